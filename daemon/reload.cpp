#include "daemon/reload.hpp"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <charconv>
#include <chrono>
#include <ctime>
#include <exception>

#include "config/diff.hpp"
#include "config/reader.hpp"
#include "core/log.hpp"
#include "core/parallel.hpp"
#include "daemon/field_loop.hpp"
#include "daemon/notify.hpp"

namespace vset::daemon {

namespace {

constexpr std::string_view kLiveTiming[] = {"timing.tracking_offset_ms", "timing.starve_after_ms",
                                            "timing.interpolation", "timing.max_lag_fields"};
// How long a reload waits for the loop to take its change (a frame boundary comes every few
// tens of milliseconds while it runs).
constexpr auto kApplyTimeout = std::chrono::seconds(5);
constexpr int kNice = 10;  // the reloader thread's niceness

// "source[3]..." -> 3 and the rest ("", ".latency_ms"); nullopt for any other key.
std::optional<std::pair<std::size_t, std::string_view>> source_key(std::string_view key) {
    constexpr std::string_view kPrefix = "source[";
    if (!key.starts_with(kPrefix)) {
        return std::nullopt;
    }
    std::size_t i = 0;
    const char* first = key.data() + kPrefix.size();
    const auto [end, ec] = std::from_chars(first, key.data() + key.size(), i);
    if (ec != std::errc{} || end == key.data() + key.size() || *end != ']') {
        return std::nullopt;
    }
    return std::make_pair(i, key.substr(static_cast<std::size_t>(end + 1 - key.data())));
}

// Added, removed, renamed or of another type: another device, which needs a restart.
bool source_replaced(const std::vector<std::string>& since_start, std::size_t index) {
    for (const std::string& k : since_start) {
        if (k == "source") {
            return true;
        }
        if (const auto s = source_key(k); s && s->first == index) {
            if (s->second.empty() || s->second == ".type" || s->second == ".name") {
                return true;
            }
        }
    }
    return false;
}

bool source_latency_key(std::string_view key) {
    const auto s = source_key(key);
    return s && s->second == ".latency_ms";
}

bool live_here(const std::string& key, const std::vector<std::string>& since_start) {
    if (!live_key(key)) {
        return false;
    }
    const auto s = source_key(key);
    return !s || !source_replaced(since_start, s->first);
}

std::string join(const std::vector<std::string>& keys) {
    std::string s;
    for (const std::string& k : keys) {
        s += (s.empty() ? "" : ", ") + k;
    }
    return s;
}

std::string utc_now() {
    const std::time_t t = std::time(nullptr);
    std::tm tm{};
    gmtime_r(&t, &tm);
    char b[32];
    std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", &tm);
    return b;
}

std::optional<std::string> scene_text(const Studio& s) {
    const std::string& file = s.render.scene.file;
    return file.empty() ? std::nullopt : std::optional<std::string>(config::read_config_file(file));
}

}  // namespace

bool live_key(std::string_view path) {
    if (path.starts_with("render.") || path == "render" || path.starts_with("scene:")) {
        return true;
    }
    for (const std::string_view k : kLiveTiming) {
        if (path == k) {
            return true;
        }
    }
    return source_latency_key(path);
}

ReloadPlan plan_reload(const std::vector<std::string>& since_start, const std::vector<std::string>& since_applied) {
    ReloadPlan p;
    for (const std::string& k : since_start) {
        if (!live_here(k, since_start)) {
            p.restart.push_back(k);
        }
    }
    for (const std::string& k : since_applied) {
        if (live_here(k, since_start)) {
            p.live.push_back(k);
            p.render = p.render || k.starts_with("render") || k.starts_with("scene:");
        }
    }
    return p;
}

std::vector<std::string> changed_config_keys(std::string_view config_before, std::string_view config_after,
                                             const std::optional<std::string>& scene_before,
                                             const std::optional<std::string>& scene_after) {
    std::vector<std::string> keys = config::changed_keys(config_before, config_after);
    if (scene_before && scene_after) {
        for (const std::string& k : config::changed_keys(*scene_before, *scene_after)) {
            keys.push_back("scene:" + k);
        }
    } else if (scene_before || scene_after) {  // a scene file instead of the built-in set, or back
        keys.push_back("scene:");
    }
    return keys;
}

Reloader::Reloader(std::string config_file, std::string started, const Studio& running, FieldLoop& loop,
                   Notifier& notifier)
    : config_file_(std::move(config_file)),
      running_(running),
      loop_(loop),
      notifier_(notifier),
      started_config_(std::move(started)) {
    applied_config_ = started_config_;
    try {
        started_scene_ = scene_text(running_);
    } catch (const std::exception& e) {  // gone since the start: every reload will report it
        log::warning(std::string("reload: ") + e.what());
    }
    applied_scene_ = started_scene_;
    status_.tracking_offset_ms = running_.timing.tracking_offset_ms;
    status_.starve_after_ms = running_.timing.starve_after_ms;
    status_.interpolation = running_.timing.interpolation == tracking::Interpolation::nearest ? "nearest" : "linear";
    status_.max_lag_fields = running_.timing.max_lag_fields;
    shift_.assign(running_.sources.size(), Duration{0});
    for (std::size_t i = 0; i < running_.sources.size(); ++i) {
        const Duration configured =
            i < running_.configured_latency.size() ? running_.configured_latency[i] : Duration{0};
        status_.source_latency_ms.emplace_back(running_.sources[i]->name(), configured.ms());
    }
}

Reloader::~Reloader() {
    stop();
}

void Reloader::start(std::atomic<bool>& sighup) {
    if (thread_.joinable()) {
        return;
    }
    stop_ = false;
    thread_ = std::thread([this, &sighup] {
        // Building a scene takes CPU the field loop may need: the loop wins (niceness only goes
        // up without privileges, hence a thread of its own).
        static_cast<void>(setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), kNice));
        // And it never takes OpenCV's pool, whose busy flag is process-wide: while it held it, the
        // loop's own parallel loops would run serially (core/parallel.hpp).
        serial_here = true;
        std::unique_lock lock(wake_mutex_);
        while (!stop_) {
            // The signal handler can only set a flag: it is looked at ten times a second.
            wake_.wait_for(lock, std::chrono::milliseconds(100), [this] { return stop_ || requested_ > done_; });
            const bool hup = sighup.exchange(false);
            if (stop_ || (!hup && requested_ == done_)) {
                continue;
            }
            const std::uint64_t serving = requested_;  // the requests made so far get this outcome
            lock.unlock();
            if (hup) {
                log::notice("SIGHUP: reloading " + (config_file_.empty() ? "the built-in config" : config_file_));
            }
            ReloadOutcome o = run_once();
            lock.lock();
            done_ = serving;
            outcome_ = std::move(o);
            done_cv_.notify_all();
        }
        done_cv_.notify_all();
    });
}

