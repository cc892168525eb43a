// Everything one config file describes, built but not yet started: the daemon's wiring.
// Loading validates the whole file and constructs every component without opening any device,
// so `vsetd --check-config` and a real start share one code path and fail identically.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/genlock.hpp"
#include "core/video_format.hpp"
#include "daemon/control_settings.hpp"
#include "daemon/latency_monitor.hpp"
#include "drivers/source.hpp"
#include "drivers/video_input.hpp"
#include "render/settings.hpp"
#include "sim/sim_device.hpp"
#include "sinks/camera_output.hpp"
#include "sinks/sink.hpp"
#include "tracking/fusion_settings.hpp"
#include "tracking/pose_buffer.hpp"

namespace vset::config {
class Document;
}

namespace vset::daemon {

struct TimingSettings {
    // The live video reaches the compositor this many fields after it was captured (a frame
    // store's delay): it gives late tracking samples time to arrive before they are needed.
    int video_delay_fields = 2;
    // Added to each field's capture instant when the camera is evaluated (fine trim, signed).
    double tracking_offset_ms = 0.0;
    tracking::Interpolation interpolation = tracking::Interpolation::linear;
    // A field whose newest usable sample is older than this is flagged "tracking starved".
    double starve_after_ms = 100.0;
    // When the loop falls further behind than this, it skips ahead (counted and logged).
    int max_lag_fields = 4;
    // Which source drives the camera in [fusion] method = "single" (default: the first [[source]]).
    std::string camera_source;
    // Where the field clock comes from: free run, the live video (PLL) or PTP (ST 2059-1).
    FieldReferenceSettings reference;
};

struct RunSettings {
    double duration_s = 0.0;         // 0: run until stopped
    std::string field_log;           // per-field JSON lines (diagnostics); empty: off
    double status_interval_s = 1.0;  // STATUS= and journal status cadence
    double health_log_s = 10.0;      // one health line per source this often; 0: state changes only
    int realtime_priority = 0;       // 1..99: the loop and render threads run SCHED_FIFO at it; 0: normal
};

struct Studio {
    std::string config_name;
    VideoFormat format;
    TimingSettings timing;
    RunSettings run;
    ControlSettings control;  // [control]: the status interface
    render::RenderSettings render;
    std::vector<std::unique_ptr<drivers::TrackingSource>> sources;
    // How the sources become one camera, and each source's measurement model (same order).
    tracking::FusionConfig fusion;
    std::vector<tracking::FusionSourceSettings> fusion_sources;
    // Per source: its zoom_raw / focus_raw are encoder counts (FreeD, CAN, Modbus), which the
    // tracking outputs pass through so other engines keep their own lens calibration.
    std::vector<bool> lens_counts;
    // Latency estimation ([latency]): against which source, and each source's configured latency.
    LatencySettings latency;
    std::optional<std::size_t> latency_reference;
    std::vector<Duration> configured_latency;
    std::unique_ptr<drivers::VideoInput> input;
    std::vector<std::unique_ptr<sinks::Sink>> sinks;
    // Tracking outputs: every field's camera re-published (FreeD, OpenTrackIO), the tracking hub.
    std::vector<std::unique_ptr<sinks::CameraOutput>> tracking_outputs;
    // Devices simulated inside the daemon (the embedded studio): they speak real bytes over
    // real transports to the daemon's own drivers.
    std::vector<std::unique_ptr<sim::SimulatedDevice>> simulated_devices;
};

struct LoadOptions {
    // Read the clean-plate keyer's plate file; off when the run is to capture it.
    bool load_clean_plate = true;
    // Build the [sim] devices. Off for a live reload's check beside the running daemon: making
    // one may open its transport (a pty and its symlink), which the running devices own; their
    // tables are then only checked at the next start.
    bool simulated_devices = true;
};

// Validates and builds; throws config::ConfigError (file:line:col: key: expectation).
Studio load_studio(const config::Document& doc, const LoadOptions& options = {});

// The built-in simulated studio (config/examples/studio-sim.toml, compiled in), and the name its
// messages give as the file.
std::string_view embedded_default_config();
inline constexpr const char* kEmbeddedConfigName = "<built-in studio-sim.toml>";

}  // namespace vset::daemon
