#include "drivers/freed_udp.hpp"

#include <cmath>
#include <utility>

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
    if (listener_.running()) {
        return;
    }
    UdpReceiverOptions o;
    o.bind_address = settings_.bind;
    o.port = settings_.port;
    o.allowed_senders = settings_.allowed_senders;
    o.buffer_size = kReceiveBuffer;
    publisher_.restart_timing();
    UdpListener::Callbacks c;
    c.datagram = [this](const Datagram& d) { handle_datagram(d); };
    c.refused = [this](ReceiveStatus st) {
        reject(st == ReceiveStatus::sender_not_allowed ? Reason::sender_not_allowed : Reason::too_large);
    };
    listener_.start(o, std::move(c));
}

void FreedUdpSource::stop() {
    listener_.stop();
}

void FreedUdpSource::handle_datagram(const Datagram& d) {
    const freed::DecodeResult r = freed::decode_d1(d.bytes);
    switch (r.reject) {
        case freed::Reject::none:
            break;
        case freed::Reject::wrong_length:
            return reject(Reason::wrong_length);
        case freed::Reject::wrong_type:
            return reject(Reason::wrong_type);
        case freed::Reject::bad_checksum:
            return reject(Reason::bad_checksum);
    }
    const freed::D1& m = r.message;
    if (settings_.camera_id != freed::kAnyCamera && m.camera != settings_.camera_id) {
        return reject(Reason::camera_mismatch);
    }
    publisher_.publish(m, d.received);
    listener_.mark_running();
}

void FreedUdpSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth FreedUdpSource::health() const {
    SourceHealth h;
    h.frames_received = listener_.frames_received();
    publisher_.fill_health(h);
    rejected_.fill(h.rejected);  // only reasons that occurred: a healthy source reports none
    listener_.fill_events(h.events);
    h.state = listener_.state();
    return h;
}

}  // namespace vset::drivers
