#include "sim/can_encoder_device.hpp"

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <set>
#include <stdexcept>

#include "config/reader.hpp"
#include "drivers/cia406.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/slcan.hpp"
#include "drivers/socketcan.hpp"
#include "drivers/source.hpp"
#include "sim/sample_random.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {

namespace cia406 = drivers::cia406;
namespace slcan = drivers::slcan;
using drivers::CanFrame;

namespace {

constexpr std::size_t kNotTpdo = SIZE_MAX;

using Random = SampleRandom;

constexpr std::uint64_t kStreamNoise = 0x4E;
constexpr std::uint64_t kStreamCorrupt = 0xC0;
constexpr std::uint64_t kStreamGarbage = 0x6A;

}  // namespace

tracking::LensTable CanEncoderDeviceSettings::default_lens() {
    return drivers::default_freed_lens();
}

CanEncoderDeviceSettings can_encoder_device_settings_from(config::Table& t) {
    CanEncoderDeviceSettings s;
    const std::string transport = t.choice("transport", "slcan", {"slcan", "socketcan"});
    s.transport = transport == "socketcan" ? CanTransport::socketcan : CanTransport::slcan;
    if (s.transport == CanTransport::slcan) {
        s.link = t.require_string("link");
        if (s.link.empty() || s.link.front() != '/') {
            t.fail("link", "expected an absolute path for the adapter's symlink, e.g. \"/tmp/vset-canopen\"");
        }
        if (t.has("interface")) {
            t.fail("interface", "applies to transport = \"socketcan\" only");
        }
    } else {
        s.interface = t.string("interface", s.interface);
        if (s.interface.empty() || s.interface.size() > 15) {
            t.fail("interface", "expected a network interface name of 1..15 characters, e.g. \"vcan0\"");
        }
        if (t.has("link")) {
            t.fail("link", "applies to transport = \"slcan\" only");
        }
    }
    s.bus_bitrate = static_cast<int>(t.integer("bus_bitrate", s.bus_bitrate, 10000, 1000000));
    if (slcan::bitrate_code(s.bus_bitrate) < 0) {
        t.fail("bus_bitrate", "expected one of 10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000, 1000000");
    }
    s.latency_ms = t.number("latency_ms", s.latency_ms, 0.0, 1000.0);
    s.seed = static_cast<std::uint64_t>(t.integer("seed", static_cast<std::int64_t>(s.seed), 0, INT64_MAX));
    s.garbage_probability = t.number("garbage_probability", 0.0, 0.0, 1.0);
    s.corrupt_probability = t.number("corrupt_probability", 0.0, 0.0, 1.0);
    s.heartbeat_ms = static_cast<std::uint16_t>(t.integer("heartbeat_ms", 0, 0, 65535));
    s.focus_counts_per_metre = t.number("focus_counts_per_metre", s.focus_counts_per_metre, 1e-3, 1e9);
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    }
    auto nodes = t.tables("node");
    if (nodes.empty()) {
        t.fail("node", "expected at least one [[sim.canopen.node]] table (axis, id, counts_per_rev ...)");
    }
    if (nodes.size() > 32) {
        t.fail("node", "at most 32 simulated nodes");
    }
    std::set<int> ids;
    std::set<std::uint32_t> cobs;
    for (auto& n : nodes) {
        SimEncoderNode e;
        e.encoder = drivers::encoder_node_from(n, 10, false, true);
        const std::string tx = n.choice("transmission", "cyclic", {"cyclic", "sync"});
        e.sync_transmission = tx == "sync";
        e.noise_counts = n.number("noise_counts", 0.0, 0.0, 1e6);
        n.finish();
        if (!ids.insert(e.encoder.id).second) {
            n.fail("id", "node id " + std::to_string(e.encoder.id) + " is used twice");
        }
        if (!cobs.insert(e.encoder.cob_id).second) {
            n.fail("cob_id", "two nodes send their position with COB-ID " + std::to_string(e.encoder.cob_id));
        }
        s.nodes.push_back(e);
    }
    t.finish();
    return s;
}

