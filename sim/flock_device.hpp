// The simulated Ascension Flock of Birds: a magnetic tracker on a pseudo-terminal, whose camera
// bird follows the ground-truth CameraScript (shared/reference/protocols.md; the codec is
// drivers/flock_of_birds.hpp, the axes drivers/flock_source.hpp).
//
// It answers the commands a Flock answers: 'B' point (the records of the latest measurement; it
// also ends a stream), '@' stream, 'Y' POSITION/ANGLES, ']' POSITION/QUATERNION (for the bird
// named by a preceding 0xF0 + address prefix, else the master: the first of `birds`), 'P' 35 n
// group mode on/off; other bytes are counted as unknown commands. It powers on like a Flock:
// POSITION/ANGLES, group mode off, not streaming. A replug (a new pty) keeps the unit's settings
// but ends the stream.
//
// Measurement k describes the instant t_k = k / rate on CLOCK_MONOTONIC (ticks aligned to epoch 0)
// and is sent at t_k + latency: in stream mode one record per cycle (the master bird's; in group
// mode every bird's, each followed by its address byte). The camera bird reports the camera, the
// other birds sit at rest at (0, 0.25 * address, 0) m in front of the transmitter.
//
// What the camera bird reports, in order (everything random a pure function of (seed, k, address)):
//   1. the ideal report: sensor = inverse(mount.base) * camera_in_world * inverse(mount.camera)
//      (the sensor's pose in the transmitter frame, vset axes: the driver's device report);
//   2. metal disturbance near `metal_point` (studio metres): the position is pushed away from
//      the point by metal_error_mm * (1 m / d)^3 and the azimuth turned by
//      metal_error_deg * (1 m / d)^3, d the sensor's distance from the point (at least
//      metal_min_distance_m);
//   3. magnetic drift: a slow sinusoidal bias, per axis amplitude drift_position_mm on x, y, z
//      (transmitter frame) and drift_angle_deg on azimuth, elevation, roll, period
//      drift_period_s, each axis with its own phase (from the seed): |bias| <= the amplitude;
//   4. Gaussian noise (noise_position_mm, noise_angle_deg);
//   5. quantisation to the record's words (positions saturate at the transmitter's full scale,
//      counted).
// truth(k, address) returns every one of these terms, so a test or a later fusion stage can
// compare what arrived with the ground truth and with the errors the device added.
//
// Fault injection: garbage_bytes bytes (MSB clear: the receiver discards them while hunting for
// the phasing bit) before each cycle; truncate_probability: a record cut short after 1..N-1
// bytes; corrupt_probability: a record whose first byte lost its phasing bit; silence_every_s /
// silence_s: silent for silence_s at the start of every silence_every_s (and set_silent());
// power_cycle() (the unit forgets its settings, the tty stays); and the faults of every simulated
// serial device (sim/pty_device.hpp: inject, unplug, replug). The pty is not paced at the baud
// rate.
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "drivers/flock_of_birds.hpp"
#include "drivers/flock_source.hpp"
#include "sim/camera_script.hpp"
#include "sim/pty_device.hpp"
#include "sim/sim_device.hpp"
#include "tracking/mount.hpp"

namespace vset::config {
class Table;
}

namespace vset::sim {

struct FlockDeviceSettings {
    std::string link;                    // a by-id style symlink kept at the slave; empty: none
    Rational rate{1033, 10};             // measurement cycles per second
    double latency_ms = 0.0;             // sent this long after the instant measured
    std::vector<std::uint8_t> birds{1};  // bus addresses 1..14; the first is the master
    std::uint8_t camera_bird = 1;        // one of birds
    drivers::flock::PositionScale scale = drivers::flock::PositionScale::standard;
    drivers::QuaternionSense quaternion_sense = drivers::QuaternionSense::sensor_to_transmitter;
    tracking::MountTransform mount;  // the transmitter in the studio, the camera on the sensor
    double noise_position_mm = 0.0;
    double noise_angle_deg = 0.0;
    std::uint64_t seed = 1;
    double drift_position_mm = 0.0;
    double drift_angle_deg = 0.0;
    double drift_period_s = 60.0;
    std::optional<glm::dvec3> metal_point;  // studio metres; none: no disturbance
    double metal_error_mm = 0.0;            // position error 1 m from the point
    double metal_error_deg = 0.0;           // azimuth error 1 m from the point
    double metal_min_distance_m = 0.2;
    std::size_t garbage_bytes = 0;
    double truncate_probability = 0.0;
    double corrupt_probability = 0.0;
    double silence_every_s = 0.0;  // 0: never
    double silence_s = 0.0;
};

// Reads [[sim.flock]] (keys in config/vsetd.toml; [sim.flock.mount] as [source.mount]); rejects
// unknown keys; throws config::ConfigError at the offending key.
FlockDeviceSettings flock_device_settings_from(config::Table& t);

// Everything about one record of measurement k: the ground truth and each error the device added.
struct FlockTruth {
    std::int64_t k = 0;
    MonoInstant t;  // the instant measured
    std::uint8_t address = 0;
    bool camera = false;             // the camera bird (else a bird at rest)
    tracking::Pose camera_world;     // the camera in the studio (camera bird only)
    tracking::Pose sensor;           // the ideal report: sensor in the transmitter frame, vset axes
    glm::dvec3 metal_position{0.0};  // metres, transmitter frame (vset axes)
    double metal_azimuth_deg = 0.0;
    glm::dvec3 drift_position{0.0};    // metres, transmitter frame (vset axes)
    glm::dvec3 drift_angles_deg{0.0};  // azimuth, elevation, roll
    glm::dvec3 noise_position{0.0};
    glm::dvec3 noise_angles_deg{0.0};
    // The report before quantisation: sensor + every error, in vset axes; its angles.
    tracking::Pose reported;
    double azimuth_deg = 0.0, elevation_deg = 0.0, roll_deg = 0.0;
    // The record's words as sent in each format, and whether a position saturated.
    std::array<std::int16_t, 6> angles_words{};
    std::array<std::int16_t, 7> quaternion_words{};
    bool saturated = false;
    // Faults drawn for this record.
    bool truncate = false;
    double truncate_point = 0.0;  // [0, 1): a truncated record of N bytes sends 1 + floor(point * (N - 1))
    bool corrupt = false;
};

enum class FlockFault : std::uint8_t { none, truncated, corrupted };

// One record as written.
struct FlockSent {
    std::int64_t k = 0;
    std::uint8_t address = 0;
    drivers::flock::RecordFormat format = drivers::flock::RecordFormat::position_angles;
    bool group_mode = false;
    FlockFault fault = FlockFault::none;
};

struct FlockDeviceCounters {
    std::uint64_t commands = 0;          // commands understood ('P' 35 n once, a 0xF0 prefix once)
    std::uint64_t unknown_commands = 0;  // bytes that are not a command it knows
    std::uint64_t cycles = 0;            // measurement cycles sent (stream or point)
    std::uint64_t records = 0;           // records written (faulty ones included)
    std::uint64_t garbage = 0;           // garbage bytes written
    std::uint64_t truncated = 0;
    std::uint64_t corrupted = 0;
    std::uint64_t silent = 0;     // cycles not sent: silence
    std::uint64_t skipped = 0;    // cycles whose send time had passed (the thread fell behind)
    std::uint64_t saturated = 0;  // records with a position beyond full scale
    std::uint64_t write_errors = 0;
};

class FlockDevice final : public SimulatedDevice, private PtyBehaviour {
public:
    static constexpr std::size_t kSentHistory = 4096;  // sent() keeps the newest this many

