// The simulated camera as a live video input: renders the ground truth on the field clock.
//
// A thread waits until each field's capture instant t_n (by default instant_ns(n) of
// TickClock(format.field_rate()) on CLOCK_MONOTONIC, epoch 0; with a CameraClock error, the
// camera's own clock: see CameraFieldClock), renders field n with the camera
// of the ground truth at t_n into the ring's spare buffer and publishes it (drivers/field_ring.hpp,
// shared with the V4L2 capture input): take_field() never waits for a render.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "drivers/field_ring.hpp"
#include "drivers/video_input.hpp"
#include "sim/camera_script.hpp"
#include "sim/synthetic_camera.hpp"

namespace vset::sim {

// An unlocked camera: its crystal runs rate_ppm fast and its fields are phase_ms late against the
// studio's CLOCK_MONOTONIC field clock. Zero (the default) is a camera locked to that clock.
struct CameraClockError {
    double rate_ppm = 0.0;
    double phase_ms = 0.0;
};

// The camera's field clock: field n is captured when the camera's own clock reads n / rate, and
// that clock reads (t - phase) * (1 + rate_ppm 1e-6) at CLOCK_MONOTONIC t, so field n is stamped
// (as a capture card stamps it, on CLOCK_MONOTONIC) at phase + instant_ns(n) / (1 + rate_ppm 1e-6).
class CameraFieldClock {
public:
    CameraFieldClock(Rational field_rate, CameraClockError error = {});
    MonoInstant capture_instant(std::int64_t n) const;
    // The last field captured at or before t.
    std::int64_t last_field_at_or_before(MonoInstant t) const;
    std::int64_t first_field_at_or_after(MonoInstant t) const;

private:
    TickClock nominal_;
    std::int64_t phase_ns_;
    double scale_;  // 1 / (1 + rate_ppm 1e-6)
    bool exact_;    // no rate error: integer arithmetic only, identical to TickClock
};

class SimCameraInput final : public drivers::VideoInput {
public:
    static constexpr int kDefaultRing = 6;

    // keep_alpha: also keep each field's ground-truth alpha (CV_32F) for take_alpha().
    // clock_error: an unlocked camera (for the genlock's video lock); default: locked.
    SimCameraInput(std::string name, CameraScript script, SceneSettings scene = {}, int ring_size = kDefaultRing,
                   bool keep_alpha = false, CameraClockError clock_error = {});
    ~SimCameraInput() override;

    const std::string& name() const override { return name_; }
    // Starts rendering from the first field whose capture instant is not yet past. Throws
    // drivers::DeviceError when already running or for a format with an odd width.
    void start(const VideoFormat& format) override;
    void stop() override;
    bool take_field(std::int64_t index, VideoField& out) override;
    drivers::VideoInputHealth health() const override;

    // The ground-truth alpha of field `index` if it is still in the ring (keep_alpha only).
    bool take_alpha(std::int64_t index, cv::Mat& out);
    const CameraScript& script() const { return script_; }
    const CameraClockError& clock_error() const { return clock_error_; }
    // Fields not rendered because the renderer fell more than a field behind (a render takes
    // longer than a field period on a loaded machine); the camera then resumes at the newest field.
    std::uint64_t fields_skipped() const { return skipped_.load(); }
    // Index of the newest field in the ring; -1 before the first.
    std::int64_t latest_index() const override { return latest_.load(); }

private:
    void run(std::int64_t first);

    std::string name_;
    CameraScript script_;
    SceneSettings scene_;
    bool keep_alpha_;
    CameraClockError clock_error_;
    VideoFormat format_;
    std::unique_ptr<SyntheticCamera> camera_;
    drivers::FieldRing ring_;
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<bool> running_{false};
    std::atomic<std::uint64_t> captured_{0}, missing_{0}, skipped_{0};
    std::atomic<std::int64_t> latest_{-1};
};

}  // namespace vset::sim
