#include "drivers/freed_serial.hpp"

#include <algorithm>
#include <chrono>
#include <stdexcept>
#include <thread>

#include "config/reader.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/freed_udp.hpp"

namespace vset::drivers {

namespace freed_d0 {
std::array<std::uint8_t, 4> encode(std::uint8_t camera, std::uint8_t command) {
    std::array<std::uint8_t, 4> b{kType, camera, command, 0};
    b[3] = freed::checksum(std::span<const std::uint8_t>(b).first(3));
    return b;
}
}  // namespace freed_d0

FreedSerialSettings freed_serial_settings_from(config::Table& t) {
    (void)t.string("type", "");
    (void)t.string("name", "");
    FreedSerialSettings s;
    s.port.path = t.require_string("device");
    if (s.port.path.empty()) {
        t.fail("device", "expected the serial device path, e.g. \"/dev/ttyUSB0\"");
    }
    s.port.baud = static_cast<int>(t.integer("baud", 38400, 9600, 230400));
    if (!baud_supported(s.port.baud)) {
        t.fail("baud", "expected a standard rate: 9600, 19200, 38400, 57600, 115200 or 230400, got " +
                           std::to_string(s.port.baud));
    }
    const std::string parity = t.choice("parity", "odd", {"odd", "none", "even"});
    s.port.parity = parity == "none" ? Parity::none : parity == "even" ? Parity::even : Parity::odd;
    s.port.data_bits = static_cast<int>(t.integer("data_bits", 8, 7, 8));
    s.port.stop_bits = static_cast<int>(t.integer("stop_bits", 1, 1, 2));
    s.mode = t.choice("mode", "stream", {"stream", "poll"}) == "poll" ? FreedSerialMode::poll : FreedSerialMode::stream;
    s.poll_interval = Duration::from_ms(static_cast<double>(t.integer("poll_interval_ms", 33, 1, 1000)));
    s.camera_id = static_cast<std::uint8_t>(t.integer("camera_id", freed::kAnyCamera, 0, 255));
    s.latency = Duration::from_ms(t.number("latency_ms", 0.0, 0.0, 1000.0));
    const std::string rate = t.string("sample_rate", "");
    if (!rate.empty()) {
        try {
            s.sample_rate = parse_rate(rate);
        } catch (const std::invalid_argument& e) {
            t.fail("sample_rate",
                   std::string("expected the device's send rate, e.g. \"29.97\" or \"25\": ") + e.what());
        }
    }
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    } else {
        s.lens = default_freed_lens();
    }
    t.finish();
    return s;
}

std::unique_ptr<TrackingSource> make_freed_serial(const std::string& name, config::Table& settings) {
    return std::make_unique<FreedSerialSource>(name, freed_serial_settings_from(settings));
}

const char* FreedSerialSource::reason_text(Reason r) {
    switch (r) {
        case Reason::bad_checksum:
            return "bad checksum";
        case Reason::garbage:
            return "garbage bytes";
        case Reason::camera_mismatch:
            return "camera id mismatch";
        case Reason::count_:
            break;
    }
    return "unknown";
}

FreedSerialSource::FreedSerialSource(std::string name, FreedSerialSettings settings)
    : name_(std::move(name)),
      settings_(std::move(settings)),
      publisher_(settings_.lens, settings_.latency, settings_.sample_rate) {}

FreedSerialSource::~FreedSerialSource() {
    stop();
}

std::string FreedSerialSource::device_error() const {
    std::lock_guard<std::mutex> lock(error_mutex_);
    return device_error_;
}

bool FreedSerialSource::try_open() {
    try {
        port_ = std::make_unique<SerialPort>(settings_.port);
    } catch (const DeviceError& e) {
        std::lock_guard<std::mutex> lock(error_mutex_);
        device_error_ = e.what();
        return false;
    }
    {
        std::lock_guard<std::mutex> lock(error_mutex_);
        device_error_.clear();
    }
    if (opened_once_) {
        reconnects_.fetch_add(1, std::memory_order_relaxed);
    }
    opened_once_ = true;
    state_.store(State::waiting_data, std::memory_order_relaxed);
    if (settings_.mode == FreedSerialMode::stream) {
        send_command(freed_d0::kStart);
    }
    return true;
}

void FreedSerialSource::start() {
    if (thread_.joinable()) {
        return;
    }
    stop_requested_.store(false, std::memory_order_relaxed);
    opened_once_ = false;
    publisher_.restart_timing();
    // Tried here so the state is meaningful as soon as start() returns; a tty opened with
    // O_NONBLOCK never blocks the caller.
    state_.store(State::waiting_device, std::memory_order_relaxed);
    (void)try_open();
    thread_ = std::thread([this] { run(); });
}

void FreedSerialSource::stop() {
    if (!thread_.joinable()) {
        return;
    }
    stop_requested_.store(true, std::memory_order_relaxed);
    thread_.join();
    port_.reset();
    state_.store(State::stopped, std::memory_order_relaxed);
}

void FreedSerialSource::send_command(std::uint8_t command) {
    if (!port_ || !port_->write(freed_d0::encode(settings_.camera_id, command))) {
        write_errors_.fetch_add(1, std::memory_order_relaxed);
    }
}

