#include "drivers/modbus_source.hpp"

#include <modbus.h>

#include <algorithm>
#include <cerrno>
#include <chrono>

#include "config/reader.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/source_settings.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {

namespace {

// What both transports read.
void read_common(config::Table& t, ModbusSettings& s, int max_unit) {
    s.unit_id = static_cast<int>(t.integer("unit_id", 1, max_unit == 247 ? 1 : 0, max_unit));
    s.poll_rate_hz = t.number("poll_rate_hz", 50.0, 1.0, 1000.0);
    s.response_timeout = Duration::from_ms(t.number("response_timeout_ms", 100.0, 1.0, 10000.0));
    s.max_gap = static_cast<int>(t.integer("max_gap_registers", 0, 0, 32));
    const SourceTiming timing = source_timing_from(t);
    if (timing.sample_rate) {
        t.fail("sample_rate",
               "does not apply to a polled Modbus device: each sample is stamped at the middle of its poll's "
               "round trip (set poll_rate_hz for the rate)");
    }
    s.latency = timing.latency;
    s.map = modbus::register_map_from(t, s.max_gap);
    if (auto lens = t.table("lens")) {
        if (!s.map.has(modbus::Axis::zoom)) {
            lens->fail("zoom", "a lens table needs a zoom axis in the register map ([source.zoom])");
        }
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    } else if (s.map.has(modbus::Axis::zoom)) {
        s.lens = default_freed_lens();
    }
    s.mount = source_mount_from(t);
}

}  // namespace

ModbusSettings modbus_tcp_settings_from(config::Table& t) {
    skip_source_identity(t);
    ModbusSettings s;
    s.transport = ModbusTransport::tcp;
    s.host = t.require_string("host");
    if (s.host.empty()) {
        t.fail("host", "expected the device's address or host name, e.g. \"192.168.10.30\"");
    }
    s.port = static_cast<std::uint16_t>(t.integer("port", 502, 1, 65535));
    read_common(t, s, 255);
    t.finish();
    return s;
}

ModbusSettings modbus_rtu_settings_from(config::Table& t) {
    skip_source_identity(t);
    ModbusSettings s;
    s.transport = ModbusTransport::rtu;
    s.serial = serial_settings_from(t, SerialSettings{"", 19200, 8, Parity::even, 1});
    read_common(t, s, 247);
    t.finish();
    return s;
}

std::unique_ptr<TrackingSource> make_modbus_tcp(const std::string& name, config::Table& settings) {
    return std::make_unique<ModbusSource>(name, modbus_tcp_settings_from(settings));
}

std::unique_ptr<TrackingSource> make_modbus_rtu(const std::string& name, config::Table& settings) {
    return std::make_unique<ModbusSource>(name, modbus_rtu_settings_from(settings));
}

tracking::TrackingSample sample_from_axes(const modbus::AxisValues& v, const tracking::LensTable& lens,
                                          bool* lens_clamped) {
    using modbus::Axis;
    tracking::TrackingSample s;
    const auto get = [&v](Axis a) { return v.has(a) ? v.get(a) : 0.0; };
    s.pose.position = glm::dvec3(get(Axis::x), get(Axis::y), get(Axis::height));
    s.pose.orientation =
        tracking::orientation_from_ptr({tracking::deg_to_rad(get(Axis::pan)), tracking::deg_to_rad(get(Axis::tilt)),
                                        tracking::deg_to_rad(get(Axis::roll))});
    bool clamped = false;
    if (v.has(Axis::zoom)) {
        s.zoom_raw = v.get(Axis::zoom);
        if (!lens.empty()) {
            s.hfov = lens.hfov_for_zoom(s.zoom_raw, &clamped);
        }
    }
    if (v.has(Axis::focus)) {
        s.focus_raw = v.get(Axis::focus);
    }
    if (lens_clamped != nullptr) {
        *lens_clamped = clamped;
    }
    return s;
}

struct ModbusSource::Link {
    modbus_t* ctx = nullptr;
    ~Link() {
        if (ctx != nullptr) {
            modbus_close(ctx);
            modbus_free(ctx);
        }
    }
};

ModbusSource::ModbusSource(std::string name, ModbusSettings settings)
    : name_(std::move(name)),
      settings_(std::move(settings)),
      publisher_(SourceTiming{settings_.latency, std::nullopt}, settings_.mount) {
    int most = 0;
    for (const modbus::Block& b : settings_.map.blocks) {
        most = std::max<int>(most, b.count);
    }
    registers_.resize(static_cast<std::size_t>(most));
}

