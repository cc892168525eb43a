#include "drivers/flock_source.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "config/reader.hpp"

namespace vset::drivers {

namespace {

constexpr double kMetresPerInch = 0.0254;
constexpr double kQuaternionNormTolerance = 0.01;

}  // namespace

SerialSettings FlockSettings::default_port() {
    SerialSettings s;
    s.baud = 38400;
    s.data_bits = 8;
    s.parity = Parity::none;
    s.stop_bits = 1;
    return s;
}

FlockSettings flock_settings_from(config::Table& t) {
    skip_source_identity(t);
    FlockSettings s;
    s.port = serial_settings_from(t, FlockSettings::default_port());
    s.mode = t.choice("mode", "stream", {"stream", "poll"}) == "poll" ? FlockMode::poll : FlockMode::stream;
    s.poll_interval = Duration::from_ms(static_cast<double>(t.integer("poll_interval_ms", 10, 1, 1000)));
    s.format =
        t.choice("record", "position-angles", {"position-angles", "position-quaternion"}) == "position-quaternion"
            ? flock::RecordFormat::position_quaternion
            : flock::RecordFormat::position_angles;
    s.quaternion_sense = t.choice("quaternion_sense", "sensor-to-transmitter",
                                  {"sensor-to-transmitter", "transmitter-to-sensor"}) == "transmitter-to-sensor"
                             ? QuaternionSense::transmitter_to_sensor
                             : QuaternionSense::sensor_to_transmitter;
    s.scale = t.choice("scaling", "standard", {"standard", "extended"}) == "extended" ? flock::PositionScale::extended
                                                                                      : flock::PositionScale::standard;
    if (t.has("birds")) {
        const std::vector<double> birds = t.numbers("birds", 0, flock::command::kMaxPrefixAddress, 1.0,
                                                    static_cast<double>(flock::command::kMaxPrefixAddress));
        for (const double b : birds) {
            if (b != std::floor(b)) {
                t.fail("birds", "expected whole bus addresses 1..14, got " + std::to_string(b));
            }
            const auto a = static_cast<std::uint8_t>(b);
            if (std::find(s.birds.begin(), s.birds.end(), a) != s.birds.end()) {
                t.fail("birds", "bird address " + std::to_string(a) + " is listed twice");
            }
            s.birds.push_back(a);
        }
    }
    if (s.group_mode()) {
        if (!t.has("camera_bird")) {
            t.fail("camera_bird", "required with birds (group mode): the address of the bird on the camera");
        }
        s.camera_bird = static_cast<std::uint8_t>(t.integer("camera_bird", 0, 1, flock::command::kMaxPrefixAddress));
        if (std::find(s.birds.begin(), s.birds.end(), s.camera_bird) == s.birds.end()) {
            t.fail("camera_bird", "expected one of the addresses in birds, got " + std::to_string(s.camera_bird));
        }
    } else if (t.has("camera_bird")) {
        (void)t.integer("camera_bird", 0, 0, flock::command::kMaxPrefixAddress);
        t.fail("camera_bird", "only meaningful in group mode: list the birds (birds = [1, 2, ...]) or remove it");
    }
    s.reconfigure_after = Duration::from_ms(static_cast<double>(t.integer("reconfigure_after_ms", 1000, 100, 60000)));
    s.timing = source_timing_from(t);
    s.mount = source_mount_from(t);
    t.finish();
    return s;
}

std::vector<std::uint8_t> flock_setup_commands(const FlockSettings& s) {
    std::vector<std::uint8_t> out;
    const std::uint8_t format = flock::command::format(s.format);
    if (s.group_mode()) {
        for (const std::uint8_t b : s.birds) {
            out.push_back(flock::command::to_bird(b));
            out.push_back(format);
        }
    } else {
        out.push_back(format);
    }
    const auto group = flock::command::group_mode(s.group_mode());
    out.insert(out.end(), group.begin(), group.end());
    if (s.mode == FlockMode::stream) {
        out.push_back(flock::command::kStream);
    }
    return out;
}

glm::dvec3 position_from_flock(double x_in, double y_in, double z_in) {
    // X forward, Y right, Z down -> X right, Y forward, Z up.
    return glm::dvec3(y_in, x_in, -z_in) * kMetresPerInch;
}

glm::dquat orientation_from_flock_angles(double azimuth_deg, double elevation_deg, double roll_deg) {
    // C Rz(az) Ry(el) Rx(roll) C = Rz(-az) Rx(el) Ry(roll): vset's pan, tilt, roll.
    return tracking::orientation_from_ptr(
        {tracking::deg_to_rad(azimuth_deg), tracking::deg_to_rad(elevation_deg), tracking::deg_to_rad(roll_deg)});
}

glm::dquat orientation_from_flock_quaternion(double w, double x, double y, double z, QuaternionSense sense) {
    if (sense == QuaternionSense::transmitter_to_sensor) {
        x = -x;
        y = -y;
        z = -z;
    }
    // The rotation axis maps through C, the angle stays: (w, C (x, y, z)).
    return glm::normalize(glm::dquat(w, y, x, -z));
}

tracking::Pose pose_from_record(const flock::Record& r, QuaternionSense sense) {
    tracking::Pose p;
    p.position = position_from_flock(r.x_in, r.y_in, r.z_in);
    p.orientation = r.format == flock::RecordFormat::position_quaternion
                        ? orientation_from_flock_quaternion(r.qw, r.qx, r.qy, r.qz, sense)
                        : orientation_from_flock_angles(r.azimuth_deg, r.elevation_deg, r.roll_deg);
    return p;
}

std::unique_ptr<TrackingSource> make_flock_of_birds(const std::string& name, config::Table& settings) {
    return std::make_unique<FlockSource>(name, flock_settings_from(settings));
}

FlockSource::FlockSource(std::string name, FlockSettings settings)
    : name_(std::move(name)),
      settings_(std::move(settings)),
      publisher_(settings_.timing, settings_.mount),
      scanner_(settings_.record_bytes()),
      link_(settings_.port, *this) {}

FlockSource::~FlockSource() {
    link_.stop();
}

void FlockSource::start() {
    publisher_.restart_timing();
    link_.start();
}

void FlockSource::stop() {
    link_.stop();
}

void FlockSource::send_setup(SerialLink& link, MonoInstant now) {
    (void)link.write(flock_setup_commands(settings_));
    last_record_ = now;
    next_poll_ = now;
}

void FlockSource::on_open(SerialLink& link) {
    // A record cut off when the device went away is lost: count it.
    if (scanner_.reset() > 0) {
        rejected_.add(Reason::truncated);
    }
    send_setup(link, now_monotonic());
}

void FlockSource::on_close(SerialLink& link) {
    if (settings_.mode == FlockMode::stream) {
        (void)link.write(std::span<const std::uint8_t>(&flock::command::kPoint, 1));  // ends the stream
    }
}

std::optional<MonoInstant> FlockSource::on_idle(SerialLink& link, MonoInstant now) {
    if (now - last_record_ >= settings_.reconfigure_after) {
        events_.add(Event::reconfigured);
        send_setup(link, now);
    }
    const MonoInstant reconfigure_at = last_record_ + settings_.reconfigure_after;
    if (settings_.mode != FlockMode::poll) {
        return reconfigure_at;
    }
    if (now >= next_poll_) {
        (void)link.write(std::span<const std::uint8_t>(&flock::command::kPoint, 1));
        next_poll_ = next_poll_ + settings_.poll_interval;
        if (next_poll_ < now) {
            next_poll_ = now + settings_.poll_interval;  // fell behind: no burst of polls
        }
    }
    return std::min(next_poll_, reconfigure_at);
}

void FlockSource::on_bytes(std::span<const std::uint8_t> bytes, MonoInstant read_time) {
    scanner_.feed(bytes, [&](const flock::RecordScanner::Event& e) {
        switch (e.kind) {
            case flock::RecordScanner::Event::Kind::record:
                on_record(e.bytes, read_time);
                break;
            case flock::RecordScanner::Event::Kind::phasing_error:
                rejected_.add(Reason::phasing);
                rejected_.add(Reason::discarded, e.bytes.size());
                break;
            case flock::RecordScanner::Event::Kind::skipped:
                rejected_.add(Reason::discarded, e.bytes.size());
                break;
        }
    });
}

void FlockSource::on_record(std::span<const std::uint8_t> bytes, MonoInstant read_time) {
    frames_received_.fetch_add(1, std::memory_order_relaxed);
    const flock::Record r = flock::decode_record(bytes, settings_.format, settings_.group_mode(), settings_.scale);
    if (settings_.group_mode()) {
        if (std::find(settings_.birds.begin(), settings_.birds.end(), r.address) == settings_.birds.end()) {
            rejected_.add(Reason::wrong_address);
            return;
        }
        // A healthy record from a bird we asked for: the device is configured and talking.
        last_record_ = read_time;
        link_.mark_data();
        if (r.address != settings_.camera_bird) {
            events_.add(Event::other_birds);
            return;
        }
    }
    if (r.format == flock::RecordFormat::position_quaternion) {
        const double norm = std::sqrt(r.qw * r.qw + r.qx * r.qx + r.qy * r.qy + r.qz * r.qz);
        if (!(std::abs(norm - 1.0) <= kQuaternionNormTolerance)) {
            rejected_.add(Reason::bad_quaternion);
            return;
        }
    }
    last_record_ = read_time;
    tracking::TrackingSample s;
    s.pose = pose_from_record(r, settings_.quaternion_sense);
    publisher_.publish(s, read_time);
    link_.mark_data();
}

void FlockSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth FlockSource::health() const {
    SourceHealth h;
    h.frames_received = frames_received_.load(std::memory_order_relaxed);
    publisher_.fill_health(h);
    rejected_.fill(h.rejected);
    events_.fill(h.events);
    link_.fill_health(h);
    return h;
}

}  // namespace vset::drivers