void FreedSerialSource::run() {
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        if (port_) {
            session();
            if (port_ && settings_.mode == FreedSerialMode::stream) {
                send_command(freed_d0::kStop);  // stopping, not a lost device
            }
            port_.reset();
            continue;
        }
        // Waiting for the device: sleep in short slices so stop() stays prompt.
        const MonoInstant retry_at = now_monotonic() + Duration::from_ms(kRetryMs);
        while (!stop_requested_.load(std::memory_order_relaxed) && now_monotonic() < retry_at) {
            std::this_thread::sleep_for(std::chrono::milliseconds(kPollTimeoutMs));
        }
        if (!stop_requested_.load(std::memory_order_relaxed)) {
            (void)try_open();
        }
    }
}

void FreedSerialSource::session() {
    std::array<std::uint8_t, 512> buffer{};
    std::vector<std::uint8_t> pending;
    pending.reserve(4 * buffer.size());
    const bool polling = settings_.mode == FreedSerialMode::poll;
    MonoInstant next_poll = now_monotonic();
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        int timeout = kPollTimeoutMs;
        if (polling) {
            const MonoInstant now = now_monotonic();
            if (now >= next_poll) {
                send_command(freed_d0::kPoll);
                next_poll = next_poll + settings_.poll_interval;
                if (next_poll < now) {
                    next_poll = now + settings_.poll_interval;  // fell behind: no burst of polls
                }
            }
            const std::int64_t ms = (next_poll - now_monotonic()).ns / 1'000'000;
            timeout = static_cast<int>(std::clamp<std::int64_t>(ms, 0, kPollTimeoutMs));
        }
        std::size_t n = 0;
        const SerialRead st = port_->read(buffer, n, timeout);
        switch (st) {
            case SerialRead::timeout:
                continue;
            case SerialRead::error:
                read_errors_.fetch_add(1, std::memory_order_relaxed);
                std::this_thread::sleep_for(std::chrono::milliseconds(kPollTimeoutMs));
                continue;
            case SerialRead::closed: {
                device_lost_.fetch_add(1, std::memory_order_relaxed);
                {
                    std::lock_guard<std::mutex> lock(error_mutex_);
                    device_error_ = "serial device " + port_->path() + ": device went away";
                }
                state_.store(State::waiting_device, std::memory_order_relaxed);
                port_.reset();
                return;
            }
            case SerialRead::data:
                break;
        }
        const MonoInstant read_time = now_monotonic();
        pending.insert(pending.end(), buffer.begin(), buffer.begin() + static_cast<std::ptrdiff_t>(n));
        scan(pending, read_time);
    }
}

void FreedSerialSource::scan(std::vector<std::uint8_t>& pending, MonoInstant read_time) {
    std::size_t pos = 0;
    while (pos < pending.size()) {
        if (pending[pos] != freed::kD1Type) {
            const auto next =
                std::find(pending.begin() + static_cast<std::ptrdiff_t>(pos), pending.end(), freed::kD1Type);
            const auto skip = static_cast<std::size_t>(next - pending.begin()) - pos;
            reject(Reason::garbage, skip);
            pos += skip;
            continue;
        }
        if (pending.size() - pos < freed::kD1Size) {
            break;  // a frame's start: wait for the rest
        }
        const freed::DecodeResult r =
            freed::decode_d1(std::span<const std::uint8_t>(pending).subspan(pos, freed::kD1Size));
        if (!r.ok()) {
            // Not a frame after all (a stray 0xD1): move on one byte only, so a valid frame that
            // starts inside these 29 bytes is still found.
            reject(Reason::bad_checksum);
            pos += 1;
            continue;
        }
        frames_received_.fetch_add(1, std::memory_order_relaxed);
        pos += freed::kD1Size;
        accept(r.message, read_time);
    }
    pending.erase(pending.begin(), pending.begin() + static_cast<std::ptrdiff_t>(pos));
}

void FreedSerialSource::accept(const freed::D1& m, MonoInstant read_time) {
    if (settings_.camera_id != freed::kAnyCamera && m.camera != settings_.camera_id) {
        reject(Reason::camera_mismatch);
        return;
    }
    publisher_.publish(m, read_time);
    state_.store(State::running, std::memory_order_relaxed);
}

void FreedSerialSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth FreedSerialSource::health() const {
    SourceHealth h;
    h.frames_received = frames_received_.load(std::memory_order_relaxed);
    publisher_.fill_health(h);
    for (std::size_t i = 0; i < rejected_.size(); ++i) {
        const std::uint64_t n = rejected_[i].load(std::memory_order_relaxed);
        if (n != 0) {
            h.rejected[reason_text(static_cast<Reason>(i))] = n;
        }
    }
    for (const auto& [what, counter] :
         {std::pair<const char*, const std::atomic<std::uint64_t>*>{"device lost", &device_lost_},
          {"reconnects", &reconnects_},
          {"write errors", &write_errors_},
          {"read errors", &read_errors_}}) {
        if (const std::uint64_t n = counter->load(std::memory_order_relaxed); n != 0) {
            h.events[what] = n;
        }
    }
    switch (state_.load(std::memory_order_relaxed)) {
        case State::stopped:
            h.state = "stopped";
            break;
        case State::waiting_device:
            h.state = "waiting for device";
            break;
        case State::waiting_data:
            h.state = "waiting for data";
            break;
        case State::running:
            h.state = "running";
            break;
    }
    return h;
}

}  // namespace vset::drivers
