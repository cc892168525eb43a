#include "drivers/opentrackio_source.hpp"

#include <time.h>

#include <cstdlib>
#include <utility>

#include "config/reader.hpp"
#include "drivers/udp_socket.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {

namespace otio = opentrackio;

namespace {

std::int64_t clock_ns(clockid_t id) {
    timespec ts{};
    clock_gettime(id, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

}  // namespace

std::string opentrackio_multicast_group(std::uint32_t source_number) {
    return "239.135.1." + std::to_string(source_number);
}

std::int64_t tai_minus_monotonic_ns() {
    const std::int64_t before = clock_ns(CLOCK_MONOTONIC);
    const std::int64_t tai = clock_ns(CLOCK_TAI);
    const std::int64_t after = clock_ns(CLOCK_MONOTONIC);
    return tai - (before + (after - before) / 2);
}

std::optional<MonoInstant> ptp_to_monotonic(const otio::Timestamp& ts, std::int64_t tai_minus_monotonic) {
    // int64 nanoseconds reach 2262; later (or garbage) seconds cannot be represented.
    if (ts.seconds < 0 || ts.seconds > 9'000'000'000LL || ts.nanoseconds > 999'999'999u) {
        return std::nullopt;
    }
    const std::int64_t tai = ts.seconds * 1'000'000'000 + static_cast<std::int64_t>(ts.nanoseconds);
    return MonoInstant{tai - tai_minus_monotonic};
}

OpenTrackioSettings opentrackio_settings_from(config::Table& t) {
    skip_source_identity(t);
    OpenTrackioSettings s;
    s.port = static_cast<std::uint16_t>(t.integer("port", otio::kDefaultPort, 1, 65535));
    if (t.has("source_number")) {
        s.source_number = static_cast<std::uint32_t>(t.integer("source_number", 1, 1, 200));
    }
    std::uint32_t ip = 0;
    if (t.has("multicast_group")) {
        s.multicast_group = t.string("multicast_group", "");
        if (!s.multicast_group.empty() && (!parse_ipv4(s.multicast_group, ip) || !is_ipv4_multicast(ip))) {
            t.fail("multicast_group",
                   "expected an IPv4 multicast address such as \"239.135.1.1\" (or \"\" for "
                   "unicast), got \"" +
                       s.multicast_group + "\"");
        }
    } else if (s.source_number) {
        s.multicast_group = opentrackio_multicast_group(*s.source_number);
    }
    const bool multicast = !s.multicast_group.empty();
    s.interface_name = t.string("interface", "");
    if (!s.interface_name.empty()) {
        if (!multicast) {
            t.fail("interface", "only applies to multicast: set multicast_group or source_number, or remove it");
        }
        if (s.interface_name.size() >= 16 || s.interface_name.find('/') != std::string::npos) {
            t.fail("interface", "expected a network interface name such as \"eth0\", got \"" + s.interface_name + "\"");
        }
    }
    s.bind = t.string("bind", multicast ? "0.0.0.0" : "127.0.0.1");
    if (!parse_ipv4(s.bind, ip)) {
        t.fail("bind", "expected an IPv4 address such as \"127.0.0.1\" or \"0.0.0.0\", got \"" + s.bind + "\"");
    }
    if (multicast && s.bind != "0.0.0.0" && s.bind != s.multicast_group) {
        t.fail("bind", "to receive multicast group " + s.multicast_group +
                           " bind to \"0.0.0.0\" or to the group, not \"" + s.bind + "\"");
    }
    s.allowed_senders = t.strings("allowed_senders", 64);
    for (const auto& a : s.allowed_senders) {
        if (!parse_ipv4(a, ip)) {
            t.fail("allowed_senders", "expected IPv4 addresses such as \"127.0.0.1\", got \"" + a + "\"");
        }
    }
    const std::string stamps = t.choice("timestamps", "arrival", {"arrival", "ptp", "device"});
    s.timestamps = stamps == "ptp"      ? OpenTrackioTimestamps::ptp
                   : stamps == "device" ? OpenTrackioTimestamps::device
                                        : OpenTrackioTimestamps::arrival;
    if (auto clock = t.table("device_clock")) {
        if (s.timestamps != OpenTrackioTimestamps::device) {
            clock->fail("", "only applies to timestamps = \"device\"");
        }
        tracking::device_clock_limits_from(*clock, s.device_clock);
        clock->finish();
    }
    const std::string sum =
        t.choice("checksum", "fletcher16", {"fletcher16", "fletcher16-swapped", "fletcher16-mod255"});
    otio::parse_checksum_variant(sum, s.checksum);
    s.sensor_width_mm = t.number("sensor_width_mm", 0.0, 0.0, 100.0);
    if (t.has("sensor_width_mm") && s.sensor_width_mm <= 0.0) {
        t.fail("sensor_width_mm", "expected the sensor width in millimetres, more than 0");
    }
    s.timing = source_timing_from(t);
    s.mount = source_mount_from(t);
    t.finish();
    return s;
}

std::unique_ptr<TrackingSource> make_opentrackio(const std::string& name, config::Table& settings) {
    return std::make_unique<OpenTrackioSource>(name, opentrackio_settings_from(settings));
}

OpenTrackioSource::OpenTrackioSource(std::string name, OpenTrackioSettings settings)
    : name_(std::move(name)),
      settings_(std::move(settings)),
      publisher_(settings_.timing, settings_.mount),
      reassembler_(settings_.max_payload_bytes),
      device_clock_(settings_.device_clock) {}

OpenTrackioSource::~OpenTrackioSource() {
    stop();
}

void OpenTrackioSource::start() {
    if (listener_.running()) {
        return;
    }
    UdpReceiverOptions o;
    o.bind_address = settings_.bind;
    o.port = settings_.port;
    o.allowed_senders = settings_.allowed_senders;
    o.buffer_size = kReceiveBuffer;
    o.multicast_group = settings_.multicast_group;
    o.interface_name = settings_.interface_name;
    publisher_.restart_timing();
    device_clock_.restart();
    reassembler_.flush();
    duplicates_.clear();
    UdpListener::Callbacks c;
    c.datagram = [this](const Datagram& d) { handle_datagram(d.bytes, d.received); };
    c.refused = [this](ReceiveStatus st) {
        reject(st == ReceiveStatus::sender_not_allowed ? Reason::sender_not_allowed : Reason::too_large);
    };
    c.idle = [this] {
        if (reassembler_.in_progress() && now_monotonic() - last_segment_ > kIncompleteTimeout) {
            reassembler_.flush();
            reject(Reason::incomplete_payload);
        }
    };
    // Binds and joins on this thread, so a failure reaches the caller as DeviceError.
    listener_.start(o, std::move(c));
}

void OpenTrackioSource::stop() {
    listener_.stop();
}

void OpenTrackioSource::handle_datagram(std::span<const std::uint8_t> bytes, MonoInstant received) {
    const otio::ParsedDatagram p = otio::parse_datagram(bytes, settings_.checksum);
    switch (p.reject) {
        case otio::Reject::none:
            break;
        case otio::Reject::short_header:
            return reject(Reason::short_header);
        case otio::Reject::bad_identifier:
            return reject(Reason::bad_identifier);
        case otio::Reject::length_mismatch:
            return reject(Reason::length_mismatch);
        case otio::Reject::bad_checksum:
            return reject(Reason::bad_checksum);
        case otio::Reject::unsupported_encoding:
            return reject(Reason::unsupported_encoding);
        case otio::Reject::vendor_encoding:
            return reject(Reason::vendor_encoding);
    }
    if (duplicates_.repeated(bytes)) {
        return reject(Reason::duplicate);
    }
    const otio::Reassembler::Outcome o = reassembler_.add(p);
    if (o.abandoned) {
        reject(Reason::incomplete_payload);
    }
    if (reassembler_.in_progress()) {
        last_segment_ = received;
    }
    using Status = otio::Reassembler::Status;
    switch (o.status) {
        case Status::complete:
            break;
        case Status::pending:
            return;
        case Status::duplicate:
            return reject(Reason::duplicate);
        case Status::stale:
            return reject(Reason::stale_segment);
        case Status::overlapping:
            return reject(Reason::overlapping_segment);
        case Status::out_of_range:
            return reject(Reason::segment_out_of_range);
        case Status::too_large:
            return reject(Reason::payload_too_large);
        case Status::bad_segment:
            return reject(Reason::bad_segment);
    }
    if (o.segments > 1) {
        events_.add(Event::segmented);
    }
    const otio::PayloadResult r = otio::decode_payload(o.encoding, o.payload);
    if (!r.ok) {
        return reject(Reason::malformed_payload);
    }
    handle_sample(r.sample, received);
}

void OpenTrackioSource::handle_sample(const otio::Sample& m, MonoInstant received) {
    if (settings_.source_number && m.source_number && *m.source_number != *settings_.source_number) {
        return reject(Reason::source_number_mismatch);
    }
    if (m.static_data) {
        events_.add(Event::static_blocks);
        if (m.static_data->sensor_width_mm && *m.static_data->sensor_width_mm > 0.0) {
            static_sensor_width_mm_ = *m.static_data->sensor_width_mm;
        }
    }
    if (m.transforms.empty()) {
        if (m.static_data) {
            events_.add(Event::static_only);
            return;
        }
        return reject(Reason::no_transform);
    }
    tracking::TrackingSample s;
    s.pose = otio::camera_pose(m.transforms);
    if (m.lens) {
        const otio::Lens& l = *m.lens;
        if (l.pinhole_focal_length_mm) {
            const double width = static_sensor_width_mm_ > 0.0 ? static_sensor_width_mm_ : settings_.sensor_width_mm;
            s.hfov = tracking::hfov_from_focal_length(*l.pinhole_focal_length_mm, width);
            if (s.hfov == 0.0) {
                events_.add(Event::hfov_unknown);
            }
        }
        s.focus_m = l.focus_distance_m.value_or(0.0);
        s.iris_fstop = l.f_stop.value_or(0.0);
        s.zoom_raw = l.encoders.zoom.value_or(0.0);
        s.focus_raw = l.encoders.focus.value_or(0.0);
    }
    std::optional<MonoInstant> device_time;
    if (settings_.timestamps != OpenTrackioTimestamps::arrival) {
        if (!m.timing.sample_timestamp) {
            events_.add(Event::no_sample_timestamp);
        } else if (settings_.timestamps == OpenTrackioTimestamps::ptp) {
            const auto t = ptp_to_monotonic(*m.timing.sample_timestamp, tai_minus_monotonic_ns());
            if (t && std::llabs((*t - received).ns) <= kMaxTimestampSkew.ns) {
                device_time = t;
            } else {
                events_.add(Event::implausible_timestamp);
            }
        } else if (const auto ns = ptp_to_monotonic(*m.timing.sample_timestamp, 0)) {
            // The tracker's clock as it is: only the fit relates it to ours.
            device_time = device_clock_.map(ns->ns, received);
            clock_health_.store(device_clock_);
        } else {
            events_.add(Event::implausible_timestamp);
        }
    }
    publisher_.publish(s, received, device_time);
    listener_.mark_running();
}

void OpenTrackioSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth OpenTrackioSource::health() const {
    SourceHealth h;
    h.frames_received = listener_.frames_received();
    publisher_.fill_health(h);
    rejected_.fill(h.rejected);
    events_.fill(h.events);
    clock_health_.fill(h.events);
    listener_.fill_events(h.events);
    h.state = listener_.state();
    return h;
}

}  // namespace vset::drivers