ModbusSource::~ModbusSource() {
    stop();
}

void ModbusSource::start() {
    if (thread_.joinable()) {
        return;
    }
    {
        std::lock_guard<std::mutex> lock(wake_mutex_);
        stop_requested_ = false;
    }
    publisher_.restart_timing();
    state_.store(State::connecting, std::memory_order_relaxed);
    thread_ = std::thread([this] { run(); });
}

void ModbusSource::stop() {
    if (!thread_.joinable()) {
        return;
    }
    {
        std::lock_guard<std::mutex> lock(wake_mutex_);
        stop_requested_ = true;
    }
    wake_.notify_all();
    thread_.join();
    state_.store(State::stopped, std::memory_order_relaxed);
}

bool ModbusSource::sleep_until_or_stop(MonoInstant t) {
    std::unique_lock<std::mutex> lock(wake_mutex_);
    for (;;) {
        if (stop_requested_) {
            return false;
        }
        const Duration left = t - now_monotonic();
        if (left.ns <= 0) {
            return true;
        }
        wake_.wait_for(lock, std::chrono::nanoseconds(left.ns));
    }
}

void ModbusSource::set_error(std::string e) {
    std::lock_guard<std::mutex> lock(error_mutex_);
    device_error_ = std::move(e);
}

std::string ModbusSource::device_error() const {
    std::lock_guard<std::mutex> lock(error_mutex_);
    return device_error_;
}

ModbusSource::Reason ModbusSource::classify(int err) {
    if (err == ETIMEDOUT) {
        return Reason::timeout;
    }
    if (err > MODBUS_ENOBASE && err <= EMBXGTAR) {
        return Reason::exception;
    }
    switch (err) {
        case EMBBADCRC:
            return Reason::bad_crc;
        case EMBBADDATA:
        case EMBBADEXC:
        case EMBUNKEXC:
        case EMBMDATA:
        case EMBBADSLAVE:
            return Reason::bad_response;
        case ECONNRESET:
        case ECONNREFUSED:
        case ECONNABORTED:
        case ENOTCONN:
        case EPIPE:
        case EIO:
        case ENXIO:
        case ENODEV:
        case EBADF:
        case ENETDOWN:
        case ENETUNREACH:
        case EHOSTUNREACH:
        case ESHUTDOWN:
            return Reason::connection_lost;
        default:
            return Reason::other;
    }
}

bool ModbusSource::open_link() {
    auto link = std::make_unique<Link>();
    std::string what;
    if (settings_.transport == ModbusTransport::tcp) {
        const std::string port = std::to_string(settings_.port);
        what = settings_.host + ":" + port;
        link->ctx = modbus_new_tcp_pi(settings_.host.c_str(), port.c_str());
    } else {
        const SerialSettings& s = settings_.serial;
        what = s.path;
        const char parity = s.parity == Parity::none ? 'N' : s.parity == Parity::even ? 'E' : 'O';
        link->ctx = modbus_new_rtu(s.path.c_str(), s.baud, parity, s.data_bits, s.stop_bits);
    }
    if (link->ctx == nullptr) {
        set_error(what + ": cannot create the Modbus context: " + modbus_strerror(errno));
        return false;
    }
    const std::int64_t us = settings_.response_timeout.ns / 1000;
    (void)modbus_set_slave(link->ctx, settings_.unit_id);
    (void)modbus_set_response_timeout(link->ctx, static_cast<std::uint32_t>(us / 1'000'000),
                                      static_cast<std::uint32_t>(us % 1'000'000));
    // No byte timeout: the whole response must arrive within the response timeout, so a
    // truncated response costs one response timeout, never more.
    (void)modbus_set_byte_timeout(link->ctx, 0, 0);
    if (modbus_connect(link->ctx) == -1) {
        set_error(what + ": " + modbus_strerror(errno));
        modbus_free(link->ctx);
        link->ctx = nullptr;
        return false;
    }
    link_ = std::move(link);
    return true;
}

void ModbusSource::close_link() {
    link_.reset();
}

