// What a tracking source delivers: one observation of the camera at one instant.
#pragma once

#include <array>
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
    // How sure the source is, where it can tell (the pattern-grid tracker, from its residuals):
    // covariance of the orientation error (rotation vector, radians, world axes) and the position
    // error (metres), row-major 6 x 6 in that order; and the standard deviation of hfov (radians).
    std::optional<std::array<double, 36>> covariance;
    double hfov_sigma = 0.0;  // 0: not reported
    // Non-null: the source looked at instant t and could not measure the camera (the reason, a
    // static string: "too few points", "no grid in view", ...). pose and the rest are meaningless;
    // fusion leans on the other sources, and a PoseBuffer ignores the sample.
    const char* lost = nullptr;
};

}  // namespace vset::tracking
