#include "sinks/opentrackio_output.hpp"

#include <cmath>

#include "config/reader.hpp"
#include "drivers/camera_wire.hpp"
#include "drivers/opentrackio_source.hpp"
#include "drivers/source.hpp"
#include "sinks/freed_output.hpp"

namespace vset::sinks {

namespace otio = drivers::opentrackio;

otio::Sample opentrackio_sample_for(const PublishedCamera& c, const OpenTrackioOutputSettings& s, std::int64_t tai_ns,
                                    Rational field_rate, bool with_static, int width, int height) {
    otio::Sample m;
    m.source_number = s.source_number;
    m.timing.mode = "internal";  // the sample carries its own PTP timestamp
    m.timing.sample_rate = otio::FrameRate{field_rate.num, field_rate.den};
    m.timing.sample_timestamp = otio::timestamp_from_tai_ns(tai_ns);
    m.timing.sequence_number = static_cast<std::int64_t>(static_cast<std::uint32_t>(c.field_index));
    m.transforms.push_back(otio::transform_from_pose(c.camera.pose, "Camera"));
    otio::Lens lens;
    lens.pinhole_focal_length_mm = drivers::pinhole_focal_length_mm(c.camera.hfov, s.sensor_width_mm);
    if (c.camera.focus_m > 0.0) {
        lens.focus_distance_m = c.camera.focus_m;
    }
    m.lens = lens;
    if (with_static) {
        otio::Static st;
        st.sensor_width_mm = s.sensor_width_mm;
        st.sensor_height_mm = s.sensor_height_mm;
        if (width > 0 && height > 0) {
            st.resolution_width = width;
            st.resolution_height = height;
        }
        st.make = "vset";
        st.model = "vsetd";
        m.static_data = st;
    }
    return m;
}

OpenTrackioOutput::OpenTrackioOutput(std::string name, OpenTrackioOutputSettings settings,
                                     drivers::UdpSenderOptions udp)
    : QueuedCameraOutput(std::move(name), "opentrackio"), settings_(settings), udp_(std::move(udp)) {}

OpenTrackioOutput::~OpenTrackioOutput() {
    stop();
}

std::string OpenTrackioOutput::describe() const {
    std::uint32_t ip = 0;
    drivers::parse_ipv4(udp_.address, ip);
    return std::string("OpenTrackIO ") + (settings_.encoding == otio::Encoding::cbor ? "CBOR" : "JSON") + " source " +
           std::to_string(settings_.source_number) + " to " + udp_.address + ":" + std::to_string(udp_.port) +
           (drivers::is_ipv4_multicast(ip)
                ? " (multicast" + (udp_.interface_name.empty() ? "" : " on " + udp_.interface_name) + ")"
                : "");
}

void OpenTrackioOutput::open(const VideoFormat& format) {
    format_ = format;
    last_static_.reset();
    try {
        tx_ = std::make_unique<drivers::UdpSender>(udp_);
    } catch (const drivers::DeviceError& e) {
        throw drivers::DeviceError("tracking output \"" + name() + "\": " + e.what());
    }
}

bool OpenTrackioOutput::transmit(const PublishedCamera& camera) {
    const std::int64_t tai =
        camera.capture_tai ? camera.capture_tai->ns : camera.capture.ns + drivers::tai_minus_monotonic_ns();
    const bool with_static = !last_static_ ||
                             (camera.capture - *last_static_).seconds() >= settings_.static_interval_s ||
                             camera.capture < *last_static_;
    const otio::Sample sample = opentrackio_sample_for(camera, settings_, tai, format_.field_rate(), with_static,
                                                       format_.width, format_.height);
    // The codec returns fresh vectors: this allocates, but on the writer thread, never the field loop's.
    const std::vector<std::uint8_t> payload = otio::encode_payload(sample, settings_.encoding);
    const auto sequence = static_cast<std::uint16_t>(static_cast<std::uint64_t>(camera.field_index) & 0xFFFF);
    const auto datagrams = otio::encode_segments(static_cast<std::uint8_t>(settings_.encoding), sequence, payload,
                                                 settings_.max_segment_bytes);
    for (const auto& d : datagrams) {
        if (!tx_->send(d)) {
            // A sample missing a segment is discarded by the receiver: the field is lost.
            drop(drop_for_send_errno(tx_->last_error()));
            return false;
        }
    }
    if (with_static) {
        last_static_ = camera.capture;
        event(Event::static_blocks);
    }
    return true;
}

void OpenTrackioOutput::close() {
    tx_.reset();
}

void OpenTrackioOutput::fill_health(CameraOutputHealth& h) const {
    h.state = "running";
}

std::unique_ptr<CameraOutput> make_opentrackio_output(std::string name, config::Table& settings) {
    OpenTrackioOutputSettings s;
    s.source_number = static_cast<std::uint32_t>(settings.integer("source_number", s.source_number, 1, 200));
    drivers::UdpSenderOptions udp =
        udp_output_options_from(settings, drivers::opentrackio_multicast_group(s.source_number), otio::kDefaultPort);
    s.encoding =
        settings.choice("encoding", "json", {"json", "cbor"}) == "cbor" ? otio::Encoding::cbor : otio::Encoding::json;
    s.sensor_width_mm = settings.number("sensor_width_mm", s.sensor_width_mm, 0.1, 100.0);
    s.sensor_height_mm = settings.number("sensor_height_mm", s.sensor_height_mm, 0.1, 100.0);
    s.static_interval_s = settings.number("static_interval_s", s.static_interval_s, 0.01, 60.0);
    s.max_segment_bytes = static_cast<std::size_t>(settings.integer(
        "max_segment_bytes", static_cast<std::int64_t>(s.max_segment_bytes), 64, otio::kMaxSegmentPayload));
    settings.finish();
    return std::make_unique<OpenTrackioOutput>(std::move(name), s, std::move(udp));
}

}  // namespace vset::sinks
