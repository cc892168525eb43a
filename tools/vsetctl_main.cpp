// vsetctl: the running daemon's status from its control interface ([control], GET /status), and
// its live adjustments (POST /control/KEY, POST /save; daemon/live_control.hpp).
//
//   vsetctl [--connect ADDR] [--token T] [--json] [--timeout S] status | sources | get PATH | reload
//   vsetctl [...] set KEY VALUE | save
//
// ADDR is what [control] listen says ("127.0.0.1:8787", "[::1]:8787", "unix:/run/vset/vsetd.sock";
// default $VSET_CONNECT, else 127.0.0.1:8787); the token defaults to $VSET_TOKEN. PATH is a dotted
// path into the status JSON (docs/status.md): "fields.delivered", "sources.head.rate_hz" (an array
// element by its "name" or its index), "genlock", or a live-adjustable key ("render.keyer.gain",
// "source.head.latency_ms": its value now). VALUE is JSON: 1.2, [0.06, 0.42, 0.09]. `reload` asks
// for a live reload (POST /reload, daemon/reload.hpp) and prints its outcome. Exit codes: 0; 1 no
// such path or key, or an HTTP error; 3 reloaded, but some changed keys need a restart; 64 usage;
// 65 the daemon refused the value (its message names the key and the allowed range); 69 the daemon
// is not reachable; 77 the token is missing or wrong; 78 the new config was refused (the old one
// keeps running).
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "daemon/control_settings.hpp"

