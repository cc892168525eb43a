#include "sinks/freed_output.hpp"

#include <poll.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>

#include "config/reader.hpp"
#include "drivers/camera_wire.hpp"
#include "drivers/source.hpp"
#include "drivers/source_settings.hpp"

namespace vset::sinks {

namespace {

constexpr double kMaxPositionMm = static_cast<double>(0x7FFFFF) / 64.0;  // the 24-bit range, 1/64 mm
constexpr double kMaxCount = static_cast<double>(0xFFFFFF);

std::uint32_t count_field(double raw) {
    return static_cast<std::uint32_t>(std::clamp(std::round(raw), 0.0, kMaxCount));
}

}  // namespace

FreedEncoded freed_d1_for(const PublishedCamera& c, const FreedOutputSettings& s) {
    FreedEncoded out;
    drivers::freed::D1& m = out.message;
    m.camera = s.camera_id;
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(c.camera.pose.orientation);
    m.pan_deg = tracking::rad_to_deg(a.pan);
    m.tilt_deg = tracking::rad_to_deg(a.tilt);
    m.roll_deg = tracking::rad_to_deg(a.roll);
    const glm::dvec3 mm = c.camera.pose.position * 1000.0;
    m.x_mm = mm.x;
    m.y_mm = mm.y;
    m.z_mm = mm.z;
    out.position_clamped =
        std::abs(mm.x) > kMaxPositionMm || std::abs(mm.y) > kMaxPositionMm || std::abs(mm.z) > kMaxPositionMm;

    const bool zcam = s.profile == drivers::FreedProfile::zcam;
    const double focus = zcam ? c.camera.focus_m : static_cast<double>(s.focus_counts);
    const auto counter = static_cast<unsigned>(static_cast<std::uint64_t>(c.field_index) & 0xF);
    drivers::write_freed_lens_for_hfov(s.profile, s.lens, s.sensor_width_mm, c.camera.hfov, focus, counter, 0.0, m);
    if (s.raw_lens && c.zoom_raw && std::isfinite(*c.zoom_raw)) {
        m.zoom = count_field(*c.zoom_raw);
        out.raw_lens = true;
    }
    if (s.raw_lens && c.focus_raw && std::isfinite(*c.focus_raw)) {
        m.focus = count_field(*c.focus_raw);
        out.raw_lens = true;
    }
    // Profiles without a counter of their own carry the field index, so a receiver sees gaps.
    if (s.profile == drivers::FreedProfile::generic || s.profile == drivers::FreedProfile::stype ||
        s.profile == drivers::FreedProfile::signed_center) {
        m.spare = static_cast<std::uint16_t>(static_cast<std::uint64_t>(c.field_index) & 0xFFFF);
    }
    return out;
}

FreedOutputSettings freed_output_settings_from(config::Table& t) {
    FreedOutputSettings s;
    s.camera_id = static_cast<std::uint8_t>(t.integer("camera_id", s.camera_id, 0, 255));
    const std::string profile =
        t.choice("profile", "generic", {"generic", "sony", "panasonic", "z-cam", "stype", "ncam", "signed"});
    s.profile = drivers::freed_profile_from_name(profile).value_or(drivers::FreedProfile::generic);
    s.lens = drivers::default_lens_for(s.profile);
    s.sensor_width_mm = t.number("sensor_width_mm", s.sensor_width_mm, 1.0, 100.0);
    s.raw_lens = t.boolean("raw_lens", s.raw_lens);
    s.focus_counts = static_cast<std::uint32_t>(t.integer("focus_counts", s.focus_counts, 0, 0xFFFFFF));
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    }
    return s;
}