CanEncoderDevice::CanEncoderDevice(CameraScript script, CanEncoderDeviceSettings settings)
    : script_(std::move(script)), settings_(std::move(settings)) {
    if (settings_.nodes.empty() || settings_.nodes.size() > 32) {
        throw std::runtime_error("simulated CANopen encoders: expected 1..32 nodes");
    }
    nodes_.resize(settings_.nodes.size());
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
        nodes_[i].cycle_ms = settings_.nodes[i].encoder.cyclic_timer_ms;
    }
    if (settings_.transport == CanTransport::slcan) {
        PtyBehaviour& behaviour = *this;
        pty_ = std::make_unique<PtyDevice>("simulated slcan adapter", behaviour, settings_.link);
    } else {
        drivers::SocketCanOptions o;
        o.interface = settings_.interface;
        o.error_frames = false;
        try {
            socket_ = std::make_unique<drivers::SocketCan>(o);
        } catch (const drivers::DeviceError& e) {
            throw std::runtime_error(std::string("simulated CANopen encoders: ") + e.what());
        }
    }
}

CanEncoderDevice::~CanEncoderDevice() {
    stop();
    pty_.reset();
}

void CanEncoderDevice::start() {
    if (pty_) {
        pty_->start();
        return;
    }
    if (can_thread_.joinable()) {
        return;
    }
    can_stop_.store(false);
    can_thread_ = std::thread([this] { socketcan_run(); });
}

void CanEncoderDevice::stop() {
    if (pty_) {
        pty_->stop();
    }
    can_stop_.store(true);
    if (can_thread_.joinable()) {
        can_thread_.join();
    }
}

std::string CanEncoderDevice::describe() const {
    std::string nodes;
    for (const SimEncoderNode& n : settings_.nodes) {
        nodes += (nodes.empty() ? "" : ", ") + std::string(drivers::axis_name(n.encoder.axis)) + " node " +
                 std::to_string(n.encoder.id);
    }
    const std::string where =
        pty_ ? "an slcan adapter on " + slave_path() + (settings_.link.empty() ? "" : " (link " + settings_.link + ")")
             : "SocketCAN " + settings_.interface;
    return "CANopen CiA 406 encoders (" + nodes + ") behind " + where + " at " + std::to_string(settings_.bus_bitrate) +
           " bit/s";
}

std::string CanEncoderDevice::summary() const {
    const CanEncoderDeviceCounters c = counters();
    return "sent " + std::to_string(c.tpdos) + " TPDOs, " + std::to_string(c.boot_ups) + " boot-ups, answered " +
           std::to_string(c.sdo_requests) + " SDO requests and " + std::to_string(c.nmt_commands) + " NMT commands, " +
           std::to_string(c.bad_commands) + " commands refused, " + std::to_string(c.dropped) + " frames dropped, " +
           std::to_string(c.corrupted_lines) + " lines corrupted, " + std::to_string(c.garbage_bytes) +
           " garbage bytes, " + std::to_string(c.write_errors) + " write errors";
}

std::string CanEncoderDevice::slave_path() const {
    return pty_ ? pty_->slave_path() : std::string();
}

void CanEncoderDevice::unplug() {
    if (pty_) {
        pty_->unplug();
    }
}

void CanEncoderDevice::replug() {
    if (pty_) {
        pty_->replug();
    }
}

bool CanEncoderDevice::plugged() const {
    return pty_ ? pty_->plugged() : socket_ != nullptr;
}

void CanEncoderDevice::inject(std::span<const std::uint8_t> bytes) {
    if (pty_) {
        pty_->inject(bytes);
    }
}

bool CanEncoderDevice::adapter_open() const {
    std::lock_guard<std::mutex> lock(state_mutex_);
    return pty_ ? open_ : socket_ != nullptr;
}

void CanEncoderDevice::unplug_node(std::size_t i) {
    std::lock_guard<std::mutex> lock(state_mutex_);
    nodes_.at(i).on_bus = false;
}

void CanEncoderDevice::replug_node(std::size_t i) {
    std::lock_guard<std::mutex> lock(state_mutex_);
    NodeState& n = nodes_.at(i);
    n.on_bus = true;
    n.nmt = static_cast<std::uint8_t>(cia406::NmtState::pre_operational);
    n.cycle_ms = settings_.nodes[i].encoder.cyclic_timer_ms;
    n.bootup_pending = true;
    n.scheduled = false;
}

