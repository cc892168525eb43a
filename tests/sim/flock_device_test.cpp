// The simulated Flock of Birds against the daemon's FlockSource, over a real pty: round trips
// against the ground truth, the errors the device adds (drift, metal) bounded and reported, and
// recovery from every fault it injects.
#include "sim/flock_device.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "drivers/flock_of_birds.hpp"
#include "drivers/flock_source.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_device.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"
#include "tracking/mount.hpp"

namespace vset::sim {
namespace {

namespace flock = drivers::flock;
using drivers::FlockSettings;
using drivers::FlockSource;
using tracking::TrackingSample;

using test_support::wait_until;

std::uint64_t rejected(const drivers::SourceHealth& h, const std::string& reason) {
    const auto it = h.rejected.find(reason);
    return it == h.rejected.end() ? 0 : it->second;
}

std::uint64_t event(const drivers::SourceHealth& h, const std::string& what) {
    const auto it = h.events.find(what);
    return it == h.events.end() ? 0 : it->second;
}

double angle_between(const glm::dquat& a, const glm::dquat& b) {
    const double d = std::min(1.0, std::abs(glm::dot(glm::normalize(a), glm::normalize(b))));
    return 2.0 * std::acos(d);
}

// The transmitter 1 m up, 0.3 m behind the start position, turned 10 degrees right; the camera's
// entrance pupil 10 cm in front of and 5 cm below the sensor. The default move then stays within
// the standard transmitter's 36 inches.
tracking::MountTransform studio_mount() {
    tracking::MountTransform m;
    m.base.position = glm::dvec3(0.0, -0.3, 1.0);
    m.base.orientation = tracking::orientation_from_ptr({tracking::deg_to_rad(10.0), 0.0, 0.0});
    m.camera.position = glm::dvec3(0.0, 0.1, -0.05);
    return m;
}

FlockDeviceSettings device_settings() {
    FlockDeviceSettings s;
    s.mount = studio_mount();
    return s;
}

FlockSettings source_for(const FlockDevice& dev) {
    FlockSettings s;
    s.port.path = dev.path();
    s.mount = dev.settings().mount;
    s.scale = dev.settings().scale;
    s.quaternion_sense = dev.settings().quaternion_sense;
    return s;
}

// Half a wire step: the quantisation of one word.
double half_step_m(flock::PositionScale s) {
    return 2.0 * flock::full_scale_inches(s) / 32768.0 * 0.0254;
}
constexpr double kHalfStepDeg = 2.0 * 180.0 / 32768.0;

std::vector<FlockSent> camera_records(const FlockDevice& dev, bool intact_only = true) {
    std::vector<FlockSent> out;
    for (const FlockSent& s : dev.sent()) {
        if (s.address == dev.settings().camera_bird && (!intact_only || s.fault == FlockFault::none)) {
            out.push_back(s);
        }
    }
    return out;
}

// How many records with `fault` the device sent before the n-th intact one (all of them read,
// since a later record was).
std::uint64_t faults_before_last_sample(const FlockDevice& dev, std::size_t n, FlockFault fault) {
    std::uint64_t faults = 0;
    std::size_t intact = 0;
    for (const FlockSent& s : camera_records(dev, false)) {
        if (intact == n) {
            break;
        }
        if (s.fault == FlockFault::none) {
            ++intact;
        } else if (s.fault == fault) {
            ++faults;
        }
    }
    return faults;
}

// Streams until `n` samples arrived, stops the source, returns them.
std::vector<TrackingSample> collect(FlockSource& src, std::size_t n) {
    std::vector<TrackingSample> got;
    EXPECT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= n;
    })) << got.size()
        << " samples";
    src.stop();
    src.drain(got);
    return got;
}