drivers::UdpSenderOptions udp_output_options_from(config::Table& t, const std::string& default_address,
                                                  std::uint16_t default_port) {
    drivers::UdpSenderOptions o;
    o.address = default_address.empty() ? t.require_string("address") : t.string("address", default_address);
    std::uint32_t ip = 0;
    if (!drivers::parse_ipv4(o.address, ip)) {
        t.fail("address",
               "expected an IPv4 address or multicast group such as \"192.168.10.20\", got \"" + o.address + "\"");
    }
    if (ip == 0 || ip == 0xFFFFFFFFu) {
        t.fail("address", "expected a unicast address or a multicast group, got \"" + o.address + "\"");
    }
    const bool multicast = drivers::is_ipv4_multicast(ip);
    o.port = static_cast<std::uint16_t>(t.integer("port", default_port, 1, 65535));
    o.local_address = t.string("local_address", "");
    std::uint32_t local = 0;
    if (!o.local_address.empty() && !drivers::parse_ipv4(o.local_address, local)) {
        t.fail("local_address", "expected an IPv4 address, got \"" + o.local_address + "\"");
    }
    for (const char* key : {"interface", "multicast_ttl", "multicast_loopback"}) {
        if (!multicast && t.has(key)) {
            t.fail(key, "only for a multicast address (224.0.0.0/4); \"" + o.address + "\" is unicast");
        }
    }
    o.interface_name = t.string("interface", "");
    if (o.interface_name.size() >= 16) {
        t.fail("interface", "expected a network interface name such as \"eth0\"");
    }
    o.multicast_ttl = static_cast<int>(t.integer("multicast_ttl", o.multicast_ttl, 0, 255));
    o.multicast_loopback = t.boolean("multicast_loopback", o.multicast_loopback);
    o.connect = true;
    return o;
}

// ---- UDP ----

FreedUdpOutput::FreedUdpOutput(std::string name, FreedOutputSettings settings, drivers::UdpSenderOptions udp)
    : QueuedCameraOutput(std::move(name), "freed-udp"), settings_(std::move(settings)), udp_(std::move(udp)) {}

FreedUdpOutput::~FreedUdpOutput() {
    stop();
}

std::string FreedUdpOutput::describe() const {
    return "FreeD D1 camera " + std::to_string(settings_.camera_id) + " (" +
           drivers::freed_profile_name(settings_.profile) + ") to " + udp_.address + ":" + std::to_string(udp_.port);
}

void FreedUdpOutput::open(const VideoFormat& format) {
    (void)format;
    try {
        tx_ = std::make_unique<drivers::UdpSender>(udp_);
    } catch (const drivers::DeviceError& e) {
        throw drivers::DeviceError("tracking output \"" + name() + "\": " + e.what());
    }
}

bool FreedUdpOutput::transmit(const PublishedCamera& camera) {
    const FreedEncoded e = freed_d1_for(camera, settings_);
    event(Event::position_clamped, e.position_clamped ? 1 : 0);
    event(Event::raw_lens, e.raw_lens ? 1 : 0);
    const auto bytes = drivers::freed::encode_d1(e.message);
    if (!tx_->send(bytes)) {
        drop(drop_for_send_errno(tx_->last_error()));
        return false;
    }
    return true;
}

void FreedUdpOutput::close() {
    tx_.reset();
}

void FreedUdpOutput::fill_health(CameraOutputHealth& h) const {
    h.state = "running";
}

// ---- serial ----

FreedSerialOutput::FreedSerialOutput(std::string name, FreedOutputSettings settings, drivers::SerialSettings port)
    : QueuedCameraOutput(std::move(name), "freed-serial"),
      settings_(std::move(settings)),
      port_settings_(std::move(port)) {}

FreedSerialOutput::~FreedSerialOutput() {
    stop();
}

std::string FreedSerialOutput::describe() const {
    return "FreeD D1 camera " + std::to_string(settings_.camera_id) + " (" +
           drivers::freed_profile_name(settings_.profile) + ") on " + port_settings_.path + " at " +
           std::to_string(port_settings_.baud) + " baud";
}

bool FreedSerialOutput::try_open() {
    try {
        port_ = std::make_unique<drivers::SerialPort>(port_settings_);
    } catch (const drivers::DeviceError& e) {
        std::lock_guard<std::mutex> lock(error_mutex_);
        error_ = e.what();
        return false;
    }
    {
        std::lock_guard<std::mutex> lock(error_mutex_);
        error_.clear();
    }
    if (opened_once_) {
        event(Event::reconnects);
    }
    opened_once_ = true;
    device_open_.store(true, std::memory_order_relaxed);
    return true;
}