namespace {

using nlohmann::ordered_json;

constexpr int kExitUsage = 64;
constexpr int kExitDataErr = 65;
constexpr int kExitUnavailable = 69;
constexpr int kExitNoPermission = 77;
constexpr int kExitNeedsRestart = 3;
constexpr int kExitConfig = 78;
// A reload answers when the new scene is built and swapped in: give it longer than a status.
constexpr double kReloadTimeoutS = 30.0;

void usage(std::FILE* to) {
    std::fputs(
        "usage: vsetctl [--connect ADDR] [--token TOKEN] [--json] [--timeout S] COMMAND\n"
        "  status       the daemon at a glance: fields, timing, genlock, fusion, budget, devices\n"
        "  sources      one line per tracking source: health, state, rate, last sample, rejections\n"
        "  get PATH     one value of the status JSON by dotted path (fields.delivered, sources.head.rate_hz),\n"
        "               or a live-adjustable key's value (render.keyer.gain)\n"
        "  set KEY VAL  change a live-adjustable key now (VAL is JSON: 1.2, [0.06, 0.42, 0.09])\n"
        "  save         write the changes made with set back to the config (and scene) file\n"
        "  reload       re-read the config file and apply what can change live (like systemctl reload)\n"
        "ADDR: HOST:PORT, [IPV6]:PORT or unix:/path ([control] listen; default $VSET_CONNECT or 127.0.0.1:8787)\n"
        "TOKEN: [control] token (default $VSET_TOKEN)\n",
        to);
}

std::string num(const ordered_json& v, int decimals) {
    if (!v.is_number()) {
        return "-";
    }
    char b[64];
    std::snprintf(b, sizeof b, "%.*f", decimals, v.get<double>());
    return b;
}

std::string str(const ordered_json& v) {
    return v.is_string() ? v.get<std::string>() : v.is_null() ? std::string("-") : v.dump();
}

std::string counts(const ordered_json& m) {
    std::string s;
    for (const auto& [k, v] : m.items()) {
        s += (s.empty() ? "" : ", ") + k + " " + v.dump();
    }
    return s.empty() ? "none" : s;
}

std::string names(const ordered_json& a) {
    std::string s;
    for (const auto& n : a) {
        s += (s.empty() ? "" : "+") + n.get<std::string>();
    }
    return s.empty() ? "none" : s;
}

void print_sources(const ordered_json& j) {
    std::printf("%-16s %-9s %-22s %10s %12s %10s  %s\n", "SOURCE", "HEALTH", "STATE", "RATE/s", "LAST SAMPLE",
                "SAMPLES", "REJECTED / LATENCY");
    for (const auto& s : j.at("sources")) {
        std::string extra = "rejected: " + counts(s.at("rejected"));
        const ordered_json& lat = s.at("latency");
        if (lat.is_object()) {
            extra += lat.at("estimated").get<bool>()
                         ? "; latency " + num(lat.at("estimate_ms"), 3) + " +- " + num(lat.at("sigma_ms"), 3) + " ms"
                         : "; latency: " + str(lat.at("why_not"));
        }
        const std::string age =
            s.at("last_sample_age_ms").is_number() ? num(s.at("last_sample_age_ms"), 0) + " ms" : std::string("none");
        std::printf("%-16s %-9s %-22s %10s %12s %10s  %s\n", str(s.at("name")).c_str(), str(s.at("health")).c_str(),
                    str(s.at("state")).c_str(), num(s.at("rate_hz"), 2).c_str(), age.c_str(),
                    s.at("samples_accepted").dump().c_str(), extra.c_str());
    }
}

void print_status(const ordered_json& j) {
    const auto& d = j.at("daemon");
    const auto& f = j.at("fields");
    const auto& c = f.at("cost_ms");
    const auto& g = j.at("genlock");
    const auto& t = j.at("tracking");
    const auto& cam = t.at("camera");
    const auto& b = j.at("render").at("budget");
    std::printf("vsetd %s, pid %s, up %s s, config %s\n", str(d.at("version")).c_str(), d.at("pid").dump().c_str(),
                num(d.at("uptime_s"), 1).c_str(),
                d.at("config").get<std::string>().empty() ? "(built in)" : str(d.at("config")).c_str());
    std::printf("fields:   %s delivered, %s late, %s skipped, %s without live video (%s)\n",
                f.at("delivered").dump().c_str(), f.at("late").dump().c_str(), f.at("skipped").dump().c_str(),
                f.at("video_missing").dump().c_str(), str(j.at("video").at("format")).c_str());
    std::printf("timing:   per field median %s ms, p99 %s ms, max %s ms; period %s ms\n", num(c.at("p50"), 2).c_str(),
                num(c.at("p99"), 2).c_str(), num(c.at("max"), 2).c_str(),
                num(j.at("video").at("field_period_ms"), 2).c_str());
    std::printf("genlock:  %s, %s, phase %s us, %s ppm\n", str(g.at("reference")).c_str(), str(g.at("state")).c_str(),
                num(g.at("phase_error_us"), 1).c_str(), num(g.at("frequency_offset_ppm"), 2).c_str());
    std::printf("camera:   pan %s, tilt %s, roll %s deg, hfov %s deg, at (%s, %s, %s) m; %s held, %s starved\n",
                num(cam.at("pan_deg"), 3).c_str(), num(cam.at("tilt_deg"), 3).c_str(),
                num(cam.at("roll_deg"), 3).c_str(), num(cam.at("hfov_deg"), 3).c_str(), num(cam.at("x_m"), 3).c_str(),
                num(cam.at("y_m"), 3).c_str(), num(cam.at("z_m"), 3).c_str(), t.at("held").dump().c_str(),
                t.at("starved").dump().c_str());
    const auto& fu = j.at("fusion");
    if (fu.at("method") == "filter") {
        const auto& dr = fu.at("drives");
        std::string degraded;
        for (const auto& s : fu.at("sources")) {
            if (s.at("degraded").get<bool>()) {
                degraded += "; " + str(s.at("name")) + " degraded (" + str(s.at("degraded_reason")) + ")";
            }
        }
        std::printf("fusion:   orientation <- %s, position <- %s, hfov <- %s, focus <- %s%s\n",
                    names(dr.at("orientation")).c_str(), names(dr.at("position")).c_str(), names(dr.at("hfov")).c_str(),
                    names(dr.at("focus")).c_str(), degraded.c_str());
    } else {
        std::printf("fusion:   single source \"%s\"\n", str(fu.at("camera_source")).c_str());
    }
    std::printf("budget:   %s ms%s, level %s of %s (%s), %s down, %s up\n", num(b.at("budget_ms"), 2).c_str(),
                b.at("enabled").get<bool>() ? "" : " (governor off)", b.at("level").dump().c_str(),
                b.at("max_level").dump().c_str(), str(b.at("level_name")).c_str(), b.at("steps_down").dump().c_str(),
                b.at("steps_up").dump().c_str());
    for (const auto& p : j.at("render").at("passes")) {
        if (!p.at("status").get<std::string>().empty()) {
            std::printf("pass:     %s\n", str(p.at("status")).c_str());
        }
    }
    if (const auto& in = j.at("input"); in.is_object()) {
        std::printf("input:    %s: %s, %s fields captured, %s missing\n", str(in.at("name")).c_str(),
                    str(in.at("state")).c_str(), in.at("fields_captured").dump().c_str(),
                    in.at("fields_missing").dump().c_str());
    }
    for (const auto& k : j.at("sinks")) {
        std::printf("sink:     %s: %s, %s frames written, %s dropped\n", str(k.at("name")).c_str(),
                    str(k.at("state")).c_str(), k.at("frames_written").dump().c_str(),
                    k.at("frames_dropped").dump().c_str());
    }
    for (const auto& o : j.at("tracking_outputs")) {
        std::printf("output:   %s: %s, %s of %s fields sent; dropped: %s\n", str(o.at("name")).c_str(),
                    str(o.at("state")).c_str(), o.at("sent").dump().c_str(), o.at("published").dump().c_str(),
                    counts(o.at("dropped")).c_str());
    }
    std::printf("\n");
    print_sources(j);
}

// A dotted path; array elements by "name" or index. Null when there is no such value.
const ordered_json* lookup(const ordered_json& root, std::string_view path) {
    const ordered_json* at = &root;
    while (!path.empty()) {
        const std::size_t dot = path.find('.');
        const std::string key(path.substr(0, dot));
        path = dot == std::string_view::npos ? std::string_view{} : path.substr(dot + 1);
        if (at->is_object()) {
            const auto it = at->find(key);
            if (it == at->end()) {
                return nullptr;
            }
            at = &*it;
        } else if (at->is_array()) {
            const ordered_json* found = nullptr;
            for (const auto& e : *at) {
                if (e.is_object() && e.contains("name") && e.at("name") == key) {
                    found = &e;
                }
            }
            if (!found && !key.empty() && key.find_first_not_of("0123456789") == std::string::npos &&
                std::stoul(key) < at->size()) {
                found = &(*at)[std::stoul(key)];
            }
            if (!found) {
                return nullptr;
            }
            at = found;
        } else {
            return nullptr;
        }
    }
    return at;
}

// 0 when `res` is an answer to use; else the exit code, with the reason on stderr.
int failed_request(const httplib::Result& res, const std::string& address, const std::string& token) {
    if (!res) {
        std::fprintf(stderr, "vsetctl: cannot reach vsetd at %s (%s); is it running, with a [control] table?\n",
                     address.c_str(), httplib::to_string(res.error()).c_str());
        return kExitUnavailable;
    }
    if (res->status == 401) {
        std::fprintf(stderr, "vsetctl: vsetd at %s wants its token: %s (--token or VSET_TOKEN)\n", address.c_str(),
                     token.empty() ? "none was given" : "the one given is not it");
        return kExitNoPermission;
    }
    return 0;
}

// ---------------------------------------------------------------------------------------------
// Live adjustments: set and save (POST), and get for a live key (from the status's "control").

// The value of a live-adjustable key in the status, or null.
const ordered_json* live_value(const ordered_json& status, const std::string& key) {
    const auto c = status.find("control");
    if (c == status.end() || !c->is_object()) {
        return nullptr;
    }
    const auto& values = c->at("values");
    const auto it = values.find(key);
    return it == values.end() ? nullptr : &*it;
}

// POST /control/KEY or /save; prints the daemon's answer. Returns the exit code.
int change(httplib::Client& client, const httplib::Headers& headers, const std::vector<std::string>& args, bool as_json,
           const std::string& where, const std::string& token) {
    std::string path = "/save";
    std::string body;
    if (args[0] == "set") {
        path = "/control/" + args[1];
        // JSON when it parses (numbers, arrays); otherwise as a string, which the daemon's reader
        // then refuses with its own message.
        ordered_json v = ordered_json::parse(args[2], nullptr, false);
        body = ordered_json{{"value", v.is_discarded() ? ordered_json(args[2]) : v}}.dump();
    }
    const httplib::Result res = client.Post(path, headers, body, "application/json");
    if (const int code = failed_request(res, where, token)) {
        return code;
    }
    const ordered_json j = ordered_json::parse(res->body, nullptr, false);
    if (res->status != 200) {
        const std::string why =
            j.is_object() && j.contains("error") ? str(j.at("error")) : "HTTP " + std::to_string(res->status);
        std::fprintf(stderr, "vsetctl: %s\n", why.c_str());
        return res->status == 400 ? kExitDataErr : 1;
    }
    if (as_json || j.is_discarded()) {
        std::printf("%s\n", as_json ? j.dump(2).c_str() : res->body.c_str());
    } else if (args[0] == "set") {
        std::printf("%s = %s (change %s; not saved: vsetctl save writes it to the config)\n", str(j.at("key")).c_str(),
                    j.at("value").dump().c_str(), j.at("sequence").dump().c_str());
    } else {
        for (const auto& f : j.at("files")) {
            std::printf("saved %s to %s\n", names(j.at("saved")).c_str(), str(f).c_str());
        }
        if (j.at("files").empty()) {
            std::printf("nothing to save\n");
        }
    }
    return 0;
}

// POST /reload: the outcome's message, or its JSON.
int reload_command(httplib::Client& client, const httplib::Headers& headers, const std::string& address,
                   const std::string& token, bool as_json) {
    client.set_read_timeout(static_cast<time_t>(kReloadTimeoutS), 0);
    const httplib::Result res = client.Post("/reload", headers, "", "application/json");
    if (const int code = failed_request(res, address, token)) {
        return code;
    }
    if (res->status != 200 && res->status != 422) {
        std::fprintf(stderr, "vsetctl: vsetd at %s answered HTTP %d: %s\n", address.c_str(), res->status,
                     res->body.c_str());
        return 1;
    }
    try {
        const ordered_json j = ordered_json::parse(res->body);
        const std::string result = j.at("result").get<std::string>();
        if (as_json) {
            std::printf("%s\n", j.dump(2).c_str());
        } else {
            std::fprintf(result == "refused" ? stderr : stdout, "vsetctl: reload %s: %s\n", result.c_str(),
                         str(j.at("message")).c_str());
        }
        return result == "refused" ? kExitConfig : result == "needs_restart" ? kExitNeedsRestart : 0;
    } catch (const nlohmann::json::exception& e) {
        std::fprintf(stderr, "vsetctl: vsetd at %s sent an answer this vsetctl does not understand: %s\n",
                     address.c_str(), e.what());
        return 1;
    }
}

bool valid_command(const std::vector<std::string>& args) {
    if (args.empty()) {
        return false;
    }
    const std::string& c = args[0];
    return ((c == "status" || c == "sources" || c == "save" || c == "reload") && args.size() == 1) ||
           (c == "get" && args.size() == 2) || (c == "set" && args.size() == 3);
}

}  // namespace