    // Opens the pty (and the link); throws std::runtime_error naming the failing call.
    FlockDevice(CameraScript script, FlockDeviceSettings settings);
    ~FlockDevice() override;
    FlockDevice(const FlockDevice&) = delete;
    FlockDevice& operator=(const FlockDevice&) = delete;

    void start() override { pty_.start(); }
    void stop() override { pty_.stop(); }
    std::string describe() const override;
    std::string summary() const override;

    // The path to open: the link if configured, else the slave (which changes on replug()).
    std::string path() const;
    std::string slave_path() const { return pty_.slave_path(); }
    void inject(std::span<const std::uint8_t> bytes) { pty_.inject(bytes); }
    void unplug() { pty_.unplug(); }
    void replug() { pty_.replug(); }
    bool plugged() const { return pty_.plugged(); }
    void set_silent(bool silent) { silent_.store(silent, std::memory_order_relaxed); }
    // The unit loses power and comes back: POSITION/ANGLES, group mode off, not streaming.
    void power_cycle();

    bool streaming() const;
    bool group_mode() const;
    drivers::flock::RecordFormat format(std::uint8_t address) const;
    FlockDeviceCounters counters() const;
    std::vector<FlockSent> sent() const;  // in order, the newest kSentHistory
    const FlockDeviceSettings& settings() const { return settings_; }
    Rational rate() const { return clock_.rate(); }

    // Measurement k of bird `address` exactly as the device sends it (pure).
    FlockTruth truth(std::int64_t k, std::uint8_t address) const;
    // The bytes of that record in a format and mode (faults applied).
    std::vector<std::uint8_t> record_bytes(const FlockTruth& t, drivers::flock::RecordFormat format,
                                           bool group_mode) const;

private:
    struct BirdState {
        std::uint8_t address = 0;
        drivers::flock::RecordFormat format = drivers::flock::RecordFormat::position_angles;
    };

    void on_plug() override;
    void on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) override;
    MonoInstant on_tick(MonoInstant now, PtyDevice& device) override;
    void send_cycle(std::int64_t k, PtyDevice& device);  // mutex_ held
    void command(std::uint8_t b, PtyDevice& device);     // mutex_ held
    BirdState* bird(std::uint8_t address);               // mutex_ held
    bool silent_at(MonoInstant t) const;

    CameraScript script_;
    FlockDeviceSettings settings_;
    TickClock clock_;
    Duration latency_;
    mutable std::mutex mutex_;  // guards everything below (taken inside the pty's callbacks too)
    std::vector<BirdState> birds_;
    bool group_mode_ = false;
    bool streaming_ = false;
    std::int64_t next_k_ = 0;
    std::uint8_t prefix_ = 0;  // 0xF0 + address seen: the next command's bird (0: none)
    int pending_ = 0;          // 'P' bytes still expected (2: parameter, 1: value)
    std::uint8_t parameter_ = 0;
    std::deque<FlockSent> sent_;
    FlockDeviceCounters counters_;
    std::atomic<bool> silent_{false};
    PtyDevice pty_;  // last: its thread calls the members above
};

// The sim device table's factory for [[sim.flock]].
std::unique_ptr<SimulatedDevice> make_flock_device(const CameraScript& script, config::Table& settings);

}  // namespace vset::sim