void FreedSerialOutput::lose_device(const std::string& why) {
    event(Event::device_lost);
    port_.reset();
    device_open_.store(false, std::memory_order_relaxed);
    retry_at_ = now_monotonic() + Duration::from_ms(kRetryMs);
    std::lock_guard<std::mutex> lock(error_mutex_);
    error_ = "serial device " + port_settings_.path + ": " + why;
}

void FreedSerialOutput::open(const VideoFormat& format) {
    (void)format;
    // Tried here so the state means something as soon as start() returns; a tty opened with
    // O_NONBLOCK never blocks. A missing device is waited for, not an error.
    opened_once_ = false;
    if (!try_open()) {
        retry_at_ = now_monotonic() + Duration::from_ms(kRetryMs);
    }
}

void FreedSerialOutput::idle(MonoInstant now) {
    if (!port_) {
        if (now >= retry_at_ && !try_open()) {
            retry_at_ = now + Duration::from_ms(kRetryMs);
        }
        return;
    }
    // A vanished device (USB adapter pulled, pty master closed) hangs up even when nothing is written.
    pollfd p{port_->fd(), 0, 0};
    if (::poll(&p, 1, 0) > 0 && (p.revents & (POLLHUP | POLLERR | POLLNVAL))) {
        lose_device("device went away");
    }
}

bool FreedSerialOutput::transmit(const PublishedCamera& camera) {
    if (!port_) {
        drop(Drop::no_device);
        return false;
    }
    const FreedEncoded e = freed_d1_for(camera, settings_);
    event(Event::position_clamped, e.position_clamped ? 1 : 0);
    event(Event::raw_lens, e.raw_lens ? 1 : 0);
    const auto bytes = drivers::freed::encode_d1(e.message);
    std::size_t done = 0;
    const MonoInstant give_up = now_monotonic() + Duration::from_ms(kStallTimeoutMs);
    while (done < bytes.size()) {
        const ssize_t w = ::write(port_->fd(), bytes.data() + done, bytes.size() - done);
        if (w > 0) {
            done += static_cast<std::size_t>(w);
            continue;
        }
        const int err = w < 0 ? errno : EAGAIN;
        if (err == EINTR) {
            continue;
        }
        if (err == EAGAIN) {
            // Nothing of this frame written yet: drop it whole rather than queue behind a full
            // buffer. Begun: finish it (a torn frame costs the receiver a resync), but not forever.
            if (done == 0 || now_monotonic() >= give_up) {
                drop(Drop::device_busy);
                return false;
            }
            pollfd p{port_->fd(), POLLOUT, 0};
            (void)::poll(&p, 1, 5);
            continue;
        }
        if (err == EIO || err == ENXIO || err == ENODEV || err == EPIPE || err == EBADF) {
            lose_device(std::string("device went away (") + std::strerror(err) + ")");
            drop(Drop::device_lost);
            return false;
        }
        drop(Drop::write_failed);
        return false;
    }
    return true;
}

void FreedSerialOutput::close() {
    port_.reset();
    device_open_.store(false, std::memory_order_relaxed);
}

void FreedSerialOutput::fill_health(CameraOutputHealth& h) const {
    h.state = device_open_.load(std::memory_order_relaxed) ? "running" : "waiting for device";
    std::lock_guard<std::mutex> lock(error_mutex_);
    h.error = error_;
}

std::unique_ptr<CameraOutput> make_freed_udp_output(std::string name, config::Table& settings) {
    FreedOutputSettings s = freed_output_settings_from(settings);
    drivers::UdpSenderOptions udp = udp_output_options_from(settings, "", 40000);
    settings.finish();
    return std::make_unique<FreedUdpOutput>(std::move(name), std::move(s), std::move(udp));
}

std::unique_ptr<CameraOutput> make_freed_serial_output(std::string name, config::Table& settings) {
    FreedOutputSettings s = freed_output_settings_from(settings);
    drivers::SerialSettings line;  // 38400 8O1: the FreeD serial line
    drivers::SerialSettings port = drivers::serial_settings_from(settings, line);
    settings.finish();
    return std::make_unique<FreedSerialOutput>(std::move(name), std::move(s), std::move(port));
}

}  // namespace vset::sinks