// Sample i is exactly the record the device sent i-th (decoded by the codec and turned into the
// studio by the same mount), and that equals the ground-truth camera within `pos_tol` metres and
// `ang_tol` radians.
void expect_ground_truth(const FlockDevice& dev, const FlockSettings& src, const std::vector<FlockSent>& sent,
                         const std::vector<TrackingSample>& got, double pos_tol, double ang_tol) {
    ASSERT_FALSE(got.empty());
    ASSERT_LE(got.size(), sent.size());
    for (std::size_t i = 0; i < got.size(); ++i) {
        const FlockTruth tr = dev.truth(sent[i].k, sent[i].address);
        ASSERT_TRUE(tr.camera);
        const auto bytes = dev.record_bytes(tr, sent[i].format, sent[i].group_mode);
        const flock::Record r = flock::decode_record(bytes, sent[i].format, sent[i].group_mode, src.scale);
        const tracking::Pose exact = src.mount.apply(drivers::pose_from_record(r, src.quaternion_sense));
        EXPECT_NEAR(glm::length(got[i].pose.position - exact.position), 0.0, 1e-9) << "sample " << i;
        EXPECT_NEAR(angle_between(got[i].pose.orientation, exact.orientation), 0.0, 1e-6) << "sample " << i;
        EXPECT_LE(glm::length(got[i].pose.position - tr.camera_world.position), pos_tol) << "sample " << i;
        EXPECT_LE(angle_between(got[i].pose.orientation, tr.camera_world.orientation), ang_tol) << "sample " << i;
    }
}

// Quantisation bounds for the studio mount: each position word is within half a step (three axes),
// each angle within half a step (three angles, composed), and the camera sits 0.112 m from the
// sensor, so an orientation error moves it by that lever.
double position_bound(flock::PositionScale s, double angle_bound) {
    return std::sqrt(3.0) * half_step_m(s) + 0.112 * angle_bound + 1e-9;
}
const double kAngleBound = 3.0 * tracking::deg_to_rad(kHalfStepDeg) + 1e-9;

TEST(FlockDevice, StreamRoundTripPositionAngles) {
    FlockDevice dev(CameraScript::default_move(), device_settings());
    dev.start();
    const FlockSettings s = source_for(dev);
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 30);
    EXPECT_TRUE(src.health().rejected.empty());
    EXPECT_GE(dev.counters().commands, 3u);  // 'Y', 'P' 35 0, '@'
    EXPECT_FALSE(dev.group_mode());
    EXPECT_TRUE(wait_until([&] { return !dev.streaming(); }));  // 'B' on stop ended the stream
    EXPECT_EQ(dev.counters().saturated, 0u);
    expect_ground_truth(dev, s, camera_records(dev), got, position_bound(s.scale, kAngleBound), kAngleBound);
}

TEST(FlockDevice, StreamRoundTripPositionQuaternionBothSenses) {
    for (const auto sense :
         {drivers::QuaternionSense::sensor_to_transmitter, drivers::QuaternionSense::transmitter_to_sensor}) {
        FlockDeviceSettings ds = device_settings();
        ds.quaternion_sense = sense;
        FlockDevice dev(CameraScript::default_move(), ds);
        dev.start();
        FlockSettings s = source_for(dev);
        s.format = flock::RecordFormat::position_quaternion;
        FlockSource src("bird", s);
        src.start();
        const auto got = collect(src, 30);
        EXPECT_TRUE(src.health().rejected.empty());
        EXPECT_EQ(dev.format(1), flock::RecordFormat::position_quaternion);
        // A quaternion word is within 2 / 32768 of the truth: the rotation within about 4 of those.
        const double ang = 4.0 * 2.0 / 32768.0 + kAngleBound;
        expect_ground_truth(dev, s, camera_records(dev), got, position_bound(s.scale, ang), ang);
    }
}

