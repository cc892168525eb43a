#include "sim/flock_device.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "config/reader.hpp"
#include "drivers/source_settings.hpp"
#include "sim/sample_random.hpp"

namespace vset::sim {

namespace flock = drivers::flock;

namespace {

constexpr double kMetresPerInch = 0.0254;
constexpr double kTwoPi = 6.283185307179586;

using RecordRandom = SampleRandom;

Rational rate_from(config::Table& t, const Rational& fallback) {
    if (!t.has("rate")) {
        return fallback;
    }
    const std::string text = t.string("rate", "");
    Rational r;
    try {
        r = parse_rate(text);
    } catch (const std::invalid_argument&) {
        // Also plain decimals such as "103.3" (to the millihertz).
        std::size_t used = 0;
        double v = 0.0;
        try {
            v = std::stod(text, &used);
        } catch (const std::exception&) {
            used = 0;
        }
        if (used != text.size() || !(v > 0.0) || v > 1000.0) {
            t.fail("rate", "expected cycles per second, e.g. \"103.3\", \"1033/10\" or \"50\", got \"" + text + "\"");
        }
        r = Rational::make(std::llround(v * 1000.0), 1000);
    }
    if (r.value() > 1000.0 || r.num <= 0) {
        t.fail("rate", "expected at most 1000 cycles per second, got \"" + text + "\"");
    }
    return r;
}

std::uint8_t address_of(double v, config::Table& t, std::string_view key) {
    if (v != std::floor(v)) {
        t.fail(key, "expected whole bus addresses 1..14");
    }
    return static_cast<std::uint8_t>(v);
}

}  // namespace

FlockDeviceSettings flock_device_settings_from(config::Table& t) {
    FlockDeviceSettings s;
    s.link = t.string("link", "/tmp/vset-sim-flock");
    s.rate = rate_from(t, s.rate);
    s.latency_ms = t.number("latency_ms", s.latency_ms, 0.0, 1000.0);
    if (t.has("birds")) {
        s.birds.clear();
        for (const double b : t.numbers("birds", 1, 14, 1.0, 14.0)) {
            const std::uint8_t a = address_of(b, t, "birds");
            if (std::find(s.birds.begin(), s.birds.end(), a) != s.birds.end()) {
                t.fail("birds", "bird address " + std::to_string(a) + " is listed twice");
            }
            s.birds.push_back(a);
        }
    }
    s.camera_bird = static_cast<std::uint8_t>(t.integer("camera_bird", s.birds.front(), 1, 14));
    if (std::find(s.birds.begin(), s.birds.end(), s.camera_bird) == s.birds.end()) {
        t.fail("camera_bird", "expected one of the addresses in birds, got " + std::to_string(s.camera_bird));
    }
    s.scale = t.choice("scaling", "standard", {"standard", "extended"}) == "extended" ? flock::PositionScale::extended
                                                                                      : flock::PositionScale::standard;
    s.quaternion_sense = t.choice("quaternion_sense", "sensor-to-transmitter",
                                  {"sensor-to-transmitter", "transmitter-to-sensor"}) == "transmitter-to-sensor"
                             ? drivers::QuaternionSense::transmitter_to_sensor
                             : drivers::QuaternionSense::sensor_to_transmitter;
    s.noise_position_mm = t.number("noise_position_mm", 0.0, 0.0, 1000.0);
    s.noise_angle_deg = t.number("noise_angle_deg", 0.0, 0.0, 10.0);
    s.seed = static_cast<std::uint64_t>(t.integer("seed", 1, 0, INT64_MAX));
    s.drift_position_mm = t.number("drift_position_mm", 0.0, 0.0, 1000.0);
    s.drift_angle_deg = t.number("drift_angle_deg", 0.0, 0.0, 45.0);
    s.drift_period_s = t.number("drift_period_s", s.drift_period_s, 0.1, 86400.0);
    if (t.has("metal_point")) {
        const auto p = t.numbers("metal_point", 3, 3, -1000.0, 1000.0);
        s.metal_point = glm::dvec3(p[0], p[1], p[2]);
    }
    s.metal_error_mm = t.number("metal_error_mm", 0.0, 0.0, 1000.0);
    s.metal_error_deg = t.number("metal_error_deg", 0.0, 0.0, 45.0);
    s.metal_min_distance_m = t.number("metal_min_distance_m", s.metal_min_distance_m, 0.01, 100.0);
    if (!s.metal_point && (s.metal_error_mm > 0.0 || s.metal_error_deg > 0.0)) {
        t.fail(t.has("metal_error_mm") ? "metal_error_mm" : "metal_error_deg",
               "needs metal_point = [x, y, z]: where the metal is in the studio");
    }
    s.garbage_bytes = static_cast<std::size_t>(t.integer("garbage_bytes", 0, 0, 4096));
    s.truncate_probability = t.number("truncate_probability", 0.0, 0.0, 1.0);
    s.corrupt_probability = t.number("corrupt_probability", 0.0, 0.0, 1.0);
    s.silence_every_s = t.number("silence_every_s", 0.0, 0.0, 86400.0);
    s.silence_s = t.number("silence_s", 0.0, 0.0, 86400.0);
    if (s.silence_every_s > 0.0 && s.silence_s >= s.silence_every_s) {
        t.fail("silence_s", "expected less than silence_every_s (or the device never speaks)");
    }
    s.mount = drivers::source_mount_from(t);
    t.finish();
    return s;
}

FlockDevice::FlockDevice(CameraScript script, FlockDeviceSettings settings)
    : script_(std::move(script)),
      settings_(std::move(settings)),
      clock_(settings_.rate),
      latency_(Duration::from_ms(settings_.latency_ms)),
      pty_("simulated Flock of Birds", *this, settings_.link) {
    if (settings_.birds.empty() ||
        std::find(settings_.birds.begin(), settings_.birds.end(), settings_.camera_bird) == settings_.birds.end()) {
        throw std::invalid_argument("simulated Flock of Birds: camera_bird must be one of birds");
    }
    std::lock_guard<std::mutex> lock(mutex_);
    for (const std::uint8_t a : settings_.birds) {
        birds_.push_back(BirdState{a, flock::RecordFormat::position_angles});
    }
}

FlockDevice::~FlockDevice() {
    pty_.stop();
}

std::string FlockDevice::path() const {
    return settings_.link.empty() ? pty_.slave_path() : settings_.link;
}

std::string FlockDevice::describe() const {
    return "Ascension Flock of Birds on " + path() + " (" + std::to_string(settings_.birds.size()) +
           (settings_.birds.size() == 1 ? " bird" : " birds") + ", camera bird " +
           std::to_string(settings_.camera_bird) + ") at " + std::to_string(rate().num) + "/" +
           std::to_string(rate().den) + " per second";
}

std::string FlockDevice::summary() const {
    const FlockDeviceCounters c = counters();
    return "Flock of Birds: " + std::to_string(c.records) + " records in " + std::to_string(c.cycles) + " cycles (" +
           std::to_string(c.truncated) + " truncated, " + std::to_string(c.corrupted) + " without phasing bit, " +
           std::to_string(c.saturated) + " saturated), " + std::to_string(c.garbage) + " garbage bytes, " +
           std::to_string(c.silent) + " silent and " + std::to_string(c.skipped) + " skipped cycles, " +
           std::to_string(c.commands) + " commands (" + std::to_string(c.unknown_commands) + " unknown)";
}

void FlockDevice::power_cycle() {
    std::lock_guard<std::mutex> lock(mutex_);
    for (BirdState& b : birds_) {
        b.format = flock::RecordFormat::position_angles;
    }
    group_mode_ = false;
    streaming_ = false;
    prefix_ = 0;
    pending_ = 0;
}

bool FlockDevice::streaming() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return streaming_;
}

