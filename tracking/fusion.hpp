// Fusion: the asynchronous samples of every tracking source, combined by timestamp into one
// camera (pose, field of view, focus) at any instant, in particular the instant of each field.
//
// The filter. An error-state Kalman filter with a constant-velocity (or constant-acceleration)
// motion model, in independent blocks (their cross-covariances are dropped: a sample's rotation-position
// correlation, which only the pattern tracker reports, is the one thing lost):
//   rotation     nominal orientation q (unit quaternion, camera -> world), angular velocity w
//                (world axes) and, constant-acceleration, its rate; error state
//                [dtheta (rotation vector, world), dw, (dalpha,) bias_1, ...];
//                corrections are multiplicative, q <- exp(dtheta) * q, so no Euler angle and no
//                singularity exists anywhere in the state;
//   translation  position p and velocity v (world, metres); error [dp, dv, bias_1, ...];
//   lens         field of view and focus distance, each with its rate.
// A drifting source (a magnetic tracker) gets a rotation bias and a position bias of its own,
// random walks estimated beside the camera: its reports are exp(b_rot) * q and p + b_pos.
//
// Measurement models: each source observes only the axes it is configured with (an encoder head
// orientation and lens, a pedestal encoder height, an optical tracker the pose, the pattern
// tracker pose and field of view with its own covariance). Covariance updates use the Joseph
// form (expanded, exact for any gain) and are symmetrised; innovations are gated by their
// Mahalanobis distance against a chi-square bound. With adaptive_noise_max > 1 the process
// noise of the orientation and position blocks follows the innovations (larger than expected:
// up; smaller: back down), and a sample that fails the gate gets a second look against the
// loosest model before it is called an outlier.
//
// Time. Samples are kept in time order for `history`; a sample that arrives late (its instant
// is earlier than samples already applied) is put in its place and the filter re-runs from the
// state before it. The filter is lazy: add() only files the sample (cheap, on the field loop
// thread), evaluate() applies whatever is pending and answers for an instant. For an instant
// inside the samples the answer is the causal estimate (propagated from the last state at or
// before it) or, with smoothing, the Rauch-Tung-Striebel smoothed one that also uses the samples
// after it (they exist, since the video is delayed). Past the newest sample the camera is
// predicted at constant velocity, at most `max_prediction` ahead, and flagged.
//
// Not thread-safe: one thread adds and evaluates. Everything is allocated at construction.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "tracking/camera.hpp"
#include "tracking/sample.hpp"