TEST(FlockDevice, GroupModeDeliversTheCameraBird) {
    FlockDeviceSettings ds = device_settings();
    ds.birds = {1, 2, 3};
    ds.camera_bird = 2;
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    FlockSettings s = source_for(dev);
    s.birds = {1, 2, 3};
    s.camera_bird = 2;
    s.format = flock::RecordFormat::position_quaternion;
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 20);
    EXPECT_TRUE(dev.group_mode());
    for (const std::uint8_t b : {1, 2, 3}) {
        EXPECT_EQ(dev.format(b), flock::RecordFormat::position_quaternion) << int(b);
    }
    const auto h = src.health();
    EXPECT_TRUE(h.rejected.empty());
    EXPECT_GE(event(h, "other birds"), 2u * got.size() - 2u);
    const auto sent = camera_records(dev);
    ASSERT_FALSE(sent.empty());
    EXPECT_TRUE(sent.front().group_mode);
    const double ang = 4.0 * 2.0 / 32768.0 + kAngleBound;
    expect_ground_truth(dev, s, sent, got, position_bound(s.scale, ang), ang);
}

TEST(FlockDevice, ExtendedRangeReachesFurtherThanStandard) {
    // The transmitter 1.5 m to the side: beyond the standard transmitter's 36 inches (0.914 m).
    FlockDeviceSettings ds;
    ds.mount.base.position = glm::dvec3(-1.5, 0.0, 1.2);
    ds.scale = flock::PositionScale::extended;
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    const FlockSettings s = source_for(dev);
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 20);
    EXPECT_EQ(dev.counters().saturated, 0u);
    expect_ground_truth(dev, s, camera_records(dev), got, std::sqrt(3.0) * half_step_m(s.scale) + 1e-9, kAngleBound);

    // The same place with the standard transmitter saturates (the device counts it), and the
    // report stops at full scale.
    ds.scale = flock::PositionScale::standard;
    FlockDevice standard(CameraScript::default_move(), ds);
    const FlockTruth tr = standard.truth(1000, 1);
    EXPECT_TRUE(tr.saturated);
    EXPECT_EQ(tr.angles_words[1], 32764);  // the sensor is 1.5 m to the transmitter's right (Flock +Y)
}

TEST(FlockDevice, PollModeAnswersEachPoint) {
    FlockDevice dev(CameraScript::default_move(), device_settings());
    dev.start();
    FlockSettings s = source_for(dev);
    s.mode = drivers::FlockMode::poll;
    s.poll_interval = Duration::from_ms(5.0);
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 10);
    EXPECT_FALSE(dev.streaming());
    EXPECT_TRUE(src.health().rejected.empty());
    expect_ground_truth(dev, s, camera_records(dev), got, position_bound(s.scale, kAngleBound), kAngleBound);
}

TEST(FlockDevice, DriftIsBoundedAndReportedAsGroundTruth) {
    FlockDeviceSettings ds;  // identity mount: the sample's pan/tilt/roll are the Flock's angles
    ds.mount.base.position = glm::dvec3(0.0, -0.3, 1.0);
    ds.drift_position_mm = 5.0;
    ds.drift_angle_deg = 0.5;
    ds.drift_period_s = 1.0;  // fast, so a short test sees it move
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    const FlockSettings s = source_for(dev);
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 60);
    const auto sent = camera_records(dev);
    ASSERT_LE(got.size(), sent.size());
    const double q = half_step_m(s.scale) + 1e-9;
    const double qa = kHalfStepDeg + 1e-9;
    double largest = 0.0;
    for (std::size_t i = 0; i < got.size(); ++i) {
        const FlockTruth tr = dev.truth(sent[i].k, sent[i].address);
        // In the transmitter frame (the base has no rotation): per axis within the drift.
        const glm::dvec3 measured = got[i].pose.position - ds.mount.base.position;
        const glm::dvec3 error = measured - tr.sensor.position;
        for (int a = 0; a < 3; ++a) {
            EXPECT_LE(std::abs(error[a]), 5e-3 + q) << "sample " << i << " axis " << a;
            // The simulator reports the bias it added: removing it leaves the quantisation.
            EXPECT_NEAR(error[a], tr.drift_position[a], q) << "sample " << i << " axis " << a;
            EXPECT_LE(std::abs(tr.drift_position[a]), 5e-3);
            largest = std::max(largest, std::abs(error[a]));
        }
        const tracking::PanTiltRoll m = tracking::ptr_from_orientation(got[i].pose.orientation);
        const tracking::PanTiltRoll t = tracking::ptr_from_orientation(tr.sensor.orientation);
        const double da[3] = {tracking::rad_to_deg(m.pan - t.pan), tracking::rad_to_deg(m.tilt - t.tilt),
                              tracking::rad_to_deg(m.roll - t.roll)};
        for (int a = 0; a < 3; ++a) {
            EXPECT_LE(std::abs(da[a]), 0.5 + qa) << "sample " << i << " angle " << a;
            EXPECT_NEAR(da[a], tr.drift_angles_deg[a], qa) << "sample " << i << " angle " << a;
        }
        // Nothing else was added.
        EXPECT_EQ(tr.metal_position, glm::dvec3(0.0));
        EXPECT_EQ(tr.noise_position, glm::dvec3(0.0));
    }
    // The drift is really there: well beyond the quantisation.
    EXPECT_GT(largest, 1e-3);
}