bool FlockDevice::group_mode() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return group_mode_;
}

flock::RecordFormat FlockDevice::format(std::uint8_t address) const {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const BirdState& b : birds_) {
        if (b.address == address) {
            return b.format;
        }
    }
    return flock::RecordFormat::position_angles;
}

FlockDeviceCounters FlockDevice::counters() const {
    std::lock_guard<std::mutex> lock(mutex_);
    FlockDeviceCounters c = counters_;
    c.write_errors = pty_.write_errors();
    return c;
}

std::vector<FlockSent> FlockDevice::sent() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return {sent_.begin(), sent_.end()};
}

bool FlockDevice::silent_at(MonoInstant t) const {
    if (silent_.load(std::memory_order_relaxed)) {
        return true;
    }
    if (settings_.silence_every_s <= 0.0 || settings_.silence_s <= 0.0) {
        return false;
    }
    const auto every = static_cast<std::int64_t>(std::llround(settings_.silence_every_s * 1e9));
    const auto len = static_cast<std::int64_t>(std::llround(settings_.silence_s * 1e9));
    const std::int64_t phase = ((t.ns % every) + every) % every;
    return phase < len;
}

FlockTruth FlockDevice::truth(std::int64_t k, std::uint8_t address) const {
    FlockTruth tr;
    tr.k = k;
    tr.t = MonoInstant{clock_.instant_ns(k)};
    tr.address = address;
    tr.camera = address == settings_.camera_bird;
    const tracking::Pose base_inverse = tracking::inverse(settings_.mount.base);
    if (tr.camera) {
        tr.camera_world = script_.at(tr.t).pose;
        tr.sensor = tracking::compose(tracking::compose(base_inverse, tr.camera_world),
                                      tracking::inverse(settings_.mount.camera));
    } else {
        tr.sensor.position = glm::dvec3(0.0, 0.25 * address, 0.0);
    }

    RecordRandom rnd(settings_.seed, k, address);
    // Drawn in a fixed order, so turning one error on does not change the others.
    const glm::dvec3 n_pos(rnd.gaussian(), rnd.gaussian(), rnd.gaussian());
    const glm::dvec3 n_ang(rnd.gaussian(), rnd.gaussian(), rnd.gaussian());
    tr.truncate = rnd.uniform() < settings_.truncate_probability;
    tr.truncate_point = rnd.uniform();
    tr.corrupt = !tr.truncate && rnd.uniform() < settings_.corrupt_probability;

    if (settings_.metal_point) {
        const glm::dvec3 metal = base_inverse.position + base_inverse.orientation * *settings_.metal_point;
        const glm::dvec3 r = tr.sensor.position - metal;
        const double len = glm::length(r);
        const double d = std::max(len, settings_.metal_min_distance_m);
        const double falloff = 1.0 / (d * d * d);  // (1 m / d)^3
        const glm::dvec3 away = len > 1e-12 ? r / len : glm::dvec3(0.0, 0.0, 1.0);
        tr.metal_position = away * (settings_.metal_error_mm * 1e-3 * falloff);
        tr.metal_azimuth_deg = settings_.metal_error_deg * falloff;
    }

    // Drift: per axis its own phase, fixed by the seed (not by k): a slow, smooth bias.
    const double t_s = static_cast<double>(tr.t.ns) * 1e-9;
    const double omega = kTwoPi / settings_.drift_period_s;
    RecordRandom phases(settings_.seed, -1, 0xD81F7);
    for (int i = 0; i < 3; ++i) {
        tr.drift_position[i] = settings_.drift_position_mm * 1e-3 * std::sin(omega * t_s + kTwoPi * phases.uniform());
    }
    for (int i = 0; i < 3; ++i) {
        tr.drift_angles_deg[i] = settings_.drift_angle_deg * std::sin(omega * t_s + kTwoPi * phases.uniform());
    }
    tr.noise_position = n_pos * (settings_.noise_position_mm * 1e-3);
    tr.noise_angles_deg = n_ang * settings_.noise_angle_deg;

    tr.reported.position = tr.sensor.position + tr.metal_position + tr.drift_position + tr.noise_position;
    const tracking::PanTiltRoll ptr = tracking::ptr_from_orientation(tr.sensor.orientation);
    tr.azimuth_deg =
        tracking::rad_to_deg(ptr.pan) + tr.metal_azimuth_deg + tr.drift_angles_deg[0] + tr.noise_angles_deg[0];
    tr.elevation_deg = tracking::rad_to_deg(ptr.tilt) + tr.drift_angles_deg[1] + tr.noise_angles_deg[1];
    tr.roll_deg = tracking::rad_to_deg(ptr.roll) + tr.drift_angles_deg[2] + tr.noise_angles_deg[2];
    tr.reported.orientation =
        tracking::orientation_from_ptr({tracking::deg_to_rad(tr.azimuth_deg), tracking::deg_to_rad(tr.elevation_deg),
                                        tracking::deg_to_rad(tr.roll_deg)});

    // vset axes (X right, Y forward, Z up) -> the Flock's (X forward, Y right, Z down), inches.
    const glm::dvec3 p = tr.reported.position;
    const double inches[3] = {p.y / kMetresPerInch, p.x / kMetresPerInch, -p.z / kMetresPerInch};
    const double full = flock::full_scale_inches(settings_.scale);
    for (int i = 0; i < 3; ++i) {
        const double counts = inches[i] * 32768.0 / full;
        tr.saturated = tr.saturated || counts > 32766.0 || counts < -32770.0;
        const std::int16_t w = flock::position_word(inches[i], settings_.scale);
        tr.angles_words[static_cast<std::size_t>(i)] = w;
        tr.quaternion_words[static_cast<std::size_t>(i)] = w;
    }
    tr.angles_words[3] = flock::angle_word(tr.azimuth_deg);
    tr.angles_words[4] = flock::angle_word(tr.elevation_deg);
    tr.angles_words[5] = flock::angle_word(tr.roll_deg);
    // The rotation's axis maps through the same change of axes: q_flock = (w, y, x, -z).
    const glm::dquat q = tr.reported.orientation;
    double qf[4] = {q.w, q.y, q.x, -q.z};
    if (settings_.quaternion_sense == drivers::QuaternionSense::transmitter_to_sensor) {
        qf[1] = -qf[1];
        qf[2] = -qf[2];
        qf[3] = -qf[3];
    }
    for (int i = 0; i < 4; ++i) {
        tr.quaternion_words[static_cast<std::size_t>(3 + i)] = flock::quaternion_word(qf[i]);
    }
    return tr;
}

