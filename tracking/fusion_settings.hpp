// The fusion's config: [fusion] for the filter, [source.fusion] for each source's measurement model.
//
// [fusion] (every key optional):
//   method = "filter"            "filter": every source fused; "single": one source
//                                ([timing] camera_source) interpolated by [timing] interpolation
//   smoothing = true             Rauch-Tung-Striebel with the samples after the field instant
//   smoothing_window_ms = 25     ... up to this far after it
//   motion = "constant-acceleration"   or "constant-velocity"
//   angular_jerk_deg = 300, linear_jerk_m = 30     process noise, constant acceleration
//   adaptive_noise_max = 100     the process noise rises up to this many times when the camera moves
//   angular_accel_deg = 300, linear_accel_m = 3    process noise, constant velocity
//   hfov_accel_deg = 50, focus_accel_m = 20        the lens axes (constant velocity)
//   history_ms = 500             late samples applied at their own instant within this
//   max_prediction_ms = 50       prediction past the newest sample, at most
//   gate_probability = 0.9999    Mahalanobis gate
//   restart_after_s = 2          no sample on an axis for this long: restart from the next one
// [source.fusion] (every key optional; defaults per driver, see `vsetd --list-drivers`):
//   observes = ["orientation", "position", "height", "hfov", "focus"]
//   orientation_sigma_deg, position_sigma_m, hfov_sigma_deg, focus_sigma_m
//   stamp_jitter_ms = 0          one sigma of the samples' timing error (noise along the motion)
//   use_sample_covariance = true, drifting, bias_walk_deg, bias_walk_m, bias_time_constant_s,
//   stale_after_ms = 250, reject_limit = 8
#pragma once

#include <string>

#include "tracking/fusion.hpp"

namespace vset::config {
class Table;
}

namespace vset::tracking {

enum class FusionMethod : std::uint8_t { filter, single };

struct FusionConfig {
    FusionMethod method = FusionMethod::filter;
    FusionSettings filter = default_fusion_settings();

    static FusionSettings default_fusion_settings() {
        FusionSettings s;
        // docs/accuracy-vs-time.md, section 6: constant acceleration follows the ramps of pans; a low
        // jerk holds steady shots still and the adaptive noise loosens it when the camera moves.
        s.motion = MotionModel::constant_acceleration;
        s.angular_jerk_deg = 300.0;
        s.adaptive_noise_max = 100.0;
        s.smoothing = true;  // the video delay leaves samples after each field: use them
        return s;
    }
};

// Reads [fusion] (the table itself) and finishes it.
FusionConfig fusion_config_from(config::Table& t);
// Reads [source.fusion] (the table itself) on top of `defaults` and finishes it.
FusionSourceSettings fusion_source_settings_from(config::Table& t, FusionSourceSettings defaults);

}  // namespace vset::tracking
