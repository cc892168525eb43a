#include "sim/freed_sender.hpp"

#include <netdb.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "config/reader.hpp"
#include "drivers/camera_wire.hpp"
#include "drivers/freed_udp.hpp"
#include "sim/sample_random.hpp"

namespace vset::sim {

tracking::LensTable FreedSenderSettings::default_lens() {
    return drivers::default_freed_lens();
}

FreedSenderSettings freed_sender_settings_from(config::Table& t) {
    FreedSenderSettings s;
    s.host = t.string("host", s.host);
    if (s.host.empty()) {
        t.fail("host", "expected a host name or address, got an empty string");
    }
    s.port = static_cast<std::uint16_t>(t.integer("port", s.port, 1, 65535));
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
    s.noise_angle_deg = t.number("noise_angle_deg", s.noise_angle_deg, 0.0, 10.0);
    s.noise_position_mm = t.number("noise_position_mm", s.noise_position_mm, 0.0, 1000.0);
    s.seed = static_cast<std::uint64_t>(t.integer("seed", static_cast<std::int64_t>(s.seed), 0, INT64_MAX));
    s.camera_id = static_cast<std::uint8_t>(t.integer("camera_id", s.camera_id, 0, 255));
    const std::string profile =
        t.choice("profile", "generic", {"generic", "sony", "panasonic", "z-cam", "stype", "ncam", "signed"});
    s.profile = drivers::freed_profile_from_name(profile).value_or(drivers::FreedProfile::generic);
    s.lens = drivers::default_lens_for(s.profile);
    s.focus_counts = static_cast<std::uint32_t>(t.integer("focus_counts", s.focus_counts, 0, 0xFFFFFF));
    s.sensor_width_mm = t.number("sensor_width_mm", s.sensor_width_mm, 1.0, 100.0);
    s.iris_fstop = t.number("iris_fstop", s.iris_fstop, 0.0, 40.95);
    s.drop_probability = t.number("drop_probability", s.drop_probability, 0.0, 1.0);
    s.corrupt_probability = t.number("corrupt_probability", s.corrupt_probability, 0.0, 1.0);
    s.truncate_probability = t.number("truncate_probability", s.truncate_probability, 0.0, 1.0);
    s.silence_every_s = t.number("silence_every_s", s.silence_every_s, 0.0, 86400.0);
    s.silence_s = t.number("silence_s", s.silence_s, 0.0, 86400.0);
    if (s.silence_s > 0.0 && s.silence_s >= s.silence_every_s) {
        t.fail("silence_s", "expected a silence shorter than silence_every_s");
    }
    s.burst_length = static_cast<int>(t.integer("burst_length", s.burst_length, 0, 1000));
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    }
    t.finish();
    return s;
}

void parse_host_port(const std::string& text, std::string& host, std::uint16_t& port) {
    auto bad = [&](const std::string& why) {
        return std::invalid_argument("not a HOST:PORT: '" + text + "' (" + why + ")");
    };
    std::string h;
    std::string p;
    if (!text.empty() && text.front() == '[') {
        const auto close = text.find(']');
        if (close == std::string::npos || close + 1 >= text.size() || text[close + 1] != ':') {
            throw bad("expected [IPv6]:PORT");
        }
        h = text.substr(1, close - 1);
        p = text.substr(close + 2);
    } else {
        const auto colon = text.rfind(':');
        if (colon == std::string::npos) {
            throw bad("missing ':PORT'");
        }
        h = text.substr(0, colon);
        p = text.substr(colon + 1);
        if (h.find(':') != std::string::npos) {
            throw bad("write IPv6 addresses as [ADDRESS]:PORT");
        }
    }
    if (h.empty()) {
        throw bad("empty host");
    }
    if (p.empty() || p.size() > 5 || p.find_first_not_of("0123456789") != std::string::npos) {
        throw bad("the port must be a number from 1 to 65535");
    }
    const long v = std::stol(p);
    if (v < 1 || v > 65535) {
        throw bad("the port must be a number from 1 to 65535");
    }
    host = h;
    port = static_cast<std::uint16_t>(v);
}