std::vector<std::uint8_t> FlockDevice::record_bytes(const FlockTruth& t, flock::RecordFormat format,
                                                    bool group_mode) const {
    std::vector<std::uint8_t> b = format == flock::RecordFormat::position_quaternion
                                      ? flock::encode_record(t.quaternion_words, group_mode, t.address)
                                      : flock::encode_record(t.angles_words, group_mode, t.address);
    if (t.truncate) {
        const std::size_t keep = 1 + static_cast<std::size_t>(t.truncate_point * static_cast<double>(b.size() - 1));
        b.resize(std::min(keep, b.size() - 1));
    } else if (t.corrupt) {
        b[0] = static_cast<std::uint8_t>(b[0] & ~flock::kPhasingBit);
    }
    return b;
}

void FlockDevice::on_plug() {
    std::lock_guard<std::mutex> lock(mutex_);
    streaming_ = false;
    prefix_ = 0;
    pending_ = 0;
}

FlockDevice::BirdState* FlockDevice::bird(std::uint8_t address) {
    for (BirdState& b : birds_) {
        if (b.address == address) {
            return &b;
        }
    }
    return nullptr;
}

void FlockDevice::send_cycle(std::int64_t k, PtyDevice& device) {
    const MonoInstant t{clock_.instant_ns(k)};
    if (silent_at(t)) {
        ++counters_.silent;
        return;
    }
    ++counters_.cycles;
    if (settings_.garbage_bytes > 0) {
        std::vector<std::uint8_t> noise(settings_.garbage_bytes);
        for (std::size_t i = 0; i < noise.size(); ++i) {
            noise[i] = static_cast<std::uint8_t>((k * 37 + static_cast<std::int64_t>(i) * 11 + 5) & 0x7F);
        }
        if (device.write(noise)) {
            counters_.garbage += noise.size();
        }
    }
    std::vector<const BirdState*> who;
    if (prefix_ != 0 && !group_mode_) {
        if (const BirdState* b = bird(prefix_)) {
            who.push_back(b);
        }
    } else if (group_mode_) {
        for (const BirdState& b : birds_) {
            who.push_back(&b);
        }
    } else {
        who.push_back(&birds_.front());
    }
    for (const BirdState* b : who) {
        const FlockTruth tr = truth(k, b->address);
        const std::vector<std::uint8_t> bytes = record_bytes(tr, b->format, group_mode_);
        if (!device.write(bytes)) {
            continue;
        }
        ++counters_.records;
        FlockFault fault = FlockFault::none;
        if (tr.truncate) {
            ++counters_.truncated;
            fault = FlockFault::truncated;
        } else if (tr.corrupt) {
            ++counters_.corrupted;
            fault = FlockFault::corrupted;
        }
        if (tr.saturated) {
            ++counters_.saturated;
        }
        sent_.push_back(FlockSent{k, b->address, b->format, group_mode_, fault});
        if (sent_.size() > kSentHistory) {
            sent_.pop_front();
        }
    }
}