void CanEncoderDevice::set_silent(bool silent) {
    std::lock_guard<std::mutex> lock(state_mutex_);
    silent_ = silent;
}

void CanEncoderDevice::bus_off() {
    std::lock_guard<std::mutex> lock(state_mutex_);
    bus_off_ = true;
}

bool CanEncoderDevice::in_bus_off() const {
    std::lock_guard<std::mutex> lock(state_mutex_);
    return bus_off_;
}

bool CanEncoderDevice::node_operational(std::size_t i) const {
    std::lock_guard<std::mutex> lock(state_mutex_);
    return nodes_.at(i).on_bus && nodes_.at(i).nmt == static_cast<std::uint8_t>(cia406::NmtState::operational);
}

std::uint16_t CanEncoderDevice::node_cycle_ms(std::size_t i) const {
    std::lock_guard<std::mutex> lock(state_mutex_);
    return nodes_.at(i).cycle_ms;
}

std::vector<SentSet> CanEncoderDevice::sent() const {
    std::lock_guard<std::mutex> lock(state_mutex_);
    return sent_;
}

CanEncoderDeviceCounters CanEncoderDevice::counters() const {
    CanEncoderDeviceCounters c;
    c.commands = commands_.load();
    c.bad_commands = bad_commands_.load();
    c.tpdos = tpdos_.load();
    c.sdo_requests = sdo_requests_.load();
    c.nmt_commands = nmt_commands_.load();
    c.boot_ups = boot_ups_.load();
    c.garbage_bytes = garbage_.load();
    c.corrupted_lines = corrupted_.load();
    c.dropped = dropped_.load();
    c.write_errors = write_errors_.load() + (pty_ ? pty_->write_errors() : 0);
    return c;
}

double CanEncoderDevice::truth(std::size_t i, MonoInstant t) const {
    const Keyframe k = script_.sample_at(t);
    switch (settings_.nodes.at(i).encoder.axis) {
        case drivers::EncoderAxis::pan:
            return k.pan_deg;
        case drivers::EncoderAxis::tilt:
            return k.tilt_deg;
        case drivers::EncoderAxis::roll:
            return k.roll_deg;
        case drivers::EncoderAxis::x:
            return k.x_m;
        case drivers::EncoderAxis::y:
            return k.y_m;
        case drivers::EncoderAxis::height:
            return k.z_m;
        case drivers::EncoderAxis::zoom:
            return settings_.lens.zoom_for_hfov(tracking::deg_to_rad(k.hfov_deg));
        case drivers::EncoderAxis::focus:
            return k.focus_m * settings_.focus_counts_per_metre;
    }
    return 0.0;
}

std::uint32_t CanEncoderDevice::position(std::size_t i, MonoInstant t, std::int64_t k) const {
    const SimEncoderNode& n = settings_.nodes.at(i);
    std::uint32_t c = drivers::axis_counts(n.encoder, truth(i, t));
    if (n.noise_counts > 0.0) {
        Random r(settings_.seed, k, kStreamNoise + 0x100 * i);
        const auto noise = static_cast<std::int64_t>(std::llround(n.noise_counts * r.gaussian()));
        const auto range = static_cast<std::int64_t>(n.encoder.range());
        std::int64_t v = static_cast<std::int64_t>(c) + noise;
        if (drivers::axis_kind(n.encoder.axis) == drivers::AxisKind::raw) {
            v = std::clamp<std::int64_t>(v, 0, range - 1);
        } else {
            v = ((v % range) + range) % range;
        }
        c = static_cast<std::uint32_t>(v);
    }
    return c;
}

// ---- the bus ----