TEST(FlockDevice, DriftIsSlowAndSmooth) {
    FlockDeviceSettings ds;
    ds.drift_position_mm = 5.0;
    ds.drift_angle_deg = 0.5;
    ds.drift_period_s = 60.0;
    FlockDevice dev(CameraScript::default_move(), ds);
    // Between consecutive measurements (9.7 ms) a sine of 5 mm and 60 s moves at most
    // 2 pi * 5 mm / 60 s * 9.7 ms = 5.1 um.
    double biggest_step = 0.0;
    double biggest = 0.0;
    for (std::int64_t k = 100000; k < 106200; ++k) {  // one period
        const FlockTruth a = dev.truth(k, 1);
        const FlockTruth b = dev.truth(k + 1, 1);
        biggest_step = std::max(biggest_step, glm::length(b.drift_position - a.drift_position));
        biggest = std::max(biggest, std::abs(a.drift_position.x));
    }
    EXPECT_LE(biggest_step, std::sqrt(3.0) * 5.2e-6);
    EXPECT_GT(biggest, 4.9e-3);  // it reaches its amplitude within one period
    EXPECT_LE(biggest, 5e-3);
}

TEST(FlockDevice, MetalDisturbanceFallsWithTheCubeOfTheDistance) {
    FlockDeviceSettings ds;
    ds.mount.base.position = glm::dvec3(0.0, -0.3, 1.0);
    ds.metal_point = glm::dvec3(0.1, 0.3, 2.0);  // a lighting bar above the camera path
    ds.metal_error_mm = 2.0;
    ds.metal_error_deg = 0.2;
    FlockDevice dev(CameraScript::default_move(), ds);
    for (std::int64_t k = 0; k < 2000; k += 97) {
        const FlockTruth tr = dev.truth(k, 1);
        const double d = glm::length(tr.camera_world.position - *ds.metal_point);
        ASSERT_GT(d, ds.metal_min_distance_m);
        EXPECT_NEAR(glm::length(tr.metal_position), 2e-3 / (d * d * d), 1e-12) << k;
        EXPECT_NEAR(tr.metal_azimuth_deg, 0.2 / (d * d * d), 1e-12) << k;
        // Pushed away from the metal.
        const glm::dvec3 away = glm::normalize(tr.camera_world.position - *ds.metal_point);
        EXPECT_NEAR(glm::dot(glm::normalize(tr.metal_position), away), 1.0, 1e-9) << k;
        // The report is the truth plus the disturbance (nothing else is on).
        EXPECT_NEAR(glm::length(tr.reported.position - (tr.sensor.position + tr.metal_position)), 0.0, 1e-12);
    }
    // Closer is worse: at half the distance eight times the error.
    FlockDeviceSettings near = ds;
    FlockDeviceSettings far = ds;
    near.mount = {};
    far.mount = {};
    near.metal_point = glm::dvec3(0.0, 0.0, 0.5);
    far.metal_point = glm::dvec3(0.0, 0.0, 1.0);
    near.birds = far.birds = {1, 2};  // bird 2 rests at (0, 0.5, 0): 0.71 m and 1.12 m from the points
    const FlockTruth a = FlockDevice(CameraScript::default_move(), near).truth(0, 2);
    const FlockTruth b = FlockDevice(CameraScript::default_move(), far).truth(0, 2);
    const double da = glm::length(a.sensor.position - *near.metal_point);
    const double db = glm::length(b.sensor.position - *far.metal_point);
    EXPECT_NEAR(glm::length(a.metal_position) / glm::length(b.metal_position), std::pow(db / da, 3.0), 1e-9);
}