FreedSender::FreedSender(CameraScript script, FreedSenderSettings settings)
    : script_(std::move(script)), settings_(std::move(settings)), clock_(settings_.rate) {
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_DGRAM;
    addrinfo* res = nullptr;
    const std::string port = std::to_string(settings_.port);
    const int rc = getaddrinfo(settings_.host.c_str(), port.c_str(), &hints, &res);
    const std::string where = "FreeD destination " + settings_.host + ":" + port;
    if (rc != 0) {
        throw std::runtime_error(where + ": " + gai_strerror(rc));
    }
    std::string last_error = "no address";
    for (addrinfo* ai = res; ai; ai = ai->ai_next) {
        const int fd = ::socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC, ai->ai_protocol);
        if (fd < 0) {
            last_error = std::strerror(errno);
            continue;
        }
        // Unconnected sendto: a connected socket would turn ICMP "port unreachable" (nobody
        // listening yet) into failed sends of later datagrams.
        std::memcpy(&dest_, ai->ai_addr, ai->ai_addrlen);
        dest_len_ = static_cast<unsigned>(ai->ai_addrlen);
        fd_ = fd;
        break;
    }
    freeaddrinfo(res);
    if (fd_ < 0) {
        throw std::runtime_error(where + ": " + last_error);
    }
}

FreedSender::~FreedSender() {
    stop();
    if (fd_ >= 0) {
        ::close(fd_);
    }
}

FreedSample FreedSender::sample(std::int64_t k) const {
    FreedSample out;
    out.k = k;
    out.t = MonoInstant{clock_.instant_ns(k)};
    const Keyframe truth = script_.sample_at(out.t);
    SampleRandom rnd(settings_.seed, k);
    // Draw in a fixed order so that turning one noise on does not change the others.
    const double n_pan = rnd.gaussian(), n_tilt = rnd.gaussian(), n_roll = rnd.gaussian();
    const double n_x = rnd.gaussian(), n_y = rnd.gaussian(), n_z = rnd.gaussian();
    out.drop = rnd.uniform() < settings_.drop_probability;
    out.corrupt = rnd.uniform() < settings_.corrupt_probability;
    out.truncate = rnd.uniform() < settings_.truncate_probability;
    if (settings_.silence_every_s > 0.0 && settings_.silence_s > 0.0) {
        const auto every = static_cast<std::int64_t>(settings_.silence_every_s * 1e9);
        const std::int64_t phase = ((out.t.ns % every) + every) % every;
        out.silent = static_cast<double>(phase) < settings_.silence_s * 1e9;
    }

    drivers::freed::D1& m = out.message;
    const double sa = settings_.noise_angle_deg;
    const double sp = settings_.noise_position_mm;
    m.camera = settings_.camera_id;
    m.pan_deg = wrap_degrees(truth.pan_deg + sa * n_pan);
    m.tilt_deg = truth.tilt_deg + sa * n_tilt;
    m.roll_deg = wrap_degrees(truth.roll_deg + sa * n_roll);
    m.x_mm = truth.x_m * 1000.0 + sp * n_x;
    m.y_mm = truth.y_m * 1000.0 + sp * n_y;
    m.z_mm = truth.z_m * 1000.0 + sp * n_z;
    const double focus =
        settings_.profile == drivers::FreedProfile::zcam ? truth.focus_m : static_cast<double>(settings_.focus_counts);
    drivers::write_freed_lens_for_hfov(settings_.profile, settings_.lens, settings_.sensor_width_mm,
                                       tracking::deg_to_rad(truth.hfov_deg), focus, static_cast<unsigned>(k & 0xF),
                                       settings_.iris_fstop, m);
    if (settings_.profile == drivers::FreedProfile::generic || settings_.profile == drivers::FreedProfile::stype ||
        settings_.profile == drivers::FreedProfile::signed_center) {
        m.spare = static_cast<std::uint16_t>(static_cast<std::uint64_t>(k) & 0xFFFF);
    }
    out.bytes = drivers::freed::encode_d1(m);
    if (out.corrupt) {
        out.bytes[drivers::freed::kD1Size - 1] ^= 0x5A;  // any non-zero change breaks the checksum
    }
    return out;
}

