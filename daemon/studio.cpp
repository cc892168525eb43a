#include "daemon/studio.hpp"

#include <filesystem>
#include <set>

#include "config/reader.hpp"
#include "core/log.hpp"
#include "drivers/grid_source.hpp"
#include "drivers/source_settings.hpp"
#include "drivers/v4l2_capture.hpp"
#include "render/clean_plate_file.hpp"
#include "render/keyer.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_camera_input.hpp"
#include "sim/sim_device.hpp"
#include "sim/synthetic_camera.hpp"
#include "sim/synthetic_set.hpp"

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

FieldReferenceSettings read_reference(config::Table& tt) {
    FieldReferenceSettings r;
    const std::string kind = tt.choice("reference", "free-run", {"free-run", "video", "ptp"});
    r.kind = kind == "video" ? ReferenceKind::video : kind == "ptp" ? ReferenceKind::ptp : ReferenceKind::free_run;
    r.ptp_clock = tt.string("ptp_clock", r.ptp_clock);
    if (r.ptp_clock != "tai" && r.ptp_clock.rfind("/dev/ptp", 0) != 0) {
        tt.fail("ptp_clock", "expected \"tai\" or a PTP hardware clock such as \"/dev/ptp0\"");
    }
    r.pll_bandwidth_hz = tt.number("pll_bandwidth_hz", r.pll_bandwidth_hz, 0.001, 1.0);
    r.ptp_bandwidth_hz = tt.number("ptp_bandwidth_hz", r.ptp_bandwidth_hz, 0.001, 1.0);
    r.max_slew_ppm = tt.number("max_slew_ppm", r.max_slew_ppm, 1.0, 100'000.0);
    r.realign_above_fields = tt.number("realign_above_fields", r.realign_above_fields, 0.5, 1e6);
    r.lock_threshold_us = tt.number("lock_threshold_us", r.lock_threshold_us, 1.0, 10'000.0);
    r.lock_fields = static_cast<int>(tt.integer("lock_fields", r.lock_fields, 1, 10'000));
    r.holdover_after_fields = static_cast<int>(tt.integer("holdover_after_fields", r.holdover_after_fields, 1, 10'000));
    r.outlier_fields = tt.number("outlier_fields", r.outlier_fields, 0.01, 0.5);
    r.confirm_fields = static_cast<int>(tt.integer("confirm_fields", r.confirm_fields, 1, 1000));
    r.ptp_step_us = tt.number("ptp_step_us", r.ptp_step_us, 1.0, 1e6);
    r.ptp_read_window_us = tt.number("ptp_read_window_us", r.ptp_read_window_us, 1.0, 10'000.0);
    return r;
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
    t.reference = read_reference(*tt);
    tt->finish();
    return t;
}

LatencySettings read_latency(config::Table& root) {
    LatencySettings l;
    auto lt = root.table("latency");
    if (!lt) {
        return l;
    }
    l.reference = lt->string("reference", "");
    l.interval_s = lt->number("interval_s", l.interval_s, 0.5, 3600.0);
    l.window_s = lt->number("window_s", l.window_s, 2.0, 120.0);
    l.max_lag_ms = lt->number("max_lag_ms", l.max_lag_ms, 5.0, 1000.0);
    l.apply = lt->boolean("apply", l.apply);
    l.apply_below_ms = lt->number("apply_below_ms", l.apply_below_ms, 0.001, 10.0);
    lt->finish();
    return l;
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
    r.realtime_priority = static_cast<int>(rt->integer("realtime_priority", 0, 0, 99));
    rt->finish();
    return r;
}

}  // namespace

Studio load_studio(const config::Document& doc, const LoadOptions& options) {
    config::Table root = doc.root();
    Studio s;
    s.config_name = doc.file();
    s.format = read_format(root);
    s.timing = read_timing(root);
    s.run = read_run(root);
    if (auto ct = root.table("control")) {
        s.control = control_settings_from(*ct);
    }
    if (auto ft = root.table("fusion")) {
        s.fusion = tracking::fusion_config_from(*ft);
    }
    s.latency = read_latency(root);

    // The ground truth of everything simulated: read first, the input and the devices share it.
    sim::CameraScript script = sim::CameraScript::default_move();
    auto sim_table = root.table("sim");
    if (sim_table) {
        if (auto move = sim_table->table("move")) {
            script = sim::camera_script_from(*move);
        }
        // vset-sim capture-light-field's track: checked here, used there.
        if (auto light_field = sim_table->table("light_field")) {
            static_cast<void>(sim::light_field_capture_from(*light_field));
        }
        // vset-sim capture-still's camera, test cylinder and lights: the same.
        if (auto still = sim_table->table("still")) {
            static_cast<void>(sim::still_capture_from(*still));
        }
        for (const sim::SimDeviceInfo& kind : sim::sim_devices()) {
            for (auto& dev : sim_table->tables(kind.kind)) {
                if (options.simulated_devices) {
                    s.simulated_devices.push_back(kind.make(script, dev));
                }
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
        // The measurement model: the driver's defaults, then [source.fusion] (read before the
        // driver finishes the table).
        tracking::FusionSourceSettings model;
        model.name = name;
        model.observes = driver->observes;
        model.drifting = driver->drifting;
        if (auto ft = t.table("fusion")) {
            model = tracking::fusion_source_settings_from(*ft, model);
        }
        s.fusion_sources.push_back(model);
        s.lens_counts.push_back(type.starts_with("freed") || type.starts_with("canopen") || type.starts_with("modbus"));
        s.configured_latency.push_back(drivers::source_timing_from(t).latency);
        if (s.latency.reference.empty() ? (type == "grid" && !s.latency_reference) : name == s.latency.reference) {
            s.latency_reference = i;
        }
        s.sources.push_back(driver->make(name, t));
    }
    if (s.fusion.method == tracking::FusionMethod::filter) {
        int drifting = 0;
        for (std::size_t i = 0; i < s.fusion_sources.size(); ++i) {
            drifting += s.fusion_sources[i].drifting ? 1 : 0;
            if (drifting > tracking::CameraFusion::kMaxDrifting) {
                source_tables[i].fail("fusion", "at most " + std::to_string(tracking::CameraFusion::kMaxDrifting) +
                                                    " drifting sources (bias states) can be fused");
            }
        }
        if (s.fusion_sources.size() > static_cast<std::size_t>(tracking::CameraFusion::kMaxSources)) {
            source_tables.back().fail(
                "type", "at most " + std::to_string(tracking::CameraFusion::kMaxSources) + " sources can be fused");
        }
    }
    if (!s.latency.reference.empty() && !s.latency_reference) {
        root.table("latency")->fail("reference", "no [[source]] is named \"" + s.latency.reference + "\"");
    }
    if (!s.timing.camera_source.empty() && !names.contains(s.timing.camera_source)) {
        auto tt = root.table("timing");
        tt->fail("camera_source", "no [[source]] is named \"" + s.timing.camera_source + "\"");
    }

    if (auto input = root.table("input")) {
        const std::string type = input->choice("type", "sim", {"sim", "v4l2", "none"});
        if (type == "v4l2") {
            // A capture card; the simulated camera's keys do not apply and are refused.
            s.input = std::make_unique<drivers::V4l2CaptureInput>(
                "v4l2-capture", drivers::v4l2_capture_settings_from(*input, s.format));
            input->finish();
        } else {
            sim::SceneSettings scene;
            if (auto sc = input->table("scene")) {
                scene = sim::scene_settings_from(*sc);
            }
            scene.grid = board;
            // A simulated camera that is not locked to the house reference: test material for
            // [timing] reference = "video".
            sim::CameraClockError clock;
            clock.rate_ppm = input->number("clock_ppm", 0.0, -1000.0, 1000.0);
            clock.phase_ms = input->number("clock_phase_ms", 0.0, -1000.0, 1000.0);
            input->finish();
            if (type == "sim") {
                s.input = std::make_unique<sim::SimCameraInput>("sim-camera", script, scene,
                                                                sim::SimCameraInput::kDefaultRing, false, clock);
            }
        }
    }

    if (auto render = root.table("render")) {
        // A scene file is relative to the config file, as an engineer reads the config.
        s.render = render::render_settings_from(*render, std::filesystem::path(doc.file()).parent_path().string());
        if (s.render.keyer.type == render::KeyerType::clean_plate && options.load_clean_plate) {
            // Loaded here, so a missing or mismatched plate fails the config check, not the start.
            try {
                s.render.clean_plate = std::make_shared<const render::CleanPlate>(
                    render::load_clean_plate(s.render.keyer.clean_plate, s.format));
            } catch (const std::exception& e) {
                render->table("keyer")->fail("clean_plate", e.what());
            }
        }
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
    std::set<std::string> output_names;
    for (auto& t : root.tables("tracking_output")) {
        s.tracking_outputs.push_back(sinks::make_camera_output(t));
        if (!output_names.insert(s.tracking_outputs.back()->name()).second) {
            t.fail("name", "two tracking outputs are named \"" + s.tracking_outputs.back()->name() +
                               "\"; give each [[tracking_output]] its own name");
        }
    }
    root.finish();
    return s;
}

}  // namespace vset::daemon