TEST(FlockDevice, MetalDisturbanceArrivesAndIsReported) {
    FlockDeviceSettings ds;
    ds.mount.base.position = glm::dvec3(0.0, -0.3, 1.0);
    ds.metal_point = glm::dvec3(0.1, 0.3, 2.0);
    ds.metal_error_mm = 2.0;
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    const FlockSettings s = source_for(dev);
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 20);
    const auto sent = camera_records(dev);
    for (std::size_t i = 0; i < got.size(); ++i) {
        const FlockTruth tr = dev.truth(sent[i].k, sent[i].address);
        const glm::dvec3 error = got[i].pose.position - tr.camera_world.position;
        EXPECT_GT(glm::length(error), 1e-3) << i;  // 2 mm / d^3 with d about 0.6 m: several mm
        EXPECT_LE(glm::length(error - tr.metal_position), std::sqrt(3.0) * half_step_m(s.scale) + 1e-9) << i;
    }
}

TEST(FlockDevice, NoiseIsAPureFunctionOfSeedAndK) {
    FlockDeviceSettings ds;
    ds.noise_position_mm = 1.0;
    ds.noise_angle_deg = 0.1;
    FlockDevice a(CameraScript::default_move(), ds);
    FlockDevice b(CameraScript::default_move(), ds);
    ds.seed = 2;
    FlockDevice c(CameraScript::default_move(), ds);
    EXPECT_EQ(a.truth(42, 1).angles_words, b.truth(42, 1).angles_words);
    EXPECT_NE(a.truth(42, 1).noise_position, c.truth(42, 1).noise_position);
    EXPECT_NE(a.truth(42, 1).noise_position, a.truth(43, 1).noise_position);
    EXPECT_GT(glm::length(a.truth(42, 1).noise_position), 0.0);
}

TEST(FlockDevice, GarbageBetweenRecordsLosesNoRecord) {
    FlockDeviceSettings ds = device_settings();
    ds.garbage_bytes = 5;
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    const FlockSettings s = source_for(dev);
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 30);
    const auto h = src.health();
    EXPECT_EQ(rejected(h, "phasing errors"), 0u);
    // 5 before each record read; at most one more cycle's garbage read without its record.
    EXPECT_GE(rejected(h, "discarded bytes"), 5u * got.size());
    EXPECT_LE(rejected(h, "discarded bytes"), 5u * (got.size() + 1));
    expect_ground_truth(dev, s, camera_records(dev), got, position_bound(s.scale, kAngleBound), kAngleBound);
}