void FreedSender::start() {
    if (thread_.joinable()) {
        return;
    }
    stop_.store(false);
    const Duration latency = Duration::from_ms(settings_.latency_ms);
    const std::int64_t first = clock_.first_tick_at_or_after((now_monotonic() - latency).ns);
    thread_ = std::thread([this, first] { run(first); });
}

void FreedSender::stop() {
    stop_.store(true);
    if (thread_.joinable()) {
        thread_.join();
    }
}

void FreedSender::run(std::int64_t k) {
    const Duration latency = Duration::from_ms(settings_.latency_ms);
    const Duration period = clock_.nominal_period();
    std::vector<FreedSample> held;  // a burst being held back
    while (!stop_.load(std::memory_order_relaxed)) {
        const MonoInstant send_at = MonoInstant{clock_.instant_ns(k)} + latency;
        const MonoInstant now = now_monotonic();
        if (now - send_at > period) {
            // Fell behind (suspended, overloaded): a real device would not replay old samples.
            const std::int64_t next = clock_.first_tick_at_or_after((now - latency).ns);
            skipped_.fetch_add(static_cast<std::uint64_t>(next - k), std::memory_order_relaxed);
            k = next;
            continue;
        }
        sleep_until(send_at);
        if (stop_.load(std::memory_order_relaxed)) {
            break;
        }
        const FreedSample s = sample(k);
        ++k;
        if (s.silent) {
            silenced_.fetch_add(1, std::memory_order_relaxed);
            continue;
        }
        if (s.drop) {
            dropped_.fetch_add(1, std::memory_order_relaxed);
            continue;
        }
        held.push_back(s);
        if (settings_.burst_length > 1 && k % settings_.burst_length != 0) {
            continue;  // held back: the burst goes out with its last sample
        }
        for (const FreedSample& h : held) {
            send(h);
        }
        held.clear();
    }
}

void FreedSender::send(const FreedSample& s) {
    const std::size_t size = s.truncate ? kTruncatedSize : s.bytes.size();
    const auto* to = reinterpret_cast<const sockaddr*>(&dest_);
    if (::sendto(fd_, s.bytes.data(), size, MSG_NOSIGNAL, to, dest_len_) == static_cast<ssize_t>(size)) {
        sent_.fetch_add(1, std::memory_order_relaxed);
        if (s.corrupt) {
            corrupted_.fetch_add(1, std::memory_order_relaxed);
        }
        if (s.truncate) {
            truncated_.fetch_add(1, std::memory_order_relaxed);
        }
    } else {
        send_errors_.fetch_add(1, std::memory_order_relaxed);
    }
}

FreedSenderCounters FreedSender::counters() const {
    FreedSenderCounters c;
    c.sent = sent_.load();
    c.dropped = dropped_.load();
    c.corrupted = corrupted_.load();
    c.skipped = skipped_.load();
    c.send_errors = send_errors_.load();
    c.truncated = truncated_.load();
    c.silenced = silenced_.load();
    return c;
}

std::string FreedSender::describe() const {
    return "FreeD D1 camera " + std::to_string(settings_.camera_id) + " to " + settings_.host + ":" +
           std::to_string(settings_.port) + " at " + std::to_string(rate().num) + "/" + std::to_string(rate().den) +
           " per second";
}

std::string FreedSender::summary() const {
    const FreedSenderCounters c = counters();
    return "sent " + std::to_string(c.sent) + " datagrams (" + std::to_string(c.corrupted) + " corrupted, " +
           std::to_string(c.truncated) + " truncated), dropped " + std::to_string(c.dropped) + ", silenced " +
           std::to_string(c.silenced) + ", skipped " + std::to_string(c.skipped) + ", send errors " +
           std::to_string(c.send_errors);
}

std::unique_ptr<SimulatedDevice> make_freed_sender(const CameraScript& script, config::Table& settings) {
    return std::make_unique<FreedSender>(script, freed_sender_settings_from(settings));
}

}  // namespace vset::sim