void CanEncoderDevice::node_nmt(std::size_t i, std::uint8_t command, std::vector<CanFrame>& out) {
    NodeState& n = nodes_[i];
    const std::uint8_t id = settings_.nodes[i].encoder.id;
    switch (command) {
        case static_cast<std::uint8_t>(cia406::NmtCommand::start):
            if (n.nmt != static_cast<std::uint8_t>(cia406::NmtState::operational)) {
                n.scheduled = false;
            }
            n.nmt = static_cast<std::uint8_t>(cia406::NmtState::operational);
            break;
        case static_cast<std::uint8_t>(cia406::NmtCommand::stop):
            n.nmt = static_cast<std::uint8_t>(cia406::NmtState::stopped);
            break;
        case static_cast<std::uint8_t>(cia406::NmtCommand::enter_pre_operational):
            n.nmt = static_cast<std::uint8_t>(cia406::NmtState::pre_operational);
            break;
        case static_cast<std::uint8_t>(cia406::NmtCommand::reset_node):
            n.cycle_ms = settings_.nodes[i].encoder.cyclic_timer_ms;
            [[fallthrough]];
        case static_cast<std::uint8_t>(cia406::NmtCommand::reset_communication):
            n.nmt = static_cast<std::uint8_t>(cia406::NmtState::pre_operational);
            n.scheduled = false;
            out.push_back(cia406::heartbeat(id, cia406::NmtState::boot_up));
            boot_ups_.fetch_add(1, std::memory_order_relaxed);
            break;
        default:
            break;
    }
}

void CanEncoderDevice::node_sdo(std::size_t i, const CanFrame& f, std::vector<CanFrame>& out) {
    const std::optional<cia406::Sdo> s = cia406::decode_sdo(f, false);
    if (!s) {
        return;  // not an SDO frame (a node ignores it)
    }
    NodeState& n = nodes_[i];
    const drivers::EncoderNode& e = settings_.nodes[i].encoder;
    const std::uint8_t id = e.id;
    sdo_requests_.fetch_add(1, std::memory_order_relaxed);
    const auto abort = [&](std::uint32_t code) {
        out.push_back(cia406::sdo_abort(id, true, s->index, s->subindex, code));
    };
    switch (s->kind) {
        case cia406::Sdo::Kind::download_request:
            if (s->index == cia406::kCyclicTimer) {
                if (s->subindex != 0) {
                    abort(cia406::abort_code::kNoSubindex);
                } else if (s->size != 2) {
                    abort(cia406::abort_code::kLengthMismatch);
                } else {
                    n.cycle_ms = static_cast<std::uint16_t>(s->value);
                    n.scheduled = false;
                    out.push_back(cia406::sdo_download_response(id, s->index, s->subindex));
                }
            } else if (s->index == cia406::kOperatingParameters || s->index == cia406::kUnitsPerRevolution ||
                       s->index == cia406::kTotalRange || s->index == cia406::kPositionValue) {
                abort(cia406::abort_code::kReadOnly);
            } else {
                abort(cia406::abort_code::kNoObject);
            }
            return;
        case cia406::Sdo::Kind::upload_request: {
            if (s->subindex != 0) {
                abort(cia406::abort_code::kNoSubindex);
                return;
            }
            std::uint32_t value = 0;
            std::uint8_t size = 4;
            switch (s->index) {
                case cia406::kOperatingParameters:
                    size = 2;
                    break;
                case cia406::kUnitsPerRevolution:
                    if (drivers::axis_kind(e.axis) != drivers::AxisKind::rotary) {
                        abort(cia406::abort_code::kNoObject);
                        return;
                    }
                    value = static_cast<std::uint32_t>(e.counts_per_unit);
                    break;
                case cia406::kTotalRange:
                    value = static_cast<std::uint32_t>(std::min<std::uint64_t>(e.range(), 0xFFFFFFFFu));
                    break;
                case cia406::kPositionValue: {
                    const MonoInstant now = now_monotonic();
                    value = position(i, now, now.ns / 1'000'000);
                    break;
                }
                case cia406::kCyclicTimer:
                    value = n.cycle_ms;
                    size = 2;
                    break;
                default:
                    abort(cia406::abort_code::kNoObject);
                    return;
            }
            out.push_back(cia406::sdo_upload_response(id, s->index, s->subindex, value, size));
            return;
        }
        case cia406::Sdo::Kind::abort:
            return;
        default:
            abort(cia406::abort_code::kBadCommand);
            return;
    }
}