TEST(FlockDevice, TruncatedRecordsLoseOnlyThemselves) {
    FlockDeviceSettings ds = device_settings();
    ds.truncate_probability = 0.3;
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    const FlockSettings s = source_for(dev);
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 40);
    const auto c = dev.counters();
    ASSERT_GT(faults_before_last_sample(dev, got.size(), FlockFault::truncated), 0u);
    const auto h = src.health();
    // Each truncated record sent before the last record that arrived was cut short by the next
    // record's phasing bit: one phasing error each. Those sent later (the device streams until the
    // 'B' of stop() reaches it) may or may not have been read.
    EXPECT_GE(rejected(h, "phasing errors"), faults_before_last_sample(dev, got.size(), FlockFault::truncated));
    EXPECT_LE(rejected(h, "phasing errors"), c.truncated);
    expect_ground_truth(dev, s, camera_records(dev), got, position_bound(s.scale, kAngleBound), kAngleBound);
}

TEST(FlockDevice, RecordsWithoutPhasingBitAreDiscarded) {
    FlockDeviceSettings ds = device_settings();
    ds.corrupt_probability = 0.3;
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    const FlockSettings s = source_for(dev);
    FlockSource src("bird", s);
    src.start();
    const auto got = collect(src, 40);
    const auto c = dev.counters();
    ASSERT_GT(faults_before_last_sample(dev, got.size(), FlockFault::corrupted), 0u);
    const auto h = src.health();
    EXPECT_EQ(rejected(h, "phasing errors"), 0u);
    // A record without its phasing bit is discarded whole by the hunt for the next one.
    EXPECT_LE(rejected(h, "discarded bytes"), 12u * c.corrupted);
    EXPECT_GE(rejected(h, "discarded bytes"), 12u * faults_before_last_sample(dev, got.size(), FlockFault::corrupted));
    expect_ground_truth(dev, s, camera_records(dev), got, position_bound(s.scale, kAngleBound), kAngleBound);
}

TEST(FlockDevice, SilenceAndRecovery) {
    FlockDevice dev(CameraScript::default_move(), device_settings());
    dev.start();
    FlockSettings s = source_for(dev);
    FlockSource src("bird", s);
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 5;
    }));
    dev.set_silent(true);
    ASSERT_TRUE(wait_until([&] { return dev.counters().silent >= 5; }));
    // Everything sent before the silence arrives, then nothing more.
    const std::uint64_t sent = dev.counters().records;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == sent;
    }));
    ASSERT_TRUE(wait_until([&] { return dev.counters().silent >= 25; }));
    src.drain(got);
    EXPECT_EQ(dev.counters().records, sent);
    EXPECT_EQ(got.size(), sent);
    const std::size_t during = got.size();
    dev.set_silent(false);
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= during + 5;
    }));
    EXPECT_TRUE(src.health().rejected.empty());
}

TEST(FlockDevice, ScheduledSilenceSkipsItsWindow) {
    FlockDeviceSettings ds = device_settings();
    ds.silence_every_s = 0.4;
    ds.silence_s = 0.1;
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    FlockSource src("bird", source_for(dev));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return dev.counters().silent >= 5 && got.size() >= 30;
    }));
    src.stop();
    for (const FlockSent& r : dev.sent()) {
        const std::int64_t t = TickClock(dev.rate()).instant_ns(r.k);
        EXPECT_GE(t % 400'000'000, 100'000'000) << "k " << r.k;
    }
}

TEST(FlockDevice, UnplugAndReplugRecover) {
    FlockDeviceSettings ds = device_settings();
    ds.link = (std::filesystem::temp_directory_path() / ("vset-flock-dev-" + std::to_string(::getpid()))).string();
    FlockDevice dev(CameraScript::default_move(), ds);
    dev.start();
    FlockSource src("bird", source_for(dev));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 5;
    }));
    dev.unplug();
    EXPECT_FALSE(std::filesystem::exists(ds.link));
    ASSERT_TRUE(wait_until([&] { return src.health().state == "waiting for device"; }));
    EXPECT_EQ(event(src.health(), "device lost"), 1u);
    src.drain(got);
    const std::size_t before = got.size();
    src.drain(got);
    EXPECT_EQ(got.size(), before);  // drain() never blocks and has nothing new
    dev.replug();
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= before + 5;
    }));
    EXPECT_EQ(event(src.health(), "reconnects"), 1u);
    EXPECT_EQ(src.health().state, "running");
    src.stop();
}