int main(int argc, char** argv) {
    const char* env_connect = std::getenv("VSET_CONNECT");
    const char* env_token = std::getenv("VSET_TOKEN");
    std::string connect = env_connect && *env_connect ? env_connect : vset::daemon::kDefaultControlAddress;
    std::string token = env_token ? env_token : "";
    bool as_json = false;
    double timeout_s = 3.0;
    std::vector<std::string> args;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        auto value = [&](const char* what) -> std::string {
            if (i + 1 >= argc) {
                std::fprintf(stderr, "vsetctl: %s needs %s\n", a.c_str(), what);
                std::exit(kExitUsage);
            }
            return argv[++i];
        };
        if (a == "--help" || a == "-h") {
            usage(stdout);
            return 0;
        } else if (a == "--connect") {
            connect = value("an address");
        } else if (a == "--token") {
            token = value("a token");
        } else if (a == "--json") {
            as_json = true;
        } else if (a == "--timeout") {
            timeout_s = std::atof(value("seconds").c_str());
        } else if (a.starts_with("--")) {
            std::fprintf(stderr, "vsetctl: unknown option %s\n", a.c_str());
            usage(stderr);
            return kExitUsage;
        } else {
            args.push_back(a);
        }
    }
    if (!valid_command(args)) {
        usage(stderr);
        return kExitUsage;
    }
    std::string why;
    const auto address = vset::daemon::parse_control_address(connect, why);
    if (!address) {
        std::fprintf(stderr, "vsetctl: --connect \"%s\": %s\n", connect.c_str(), why.c_str());
        return kExitUsage;
    }

    auto client = address->unix_socket ? std::make_unique<httplib::Client>(address->path)
                                       : std::make_unique<httplib::Client>(address->host, address->port);
    if (address->unix_socket) {
        client->set_address_family(AF_UNIX);
    }
    const auto secs = static_cast<time_t>(timeout_s);
    const auto usecs = static_cast<time_t>((timeout_s - static_cast<double>(secs)) * 1e6);
    client->set_connection_timeout(secs, usecs);
    client->set_read_timeout(secs, usecs);
    httplib::Headers headers;
    if (!token.empty()) {
        headers.emplace("Authorization", "Bearer " + token);
    }
    if (args[0] == "set" || args[0] == "save") {
        return change(*client, headers, args, as_json, address->text(), token);
    }
    if (args[0] == "reload") {
        return reload_command(*client, headers, address->text(), token, as_json);
    }
    const httplib::Result res = client->Get("/status", headers);
    if (const int code = failed_request(res, address->text(), token)) {
        return code;
    }
    if (res->status != 200) {
        std::fprintf(stderr, "vsetctl: vsetd at %s answered HTTP %d: %s\n", address->text().c_str(), res->status,
                     res->body.c_str());
        return 1;
    }
    ordered_json j;
    try {
        j = ordered_json::parse(res->body);
        if (args[0] == "get") {
            const ordered_json* v = live_value(j, args[1]);
            v = v ? v : lookup(j, args[1]);
            if (!v) {
                std::fprintf(stderr, "vsetctl: the status has no \"%s\" (see docs/status.md)\n", args[1].c_str());
                return 1;
            }
            if (as_json || v->is_structured()) {
                std::printf("%s\n", v->dump(2).c_str());
            } else {
                std::printf("%s\n", str(*v).c_str());
            }
        } else if (as_json) {
            std::printf("%s\n", (args[0] == "sources" ? j.at("sources") : j).dump(2).c_str());
        } else if (args[0] == "sources") {
            print_sources(j);
        } else {
            print_status(j);
        }
    } catch (const nlohmann::json::exception& e) {
        std::fprintf(stderr, "vsetctl: vsetd at %s sent a status this vsetctl does not understand: %s\n",
                     address->text().c_str(), e.what());
        return 1;
    }
    return 0;
}
