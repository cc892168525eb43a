// vset-sim: the simulated FreeD device of the simulated studio, and a ground-truth oracle.
//
//   vset-sim [--config FILE] [--freed HOST:PORT] [--rate R] [--latency-ms L] [--noise-deg S]
//            [--duration SECONDS] [--camera-id N]
//   vset-sim truth --at-ns T [--config FILE]
//   vset-sim frame --at-ns T --png OUT.png [--config FILE]
//   vset-sim capture-light-field --out DIR [--images N] [--config FILE]
//   vset-sim capture-still --out DIR [--config FILE]
//   vset-sim estimate-modes --still INDEX --out MODES [--cylinder X,Y] [--radius R] [--height H]
//            [--threshold T] IMAGE...
#include <signal.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <iostream>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/row_codec.hpp"
#include "core/video_format.hpp"
#include "sim/camera_script.hpp"
#include "sim/freed_sender.hpp"
#include "sim/sim_device.hpp"
#include "sim/synthetic_camera.hpp"
#include "sim/synthetic_set.hpp"
#include "tracking/grid_board.hpp"

namespace {

using namespace vset;

constexpr const char* kUsage =
    "usage: vset-sim [--config FILE] [--freed HOST:PORT] [--rate R] [--latency-ms L] [--noise-deg S]\n"
    "                [--duration SECONDS] [--camera-id N]\n"
    "       vset-sim truth --at-ns T [--config FILE]\n"
    "       vset-sim frame --at-ns T --png OUT.png [--config FILE]\n"
    "       vset-sim capture-light-field --out DIR [--images N] [--config FILE]\n"
    "       vset-sim capture-still --out DIR [--config FILE]\n"
    "       vset-sim estimate-modes --still INDEX --out MODES [--cylinder X,Y] [--radius R] [--height H]\n"
    "                [--threshold T] IMAGE...\n"
    "\n"
    "Sends the ground-truth camera move as FreeD D1 over UDP until SIGINT/SIGTERM or the duration,\n"
    "then prints a summary. Sample k describes the camera at k / rate seconds of CLOCK_MONOTONIC and\n"
    "is sent `latency` later; the spare field carries k mod 65536.\n"
    "\n"
    "  --config FILE      read [sim.move] and [sim.freed] (or the daemon's [[sim.freed]] devices, all\n"
    "                     run; the options below then apply to each) from a TOML file, and run\n"
    "                     every other simulated device it has ([[sim.flock]], [[sim.modbus]], ...;\n"
    "                     vsetd --list-drivers names them)\n"
    "  --freed HOST:PORT  destination (default 127.0.0.1:40000; IPv6 as [ADDR]:PORT)\n"
    "  --rate R           samples per second: 50, 59.94, 60000/1001 ... (default 60000/1001)\n"
    "  --latency-ms L     send each sample L ms after its instant (default 0)\n"
    "  --noise-deg S      Gaussian noise sigma on pan, tilt and roll, degrees (default 0)\n"
    "  --duration SECONDS stop after this long (default: run until a signal)\n"
    "  --camera-id N      FreeD camera id 0..255 (default 1)\n"
    "  truth --at-ns T    print the ground-truth camera at CLOCK_MONOTONIC instant T as one JSON line\n"
    "  frame --at-ns T --png OUT.png\n"
    "                     write the simulated camera's picture at T (the config's [video] format,\n"
    "                     [input.scene] and [grid] board; both fields of an interlaced frame with the\n"
    "                     camera at T) as an 8-bit BT.709 PNG, and print the ground truth as for truth\n"
    "  capture-light-field --out DIR [--images N]\n"
    "                     capture a linear-track light field of the synthetic set (sim/synthetic_set.hpp):\n"
    "                     N images (default 16, or the config's [sim.light_field] images) along the\n"
    "                     config's [sim.light_field] track, as DIR/lf_NNN.png (8-bit sRGB) and\n"
    "                     DIR/index.toml, the index a scene's [background] type = \"light_field\" reads\n"
    "  capture-still --out DIR\n"
    "                     capture a single still image of the synthetic set and its shadow modes\n"
    "                     (render/shadow_modes.hpp) with the config's [sim.still] camera, test cylinder\n"
    "                     and [[sim.still.light]] lights: DIR/still.png and DIR/index.toml (what a scene's\n"
    "                     [background] type = \"still\" reads), DIR/object_NNN.png (the test cylinder\n"
    "                     standing in light N), and the modes estimated from them, DIR/modes.toml (what a\n"
    "                     scene's [shadow] modes reads) with DIR/attenuation_NNN.png\n"
    "  estimate-modes --still INDEX --out MODES IMAGE...\n"
    "                     estimate shadow modes from photographs (render/shadow_modes.hpp): INDEX is the\n"
    "                     still's index (the photo without the test object and its capture camera), each\n"
    "                     IMAGE the same view with the test cylinder standing in one light; writes MODES\n"
    "                     and attenuation_NNN.png beside it. The cylinder: --cylinder X,Y (its base,\n"
    "                     metres, default 0,3.5), --radius R (0.15 m), --height H (1.8 m); --threshold T\n"
    "                     (0.08): the least darkening counted as shadow\n";

struct Usage : std::runtime_error {
    using std::runtime_error::runtime_error;
};

double parse_double(const std::string& opt, const std::string& v, double lo, double hi) {
    std::size_t used = 0;
    double d = 0.0;
    try {
        d = std::stod(v, &used);
    } catch (const std::exception&) {
        used = 0;
    }
    if (used != v.size() || v.empty() || !std::isfinite(d) || d < lo || d > hi) {
        throw Usage(opt + ": expected a number from " + std::to_string(lo) + " to " + std::to_string(hi) + ", got '" +
                    v + "'");
    }
    return d;
}

long long parse_int(const std::string& opt, const std::string& v, long long lo, long long hi) {
    std::size_t used = 0;
    long long n = 0;
    try {
        n = std::stoll(v, &used);
    } catch (const std::exception&) {
        used = 0;
    }
    if (used != v.size() || v.empty() || n < lo || n > hi) {
        throw Usage(opt + ": expected an integer from " + std::to_string(lo) + " to " + std::to_string(hi) + ", got '" +
                    v + "'");
    }
    return n;
}

struct Options {
    bool capture_light_field = false;
    bool capture_still = false;
    bool estimate_modes = false;
    std::optional<std::string> still_index;
    render::TestCylinder cylinder;
    double threshold = 0.08;
    std::vector<std::string> images_in;
    std::optional<std::string> out;
    std::optional<int> images;
    bool truth = false;
    bool frame = false;
    std::optional<std::string> png;
    std::optional<std::int64_t> at_ns;
    std::optional<std::string> config;
    std::optional<std::string> freed;
    std::optional<std::string> rate;
    std::optional<double> latency_ms;
    std::optional<double> noise_deg;
    std::optional<double> duration_s;
    std::optional<int> camera_id;
};

Options parse_args(int argc, char** argv) {
    Options o;
    std::vector<std::string> args(argv + 1, argv + argc);
    std::size_t i = 0;
    if (!args.empty() && args[0] == "truth") {
        o.truth = true;
        i = 1;
    } else if (!args.empty() && args[0] == "capture-light-field") {
        o.capture_light_field = true;
        i = 1;
    } else if (!args.empty() && args[0] == "capture-still") {
        o.capture_still = true;
        i = 1;
    } else if (!args.empty() && args[0] == "estimate-modes") {
        o.estimate_modes = true;
        i = 1;
    } else if (!args.empty() && args[0] == "frame") {
        o.truth = o.frame = true;  // frame takes truth's options, and --png
        i = 1;
    }
    auto value = [&](const std::string& opt) -> std::string {
        if (i + 1 >= args.size()) {
            throw Usage(opt + " needs a value");
        }
        return args[++i];
    };
    for (; i < args.size(); ++i) {
        const std::string& a = args[i];
        if (a == "--help" || a == "-h") {
            std::cout << kUsage;
            std::exit(0);
        } else if (a == "--config") {
            o.config = value(a);
        } else if (o.capture_light_field && a == "--out") {
            o.out = value(a);
        } else if (o.capture_light_field && a == "--images") {
            o.images = static_cast<int>(parse_int(a, value(a), 2, 1024));
        } else if (o.capture_light_field) {
            throw Usage("unknown argument '" + a + "' for 'capture-light-field'");
        } else if (o.capture_still && a == "--out") {
            o.out = value(a);
        } else if (o.capture_still) {
            throw Usage("unknown argument '" + a + "' for 'capture-still'");
        } else if (o.estimate_modes && a == "--still") {
            o.still_index = value(a);
        } else if (o.estimate_modes && a == "--out") {
            o.out = value(a);
        } else if (o.estimate_modes && a == "--cylinder") {
            const std::string v = value(a);
            const std::size_t comma = v.find(',');
            if (comma == std::string::npos) {
                throw Usage("--cylinder: expected X,Y in metres, got '" + v + "'");
            }
            o.cylinder.base = {parse_double(a, v.substr(0, comma), -1e4, 1e4),
                               parse_double(a, v.substr(comma + 1), -1e4, 1e4)};
        } else if (o.estimate_modes && a == "--radius") {
            o.cylinder.radius_m = parse_double(a, value(a), 0.001, 100.0);
        } else if (o.estimate_modes && a == "--height") {
            o.cylinder.height_m = parse_double(a, value(a), 0.001, 100.0);
        } else if (o.estimate_modes && a == "--threshold") {
            o.threshold = parse_double(a, value(a), 0.001, 0.999);
        } else if (o.estimate_modes && !a.empty() && a[0] != '-') {
            o.images_in.push_back(a);
        } else if (o.estimate_modes) {
            throw Usage("unknown argument '" + a + "' for 'estimate-modes'");
        } else if (o.frame && a == "--png") {
            o.png = value(a);
        } else if (o.truth && a == "--at-ns") {
            o.at_ns = parse_int(a, value(a), INT64_MIN, INT64_MAX);
        } else if (!o.truth && a == "--freed") {
            o.freed = value(a);
        } else if (!o.truth && a == "--rate") {
            o.rate = value(a);
        } else if (!o.truth && a == "--latency-ms") {
            o.latency_ms = parse_double(a, value(a), 0.0, 1000.0);
        } else if (!o.truth && a == "--noise-deg") {
            o.noise_deg = parse_double(a, value(a), 0.0, 10.0);
        } else if (!o.truth && a == "--duration") {
            o.duration_s = parse_double(a, value(a), 0.0, 1e7);
        } else if (!o.truth && a == "--camera-id") {
            o.camera_id = static_cast<int>(parse_int(a, value(a), 0, 255));
        } else {
            throw Usage("unknown argument '" + a + "'" + (o.frame ? " for 'frame'" : o.truth ? " for 'truth'" : ""));
        }
    }
    if (o.truth && !o.at_ns) {
        throw Usage(std::string(o.frame ? "frame" : "truth") + " needs --at-ns T");
    }
    if (o.capture_light_field && !o.out) {
        throw Usage("capture-light-field needs --out DIR");
    }
    if (o.estimate_modes && (!o.still_index || !o.out || o.images_in.empty())) {
        throw Usage("estimate-modes needs --still INDEX, --out MODES and one or more images");
    }
    if (o.capture_still && !o.out) {
        throw Usage("capture-still needs --out DIR");
    }
    if (o.frame && !o.png) {
        throw Usage("frame needs --png OUT.png");
    }
    return o;
}

// Reads [sim.move] and [sim.freed] (one table, or the daemon's [[sim.freed]] array of devices);
// other sections belong to the daemon and are left alone.
// Reads [sim.move], the FreeD devices (a single [sim.freed] table or the daemon's array), and
// every other [[sim.<kind>]] device of the table in sim/sim_devices.cpp. A config with devices
// of other kinds but no FreeD one runs only those.
void read_config(const std::string& path, sim::CameraScript& script, std::vector<sim::FreedSenderSettings>& freed,
                 std::vector<std::unique_ptr<sim::SimulatedDevice>>& others) {
    auto doc = config::Document::parse_file(path);
    config::Table root = doc->root();
    auto sim_table = root.table("sim");
    if (!sim_table) {
        return;
    }
    if (auto move = sim_table->table("move")) {
        script = sim::camera_script_from(*move);
    }
    for (const sim::SimDeviceInfo& kind : sim::sim_devices()) {
        if (kind.kind == "freed") {
            continue;
        }
        for (auto& t : sim_table->tables(kind.kind)) {
            others.push_back(kind.make(script, t));
        }
    }
    if (!sim_table->has("freed")) {
        if (!others.empty()) {
            freed.clear();
        }
        return;
    }
    std::optional<config::Table> single;
    try {
        single = sim_table->table("freed");
    } catch (const config::ConfigError&) {
        // Not a table: the daemon's form, an array of tables (tables() reports anything else).
    }
    freed.clear();
    if (single) {
        freed.push_back(sim::freed_sender_settings_from(*single));
        return;
    }
    for (auto& t : sim_table->tables("freed")) {
        freed.push_back(sim::freed_sender_settings_from(t));
    }
}

void print_truth(const sim::CameraScript& script, std::int64_t t_ns) {
    const MonoInstant t{t_ns};
    const sim::Keyframe k = script.sample_at(t);
    const tracking::CameraState s = script.at(t);
    const glm::dquat& q = s.pose.orientation;
    std::printf(
        "{\"t_ns\":%lld,\"script_s\":%.9f,\"pan_deg\":%.9f,\"tilt_deg\":%.9f,\"roll_deg\":%.9f,"
        "\"x_m\":%.9f,\"y_m\":%.9f,\"z_m\":%.9f,\"hfov_deg\":%.9f,\"focus_m\":%.9f,"
        "\"quat_wxyz\":[%.12f,%.12f,%.12f,%.12f],\"angular_speed_deg_s\":%.6f}\n",
        static_cast<long long>(t_ns), k.t_s, k.pan_deg, k.tilt_deg, k.roll_deg, k.x_m, k.y_m, k.z_m, k.hfov_deg,
        k.focus_m, q.w, q.x, q.y, q.z, tracking::rad_to_deg(script.angular_speed(t)));
}

// The simulated camera's picture at t: what the daemon's [input] type = "sim" would capture.
void write_frame(const std::optional<std::string>& config, const sim::CameraScript& script, std::int64_t t_ns,
                 const std::string& png) {
    VideoFormat format = *find_format("1080i59.94");
    sim::SceneSettings scene;
    if (config) {
        auto doc = config::Document::parse_file(*config);
        config::Table root = doc->root();
        if (auto video = root.table("video")) {
            const std::string name = video->string("format", format.name);
            const auto f = find_format(name);
            if (!f) {
                video->fail("format", "expected one of " + known_format_names() + ", got \"" + name + "\"");
            }
            format = *f;
        }
        if (auto input = root.table("input")) {
            if (auto sc = input->table("scene")) {
                scene = sim::scene_settings_from(*sc);
            }
        }
        if (auto g = root.table("grid")) {
            scene.grid = std::make_shared<const tracking::GridBoard>(tracking::grid_board_settings_from(*g));
        }
    }
    sim::SyntheticCamera camera(format, scene);
    const tracking::CameraState state = script.at(MonoInstant{t_ns});
    Image422 frame;
    frame.create(format.width, format.height);
    Image422 field;
    for (int parity = 0; parity < format.fields_per_frame(); ++parity) {
        camera.render(state, parity, static_cast<std::uint64_t>(t_ns), field);
        if (format.interlaced()) {
            weave_field(field, parity, frame);
        } else {
            field.copy_to(frame);
        }
    }
    const RowCodec codec(format.matrix);
    cv::Mat bgr(format.height, format.width, CV_8UC3);
    std::vector<float> r(static_cast<std::size_t>(format.width)), g(r.size()), b(r.size());
    for (int row = 0; row < format.height; ++row) {
        codec.decode(frame.y.ptr<std::uint8_t>(row), frame.cb.ptr<std::uint8_t>(row), frame.cr.ptr<std::uint8_t>(row),
                     format.width, r.data(), g.data(), b.data());
        auto* out = bgr.ptr<std::uint8_t>(row);
        for (int c = 0; c < format.width; ++c) {
            const auto u = static_cast<std::size_t>(c);
            out[3 * c] = static_cast<std::uint8_t>(std::lround(255.f * std::clamp(oetf_709(b[u]), 0.f, 1.f)));
            out[3 * c + 1] = static_cast<std::uint8_t>(std::lround(255.f * std::clamp(oetf_709(g[u]), 0.f, 1.f)));
            out[3 * c + 2] = static_cast<std::uint8_t>(std::lround(255.f * std::clamp(oetf_709(r[u]), 0.f, 1.f)));
        }
    }
    if (!cv::imwrite(png, bgr)) {
        throw std::runtime_error("cannot write " + png);
    }
    std::fprintf(stderr, "vset-sim: wrote %s (%s, %s)\n", png.c_str(), format.name.c_str(),
                 scene.grid ? "with the [grid] board" : "no [grid] board");
}

// The synthetic set's light field along the config's [sim.light_field] track.
void capture_light_field(const Options& o) {
    sim::LightFieldCapture capture;
    if (o.config) {
        auto doc = config::Document::parse_file(*o.config);
        config::Table root = doc->root();
        if (auto sim_table = root.table("sim")) {
            if (auto lf = sim_table->table("light_field")) {
                capture = sim::light_field_capture_from(*lf);
            }
        }
    }
    if (o.images) {
        capture.images = *o.images;
    }
    const std::string index = sim::capture_light_field(sim::SyntheticSet{}, capture, *o.out);
    std::printf("vset-sim: wrote %d images of %d x %d and %s\n", capture.images, capture.width, capture.height,
                index.c_str());
}

// One line per estimated mode.
void print_modes(const std::vector<render::ShadowModeEstimate>& modes) {
    for (std::size_t i = 0; i < modes.size(); ++i) {
        const render::ShadowModeEstimate& m = modes[i];
        if (m.visible) {
            std::printf("  mode %zu: strength %.3f, light %.1f deg above the floor toward azimuth %.1f deg%s\n", i,
                        m.strength, tracking::rad_to_deg(m.elevation),
                        tracking::rad_to_deg(std::atan2(m.direction.x, m.direction.y)),
                        m.clipped ? " (shadow cut by the photo's edge)" : "");
        } else {
            std::printf("  mode %zu: %s\n", i, m.problem.c_str());
        }
    }
}

// The synthetic set's still image and its shadow modes, with the config's [sim.still].
void capture_still(const Options& o) {
    sim::StillCapture capture;
    if (o.config) {
        auto doc = config::Document::parse_file(*o.config);
        config::Table root = doc->root();
        if (auto sim_table = root.table("sim")) {
            if (auto still = sim_table->table("still")) {
                capture = sim::still_capture_from(*still);
            }
        }
    }
    const std::vector<render::ShadowModeEstimate> modes = sim::capture_still(sim::SyntheticSet{}, capture, *o.out);
    std::printf("vset-sim: wrote the still (%d x %d) and %zu images with the test object to %s\n", capture.width,
                capture.height, modes.size(), o.out->c_str());
    print_modes(modes);
}

// Shadow modes from photographs: the still's index and one image per light.
void estimate_modes(const Options& o) {
    const std::vector<render::ShadowModeEstimate> modes =
        render::estimate_shadow_modes(*o.still_index, o.images_in, o.cylinder, *o.out, o.threshold);
    std::printf("vset-sim: wrote %s\n", o.out->c_str());
    print_modes(modes);
}

// Command-line settings override the config's, on every device.
void apply_overrides(const Options& o, sim::FreedSenderSettings& fs) {
    if (o.freed) {
        try {
            sim::parse_host_port(*o.freed, fs.host, fs.port);
        } catch (const std::invalid_argument& e) {
            throw Usage(std::string("--freed: ") + e.what());
        }
    }
    if (o.rate) {
        try {
            fs.rate = parse_rate(*o.rate);
        } catch (const std::invalid_argument& e) {
            throw Usage(std::string("--rate: ") + e.what());
        }
        if (fs.rate.value() > 1000.0) {
            throw Usage("--rate: at most 1000 samples per second");
        }
    }
    if (o.latency_ms) {
        fs.latency_ms = *o.latency_ms;
    }
    if (o.noise_deg) {
        fs.noise_angle_deg = *o.noise_deg;
    }
    if (o.camera_id) {
        fs.camera_id = static_cast<std::uint8_t>(*o.camera_id);
    }
}

int run_senders(const Options& o, const sim::CameraScript& script, std::vector<sim::FreedSenderSettings> devices,
                std::vector<std::unique_ptr<sim::SimulatedDevice>> others) {
    if (devices.empty() && others.empty()) {
        throw Usage("the config's [[sim.freed]] array is empty: no device to run");
    }
    for (auto& fs : devices) {
        apply_overrides(o, fs);
    }

    // Signals are taken synchronously by this thread; the sender threads inherit the mask.
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGINT);
    sigaddset(&set, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &set, nullptr);