TEST(FlockDevice, PowerCycleIsRecoveredByReconfiguring) {
    FlockDevice dev(CameraScript::default_move(), device_settings());
    dev.start();
    FlockSettings s = source_for(dev);
    s.format = flock::RecordFormat::position_quaternion;
    s.reconfigure_after = Duration::from_ms(200.0);
    FlockSource src("bird", s);
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 5;
    }));
    dev.power_cycle();  // POSITION/ANGLES, not streaming: the source hears nothing
    ASSERT_TRUE(wait_until([&] { return event(src.health(), "reconfigured") >= 1; }));
    const std::size_t before = got.size();
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= before + 10;
    }));
    EXPECT_EQ(dev.format(1), flock::RecordFormat::position_quaternion);
    src.stop();
    src.drain(got);
    // Everything that arrived is right (a record in the power-on format would have been a
    // phasing error or a bad quaternion, never a sample).
    const double ang = 4.0 * 2.0 / 32768.0 + kAngleBound;
    expect_ground_truth(dev, s, camera_records(dev), got, position_bound(s.scale, ang), ang);
    EXPECT_EQ(rejected(src.health(), "bad quaternion"), 0u);
}

TEST(FlockDevice, InjectedBytesAreDiscarded) {
    FlockDevice dev(CameraScript::default_move(), device_settings());
    dev.start();
    FlockSource src("bird", source_for(dev));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 3;
    }));
    const std::uint8_t junk[] = {0x01, 0x02, 0x03, 0x04};
    dev.inject(junk);
    ASSERT_TRUE(wait_until([&] { return rejected(src.health(), "discarded bytes") == 4; }));
    const std::size_t before = got.size();
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= before + 3;
    }));
}

// ---- Config and the table of simulated devices.

config::Table flock_table(const std::shared_ptr<config::Document>& doc) {
    auto sim = doc->root().table("sim");
    EXPECT_TRUE(sim.has_value());
    auto t = sim->tables("flock");
    EXPECT_EQ(t.size(), 1u);
    return t.at(0);
}

TEST(FlockDeviceConfig, DefaultsAndValues) {
    auto doc = config::Document::parse_string("[[sim.flock]]\n", "test.toml");
    config::Table t = flock_table(doc);
    const FlockDeviceSettings s = flock_device_settings_from(t);
    EXPECT_EQ(s.link, "/tmp/vset-sim-flock");
    EXPECT_EQ(s.rate, Rational::make(1033, 10));
    EXPECT_EQ(s.birds, (std::vector<std::uint8_t>{1}));
    EXPECT_EQ(s.camera_bird, 1);
    EXPECT_EQ(s.scale, flock::PositionScale::standard);
    EXPECT_FALSE(s.metal_point.has_value());
    EXPECT_TRUE(s.mount.is_identity());

    auto doc2 = config::Document::parse_string(
        "[[sim.flock]]\nlink = \"/tmp/x\"\nrate = \"103.3\"\nlatency_ms = 8\nbirds = [1, 2, 3]\ncamera_bird = 2\n"
        "scaling = \"extended\"\nquaternion_sense = \"transmitter-to-sensor\"\nnoise_position_mm = 0.5\n"
        "noise_angle_deg = 0.05\nseed = 9\ndrift_position_mm = 3\ndrift_angle_deg = 0.2\ndrift_period_s = 120\n"
        "metal_point = [1.0, 2.0, 2.5]\nmetal_error_mm = 4\nmetal_error_deg = 0.3\nmetal_min_distance_m = 0.3\n"
        "garbage_bytes = 3\ntruncate_probability = 0.01\ncorrupt_probability = 0.02\nsilence_every_s = 30\n"
        "silence_s = 2\n[sim.flock.mount]\nposition = [0.0, 1.0, 2.4]\nrotation_deg = [0, 0, 180]\n",
        "test.toml");
    config::Table t2 = flock_table(doc2);
    const FlockDeviceSettings s2 = flock_device_settings_from(t2);
    EXPECT_EQ(s2.link, "/tmp/x");
    EXPECT_EQ(s2.rate, Rational::make(1033, 10));
    EXPECT_DOUBLE_EQ(s2.latency_ms, 8.0);
    EXPECT_EQ(s2.birds, (std::vector<std::uint8_t>{1, 2, 3}));
    EXPECT_EQ(s2.camera_bird, 2);
    EXPECT_EQ(s2.scale, flock::PositionScale::extended);
    EXPECT_EQ(s2.quaternion_sense, drivers::QuaternionSense::transmitter_to_sensor);
    EXPECT_EQ(s2.seed, 9u);
    EXPECT_DOUBLE_EQ(s2.drift_period_s, 120.0);
    ASSERT_TRUE(s2.metal_point.has_value());
    EXPECT_DOUBLE_EQ(s2.metal_point->z, 2.5);
    EXPECT_EQ(s2.garbage_bytes, 3u);
    EXPECT_DOUBLE_EQ(s2.silence_s, 2.0);
    EXPECT_DOUBLE_EQ(s2.mount.base.position.z, 2.4);
}

