#include "sim/modbus_device.hpp"

#include <modbus.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "config/reader.hpp"
#include "drivers/freed_sample.hpp"
#include "sim/sample_random.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {

namespace mb = drivers::modbus;

namespace {

using Random = SampleRandom;

constexpr std::uint64_t kNoiseStream = 1;
constexpr std::uint64_t kFaultStream = 2;

// The faults drawn for request n, always in the same order.
struct Faults {
    bool drop = false;
    bool exception = false;
    bool corrupt = false;
    bool truncate = false;
    bool garbage = false;
    Random rng;
    Faults(const ModbusDeviceSettings& s, std::int64_t n) : rng(s.seed, n, kFaultStream) {
        drop = rng.uniform() < s.drop_probability;
        exception = rng.uniform() < s.exception_probability;
        corrupt = rng.uniform() < s.corrupt_probability;
        truncate = rng.uniform() < s.truncate_probability;
        garbage = rng.uniform() < s.garbage_probability;
    }
};

constexpr std::uint8_t kExceptionBusy = 6;
constexpr std::uint8_t kExceptionGatewayTarget = 11;
constexpr int kTcpHeader = 7;

// The address span [first, end) the map uses with one function (first == end: none).
void span_of(const mb::RegisterMap& map, mb::Function f, int& first, int& end) {
    first = 65536;
    end = 0;
    for (const mb::AxisMap& m : map.axes) {
        if (m.function == f) {
            first = std::min<int>(first, m.address);
            end = std::max(end, m.address + m.words());
        }
    }
    if (end == 0) {
        first = 0;
    }
}

}  // namespace

tracking::LensTable ModbusDeviceSettings::default_lens() {
    return drivers::default_freed_lens();
}

ModbusDeviceSettings modbus_device_settings_from(config::Table& t) {
    ModbusDeviceSettings s;
    s.transport =
        t.choice("transport", "tcp", {"tcp", "rtu"}) == "rtu" ? ModbusSimTransport::rtu : ModbusSimTransport::tcp;
    const bool rtu = s.transport == ModbusSimTransport::rtu;
    const auto only = [&t](std::string_view key, bool allowed, const char* which) {
        if (t.has(key) && !allowed) {
            t.fail(key, std::string("applies to transport = \"") + which + "\" only");
        }
    };
    only("host", !rtu, "tcp");
    only("port", !rtu, "tcp");
    only("link", rtu, "rtu");
    only("corrupt_probability", rtu, "rtu");
    only("truncate_probability", rtu, "rtu");
    only("garbage_probability", rtu, "rtu");
    only("garbage_bytes", rtu, "rtu");
    s.host = t.string("host", s.host);
    if (s.host.empty()) {
        t.fail("host", "expected an address to listen on, e.g. \"127.0.0.1\"");
    }
    s.port = static_cast<std::uint16_t>(t.integer("port", s.port, 0, 65535));
    s.link = t.string("link", "");
    s.unit_id = static_cast<int>(t.integer("unit_id", 1, rtu ? 1 : 0, rtu ? 247 : 255));
    s.update_rate_hz = t.number("update_rate_hz", 0.0, 0.0, 10000.0);
    s.latency_ms = t.number("latency_ms", 0.0, 0.0, 1000.0);
    s.noise_angle_deg = t.number("noise_angle_deg", 0.0, 0.0, 10.0);
    s.noise_position_mm = t.number("noise_position_mm", 0.0, 0.0, 1000.0);
    s.seed = static_cast<std::uint64_t>(t.integer("seed", 1, 0, INT64_MAX));
    s.focus_counts = static_cast<double>(t.integer("focus_counts", 0, -2147483648LL, 4294967295LL));
    s.drop_probability = t.number("drop_probability", 0.0, 0.0, 1.0);
    s.exception_probability = t.number("exception_probability", 0.0, 0.0, 1.0);
    s.corrupt_probability = t.number("corrupt_probability", 0.0, 0.0, 1.0);
    s.truncate_probability = t.number("truncate_probability", 0.0, 0.0, 1.0);
    s.garbage_probability = t.number("garbage_probability", 0.0, 0.0, 1.0);
    s.garbage_bytes = static_cast<std::size_t>(t.integer("garbage_bytes", 8, 1, 64));
    s.map = mb::register_map_from(t, 0);
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    }
    t.finish();
    return s;
}