namespace vset::tracking {

// The axes a source can observe (a bit mask).
enum Axis : std::uint8_t {
    axis_orientation = 1,
    axis_position = 2,  // x, y, z
    axis_height = 4,    // z only (a pedestal column)
    axis_hfov = 8,
    axis_focus = 16,
};
using AxisMask = std::uint8_t;
constexpr AxisMask kAllAxes = axis_orientation | axis_position | axis_hfov | axis_focus;

// "orientation", "position", "height", "hfov", "focus"; nullptr for a bit that is not one axis.
const char* axis_name(Axis a);
// Comma-separated names of the axes in `m` ("orientation, hfov"); "none" when empty.
std::string axes_text(AxisMask m);

struct FusionSourceSettings {
    std::string name;
    AxisMask observes = kAllAxes;
    // One-sigma measurement noise, used where a sample carries no uncertainty of its own.
    double orientation_sigma_deg = 0.01;
    double position_sigma_m = 0.001;
    double hfov_sigma_deg = 0.01;
    double focus_sigma_m = 0.05;
    // Use the sample's own covariance and hfov sigma when it has them (the pattern tracker).
    bool use_sample_covariance = true;
    // One sigma of the error in the sample's instant (receive-stamp jitter, a device clock's
    // noise). A sample stamped dt late reads the camera's motion over dt: the filter adds
    // sigma^2 w w' (w the predicted rate of each axis) to its noise, so at speed it averages a
    // precise but jittery source over several samples instead of following each one.
    Duration stamp_jitter{0};
    // A drifting 6-DoF tracker: bias states that wander by about this many degrees / metres per
    // square-root second, as first-order Gauss-Markov processes with this time constant (so the
    // bias of a tracker no other source corrects stays bounded, and so does its covariance).
    bool drifting = false;
    double bias_walk_deg = 0.02;
    double bias_walk_m = 0.002;
    Duration bias_time_constant = Duration::from_seconds(600.0);
    // Degraded after this long without an accepted sample, or this many gate rejections in a row.
    Duration stale_after = Duration::from_ms(250);
    int reject_limit = 8;
};

// How the camera is expected to move between samples.
enum class MotionModel : std::uint8_t {
    constant_velocity,      // white acceleration: [angle, rate]
    constant_acceleration,  // white jerk: [angle, rate, acceleration]; ramps into and out of pans
};

struct FusionSettings {
    MotionModel motion = MotionModel::constant_velocity;
    // Process noise: the spectral density of white angular / linear acceleration, as the
    // standard deviation of the velocity change over one second (deg/s, m/s; per sqrt(s)), and
    // likewise for the lens rates. Lower values smooth more and lag more: a measured trade-off
    // (docs/accuracy-vs-time.md), not a hidden default.
    double angular_accel_deg = 300.0;
    double linear_accel_m = 3.0;
    // With constant_acceleration: the white jerk, as the acceleration change over one second
    // (deg/s^2, m/s^2; per sqrt(s)). The lens axes stay constant-velocity.
    double angular_jerk_deg = 1000.0;
    double linear_jerk_m = 30.0;
    // Adaptive process noise: up to this many times the densities above squared, raised when the
    // innovations are larger than expected and lowered when smaller (1: off). Lets a low noise
    // hold a steady shot still and still follow the ramp of a pan.
    double adaptive_noise_max = 1.0;
    double hfov_accel_deg = 50.0;
    double focus_accel_m = 20.0;
    // Late samples are applied at their own instant if they are no older than this behind the
    // newest; older ones are dropped and counted.
    Duration history = Duration::from_ms(500);
    std::size_t max_samples = 1024;  // samples held (all sources); the oldest go first
    // How far past the newest sample the camera may be predicted; beyond, it is held there.
    Duration max_prediction = Duration::from_ms(50);
    // Chi-square gate probability (per measurement, its own dimension).
    double gate_probability = 0.9999;
    // Rauch-Tung-Striebel smoothing with the samples after the evaluated instant, up to this
    // far after it (the first samples after an instant carry nearly all it can learn from later
    // ones; each further one costs time).
    bool smoothing = false;
    Duration smoothing_window = Duration::from_ms(25);
    // No accepted sample on a block for this long: it restarts from the next one (a gap of hours
    // is a restart, not a prediction).
    Duration restart_after = Duration::from_seconds(2.0);
};

// Why add() did not file a sample.
enum class AddResult : std::uint8_t {
    filed,           // in time order (the usual case)
    filed_late,      // earlier than samples already applied: the filter re-runs from before it
    lost,            // a "lost" sample: counted, nothing to apply
    too_old,         // older than the history: dropped and counted
    not_finite,      // a NaN or infinite pose / lens / time: dropped and counted
    unknown_source,  // index out of range
};

struct FusionSourceStatus {
    std::uint64_t filed = 0;
    std::uint64_t late = 0;     // filed out of order and applied at their own instant
    std::uint64_t too_old = 0;  // older than the history, dropped
    std::uint64_t lost = 0;     // the source said it could not see the camera
    std::uint64_t not_finite = 0;
    std::uint64_t accepted = 0;  // measurement updates applied
    std::uint64_t gated = 0;     // rejected by the Mahalanobis gate
    int rejects_in_row = 0;
    MonoInstant last_accepted;  // instant of the newest accepted sample (0: none)
    bool degraded = true;       // stale, or failing the gate; true until its first accepted sample
    const char* degraded_reason = "no samples yet";
    // Drifting sources: the current bias estimate.
    glm::dvec3 bias_rotation_deg{0.0};
    glm::dvec3 bias_position_m{0.0};
};

struct FusedCamera {
    CameraState camera;
    glm::dvec3 angular_velocity{0.0};  // rad/s, world
    glm::dvec3 velocity{0.0};          // m/s, world
    bool has_orientation = false;      // false until a source gave one: camera.pose is the default
    bool has_position = false;
    bool has_hfov = false;  // false: camera.hfov is the default
    bool has_focus = false;
    bool predicted = false;           // the instant is past the newest applied sample
    bool prediction_bounded = false;  // ... by more than max_prediction: held at that horizon
    bool before_history = false;      // the instant is older than the history: the oldest state
    Duration ahead{0};                // instant minus the newest applied sample (> 0: predicted)
    // One-sigma uncertainty of the answer (square root of the mean variance of the axes); with
    // smoothing, the causal estimate's, an upper bound of the smoothed one.
    double orientation_sigma_rad = 0.0;
    double position_sigma_m = 0.0;
    double hfov_sigma_rad = 0.0;
    // Which sources drove each axis (bit i: source i, non-degraded and observing it).
    std::uint64_t orientation_sources = 0;
    std::uint64_t position_sources = 0;
    std::uint64_t hfov_sources = 0;
    std::uint64_t focus_sources = 0;
};

struct FusionCounters {
    std::uint64_t reruns = 0;              // late samples that made the filter re-run
    std::uint64_t reapplied = 0;           // samples applied again by those re-runs
    std::uint64_t restarts = 0;            // a block restarted after a gap or a source that won
    std::uint64_t covariance_repairs = 0;  // a covariance that stopped being positive definite
    std::uint64_t evicted = 0;             // samples pushed out of the history by capacity
};

class CameraFusion {
public:
    static constexpr int kMaxDrifting = 2;  // drifting sources with bias states
    static constexpr int kMaxSources = 64;

    // Throws std::invalid_argument for more than kMaxSources sources or kMaxDrifting drifting
    // ones, or settings out of range.
    CameraFusion(FusionSettings settings, std::vector<FusionSourceSettings> sources);
    ~CameraFusion();
    CameraFusion(const CameraFusion&) = delete;
    CameraFusion& operator=(const CameraFusion&) = delete;

    // Files one sample of source `source` (its index in the constructor's list). Never
    // allocates; O(log n) plus a shift for a late sample.
    AddResult add(std::size_t source, const TrackingSample& s);
    // The camera at instant t. Applies pending samples first. `t` may be anywhere; answers past
    // the newest sample are predictions (flagged), before the history the oldest state.
    FusedCamera evaluate(MonoInstant t);

    std::size_t source_count() const { return sources_.size(); }
    const FusionSourceSettings& source_settings(std::size_t i) const { return sources_[i]; }
    // The status of source i, its degraded flag as of the last evaluate().
    const FusionSourceStatus& source_status(std::size_t i) const { return status_[i]; }
    const FusionCounters& counters() const { return counters_; }
    const FusionSettings& settings() const { return settings_; }
    // Forgets every sample and the state (counters keep counting).
    void clear();

    // For tests: the current (newest) covariance blocks are symmetric positive definite.
    bool covariance_healthy() const;

    struct Impl;

private:
    FusionSettings settings_;
    std::vector<FusionSourceSettings> sources_;
    std::vector<FusionSourceStatus> status_;
    FusionCounters counters_;
    std::unique_ptr<Impl> impl_;
};

}  // namespace vset::tracking
