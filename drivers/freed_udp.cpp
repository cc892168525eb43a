#include "drivers/freed_udp.hpp"

#include <chrono>
#include <cmath>
#include <system_error>
#include <thread>

#include "config/reader.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/udp_socket.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {

FreedUdpSettings freed_udp_settings_from(config::Table& t) {
    // The caller has read these to pick the driver; reading them again marks them known to finish().
    skip_source_identity(t);
    FreedUdpSettings s;
    s.bind = t.string("bind", s.bind);
    std::uint32_t ip = 0;
    if (!parse_ipv4(s.bind, ip)) {
        t.fail("bind", "expected an IPv4 address such as \"127.0.0.1\" or \"0.0.0.0\", got \"" + s.bind + "\"");
    }
    s.port = static_cast<std::uint16_t>(t.integer("port", 40000, 1, 65535));
    s.allowed_senders = t.strings("allowed_senders", 64);
    for (const auto& a : s.allowed_senders) {
        if (!parse_ipv4(a, ip)) {
            t.fail("allowed_senders", "expected IPv4 addresses such as \"127.0.0.1\", got \"" + a + "\"");
        }
    }
    read_freed_common(t, s);
    t.finish();
    return s;
}

std::unique_ptr<TrackingSource> make_freed_udp(const std::string& name, config::Table& settings) {
    return std::make_unique<FreedUdpSource>(name, freed_udp_settings_from(settings));
}

FreedUdpSource::FreedUdpSource(std::string name, FreedUdpSettings settings)
    : name_(std::move(name)), settings_(std::move(settings)), publisher_(settings_) {}

FreedUdpSource::~FreedUdpSource() {
    stop();
}

void FreedUdpSource::start() {
    if (thread_.joinable()) {
        return;
    }
    UdpReceiverOptions o;
    o.bind_address = settings_.bind;
    o.port = settings_.port;
    o.allowed_senders = settings_.allowed_senders;
    o.buffer_size = kReceiveBuffer;
    // Opened here, on the caller's thread, so a bind failure reaches the caller as DeviceError.
    auto rx = std::make_unique<UdpReceiver>(o);
    bound_port_.store(rx->port(), std::memory_order_release);
    stop_requested_.store(false, std::memory_order_relaxed);
    state_.store(State::waiting, std::memory_order_relaxed);
    publisher_.restart_timing();
    thread_ = std::thread([this, r = std::move(rx)]() mutable { run(std::move(r)); });
}

void FreedUdpSource::stop() {
    if (!thread_.joinable()) {
        return;
    }
    stop_requested_.store(true, std::memory_order_relaxed);
    thread_.join();
    bound_port_.store(0, std::memory_order_release);
    state_.store(State::stopped, std::memory_order_relaxed);
}

void FreedUdpSource::run(std::unique_ptr<UdpReceiver> rx) {
    Datagram d;
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        const ReceiveStatus st = rx->receive(d, kPollTimeoutMs);
        switch (st) {
            case ReceiveStatus::timeout:
                continue;
            case ReceiveStatus::error:
                last_errno_.store(rx->last_error(), std::memory_order_relaxed);
                state_.store(State::receive_error, std::memory_order_relaxed);
                // A persistent error returns at once; pausing keeps it from spinning a core.
                std::this_thread::sleep_for(std::chrono::milliseconds(kPollTimeoutMs));
                continue;
            case ReceiveStatus::sender_not_allowed:
                frames_received_.fetch_add(1, std::memory_order_relaxed);
                reject(Reason::sender_not_allowed);
                continue;
            case ReceiveStatus::truncated:
                frames_received_.fetch_add(1, std::memory_order_relaxed);
                reject(Reason::too_large);
                continue;
            case ReceiveStatus::datagram:
                break;
        }
        frames_received_.fetch_add(1, std::memory_order_relaxed);
        const freed::DecodeResult r = freed::decode_d1(d.bytes);
        switch (r.reject) {
            case freed::Reject::none:
                break;
            case freed::Reject::wrong_length:
                reject(Reason::wrong_length);
                continue;
            case freed::Reject::wrong_type:
                reject(Reason::wrong_type);
                continue;
            case freed::Reject::bad_checksum:
                reject(Reason::bad_checksum);
                continue;
        }
        const freed::D1& m = r.message;
        if (settings_.camera_id != freed::kAnyCamera && m.camera != settings_.camera_id) {
            reject(Reason::camera_mismatch);
            continue;
        }
        publisher_.publish(m, d.received);
        state_.store(State::running, std::memory_order_relaxed);
    }
}

void FreedUdpSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth FreedUdpSource::health() const {
    SourceHealth h;
    h.frames_received = frames_received_.load(std::memory_order_relaxed);
    publisher_.fill_health(h);
    rejected_.fill(h.rejected);  // only reasons that occurred: a healthy source reports none
    switch (state_.load(std::memory_order_relaxed)) {
        case State::stopped:
            h.state = "stopped";
            break;
        case State::waiting:
            h.state = "waiting for data";
            break;
        case State::running:
            h.state = "running";
            break;
        case State::receive_error:
            h.state = "receive error: " +
                      std::error_code(last_errno_.load(std::memory_order_relaxed), std::system_category()).message();
            break;
    }
    return h;
}

}  // namespace vset::drivers
