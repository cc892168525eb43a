#include "daemon/studio.hpp"

#include <set>

#include "config/reader.hpp"
#include "core/log.hpp"
#include "drivers/grid_source.hpp"
#include "render/keyer.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_camera_input.hpp"
#include "sim/sim_device.hpp"
#include "sim/synthetic_camera.hpp"

namespace vset::daemon {

namespace {

std::string driver_names() {
    std::string s;
    for (const auto& d : drivers::drivers()) {
        s += (s.empty() ? "\"" : ", \"") + d.type + "\"";
    }
    return s;
}

VideoFormat read_format(config::Table& root) {
    auto video = root.table("video");
    if (!video) {
        return *find_format("1080i59.94");
    }
    const std::string name = video->string("format", "1080i59.94");
    const auto f = find_format(name);
    if (!f) {
        video->fail("format", "expected one of " + known_format_names() + ", got \"" + name + "\"");
    }
    video->finish();
    return *f;
}

TimingSettings read_timing(config::Table& root) {
    TimingSettings t;
    auto tt = root.table("timing");
    if (!tt) {
        return t;
    }
    t.video_delay_fields = static_cast<int>(tt->integer("video_delay_fields", t.video_delay_fields, 0, 16));
    t.tracking_offset_ms = tt->number("tracking_offset_ms", t.tracking_offset_ms, -1000.0, 1000.0);
    t.interpolation = tt->choice("interpolation", "linear", {"linear", "nearest"}) == "nearest"
                          ? tracking::Interpolation::nearest
                          : tracking::Interpolation::linear;
    t.starve_after_ms = tt->number("starve_after_ms", t.starve_after_ms, 1.0, 60'000.0);
    t.max_lag_fields = static_cast<int>(tt->integer("max_lag_fields", t.max_lag_fields, 1, 600));
    t.camera_source = tt->string("camera_source", "");
    tt->finish();
    return t;
}

RunSettings read_run(config::Table& root) {
    RunSettings r;
    auto rt = root.table("run");
    if (!rt) {
        return r;
    }
    r.duration_s = rt->number("duration_s", r.duration_s, 0.0, 1e9);
    r.field_log = rt->string("field_log", "");
    r.status_interval_s = rt->number("status_interval_s", r.status_interval_s, 0.1, 3600.0);
    r.health_log_s = rt->number("health_log_s", r.health_log_s, 0.0, 86400.0);
    rt->finish();
    return r;
}

}  // namespace

Studio load_studio(const config::Document& doc) {
    config::Table root = doc.root();
    Studio s;
    s.config_name = doc.file();
    s.format = read_format(root);
    s.timing = read_timing(root);
    s.run = read_run(root);

    // The ground truth of everything simulated: read first, the input and the devices share it.
    sim::CameraScript script = sim::CameraScript::default_move();
    auto sim_table = root.table("sim");
    if (sim_table) {
        if (auto move = sim_table->table("move")) {
            script = sim::camera_script_from(*move);
        }
        for (const sim::SimDeviceInfo& kind : sim::sim_devices()) {
            for (auto& dev : sim_table->tables(kind.kind)) {
                s.simulated_devices.push_back(kind.make(script, dev));
            }
        }
        sim_table->finish();
    }

    // The tracking grid on the backing: the grid source measures it, the simulated camera shows it.
    std::shared_ptr<const tracking::GridBoard> board;
    if (auto g = root.table("grid")) {
        board = std::make_shared<const tracking::GridBoard>(tracking::grid_board_settings_from(*g));
    }

    std::set<std::string> names;
    auto source_tables = root.tables("source");
    for (std::size_t i = 0; i < source_tables.size(); ++i) {
        auto& t = source_tables[i];
        const std::string type = t.require_string("type");
        const drivers::DriverInfo* driver = drivers::find_driver(type);
        if (!driver) {
            t.fail("type", "unknown tracking driver \"" + type + "\"; this build has " + driver_names());
        }
        const std::string name = t.string("name", type + "-" + std::to_string(i));
        if (!names.insert(name).second) {
            t.fail("name", "two sources are named \"" + name + "\"; names must be unique");
        }
        s.sources.push_back(driver->make(name, t));
    }
    if (!s.timing.camera_source.empty() && !names.contains(s.timing.camera_source)) {
        auto tt = root.table("timing");
        tt->fail("camera_source", "no [[source]] is named \"" + s.timing.camera_source + "\"");
    }

    if (auto input = root.table("input")) {
        const std::string type = input->choice("type", "sim", {"sim", "none"});
        sim::SceneSettings scene;
        if (auto sc = input->table("scene")) {
            scene = sim::scene_settings_from(*sc);
        }
        scene.grid = board;
        input->finish();
        if (type == "sim") {
            s.input = std::make_unique<sim::SimCameraInput>("sim-camera", script, scene);
        }
    }

    if (auto render = root.table("render")) {
        s.render = render::render_settings_from(*render);
    } else {
        s.render = render::default_render_settings();
    }

    // Grid sources watch the live video and mask the talent with the keyer's matte.
    for (std::size_t i = 0; i < s.sources.size(); ++i) {
        auto* grid = dynamic_cast<drivers::GridSource*>(s.sources[i].get());
        if (!grid) {
            continue;
        }
        if (!board) {
            source_tables[i].fail("type", "a grid source needs the board: add a [grid] table");
        }
        if (!s.input) {
            // Like a device that is not plugged in: the config is fine, the source reports it.
            log::warning(
                "source \"" + grid->name() +
                "\": a grid source measures the live video, and [input] has none: it stays \"no video input\"");
        }
        grid->attach(
            s.input.get(), s.format, board,
            render::matte_function(std::make_shared<const render::LinearKeyer>(s.render.keyer, s.format.matrix)));
    }

    std::set<std::string> sink_names;
    for (auto& t : root.tables("sink")) {
        s.sinks.push_back(sinks::make_sink(t));
        if (!sink_names.insert(s.sinks.back()->name()).second) {
            t.fail("name", "two sinks are named \"" + s.sinks.back()->name() + "\"; give each [[sink]] its own name");
        }
    }
    root.finish();
    return s;
}

}  // namespace vset::daemon
