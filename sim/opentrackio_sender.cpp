#include "sim/opentrackio_sender.hpp"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "config/reader.hpp"
#include "drivers/camera_wire.hpp"
#include "drivers/opentrackio_source.hpp"
#include "drivers/source.hpp"
#include "drivers/udp_socket.hpp"
#include "sim/sample_random.hpp"
#include "tracking/camera.hpp"
#include "tracking/mount.hpp"

namespace vset::sim {

namespace otio = drivers::opentrackio;

namespace {

double probability(config::Table& t, const char* key, double fallback) {
    return t.number(key, fallback, 0.0, 1.0);
}

// A dotted quad, or a name resolved to IPv4.
std::string resolve_ipv4(const std::string& host) {
    std::uint32_t ip = 0;
    if (drivers::parse_ipv4(host, ip)) {
        return host;
    }
    addrinfo hints{};
    hints.ai_family = AF_INET;
    hints.ai_socktype = SOCK_DGRAM;
    addrinfo* res = nullptr;
    const int rc = getaddrinfo(host.c_str(), nullptr, &hints, &res);
    if (rc != 0 || res == nullptr) {
        throw std::runtime_error("OpenTrackIO destination " + host + ": " + gai_strerror(rc));
    }
    sockaddr_in a{};
    std::memcpy(&a, res->ai_addr, sizeof a);
    freeaddrinfo(res);
    return drivers::format_ipv4(ntohl(a.sin_addr.s_addr));
}

}  // namespace

otio::Transform opentrackio_sim_origin() {
    otio::Transform t;
    t.id = "Tracker";
    t.x = 1.0;
    t.y = -2.0;
    t.z = 0.0;
    t.pan_deg = 30.0;
    return t;
}

OpenTrackioSenderSettings opentrackio_sender_settings_from(config::Table& t) {
    OpenTrackioSenderSettings s;
    s.host = t.string("host", s.host);
    if (s.host.empty()) {
        t.fail("host", "expected an IPv4 address, a multicast group or a host name, got an empty string");
    }
    s.port = static_cast<std::uint16_t>(t.integer("port", s.port, 1, 65535));
    s.interface_name = t.string("interface", "");
    if (s.interface_name.size() >= 16) {
        t.fail("interface", "expected a network interface name such as \"eth0\"");
    }
    s.local_address = t.string("local_address", "");
    std::uint32_t ip = 0;
    if (!s.local_address.empty() && !drivers::parse_ipv4(s.local_address, ip)) {
        t.fail("local_address", "expected an IPv4 address, got \"" + s.local_address + "\"");
    }
    s.multicast_ttl = static_cast<int>(t.integer("multicast_ttl", s.multicast_ttl, 0, 255));
    s.multicast_loopback = t.boolean("multicast_loopback", s.multicast_loopback);
    if (t.has("rate")) {
        const std::string r = t.string("rate", "");
        try {
            s.rate = parse_rate(r);
        } catch (const std::invalid_argument& e) {
            t.fail("rate", e.what());
        }
        if (s.rate.value() > 1000.0) {
            t.fail("rate", "expected at most 1000 samples per second, got " + r);
        }
    }
    s.latency_ms = t.number("latency_ms", s.latency_ms, 0.0, 1000.0);
    s.encoding = t.choice("encoding", "json", {"json", "cbor"}) == "cbor" ? otio::Encoding::cbor : otio::Encoding::json;
    otio::parse_checksum_variant(
        t.choice("checksum", "fletcher16", {"fletcher16", "fletcher16-swapped", "fletcher16-mod255"}), s.checksum);
    s.source_number = static_cast<std::uint32_t>(t.integer("source_number", s.source_number, 0, 200));
    s.transforms = static_cast<int>(t.integer("transforms", s.transforms, 1, 2));
    s.static_interval_s = t.number("static_interval_s", s.static_interval_s, 0.01, 60.0);
    s.sensor_width_mm = t.number("sensor_width_mm", s.sensor_width_mm, 0.1, 100.0);
    s.sensor_height_mm = t.number("sensor_height_mm", s.sensor_height_mm, 0.1, 100.0);
    s.f_stop = t.number("f_stop", s.f_stop, 0.5, 64.0);
    s.max_segment_bytes = static_cast<std::size_t>(
        t.integer("max_segment_bytes", static_cast<std::int64_t>(s.max_segment_bytes), 64, otio::kMaxSegmentPayload));
    s.noise_angle_deg = t.number("noise_angle_deg", s.noise_angle_deg, 0.0, 10.0);
    s.noise_position_mm = t.number("noise_position_mm", s.noise_position_mm, 0.0, 1000.0);
    s.seed = static_cast<std::uint64_t>(t.integer("seed", static_cast<std::int64_t>(s.seed), 0, INT64_MAX));
    s.drop_probability = probability(t, "drop_probability", s.drop_probability);
    s.duplicate_probability = probability(t, "duplicate_probability", s.duplicate_probability);
    s.corrupt_probability = probability(t, "corrupt_probability", s.corrupt_probability);
    s.segment_drop_probability = probability(t, "segment_drop_probability", s.segment_drop_probability);
    s.reorder_probability = probability(t, "reorder_probability", s.reorder_probability);
    t.finish();
    return s;
}

OpenTrackioSender::OpenTrackioSender(CameraScript script, OpenTrackioSenderSettings settings)
    : script_(std::move(script)), settings_(std::move(settings)), clock_(settings_.rate) {
    static_every_ = std::max<std::int64_t>(1, std::llround(settings_.static_interval_s * settings_.rate.value()));
    drivers::UdpSenderOptions o;
    o.address = resolve_ipv4(settings_.host);
    o.port = settings_.port;
    o.local_address = settings_.local_address;
    // A device sends into the network whether anyone listens: ICMP "port unreachable" from a
    // daemon not started yet must not turn into failed sends later.
    o.connect = false;
    o.multicast_ttl = settings_.multicast_ttl;
    o.multicast_loopback = settings_.multicast_loopback;
    o.interface_name = settings_.interface_name;
    try {
        tx_ = std::make_unique<drivers::UdpSender>(o);
    } catch (const drivers::DeviceError& e) {
        throw std::runtime_error(std::string("simulated OpenTrackIO tracker: ") + e.what());
    }
}

OpenTrackioSender::~OpenTrackioSender() {
    stop();
}

bool OpenTrackioSender::static_due(std::int64_t k) const {
    return ((k % static_every_) + static_every_) % static_every_ == 0;
}

OpenTrackioSimSample OpenTrackioSender::sample(std::int64_t k, bool with_static,
                                               std::int64_t tai_minus_monotonic_ns) const {
    OpenTrackioSimSample out;
    out.k = k;
    out.t = MonoInstant{clock_.instant_ns(k)};
    out.with_static = with_static;
    const Keyframe truth = script_.sample_at(out.t);
    SampleRandom rnd(settings_.seed, k, 0x07e4'0000'0000ULL);
    // Drawn in a fixed order, so that turning one fault on does not change the others.
    const double n_pan = rnd.gaussian(), n_tilt = rnd.gaussian(), n_roll = rnd.gaussian();
    const double n_x = rnd.gaussian(), n_y = rnd.gaussian(), n_z = rnd.gaussian();
    out.drop = rnd.uniform() < settings_.drop_probability;
    out.duplicate = rnd.uniform() < settings_.duplicate_probability;
    out.corrupt = rnd.uniform() < settings_.corrupt_probability;
    const bool segment_drop = rnd.uniform() < settings_.segment_drop_probability;
    const bool reorder = rnd.uniform() < settings_.reorder_probability;
    const std::uint64_t pick_missing = rnd.bits();
    const std::uint64_t pick_corrupt = rnd.bits();

    const double sa = settings_.noise_angle_deg;
    const double sp = settings_.noise_position_mm * 1e-3;
    otio::Transform cam;
    cam.id = "Camera";
    cam.x = truth.x_m + sp * n_x;
    cam.y = truth.y_m + sp * n_y;
    cam.z = truth.z_m + sp * n_z;
    cam.pan_deg = wrap_degrees(truth.pan_deg + sa * n_pan);
    cam.tilt_deg = truth.tilt_deg + sa * n_tilt;
    cam.roll_deg = wrap_degrees(truth.roll_deg + sa * n_roll);

    otio::Sample& m = out.message;
    if (settings_.source_number != 0) {
        m.source_number = settings_.source_number;
    }
    m.timing.mode = "internal";
    m.timing.sample_rate = otio::FrameRate{settings_.rate.num, settings_.rate.den};
    m.timing.sample_timestamp = otio::timestamp_from_tai_ns(out.t.ns + tai_minus_monotonic_ns);
    const std::uint16_t seq = static_cast<std::uint16_t>(static_cast<std::uint64_t>(k) & 0xFFFF);
    m.timing.sequence_number = seq;
    m.timing.synchronization = otio::Synchronization{true, true, "ptp"};
    // Timecode: the sample count at the nominal integer rate (non-drop), hours wrapping at 24.
    const std::int64_t fps = std::max<std::int64_t>(1, std::llround(settings_.rate.value()));
    const std::int64_t kk = std::max<std::int64_t>(k, 0);
    const std::int64_t secs = kk / fps;
    otio::Timecode tc;
    tc.frames = static_cast<int>(kk % fps);
    tc.seconds = static_cast<int>(secs % 60);
    tc.minutes = static_cast<int>((secs / 60) % 60);
    tc.hours = static_cast<int>((secs / 3600) % 24);
    tc.frame_rate = otio::FrameRate{settings_.rate.num, settings_.rate.den};
    m.timing.timecode = tc;

    if (settings_.transforms == 2) {
        const otio::Transform origin = opentrackio_sim_origin();
        const tracking::Pose in_origin =
            tracking::compose(tracking::inverse(otio::transform_pose(origin)), otio::transform_pose(cam));
        m.transforms = {origin, otio::transform_from_pose(in_origin, "Camera")};
    } else {
        m.transforms = {cam};
    }

    otio::Lens lens;
    const double hfov = tracking::deg_to_rad(truth.hfov_deg);
    lens.pinhole_focal_length_mm = drivers::pinhole_focal_length_mm(hfov, settings_.sensor_width_mm);
    lens.focus_distance_m = truth.focus_m;
    lens.f_stop = settings_.f_stop;
    lens.encoders.zoom = std::clamp((60.0 - truth.hfov_deg) / 55.0, 0.0, 1.0);
    m.lens = lens;
    if (with_static) {
        otio::Static st;
        st.sensor_width_mm = settings_.sensor_width_mm;
        st.sensor_height_mm = settings_.sensor_height_mm;
        st.resolution_width = 1920;
        st.resolution_height = 1080;
        st.make = "vset";
        st.model = "vset-sim OpenTrackIO";
        m.static_data = st;
    }

    out.payload = otio::encode_payload(m, settings_.encoding);
    out.segments = otio::encode_segments(static_cast<std::uint8_t>(settings_.encoding), seq, out.payload,
                                         settings_.max_segment_bytes, settings_.checksum);
    if (out.drop) {
        return out;
    }
    std::vector<std::vector<std::uint8_t>> d = out.segments;
    const bool segmented = d.size() > 1;
    out.reordered = segmented && reorder;
    out.segment_dropped = segmented && segment_drop;
    if (out.reordered) {
        std::reverse(d.begin(), d.end());
    }
    if (out.segment_dropped) {
        d.erase(d.begin() + static_cast<std::ptrdiff_t>(pick_missing % d.size()));
    }
    if (out.corrupt) {
        d[pick_corrupt % d.size()][15] ^= 0x5A;  // the checksum's low byte: any change breaks it
    }
    for (auto& datagram : d) {
        out.datagrams.push_back(datagram);
        if (out.duplicate) {
            out.datagrams.push_back(datagram);
        }
    }
    return out;
}

void OpenTrackioSender::start() {
    if (thread_.joinable()) {
        return;
    }
    stop_.store(false);
    const Duration latency = Duration::from_ms(settings_.latency_ms);
    const std::int64_t first = clock_.first_tick_at_or_after((now_monotonic() - latency).ns);
    thread_ = std::thread([this, first] { run(first); });
}

void OpenTrackioSender::stop() {
    stop_.store(true);
    if (thread_.joinable()) {
        thread_.join();
    }
}

void OpenTrackioSender::run(std::int64_t k) {
    const Duration latency = Duration::from_ms(settings_.latency_ms);
    const Duration period = clock_.nominal_period();
    bool first = true;  // a tracker sends its static block as soon as it starts
    while (!stop_.load(std::memory_order_relaxed)) {
        const MonoInstant send_at = MonoInstant{clock_.instant_ns(k)} + latency;
        const MonoInstant now = now_monotonic();
        if (now - send_at > period) {
            const std::int64_t next = clock_.first_tick_at_or_after((now - latency).ns);
            skipped_.fetch_add(static_cast<std::uint64_t>(next - k), std::memory_order_relaxed);
            k = next;
            continue;
        }
        sleep_until(send_at);
        if (stop_.load(std::memory_order_relaxed)) {
            break;
        }
        const OpenTrackioSimSample s = sample(k, first || static_due(k), drivers::tai_minus_monotonic_ns());
        ++k;
        if (s.drop) {
            dropped_.fetch_add(1, std::memory_order_relaxed);
            continue;
        }
        first = false;
        bool ok = true;
        for (const auto& d : s.datagrams) {
            if (tx_->send(d)) {
                datagrams_.fetch_add(1, std::memory_order_relaxed);
            } else {
                ok = false;
                send_errors_.fetch_add(1, std::memory_order_relaxed);
            }
        }
        if (!ok) {
            continue;
        }
        samples_.fetch_add(1, std::memory_order_relaxed);
        static_blocks_.fetch_add(s.with_static ? 1 : 0, std::memory_order_relaxed);
        segmented_.fetch_add(s.segments.size() > 1 ? 1 : 0, std::memory_order_relaxed);
        duplicated_.fetch_add(s.duplicate ? 1 : 0, std::memory_order_relaxed);
        corrupted_.fetch_add(s.corrupt ? 1 : 0, std::memory_order_relaxed);
        segments_dropped_.fetch_add(s.segment_dropped ? 1 : 0, std::memory_order_relaxed);
        reordered_.fetch_add(s.reordered ? 1 : 0, std::memory_order_relaxed);
    }
}

OpenTrackioSenderCounters OpenTrackioSender::counters() const {
    OpenTrackioSenderCounters c;
    c.samples = samples_.load();
    c.datagrams = datagrams_.load();
    c.static_blocks = static_blocks_.load();
    c.segmented = segmented_.load();
    c.dropped = dropped_.load();
    c.duplicated = duplicated_.load();
    c.corrupted = corrupted_.load();
    c.segments_dropped = segments_dropped_.load();
    c.reordered = reordered_.load();
    c.skipped = skipped_.load();
    c.send_errors = send_errors_.load();
    return c;
}

std::string OpenTrackioSender::describe() const {
    std::uint32_t ip = 0;
    drivers::parse_ipv4(resolve_ipv4(settings_.host), ip);
    const bool multicast = drivers::is_ipv4_multicast(ip);
    return std::string("OpenTrackIO ") + (settings_.encoding == otio::Encoding::cbor ? "CBOR" : "JSON") + " to " +
           settings_.host + ":" + std::to_string(settings_.port) +
           (multicast
                ? " (multicast" + (settings_.interface_name.empty() ? "" : " on " + settings_.interface_name) + ")"
                : "") +
           " at " + std::to_string(rate().num) + "/" + std::to_string(rate().den) + " per second";
}

std::string OpenTrackioSender::summary() const {
    const OpenTrackioSenderCounters c = counters();
    return "sent " + std::to_string(c.samples) + " samples in " + std::to_string(c.datagrams) + " datagrams (" +
           std::to_string(c.segmented) + " segmented, " + std::to_string(c.static_blocks) +
           " with the static block), " + "dropped " + std::to_string(c.dropped) + ", duplicated " +
           std::to_string(c.duplicated) + ", corrupted " + std::to_string(c.corrupted) + ", missing a segment " +
           std::to_string(c.segments_dropped) + ", reordered " + std::to_string(c.reordered) + ", skipped " +
           std::to_string(c.skipped) + ", send errors " + std::to_string(c.send_errors);
}

std::unique_ptr<SimulatedDevice> make_opentrackio_sender(const CameraScript& script, config::Table& settings) {
    return std::make_unique<OpenTrackioSender>(script, opentrackio_sender_settings_from(settings));
}

}  // namespace vset::sim