struct ModbusDevice::Server {
    modbus_t* ctx = nullptr;
    modbus_mapping_t* mapping = nullptr;
    int holding_first = 0;
    int input_first = 0;
    int listen_fd = -1;
    std::vector<int> clients;
    int pair[2] = {-1, -1};  // rtu: modbus_reply writes into pair[0]; the answer is read from pair[1]
    std::uint8_t query[MODBUS_TCP_MAX_ADU_LENGTH] = {};

    ~Server() {
        for (const int c : clients) {
            ::close(c);
        }
        if (listen_fd >= 0) {
            ::close(listen_fd);
        }
        for (const int p : pair) {
            if (p >= 0) {
                ::close(p);
            }
        }
        if (mapping != nullptr) {
            modbus_mapping_free(mapping);
        }
        if (ctx != nullptr) {
            modbus_free(ctx);  // never connected: its socket is one of ours
        }
    }
};

ModbusDevice::ModbusDevice(CameraScript script, ModbusDeviceSettings settings)
    : script_(std::move(script)), settings_(std::move(settings)), server_(std::make_unique<Server>()) {
    const bool rtu = settings_.transport == ModbusSimTransport::rtu;
    const std::string what = rtu ? "simulated Modbus RTU head" : "simulated Modbus TCP head";
    Server& sv = *server_;
    int h0 = 0, h1 = 0, i0 = 0, i1 = 0;
    span_of(settings_.map, mb::Function::holding, h0, h1);
    span_of(settings_.map, mb::Function::input, i0, i1);
    sv.holding_first = h0;
    sv.input_first = i0;
    sv.mapping = modbus_mapping_new_start_address(0, 0, 0, 0, static_cast<unsigned>(h0), static_cast<unsigned>(h1 - h0),
                                                  static_cast<unsigned>(i0), static_cast<unsigned>(i1 - i0));
    if (sv.mapping == nullptr) {
        throw std::runtime_error(what + ": modbus_mapping_new failed: " + modbus_strerror(errno));
    }
    if (rtu) {
        // Never connected: modbus_reply only writes its answer to the socket set below.
        sv.ctx = modbus_new_rtu("/dev/null", 19200, 'E', 8, 1);
        if (sv.ctx == nullptr) {
            throw std::runtime_error(what + ": modbus_new_rtu failed: " + modbus_strerror(errno));
        }
        if (::socketpair(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0, sv.pair) != 0) {
            throw std::runtime_error(what + ": socketpair failed: " + std::strerror(errno));
        }
        (void)modbus_set_slave(sv.ctx, settings_.unit_id);
        (void)modbus_set_socket(sv.ctx, sv.pair[0]);
        PtyBehaviour& behaviour = *this;  // a private base: converted here, where it is accessible
        pty_ = std::make_unique<PtyDevice>(what, behaviour, settings_.link);
    } else {
        const std::string port = std::to_string(settings_.port);
        sv.ctx = modbus_new_tcp_pi(settings_.host.c_str(), port.c_str());
        if (sv.ctx == nullptr) {
            throw std::runtime_error(what + ": modbus_new_tcp_pi failed: " + modbus_strerror(errno));
        }
        // A client that sends half a request is given up on after 50 ms.
        (void)modbus_set_indication_timeout(sv.ctx, 0, 50'000);
        (void)modbus_set_byte_timeout(sv.ctx, 0, 50'000);
        std::lock_guard<std::mutex> lock(mutex_);
        listen_tcp();
    }
}

ModbusDevice::~ModbusDevice() {
    stop();
    pty_.reset();
}

void ModbusDevice::listen_tcp() {
    Server& sv = *server_;
    const std::uint16_t want = bound_port_ != 0 ? bound_port_ : settings_.port;
    const std::string where = settings_.host + ":" + std::to_string(want);
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
    addrinfo* res = nullptr;
    const std::string port = std::to_string(want);
    if (const int rc = ::getaddrinfo(settings_.host.c_str(), port.c_str(), &hints, &res); rc != 0) {
        throw std::runtime_error("simulated Modbus TCP head on " + where + ": " + gai_strerror(rc));
    }
    std::string error = "no address";
    for (addrinfo* ai = res; ai != nullptr; ai = ai->ai_next) {
        const int fd = ::socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC, ai->ai_protocol);
        if (fd < 0) {
            error = std::string("socket: ") + std::strerror(errno);
            continue;
        }
        const int one = 1;
        (void)::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
        if (::bind(fd, ai->ai_addr, ai->ai_addrlen) != 0 || ::listen(fd, 8) != 0) {
            error = std::string("bind/listen: ") + std::strerror(errno);
            ::close(fd);
            continue;
        }
        sockaddr_storage bound{};
        socklen_t len = sizeof bound;
        if (::getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &len) == 0) {
            bound_port_ = bound.ss_family == AF_INET6 ? ntohs(reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port)
                                                      : ntohs(reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
        }
        sv.listen_fd = fd;
        break;
    }
    ::freeaddrinfo(res);
    if (sv.listen_fd < 0) {
        throw std::runtime_error("simulated Modbus TCP head on " + where + ": " + error);
    }
}

void ModbusDevice::close_tcp(bool listener_too) {
    Server& sv = *server_;
    for (const int c : sv.clients) {
        ::close(c);
    }
    sv.clients.clear();
    if (listener_too && sv.listen_fd >= 0) {
        ::close(sv.listen_fd);
        sv.listen_fd = -1;
    }
}

void ModbusDevice::start() {
    if (pty_) {
        pty_->start();
        return;
    }
    if (thread_.joinable()) {
        return;
    }
    stop_.store(false);
    thread_ = std::thread([this] { run_tcp(); });
}

void ModbusDevice::stop() {
    if (pty_) {
        pty_->stop();
        return;
    }
    stop_.store(true);
    if (thread_.joinable()) {
        thread_.join();
    }
}

std::string ModbusDevice::slave_path() const {
    return pty_ ? pty_->slave_path() : std::string();
}

bool ModbusDevice::plugged() const {
    if (pty_) {
        return pty_->plugged();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    return server_->listen_fd >= 0;
}

void ModbusDevice::inject(std::span<const std::uint8_t> bytes) {
    if (pty_) {
        pty_->inject(bytes);
    }
}

void ModbusDevice::drop_connections() {
    if (pty_) {
        pty_->unplug();
        pty_->replug();
        return;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    close_tcp(false);
}

void ModbusDevice::unplug() {
    if (pty_) {
        pty_->unplug();
        return;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    close_tcp(true);
}

void ModbusDevice::replug() {
    if (pty_) {
        pty_->replug();
        return;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    close_tcp(true);
    listen_tcp();
}

ModbusDeviceCounters ModbusDevice::counters() const {
    ModbusDeviceCounters c;
    c.requests = requests_.load();
    c.answers = answers_.load();
    c.exceptions = exceptions_.load();
    c.silenced = silenced_.load();
    c.other_unit = other_unit_.load();
    c.corrupted = corrupted_.load();
    c.truncated = truncated_.load();
    c.garbage = garbage_.load();
    c.bad_input = bad_input_.load();
    c.connections = connections_.load();
    c.saturated = saturated_.load();
    return c;
}

ModbusDevice::Reading ModbusDevice::reading(MonoInstant answered, std::int64_t n) const {
    Reading r;
    const MonoInstant visible = answered - Duration::from_ms(settings_.latency_ms);
    std::int64_t k = n;
    if (settings_.update_rate_hz > 0.0) {
        // The last update tick t_k = k / rate at or before the instant the registers show.
        const double rate = settings_.update_rate_hz;
        k = static_cast<std::int64_t>(std::floor(static_cast<double>(visible.ns) * 1e-9 * rate));
        r.described = MonoInstant{std::llround(static_cast<double>(k) * 1e9 / rate)};
        if (r.described > visible) {  // rounding at the tick itself
            --k;
            r.described = MonoInstant{std::llround(static_cast<double>(k) * 1e9 / rate)};
        }
    } else {
        r.described = visible;
    }
    const Keyframe truth = script_.sample_at(r.described);
    Random rnd(settings_.seed, k, kNoiseStream);
    // Drawn in a fixed order, so that turning one noise on does not change the others.
    const double n_pan = rnd.gaussian(), n_tilt = rnd.gaussian(), n_roll = rnd.gaussian();
    const double n_x = rnd.gaussian(), n_y = rnd.gaussian(), n_z = rnd.gaussian();
    const double sa = settings_.noise_angle_deg;
    const double sp = settings_.noise_position_mm * 1e-3;
    r.values.set(mb::Axis::pan, truth.pan_deg + sa * n_pan);
    r.values.set(mb::Axis::tilt, truth.tilt_deg + sa * n_tilt);
    r.values.set(mb::Axis::roll, truth.roll_deg + sa * n_roll);
    r.values.set(mb::Axis::x, truth.x_m + sp * n_x);
    r.values.set(mb::Axis::y, truth.y_m + sp * n_y);
    r.values.set(mb::Axis::height, truth.z_m + sp * n_z);
    r.values.set(mb::Axis::zoom, settings_.lens.zoom_for_hfov(tracking::deg_to_rad(truth.hfov_deg)));
    r.values.set(mb::Axis::focus, settings_.focus_counts);
    return r;
}

std::vector<std::uint16_t> ModbusDevice::words_for(const mb::AxisMap& m, double value) const {
    std::vector<std::uint16_t> w(static_cast<std::size_t>(m.words()));
    mb::words_from_counts(m, mb::counts_from_value(m, value), w);
    return w;
}

ModbusDevice::Answer ModbusDevice::prepare(std::int64_t n, std::uint8_t unit, std::uint8_t& exception_code) {
    requests_.fetch_add(1, std::memory_order_relaxed);
    const bool rtu = settings_.transport == ModbusSimTransport::rtu;
    if (unit != settings_.unit_id) {
        other_unit_.fetch_add(1, std::memory_order_relaxed);
        if (rtu) {
            return Answer::silent;  // another slave on the bus would answer
        }
        exception_code = kExceptionGatewayTarget;
        return Answer::exception;
    }
    const Faults f(settings_, n);
    if (silent_.load(std::memory_order_relaxed) || f.drop) {
        silenced_.fetch_add(1, std::memory_order_relaxed);
        return Answer::silent;
    }
    if (const std::uint8_t code = exception_.load(std::memory_order_relaxed); code != 0) {
        exception_code = code;
        return Answer::exception;
    }
    if (f.exception) {
        exception_code = kExceptionBusy;
        return Answer::exception;
    }
    // The registers as the encoders read now.
    const Reading r = reading(now_monotonic(), n);
    modbus_mapping_t* mp = server_->mapping;
    for (const mb::AxisMap& m : settings_.map.axes) {
        bool saturated = false;
        const std::int64_t counts = mb::counts_from_value(m, r.values.get(m.axis), &saturated);
        if (saturated) {
            saturated_.fetch_add(1, std::memory_order_relaxed);
        }
        std::uint16_t* table = m.function == mb::Function::holding
                                   ? mp->tab_registers + (m.address - server_->holding_first)
                                   : mp->tab_input_registers + (m.address - server_->input_first);
        mb::words_from_counts(m, counts, std::span<std::uint16_t>(table, static_cast<std::size_t>(m.words())));
    }
    return Answer::normal;
}

void ModbusDevice::run_tcp() {
    Server& sv = *server_;
    std::vector<pollfd> fds;
    while (!stop_.load(std::memory_order_relaxed)) {
        fds.clear();
        {
            std::lock_guard<std::mutex> lock(mutex_);
            if (sv.listen_fd >= 0) {
                fds.push_back({sv.listen_fd, POLLIN, 0});
            }
            for (const int c : sv.clients) {
                fds.push_back({c, POLLIN, 0});
            }
        }
        if (fds.empty()) {
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
            continue;
        }
        if (::poll(fds.data(), fds.size(), 10) <= 0) {
            continue;
        }
        std::lock_guard<std::mutex> lock(mutex_);
        for (const pollfd& p : fds) {
            if (p.revents == 0) {
                continue;
            }
            if (p.fd == sv.listen_fd) {
                const int c = ::accept4(sv.listen_fd, nullptr, nullptr, SOCK_CLOEXEC);
                if (c >= 0) {
                    sv.clients.push_back(c);
                    connections_.fetch_add(1, std::memory_order_relaxed);
                }
                continue;
            }
            const auto it = std::find(sv.clients.begin(), sv.clients.end(), p.fd);
            if (it == sv.clients.end()) {
                continue;  // dropped meanwhile
            }
            (void)modbus_set_socket(sv.ctx, p.fd);
            const int rc = modbus_receive(sv.ctx, sv.query);
            if (rc == -1) {  // closed by the client, or not Modbus
                ::close(p.fd);
                sv.clients.erase(it);
                continue;
            }
            if (rc == 0) {
                continue;
            }
            std::uint8_t code = 0;
            const Answer a = prepare(next_request_++, sv.query[kTcpHeader - 1], code);
            if (a == Answer::silent) {
                continue;
            }
            const int sent = a == Answer::exception ? modbus_reply_exception(sv.ctx, sv.query, code)
                                                    : modbus_reply(sv.ctx, sv.query, rc, sv.mapping);
            if (sent == kTcpHeader + 2) {  // an exception response: MBAP, function | 0x80, code
                exceptions_.fetch_add(1, std::memory_order_relaxed);
            } else if (sent > 0) {
                answers_.fetch_add(1, std::memory_order_relaxed);
            }
        }
    }
}

void ModbusDevice::on_plug() {
    input_.clear();
}

void ModbusDevice::answer_rtu(std::span<const std::uint8_t> request, PtyDevice& device) {
    Server& sv = *server_;
    const std::int64_t n = next_request_++;
    if (request[0] == 0) {  // broadcast: libmodbus applies writes and never answers
        requests_.fetch_add(1, std::memory_order_relaxed);
        (void)modbus_reply(sv.ctx, request.data(), static_cast<int>(request.size()), sv.mapping);
        return;
    }
    std::uint8_t code = 0;
    const Answer a = prepare(n, request[0], code);
    if (a == Answer::silent) {
        return;
    }
    const int sent = a == Answer::exception
                         ? modbus_reply_exception(sv.ctx, request.data(), code)
                         : modbus_reply(sv.ctx, request.data(), static_cast<int>(request.size()), sv.mapping);
    if (sent <= 0) {
        return;
    }
    std::uint8_t buf[MODBUS_RTU_MAX_ADU_LENGTH + 8];
    const ssize_t got = ::recv(sv.pair[1], buf, sizeof buf, MSG_DONTWAIT);
    if (got < 4) {
        return;
    }
    std::size_t len = static_cast<std::size_t>(got);
    if ((buf[1] & mb::fc::kExceptionBit) != 0) {
        exceptions_.fetch_add(1, std::memory_order_relaxed);
    } else {
        answers_.fetch_add(1, std::memory_order_relaxed);
    }
    Faults f(settings_, n);
    if (corrupt_.load(std::memory_order_relaxed) || f.corrupt) {
        buf[len - 1] ^= 0xA5;  // the CRC's high byte: any change breaks it
        corrupted_.fetch_add(1, std::memory_order_relaxed);
    }
    if (truncate_.load(std::memory_order_relaxed) || f.truncate) {
        len /= 2;
        truncated_.fetch_add(1, std::memory_order_relaxed);
    }
    if (f.garbage) {
        std::vector<std::uint8_t> noise(settings_.garbage_bytes);
        for (auto& b : noise) {
            b = f.rng.byte();
        }
        if (device.write(noise)) {
            garbage_.fetch_add(noise.size(), std::memory_order_relaxed);
        }
    }
    (void)device.write(std::span<const std::uint8_t>(buf, len));
}

void ModbusDevice::on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) {
    input_.insert(input_.end(), bytes.begin(), bytes.end());
    last_input_ = now_monotonic();
    std::size_t pos = 0;
    while (pos < input_.size()) {
        const auto rest = std::span<const std::uint8_t>(input_).subspan(pos);
        const mb::ScanResult r = mb::scan_rtu(rest, mb::Direction::requests, nullptr, false);
        if (r.status == mb::ScanStatus::need_more) {
            break;
        }
        if (r.status == mb::ScanStatus::no_frame) {
            bad_input_.fetch_add(1, std::memory_order_relaxed);
            ++pos;
            continue;
        }
        answer_rtu(rest.first(r.frame.length), device);
        pos += r.frame.length;
    }
    input_.erase(input_.begin(), input_.begin() + static_cast<std::ptrdiff_t>(pos));
}

MonoInstant ModbusDevice::on_tick(MonoInstant now, PtyDevice& device) {
    (void)device;
    // A request that stopped half way (longer than any gap inside a frame): forget it.
    if (!input_.empty() && now - last_input_ > Duration::from_ms(50.0)) {
        bad_input_.fetch_add(input_.size(), std::memory_order_relaxed);
        input_.clear();
    }
    return now + Duration::from_ms(10.0);
}

std::string ModbusDevice::describe() const {
    std::string axes;
    for (const mb::AxisMap& m : settings_.map.axes) {
        axes += (axes.empty() ? "" : ", ") + std::string(mb::axis_name(m.axis));
    }
    if (pty_) {
        std::string s = "Modbus RTU encoder head, slave " + std::to_string(settings_.unit_id) + ", on " + slave_path();
        if (!settings_.link.empty()) {
            s += " (link " + settings_.link + ")";
        }
        return s + ": " + axes;
    }
    return "Modbus TCP encoder head, unit " + std::to_string(settings_.unit_id) + ", on " + settings_.host + ":" +
           std::to_string(bound_port_) + ": " + axes;
}

std::string ModbusDevice::summary() const {
    const ModbusDeviceCounters c = counters();
    std::string s = "answered " + std::to_string(c.answers) + " of " + std::to_string(c.requests) + " requests (" +
                    std::to_string(c.exceptions) + " exceptions, " + std::to_string(c.silenced) + " silenced";
    if (pty_) {
        s += ", " + std::to_string(c.corrupted) + " corrupted, " + std::to_string(c.truncated) + " truncated, " +
             std::to_string(c.garbage) + " garbage bytes";
    } else {
        s += ", " + std::to_string(c.connections) + " connections";
    }
    return s + ")";
}

std::unique_ptr<SimulatedDevice> make_modbus_device(const CameraScript& script, config::Table& settings) {
    return std::make_unique<ModbusDevice>(script, modbus_device_settings_from(settings));
}

}  // namespace vset::sim