void CanEncoderDevice::bus_receive(const CanFrame& f, MonoInstant now, std::vector<CanFrame>& out) {
    (void)now;
    if (f.extended || f.remote) {
        return;
    }
    if (f.id == cia406::kNmtId) {
        if (f.length < 2) {
            return;
        }
        nmt_commands_.fetch_add(1, std::memory_order_relaxed);
        for (std::size_t i = 0; i < nodes_.size(); ++i) {
            if (nodes_[i].on_bus && (f.data[1] == 0 || f.data[1] == settings_.nodes[i].encoder.id)) {
                node_nmt(i, f.data[0], out);
            }
        }
        return;
    }
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
        if (f.id == cia406::kSdoClientBase + settings_.nodes[i].encoder.id && nodes_[i].on_bus &&
            nodes_[i].nmt != static_cast<std::uint8_t>(cia406::NmtState::stopped)) {
            node_sdo(i, f, out);
        }
    }
}

void CanEncoderDevice::emit_sync_tpdos(MonoInstant now, std::vector<CanFrame>& out, std::vector<std::size_t>& who,
                                       SentSet& set) {
    set = SentSet{now, set_counter_++, 0};
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
        const SimEncoderNode& e = settings_.nodes[i];
        NodeState& n = nodes_[i];
        if (!e.sync_transmission || !n.on_bus || n.nmt != static_cast<std::uint8_t>(cia406::NmtState::operational)) {
            continue;
        }
        out.push_back(cia406::position_pdo(e.encoder.cob_id, position(i, now, set.k), e.encoder.position));
        who.push_back(i);
    }
}

MonoInstant CanEncoderDevice::bus_tick(MonoInstant now, std::vector<CanFrame>& out, std::vector<std::size_t>& who,
                                       SentSet& set) {
    MonoInstant next = now + Duration::from_ms(10.0);
    set = SentSet{};
    bool have_set = false;
    const Duration latency = Duration::from_ms(settings_.latency_ms);
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
        NodeState& n = nodes_[i];
        const SimEncoderNode& e = settings_.nodes[i];
        if (!n.on_bus) {
            continue;
        }
        if (n.bootup_pending) {
            n.bootup_pending = false;
            out.push_back(cia406::heartbeat(e.encoder.id, cia406::NmtState::boot_up));
            who.push_back(kNotTpdo);
            boot_ups_.fetch_add(1, std::memory_order_relaxed);
            n.next_heartbeat = now;
        }
        if (settings_.heartbeat_ms != 0) {
            if (now >= n.next_heartbeat) {
                out.push_back(cia406::heartbeat(e.encoder.id, static_cast<cia406::NmtState>(n.nmt)));
                who.push_back(kNotTpdo);
                n.next_heartbeat = now + Duration::from_ms(settings_.heartbeat_ms);
            }
            next = std::min(next, n.next_heartbeat);
        }
        if (e.sync_transmission || n.cycle_ms == 0 ||
            n.nmt != static_cast<std::uint8_t>(cia406::NmtState::operational)) {
            continue;
        }
        const TickClock clock(Rational::make(1000, n.cycle_ms));
        if (!n.scheduled) {
            n.next_k = clock.first_tick_at_or_after((now - latency).ns);
            n.scheduled = true;
        }
        MonoInstant send_at = MonoInstant{clock.instant_ns(n.next_k)} + latency;
        if (now - send_at > clock.nominal_period()) {
            // Fell behind (a loaded machine): a real encoder never replays old positions.
            n.next_k = clock.first_tick_at_or_after((now - latency).ns);
            send_at = MonoInstant{clock.instant_ns(n.next_k)} + latency;
        }
        if (now >= send_at) {
            const MonoInstant t{clock.instant_ns(n.next_k)};
            if (!have_set) {
                set = SentSet{t, n.next_k, 0};
                have_set = true;
            }
            if (set.t == t) {
                out.push_back(cia406::position_pdo(e.encoder.cob_id, position(i, t, n.next_k), e.encoder.position));
                who.push_back(i);
                ++n.next_k;
                send_at = MonoInstant{clock.instant_ns(n.next_k)} + latency;
            } else {
                send_at = now;  // another instant than this batch's: in the next batch, at once
            }
        }
        next = std::min(next, send_at);
    }
    return next;
}

// ---- the slcan adapter ----

void CanEncoderDevice::on_plug() {
    std::lock_guard<std::mutex> lock(state_mutex_);
    input_.clear();
    open_ = false;
    listen_only_ = false;
    timestamps_ = false;
    bitrate_code_ = -1;
    bus_off_ = false;
}