    std::vector<std::unique_ptr<sim::FreedSender>> senders;
    for (const auto& fs : devices) {
        senders.push_back(std::make_unique<sim::FreedSender>(script, fs));
    }
    const MonoInstant began = now_monotonic();
    for (std::size_t i = 0; i < senders.size(); ++i) {
        const auto& fs = devices[i];
        senders[i]->start();
        std::fprintf(stderr, "vset-sim: sending FreeD to %s:%u at %s Hz, latency %.3f ms, camera %u\n", fs.host.c_str(),
                     static_cast<unsigned>(fs.port), fs.rate.str().c_str(), fs.latency_ms,
                     static_cast<unsigned>(fs.camera_id));
    }
    for (auto& d : others) {
        d->start();
        std::fprintf(stderr, "vset-sim: running %s\n", d->describe().c_str());
    }
    const char* why = "duration reached";
    for (;;) {
        timespec wait{0, 200'000'000};
        if (o.duration_s) {
            const double left = *o.duration_s - (now_monotonic() - began).seconds();
            if (left <= 0.0) {
                break;
            }
            if (left < 0.2) {
                wait.tv_nsec = static_cast<long>(left * 1e9);
            }
        }
        const int sig = sigtimedwait(&set, nullptr, &wait);
        if (sig == SIGINT || sig == SIGTERM) {
            why = sig == SIGINT ? "SIGINT" : "SIGTERM";
            break;
        }
    }
    sim::FreedSenderCounters c;
    for (auto& sender : senders) {
        sender->stop();
        const sim::FreedSenderCounters d = sender->counters();
        c.sent += d.sent, c.corrupted += d.corrupted, c.dropped += d.dropped, c.skipped += d.skipped;
        c.send_errors += d.send_errors;
    }
    for (auto& d : others) {
        d->stop();
        std::printf("vset-sim: %s: %s\n", d->describe().c_str(), d->summary().c_str());
    }
    std::printf(
        "vset-sim: %s after %.3f s: %zu device(s) sent %llu datagrams (%llu corrupted), dropped %llu, skipped %llu, "
        "send errors %llu\n",
        why, (now_monotonic() - began).seconds(), senders.size(), static_cast<unsigned long long>(c.sent),
        static_cast<unsigned long long>(c.corrupted), static_cast<unsigned long long>(c.dropped),
        static_cast<unsigned long long>(c.skipped), static_cast<unsigned long long>(c.send_errors));
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    try {
        const Options o = parse_args(argc, argv);
        if (o.capture_light_field) {
            capture_light_field(o);
            return 0;
        }
        if (o.capture_still) {
            capture_still(o);
            return 0;
        }
        if (o.estimate_modes) {
            estimate_modes(o);
            return 0;
        }
        sim::CameraScript script = sim::CameraScript::default_move();
        std::vector<sim::FreedSenderSettings> devices(1);
        std::vector<std::unique_ptr<sim::SimulatedDevice>> others;
        if (o.config) {
            read_config(*o.config, script, devices, others);
        }
        if (o.frame) {
            write_frame(o.config, script, *o.at_ns, *o.png);
        }
        if (o.truth) {
            print_truth(script, *o.at_ns);
            return 0;
        }
        return run_senders(o, script, std::move(devices), std::move(others));
    } catch (const Usage& e) {
        std::fprintf(stderr, "vset-sim: %s\n(see vset-sim --help)\n", e.what());
        return 2;
    } catch (const config::ConfigError& e) {
        std::fprintf(stderr, "vset-sim: config error: %s\n", e.what());
        return 2;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "vset-sim: %s\n", e.what());
        return 1;
    }
}