void Reloader::stop() {
    stopping_ = true;
    {
        const std::lock_guard lock(wake_mutex_);
        stop_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) {
        thread_.join();
    }
}

ReloadOutcome Reloader::reload() {
    std::unique_lock lock(wake_mutex_);
    if (!thread_.joinable() || stop_) {
        ReloadOutcome o;
        o.result = "refused";
        o.message = "the daemon is stopping";
        return o;
    }
    const std::uint64_t ticket = ++requested_;
    wake_.notify_all();
    done_cv_.wait(lock, [&] { return done_ >= ticket || stop_; });
    if (done_ < ticket) {
        ReloadOutcome o;
        o.result = "refused";
        o.message = "the daemon is stopping";
        return o;
    }
    return outcome_;
}

ReloadOutcome Reloader::run_once() {
    notifier_.reloading();
    ReloadOutcome o = attempt();
    o.time = utc_now();
    record(o);
    notifier_.reloaded();
    return o;
}

ReloadOutcome Reloader::attempt() {
    ReloadOutcome o;
    if (stopping_) {
        o.result = "refused";
        o.message = "the daemon is stopping";
        return o;
    }
    std::string text;
    std::optional<std::string> scene;
    Studio next;
    try {
        const bool built_in = config_file_.empty();
        text = built_in ? std::string(embedded_default_config()) : config::read_config_file(config_file_);
        LoadOptions options;
        options.simulated_devices = false;  // the running ones own their ptys and sockets
        next =
            load_studio(*config::Document::parse_string(text, built_in ? kEmbeddedConfigName : config_file_), options);
        scene = scene_text(next);
    } catch (const std::exception& e) {  // config::ConfigError: file:line:col: 'key': what
        o.result = "refused";
        o.message = e.what();
        return o;
    }
    const ReloadPlan plan = plan_reload(changed_config_keys(started_config_, text, started_scene_, scene),
                                        changed_config_keys(applied_config_, text, applied_scene_, scene));
    o.needs_restart = plan.restart;
    if (!plan.live.empty()) {
        auto change = std::make_unique<LiveChange>();
        if (plan.render) {
            try {  // off the loop: images loaded, passes built, every page touched once
                change->pipeline = std::make_unique<RenderPipeline>(next.render, running_.format);
                change->pipeline->warm_up(running_.format);
            } catch (const std::exception& e) {
                o.result = "refused";
                o.message = std::string("render: ") + e.what();
                o.needs_restart.clear();
                return o;
            }
        }
        change->timing = live_timing(next.timing);
        const std::vector<std::string> since_start = config::changed_keys(started_config_, text);
        change->latency_shift = shift_;
        for (std::size_t i = 0; i < running_.sources.size(); ++i) {
            if (i < next.configured_latency.size() && i < running_.configured_latency.size() &&
                !source_replaced(since_start, i)) {
                change->latency_shift[i] = next.configured_latency[i] - running_.configured_latency[i];
            }
        }
        const std::vector<Duration> shift = change->latency_shift;
        std::vector<std::string> pipeline_lines =
            change->pipeline ? change->pipeline->describe() : std::vector<std::string>{};
        static_cast<void>(loop_.offer(std::move(change)));
        const auto deadline = std::chrono::steady_clock::now() + kApplyTimeout;
        for (;;) {
            if (std::unique_ptr<LiveChange> done = loop_.take_applied()) {
                o.field = done->applied_field;
                break;  // `done` holds what was replaced: destroyed here, off the loop
            }
            if (stopping_ || std::chrono::steady_clock::now() > deadline) {
                if (loop_.withdraw()) {
                    o.result = "refused";
                    o.message = "the field loop did not take the change (is it stopping?)";
                    o.needs_restart.clear();
                    return o;
                }
                continue;  // it took it meanwhile
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
        for (const std::string& line : pipeline_lines) {
            log::info(line);
        }
        shift_ = shift;
        const std::lock_guard lock(status_mutex_);
        status_.tracking_offset_ms = next.timing.tracking_offset_ms;
        status_.starve_after_ms = next.timing.starve_after_ms;
        status_.interpolation = next.timing.interpolation == tracking::Interpolation::nearest ? "nearest" : "linear";
        status_.max_lag_fields = next.timing.max_lag_fields;
        for (std::size_t i = 0; i < status_.source_latency_ms.size() && i < running_.configured_latency.size(); ++i) {
            status_.source_latency_ms[i].second = (running_.configured_latency[i] + shift_[i]).ms();
        }
    }
    o.applied = plan.live;
    applied_config_ = text;
    applied_scene_ = scene;
    o.result = !o.needs_restart.empty() ? "needs_restart" : !o.applied.empty() ? "applied" : "unchanged";
    if (!o.applied.empty()) {
        o.message = "applied " + join(o.applied) + " from field " + std::to_string(o.field);
    }
    if (!o.needs_restart.empty()) {
        o.message += (o.message.empty() ? "" : "; ") + std::string("needs a restart: ") + join(o.needs_restart);
    }
    if (o.message.empty()) {
        o.message = "no change";
    }
    if (on_applied_) {
        std::vector<Duration> latency(running_.sources.size());
        for (std::size_t i = 0; i < latency.size() && i < running_.configured_latency.size(); ++i) {
            latency[i] = running_.configured_latency[i] + shift_[i];
        }
        on_applied_({next.render, text, scene, latency});
    }
    return o;
}

void Reloader::record(const ReloadOutcome& o) {
    if (o.result == "refused") {
        log::error("reload refused, the running config is unchanged: " + o.message);
    } else if (o.result == "needs_restart") {
        log::warning("reload: " + o.message);
    } else {
        log::notice("reload: " + o.message);
    }
    const std::lock_guard lock(status_mutex_);
    ++status_.requests;
    status_.applied += o.field >= 0 ? 1 : 0;
    status_.refused += o.result == "refused" ? 1 : 0;
    status_.last = o;
}

ReloadStatus Reloader::status() const {
    const std::lock_guard lock(status_mutex_);
    return status_;
}

}  // namespace vset::daemon