void CanEncoderDevice::adapter_command(std::string_view line, MonoInstant now, std::string& reply,
                                       std::vector<CanFrame>& bus_out) {
    (void)now;
    commands_.fetch_add(1, std::memory_order_relaxed);
    const slcan::Line l = slcan::parse_line(line);
    const bool wrong_rate = bitrate_code_ != slcan::bitrate_code(settings_.bus_bitrate);
    bool ok = false;
    using K = slcan::Line::Kind;
    switch (l.kind) {
        case K::bitrate:
            if (!open_) {
                bitrate_code_ = l.value;
                ok = true;
            }
            break;
        case K::timestamps:
            if (!open_) {
                timestamps_ = l.value == 1;
                ok = true;
            }
            break;
        case K::open:
        case K::listen_only:
            if (!open_ && bitrate_code_ >= 0) {
                open_ = true;
                listen_only_ = l.kind == K::listen_only;
                bus_off_ = false;  // a fresh start of the controller leaves bus-off
                ok = true;
            }
            break;
        case K::close:
            if (open_) {
                open_ = false;
                ok = true;
            }
            break;
        case K::status_request:
            if (open_) {
                std::uint8_t flags = 0;
                if (bus_off_) {
                    flags |= slcan::status::kBusError | slcan::status::kErrorPassive;
                }
                if (wrong_rate) {
                    flags |= slcan::status::kBusError;
                }
                static constexpr char kHex[] = "0123456789ABCDEF";
                reply += 'F';
                reply += kHex[flags >> 4];
                reply += kHex[flags & 0xF];
                reply += '\r';
                return;
            }
            break;
        case K::version_request:
            reply += "V1013\r";
            return;
        case K::serial_request:
            reply += "NSIM1\r";
            return;
        case K::frame:
            if (open_ && !listen_only_ && !bus_off_ && !wrong_rate && l.garbage == 0) {
                bus_out.push_back(l.frame);
                reply += l.frame.extended ? "Z\r" : "z\r";
                return;
            }
            break;
        default:
            break;
    }
    if (ok) {
        reply += '\r';
    } else {
        bad_commands_.fetch_add(1, std::memory_order_relaxed);
        reply += static_cast<char>(slcan::kBel);
    }
}

void CanEncoderDevice::deliver_slcan(PtyDevice& device, const std::vector<CanFrame>& frames,
                                     const std::vector<std::size_t>& who, SentSet set, const std::string& prefix,
                                     MonoInstant now) {
    if (frames.empty()) {
        return;
    }
    if (!open_ || silent_ || bus_off_ || bitrate_code_ != slcan::bitrate_code(settings_.bus_bitrate)) {
        dropped_.fetch_add(frames.size(), std::memory_order_relaxed);
        return;
    }
    std::string text = prefix;
    std::uint64_t tpdos = 0;
    set.nodes = 0;
    const std::uint32_t ms = static_cast<std::uint32_t>((now.ns / 1'000'000) % slcan::kTimestampModulus);
    for (std::size_t j = 0; j < frames.size(); ++j) {
        std::string line =
            slcan::encode_frame(frames[j], timestamps_ ? std::optional<std::uint32_t>(ms) : std::nullopt);
        const std::size_t node = who[j];
        if (node != kNotTpdo) {
            ++tpdos;
            Random r(settings_.seed, set.k, kStreamCorrupt + 0x100 * node);
            if (settings_.corrupt_probability > 0.0 && r.uniform() < settings_.corrupt_probability) {
                // t IIIL DD..: spoil the first data digit (bad hex) or the length digit (wrong length).
                const std::size_t length_at = frames[j].extended ? 9 : 4;
                if (r.uniform() < 0.5 && frames[j].length > 0) {
                    line[length_at + 1] = 'G';
                } else {
                    line[length_at] = '9';
                }
                corrupted_.fetch_add(1, std::memory_order_relaxed);
            } else {
                set.nodes |= 1u << node;
            }
        }
        text += line;
    }
    if (device.write(std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(text.data()), text.size()))) {
        garbage_.fetch_add(prefix.size(), std::memory_order_relaxed);
        tpdos_.fetch_add(tpdos, std::memory_order_relaxed);
        if (set.nodes != 0) {
            sent_.push_back(set);
        }
    } else {
        write_errors_.fetch_add(1, std::memory_order_relaxed);
    }
}