void FlockDevice::command(std::uint8_t c, PtyDevice& device) {
    if (pending_ > 0) {  // the bytes of 'P' <parameter> <value>
        if (pending_ == 2) {
            parameter_ = c;
            if (c == flock::command::kGroupModeParameter) {
                pending_ = 1;
                return;
            }
            ++counters_.unknown_commands;  // a parameter this simulation does not know
            pending_ = 0;
            return;
        }
        pending_ = 0;
        if (parameter_ == flock::command::kGroupModeParameter) {
            group_mode_ = c != 0;
            ++counters_.commands;
        }
        return;
    }
    if (c > flock::command::kToBird && c <= flock::command::kToBird + flock::command::kMaxPrefixAddress) {
        prefix_ = static_cast<std::uint8_t>(c - flock::command::kToBird);
        ++counters_.commands;
        return;
    }
    const std::uint8_t to = prefix_;
    prefix_ = 0;
    switch (c) {
        case flock::command::kPoint: {
            ++counters_.commands;
            streaming_ = false;
            const MonoInstant now = now_monotonic();
            const std::int64_t k = clock_.last_tick_at_or_before((now - latency_).ns);
            prefix_ = to;  // a prefixed point asks that bird only
            send_cycle(k, device);
            prefix_ = 0;
            return;
        }
        case flock::command::kStream:
            ++counters_.commands;
            if (!streaming_) {
                next_k_ = clock_.first_tick_at_or_after((now_monotonic() - latency_).ns);
            }
            streaming_ = true;
            return;
        case flock::command::kPositionAngles:
        case flock::command::kPositionQuaternion: {
            BirdState* b = to != 0 ? bird(to) : &birds_.front();
            if (b == nullptr) {
                ++counters_.unknown_commands;  // no such bird on the bus
                return;
            }
            ++counters_.commands;
            b->format = c == flock::command::kPositionQuaternion ? flock::RecordFormat::position_quaternion
                                                                 : flock::RecordFormat::position_angles;
            return;
        }
        case flock::command::kChangeValue:  // counted once complete
            pending_ = 2;
            return;
        default:
            ++counters_.unknown_commands;
            return;
    }
}

void FlockDevice::on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const std::uint8_t b : bytes) {
        command(b, device);
    }
}

MonoInstant FlockDevice::on_tick(MonoInstant now, PtyDevice& device) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!streaming_) {
        return now + Duration::from_ms(10.0);
    }
    const Duration period = clock_.nominal_period();
    MonoInstant send_at = MonoInstant{clock_.instant_ns(next_k_)} + latency_;
    if (now - send_at > period) {
        // Fell behind (suspended, overloaded): a real device would not replay old measurements.
        const std::int64_t next = clock_.first_tick_at_or_after((now - latency_).ns);
        counters_.skipped += static_cast<std::uint64_t>(next - next_k_);
        next_k_ = next;
        send_at = MonoInstant{clock_.instant_ns(next_k_)} + latency_;
    }
    if (now >= send_at) {
        send_cycle(next_k_, device);
        ++next_k_;
        send_at = MonoInstant{clock_.instant_ns(next_k_)} + latency_;
    }
    return send_at;
}

std::unique_ptr<SimulatedDevice> make_flock_device(const CameraScript& script, config::Table& settings) {
    return std::make_unique<FlockDevice>(script, flock_device_settings_from(settings));
}

}  // namespace vset::sim