void expect_sim_error(const std::string& body, int line, const std::string& key) {
    auto doc = config::Document::parse_string("[[sim.flock]]\n" + body, "bad.toml");
    config::Table t = flock_table(doc);
    try {
        (void)flock_device_settings_from(t);
        ADD_FAILURE() << "no error for:\n" << body;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.line, line) << e.what();
        EXPECT_EQ(e.key, key) << e.what();
    }
}

TEST(FlockDeviceConfig, ErrorsAreLocated) {
    expect_sim_error("rate = \"fast\"\n", 2, "sim.flock[0].rate");
    expect_sim_error("rate = \"2000\"\n", 2, "sim.flock[0].rate");
    expect_sim_error("birds = [1, 2]\ncamera_bird = 4\n", 3, "sim.flock[0].camera_bird");
    expect_sim_error("birds = []\n", 2, "sim.flock[0].birds");
    expect_sim_error("metal_error_mm = 3\n", 2, "sim.flock[0].metal_error_mm");
    expect_sim_error("silence_every_s = 1\nsilence_s = 1\n", 3, "sim.flock[0].silence_s");
    expect_sim_error("truncate_probability = 2\n", 2, "sim.flock[0].truncate_probability");
    expect_sim_error("bogus = 1\n", 2, "sim.flock[0].bogus");
}

TEST(FlockDeviceConfig, TheSimTableBuildsIt) {
    const SimDeviceInfo* info = find_sim_device("flock");
    ASSERT_NE(info, nullptr);
    const std::string link =
        (std::filesystem::temp_directory_path() / ("vset-flock-table-" + std::to_string(::getpid()))).string();
    auto doc = config::Document::parse_string("[[sim.flock]]\nlink = \"" + link + "\"\n", "test.toml");
    config::Table t = flock_table(doc);
    auto dev = info->make(CameraScript::default_move(), t);
    ASSERT_NE(dev, nullptr);
    EXPECT_TRUE(std::filesystem::is_symlink(link));
    EXPECT_NE(dev->describe().find(link), std::string::npos) << dev->describe();
    dev->start();
    FlockSettings s;
    s.port.path = link;
    FlockSource src("bird", s);
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 3;
    }));
    src.stop();
    dev->stop();
    EXPECT_NE(dev->summary().find("records"), std::string::npos) << dev->summary();
    dev.reset();
    EXPECT_FALSE(std::filesystem::exists(link));
}

}  // namespace
}  // namespace vset::sim
