// Ground truth of the simulated studio: a scripted, looping camera move.
//
// The move is a pure function of the absolute CLOCK_MONOTONIC instant: script time is
// (t - epoch) mod period. The daemon's simulated camera and a separate vset-sim sending FreeD
// therefore agree on the camera at every instant without talking to each other.
//
// Each channel (pan, tilt, roll, x, y, z, hfov, focus) is interpolated on its own by a periodic
// monotone cubic Hermite spline (Fritsch-Carlson tangents): C1-continuous, exact at the keys, no
// overshoot between keys (so hfov never leaves the range the keys span), and a key that is a local
// extreme of a channel has zero velocity there (a pan that reverses eases out and in).
// Continuity::c2 makes each segment a quintic Hermite with zero acceleration at the keys instead:
// acceleration continuous as well (a servo or a hand whose torque cannot step), jerk stepping at
// the keys; it may overshoot between keys, so it is for moves, not for zooms that must stay in range.
// Angles are interpolated as angles, which is fine for ground truth; the orientation is then built
// with tracking::orientation_from_ptr.
#pragma once

#include <cstdint>
#include <vector>

#include "core/time.hpp"
#include "tracking/camera.hpp"

namespace vset::config {
class Table;
}

namespace vset::sim {

// One keyframe, in the units people write: seconds, degrees, metres.
struct Keyframe {
    double t_s = 0.0;  // script time
    double pan_deg = 0.0;
    double tilt_deg = 0.0;
    double roll_deg = 0.0;
    double x_m = 0.0;
    double y_m = 0.0;
    double z_m = 0.0;
    double hfov_deg = 40.0;
    double focus_m = 3.5;
};

// The same channels as rates (per second); t_s is unused (0).
using KeyframeRate = Keyframe;

class CameraScript {
public:
    enum class Continuity { c1, c2 };

    // keys[0].t_s must be 0 and times strictly increasing. The last key may sit at t = period_s,
    // in which case its values must equal the first key's; otherwise the loop closes by itself
    // (the first key recurs at period_s). Throws std::invalid_argument on a malformed move.
    CameraScript(std::vector<Keyframe> keys, double period_s, std::int64_t epoch_ns = 0,
                 Continuity continuity = Continuity::c1);

    // The built-in 18 s move: a pan right to +24 deg, a sweep left to -22 deg, back to the talent
    // while zooming in from 40 to 20 deg hfov and dollying 0.5 m in, then out again.
    static CameraScript default_move(std::int64_t epoch_ns = 0);

    double period_s() const { return static_cast<double>(period_ns_) * 1e-9; }
    std::int64_t period_ns() const { return period_ns_; }
    std::int64_t epoch_ns() const { return epoch_ns_; }
    // The closed list of keys: first at 0, last at period_s with the first key's values.
    const std::vector<Keyframe>& keys() const { return keys_; }

    // Script time in [0, period) of an absolute instant (exact integer modulo).
    double script_time(MonoInstant t) const;
    // Channel values (t_s set to the script time) and their rates at a script time in [0, period].
    Keyframe sample(double script_t) const;
    KeyframeRate rate(double script_t) const;

    Keyframe sample_at(MonoInstant t) const { return sample(script_time(t)); }
    KeyframeRate rate_at(MonoInstant t) const { return rate(script_time(t)); }
    // The camera at an instant: pose (orientation_from_ptr), hfov in radians, focus distance.
    tracking::CameraState at(MonoInstant t) const;
    // Magnitude of the camera's angular velocity (rad/s) at an instant, from the orientation
    // change over +-0.5 ms; what a test needs to turn a timing error into an angle error.
    double angular_speed(MonoInstant t) const;

    static tracking::CameraState state_of(const Keyframe& k);

private:
    std::vector<Keyframe> keys_;
    std::vector<Keyframe> tangents_;  // per key, per channel: d(channel)/dt at the key
    std::int64_t period_ns_ = 0;
    std::int64_t epoch_ns_ = 0;
    Continuity continuity_ = Continuity::c1;
    std::size_t segment(double script_t) const;
};

// Reads a move from its config table ([sim.move]):
//   period_s = 18.0        optional; with keys it defaults to the last key's t_s, without keys it
//                          time-scales the built-in move
//   epoch_ns = 0           optional; the CLOCK_MONOTONIC instant where script time is 0
//   [[sim.move.key]]       optional (none: the built-in move); each key needs t_s, pan_deg,
//                          tilt_deg, x_m, y_m, z_m, hfov_deg; roll_deg (0) and focus_m (3.5) optional
// Unknown keys are rejected; errors are config::ConfigError located at the offending key.
CameraScript camera_script_from(config::Table& move);

}  // namespace vset::sim