ModbusSource::PollResult ModbusSource::poll() {
    modbus_t* ctx = link_->ctx;
    (void)modbus_flush(ctx);  // a late answer to an earlier request must not be read as this one's
    modbus::AxisValues values;
    const MonoInstant t0 = now_monotonic();
    for (const modbus::Block& b : settings_.map.blocks) {
        const int rc = b.function == modbus::Function::holding
                           ? modbus_read_registers(ctx, b.address, b.count, registers_.data())
                           : modbus_read_input_registers(ctx, b.address, b.count, registers_.data());
        if (rc != b.count) {
            const int err = rc == -1 ? errno : EMBBADDATA;
            const Reason r = classify(err);
            rejected_.add(r);
            set_error(std::string(b.function == modbus::Function::holding ? "reading holding" : "reading input") +
                      " registers " + std::to_string(b.address) + ".." + std::to_string(b.address + b.count - 1) +
                      ": " + modbus_strerror(err));
            return r == Reason::connection_lost ? PollResult::lost
                   : r == Reason::timeout       ? PollResult::timeout
                                                : PollResult::failed;
        }
        frames_received_.fetch_add(1, std::memory_order_relaxed);
        (void)modbus::decode_axes(settings_.map, b.function, b.address,
                                  std::span<const std::uint16_t>(registers_.data(), b.count), values);
    }
    const MonoInstant t1 = now_monotonic();
    bool clamped = false;
    const tracking::TrackingSample s = sample_from_axes(values, settings_.lens, &clamped);
    if (clamped) {
        events_.add(Event::lens_clamped);
    }
    publisher_.publish(s, t1, t0 + Duration{(t1 - t0).ns / 2});
    return PollResult::ok;
}

void ModbusSource::run() {
    const bool tcp = settings_.transport == ModbusTransport::tcp;
    const std::int64_t backoff_max = tcp ? kBackoffMaxTcpMs : kBackoffMaxRtuMs;
    const Duration period = Duration::from_seconds(1.0 / settings_.poll_rate_hz);
    std::int64_t backoff_ms = kBackoffInitialMs;
    const auto back_off = [&] {
        const bool go_on = sleep_until_or_stop(now_monotonic() + Duration{backoff_ms * 1'000'000});
        backoff_ms = std::min(backoff_ms * 2, backoff_max);
        return go_on;
    };
    bool reopening = false;  // the last link was lost: the next open is a reconnect
    for (;;) {
        state_.store(State::connecting, std::memory_order_relaxed);
        if (!open_link()) {
            events_.add(Event::connect_failures);
            if (!back_off()) {
                break;
            }
            continue;
        }
        if (reopening) {
            events_.add(Event::reconnects);
        }
        state_.store(State::waiting_data, std::memory_order_relaxed);
        MonoInstant next = now_monotonic();
        int timeouts = 0;  // in a row
        bool stopping = false;
        for (;;) {
            if (!sleep_until_or_stop(next)) {
                stopping = true;
                break;
            }
            const PollResult r = poll();
            if (r == PollResult::ok) {
                state_.store(State::running, std::memory_order_relaxed);
                backoff_ms = kBackoffInitialMs;
                timeouts = 0;
            } else {
                state_.store(State::not_answering, std::memory_order_relaxed);
                timeouts = r == PollResult::timeout ? timeouts + 1 : 0;
                // A dead TCP peer (a rebooted head, a pulled cable) only ever shows as silence.
                if (r == PollResult::lost || (tcp && timeouts >= kTimeoutsBeforeReconnect)) {
                    break;
                }
            }
            next = next + period;
            const MonoInstant now = now_monotonic();
            if (now - next > period) {
                events_.add(Event::overruns);
                next = now;
            }
        }
        close_link();
        if (stopping) {
            break;
        }
        events_.add(Event::disconnects);
        reopening = true;
        state_.store(State::connecting, std::memory_order_relaxed);
        if (!back_off()) {
            break;
        }
    }
    close_link();
}

void ModbusSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth ModbusSource::health() const {
    SourceHealth h;
    h.frames_received = frames_received_.load(std::memory_order_relaxed);
    publisher_.fill_health(h);
    rejected_.fill(h.rejected);
    events_.fill(h.events);
    const bool tcp = settings_.transport == ModbusTransport::tcp;
    switch (state_.load(std::memory_order_relaxed)) {
        case State::stopped:
            h.state = "stopped";
            break;
        case State::connecting:
            h.state = tcp ? "connecting" : "waiting for device";
            break;
        case State::waiting_data:
            h.state = "waiting for data";
            break;
        case State::running:
            h.state = "running";
            break;
        case State::not_answering:
            h.state = "not answering";
            break;
    }
    return h;
}

}  // namespace vset::drivers