void CanEncoderDevice::on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) {
    std::lock_guard<std::mutex> lock(state_mutex_);
    const MonoInstant now = now_monotonic();
    std::string reply;
    std::vector<CanFrame> bus_in;
    for (const std::uint8_t b : bytes) {
        if (b == slcan::kCr) {
            adapter_command(input_, now, reply, bus_in);
            input_.clear();
        } else if (input_.size() < 256) {
            input_.push_back(static_cast<char>(b));
        }
    }
    if (!reply.empty()) {
        (void)device.write(
            std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(reply.data()), reply.size()));
    }
    for (const CanFrame& f : bus_in) {
        std::vector<CanFrame> out;
        std::vector<std::size_t> who;
        if (f.id == cia406::kSyncId && !f.extended && !f.remote) {
            SentSet set;
            emit_sync_tpdos(now, out, who, set);
            deliver_slcan(device, out, who, set, "", now);
            continue;
        }
        bus_receive(f, now, out);
        who.assign(out.size(), kNotTpdo);
        deliver_slcan(device, out, who, SentSet{}, "", now);
    }
}

MonoInstant CanEncoderDevice::on_tick(MonoInstant now, PtyDevice& device) {
    std::lock_guard<std::mutex> lock(state_mutex_);
    std::vector<CanFrame> out;
    std::vector<std::size_t> who;
    SentSet set;
    const MonoInstant next = bus_tick(now, out, who, set);
    std::string prefix;
    const bool has_tpdo = std::any_of(who.begin(), who.end(), [](std::size_t w) { return w != kNotTpdo; });
    if (has_tpdo && settings_.garbage_probability > 0.0) {
        Random r(settings_.seed, set.k, kStreamGarbage);
        if (r.uniform() < settings_.garbage_probability) {
            const std::size_t n = 1 + static_cast<std::size_t>(r.bits() % 8);
            while (prefix.size() < n) {
                const auto b = static_cast<char>(r.bits() & 0xFF);
                if (b != '\r' && b != '\n' && b != static_cast<char>(slcan::kBel)) {
                    prefix.push_back(b);
                }
            }
        }
    }
    deliver_slcan(device, out, who, set, prefix, now);
    return next;
}

// ---- SocketCAN ----

void CanEncoderDevice::socketcan_run() {
    while (!can_stop_.load(std::memory_order_relaxed)) {
        drivers::CanRead r;
        const drivers::CanReadStatus st = socket_->read(r, 2);
        std::vector<CanFrame> out;
        std::vector<std::size_t> who;
        std::lock_guard<std::mutex> lock(state_mutex_);
        const MonoInstant now = now_monotonic();
        SentSet set;
        if (st == drivers::CanReadStatus::frame) {
            commands_.fetch_add(1, std::memory_order_relaxed);
            if (r.frame.id == cia406::kSyncId && !r.frame.extended && !r.frame.remote) {
                emit_sync_tpdos(now, out, who, set);
            } else {
                bus_receive(r.frame, now, out);
                who.assign(out.size(), kNotTpdo);
            }
        } else {
            (void)bus_tick(now, out, who, set);
        }
        set.nodes = 0;
        for (std::size_t j = 0; j < out.size(); ++j) {
            if (silent_) {
                dropped_.fetch_add(1, std::memory_order_relaxed);
                continue;
            }
            if (socket_->write(out[j])) {
                if (who[j] != kNotTpdo) {
                    tpdos_.fetch_add(1, std::memory_order_relaxed);
                    set.nodes |= 1u << who[j];
                }
            } else {
                write_errors_.fetch_add(1, std::memory_order_relaxed);
            }
        }
        if (set.nodes != 0) {
            sent_.push_back(set);
        }
    }
}

std::unique_ptr<SimulatedDevice> make_can_encoder_device(const CameraScript& script, config::Table& settings) {
    return std::make_unique<CanEncoderDevice>(script, can_encoder_device_settings_from(settings));
}

}  // namespace vset::sim
