// What a tracking source delivers: one observation of the camera at one instant.
#pragma once

#include <cstdint>
#include <optional>

#include "core/time.hpp"
#include "tracking/camera.hpp"

namespace vset::tracking {

struct TrackingSample {
    MonoInstant t;               // the instant the sample describes: receive stamp minus source latency
    MonoInstant received;        // when it reached the host (kernel receive timestamp where available)
    std::uint32_t sequence = 0;  // per-source arrival counter
    Pose pose;                   // camera pose in the studio world (mount transform applied)
    double hfov = 0.0;           // horizontal field of view (radians) from the lens model; 0: not reported
    double focus_m = 0.0;        // focus distance (metres); 0: not reported
    double iris_fstop = 0.0;     // iris F-number; 0: not reported
    double zoom_raw = 0.0;       // raw lens encoder counts, kept for diagnostics and lens calibration
    double focus_raw = 0.0;
};

}  // namespace vset::tracking
