#include "tracking/fusion_settings.hpp"

#include "config/reader.hpp"

namespace vset::tracking {

FusionConfig fusion_config_from(config::Table& t) {
    FusionConfig c;
    FusionSettings& f = c.filter;
    c.method =
        t.choice("method", "filter", {"filter", "single"}) == "single" ? FusionMethod::single : FusionMethod::filter;
    f.motion = t.choice("motion", "constant-acceleration", {"constant-velocity", "constant-acceleration"}) ==
                       "constant-velocity"
                   ? MotionModel::constant_velocity
                   : MotionModel::constant_acceleration;
    f.smoothing = t.boolean("smoothing", f.smoothing);
    f.smoothing_window = Duration::from_ms(t.number("smoothing_window_ms", f.smoothing_window.ms(), 1.0, 1000.0));
    f.angular_accel_deg = t.number("angular_accel_deg", f.angular_accel_deg, 0.01, 1e5);
    f.linear_accel_m = t.number("linear_accel_m", f.linear_accel_m, 1e-4, 1e3);
    f.angular_jerk_deg = t.number("angular_jerk_deg", f.angular_jerk_deg, 0.01, 1e7);
    f.linear_jerk_m = t.number("linear_jerk_m", f.linear_jerk_m, 1e-4, 1e5);
    f.adaptive_noise_max = t.number("adaptive_noise_max", f.adaptive_noise_max, 1.0, 1e6);
    f.hfov_accel_deg = t.number("hfov_accel_deg", f.hfov_accel_deg, 0.01, 1e5);
    f.focus_accel_m = t.number("focus_accel_m", f.focus_accel_m, 1e-4, 1e4);
    f.history = Duration::from_ms(t.number("history_ms", f.history.ms(), 20.0, 10'000.0));
    f.max_prediction = Duration::from_ms(t.number("max_prediction_ms", f.max_prediction.ms(), 0.0, 1000.0));
    f.gate_probability = t.number("gate_probability", f.gate_probability, 0.9, 0.999999);
    f.restart_after = Duration::from_seconds(t.number("restart_after_s", f.restart_after.seconds(), 0.05, 3600.0));
    t.finish();
    return c;
}

FusionSourceSettings fusion_source_settings_from(config::Table& t, FusionSourceSettings s) {
    if (t.has("observes")) {
        AxisMask m = 0;
        for (const std::string& name : t.strings("observes", 5)) {
            bool known = false;
            for (Axis a : {axis_orientation, axis_position, axis_height, axis_hfov, axis_focus}) {
                if (name == axis_name(a)) {
                    m |= a;
                    known = true;
                }
            }
            if (!known) {
                t.fail("observes",
                       "unknown axis \"" + name + "\"; expected orientation, position, height, hfov or focus");
            }
        }
        if (m == 0) {
            t.fail("observes", "a source must observe at least one axis");
        }
        s.observes = m;
    }
    s.orientation_sigma_deg = t.number("orientation_sigma_deg", s.orientation_sigma_deg, 1e-7, 90.0);
    s.position_sigma_m = t.number("position_sigma_m", s.position_sigma_m, 1e-7, 100.0);
    s.hfov_sigma_deg = t.number("hfov_sigma_deg", s.hfov_sigma_deg, 1e-7, 90.0);
    s.focus_sigma_m = t.number("focus_sigma_m", s.focus_sigma_m, 1e-7, 1000.0);
    s.use_sample_covariance = t.boolean("use_sample_covariance", s.use_sample_covariance);
    s.stamp_jitter = Duration::from_ms(t.number("stamp_jitter_ms", s.stamp_jitter.ms(), 0.0, 100.0));
    s.drifting = t.boolean("drifting", s.drifting);
    s.bias_walk_deg = t.number("bias_walk_deg", s.bias_walk_deg, 1e-7, 10.0);
    s.bias_walk_m = t.number("bias_walk_m", s.bias_walk_m, 1e-7, 1.0);
    s.bias_time_constant =
        Duration::from_seconds(t.number("bias_time_constant_s", s.bias_time_constant.seconds(), 1.0, 1e6));
    s.stale_after = Duration::from_ms(t.number("stale_after_ms", s.stale_after.ms(), 1.0, 60'000.0));
    s.reject_limit = static_cast<int>(t.integer("reject_limit", s.reject_limit, 1, 1000));
    t.finish();
    return s;
}

}  // namespace vset::tracking
