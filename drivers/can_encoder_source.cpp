#include "drivers/can_encoder_source.hpp"

#include <linux/can/error.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <system_error>

#include "config/reader.hpp"
#include "drivers/freed_sample.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

constexpr Duration kSdoTimeout{200'000'000};
constexpr int kSdoAttempts = 2;
// A node that reports it is not operational is started again at most this often.
constexpr Duration kNotOperationalGap{500'000'000};
// slcan: an unanswered command is forgotten after this long (adapters that do not acknowledge
// transmits would otherwise shift every later reply).
constexpr Duration kReplyTimeout{1'000'000'000};
constexpr Duration kAdapterRestartDelay{500'000'000};
constexpr int kBelsBeforeRestart = 3;
constexpr Duration kIdleStep{20'000'000};

double wrap_degrees(double a) {
    a = std::fmod(a, 360.0);
    if (a > 180.0) {
        a -= 360.0;
    } else if (a <= -180.0) {
        a += 360.0;
    }
    return a;
}

struct AxisSpec {
    const char* name;
    EncoderAxis axis;
};
constexpr AxisSpec kAxes[] = {
    {"pan", EncoderAxis::pan},   {"tilt", EncoderAxis::tilt},   {"roll", EncoderAxis::roll},
    {"x", EncoderAxis::x},       {"y", EncoderAxis::y},         {"height", EncoderAxis::height},
    {"zoom", EncoderAxis::zoom}, {"focus", EncoderAxis::focus},
};

}  // namespace

EncoderNode encoder_node_from(config::Table& n, std::uint16_t default_cyclic, bool default_read_scaling,
                              bool simulated) {
    EncoderNode e;
    const std::string axis = n.require_choice("axis", {"pan", "tilt", "roll", "x", "y", "height", "zoom", "focus"});
    for (const AxisSpec& a : kAxes) {
        if (axis == a.name) {
            e.axis = a.axis;
        }
    }
    e.id = static_cast<std::uint8_t>(n.require_integer("id", 1, cia406::kMaxNode));
    const AxisKind kind = axis_kind(e.axis);
    const auto only_for = [&](const char* key, AxisKind k, const char* what) {
        if (kind != k && n.has(key)) {
            n.fail(key, std::string("applies to ") + what + " axes only, not to " + axis);
        }
    };
    only_for("counts_per_rev", AxisKind::rotary, "rotary (pan, tilt, roll)");
    only_for("offset_deg", AxisKind::rotary, "rotary (pan, tilt, roll)");
    only_for("counts_per_metre", AxisKind::linear, "linear (x, y, height)");
    only_for("offset_m", AxisKind::linear, "linear (x, y, height)");
    only_for("offset_counts", AxisKind::raw, "raw (zoom, focus)");
    if (!simulated) {
        only_for("read_scaling", AxisKind::rotary, "rotary (pan, tilt, roll)");
    }
    switch (kind) {
        case AxisKind::rotary:
            e.counts_per_unit = static_cast<double>(n.require_integer("counts_per_rev", 1, 0xFFFFFFFFLL));
            e.offset = n.number("offset_deg", 0.0, -360.0, 360.0);
            break;
        case AxisKind::linear:
            e.counts_per_unit = n.require_number("counts_per_metre", 1e-3, 1e12);
            e.offset = n.number("offset_m", 0.0, -1e6, 1e6);
            break;
        case AxisKind::raw:
            e.counts_per_unit = 1.0;
            e.offset = n.number("offset_counts", 0.0, -4294967296.0, 4294967296.0);
            break;
    }
    e.position.bytes = static_cast<std::uint8_t>(n.integer("position_bytes", 4, 1, 4));
    e.position.offset = static_cast<std::uint8_t>(n.integer("position_offset", 0, 0, 7));
    if (e.position.offset + e.position.bytes > CanFrame::kMaxLength) {
        n.fail("position_offset", "the position (" + std::to_string(e.position.bytes) +
                                      " bytes) must end within the 8 data bytes; offset at most " +
                                      std::to_string(CanFrame::kMaxLength - e.position.bytes));
    }
    const std::int64_t full = std::int64_t{1} << (8 * e.position.bytes);
    e.total_range = static_cast<std::uint64_t>(n.integer("total_range", 0, 2, full));
    if (!n.has("total_range")) {
        e.total_range = 0;
    }
    const std::int64_t sign = n.integer("sign", 1, -1, 1);
    if (sign == 0) {
        n.fail("sign", "expected 1 or -1, got 0");
    }
    e.sign = static_cast<int>(sign);
    e.cob_id = static_cast<std::uint32_t>(n.integer("cob_id", cia406::kTpdo1Base + e.id, 1, CanFrame::kMaxBaseId));
    e.cyclic_timer_ms = static_cast<std::uint16_t>(n.integer("cyclic_timer_ms", default_cyclic, 0, 65535));
    e.read_scaling = !simulated && kind == AxisKind::rotary && n.boolean("read_scaling", default_read_scaling);
    return e;
}

namespace {

void read_common(config::Table& t, CanEncoderSettings& s, bool listen_only) {
    const std::string nmt = t.choice("nmt_start", "each", {"each", "all", "none"});
    s.nmt_start = nmt == "all" ? NmtStartMode::all : nmt == "none" ? NmtStartMode::none : NmtStartMode::each;
    if (listen_only && s.nmt_start != NmtStartMode::none) {
        t.fail("nmt_start", "listen_only = true cannot send NMT start; set nmt_start = \"none\"");
    }
    const auto cyclic = static_cast<std::uint16_t>(t.integer("cyclic_timer_ms", 0, 1, 65535));
    if (listen_only && t.has("cyclic_timer_ms")) {
        t.fail("cyclic_timer_ms", "listen_only = true cannot write the cyclic timer by SDO");
    }
    const bool read_scaling = t.boolean("read_scaling", false);
    if (listen_only && read_scaling) {
        t.fail("read_scaling", "listen_only = true cannot read objects by SDO");
    }
    const std::string sync = t.choice("sync", "all", {"all", "sync"});
    s.sync = sync == "sync" ? SyncMode::sync : SyncMode::all_nodes;
    s.send_sync = Duration::from_ms(static_cast<double>(t.integer("send_sync_ms", 0, 0, 1000)));
    if (s.send_sync.ns > 0 && s.sync != SyncMode::sync) {
        t.fail("send_sync_ms", "applies only with sync = \"sync\"");
    }
    if (s.send_sync.ns > 0 && listen_only) {
        t.fail("send_sync_ms", "listen_only = true cannot send SYNC");
    }
    s.restart_after = Duration::from_ms(static_cast<double>(t.integer("restart_after_ms", 1000, 0, 60000)));
    s.timing = source_timing_from(t);
    s.mount = source_mount_from(t);

    auto nodes = t.tables("node");
    if (nodes.empty()) {
        t.fail("node", "expected at least one [[source.node]] table (axis, id, counts_per_rev ...)");
    }
    std::set<int> ids;
    std::set<int> axes;
    std::set<std::uint32_t> cobs;
    for (auto& n : nodes) {
        EncoderNode e = encoder_node_from(n, cyclic, read_scaling);
        n.finish();
        if (listen_only && e.cyclic_timer_ms != 0) {
            n.fail("cyclic_timer_ms", "listen_only = true cannot write the cyclic timer by SDO");
        }
        if (listen_only && e.read_scaling) {
            n.fail("read_scaling", "listen_only = true cannot read objects by SDO");
        }
        if (!axes.insert(static_cast<int>(e.axis)).second) {
            n.fail("axis", "axis \"" + std::string(axis_name(e.axis)) + "\" is given to two nodes");
        }
        if (!ids.insert(e.id).second) {
            n.fail("id", "node id " + std::to_string(e.id) + " is used twice");
        }
        if (!cobs.insert(e.cob_id).second) {
            n.fail(n.has("cob_id") ? "cob_id" : "id",
                   "COB-ID " + std::to_string(e.cob_id) + " carries the position of two nodes");
        }
        s.nodes.push_back(e);
    }
    bool has_zoom = false;
    for (const EncoderNode& e : s.nodes) {
        has_zoom = has_zoom || e.axis == EncoderAxis::zoom;
    }
    if (auto lens = t.table("lens")) {
        if (!has_zoom) {
            t.fail("lens", "a lens table needs a node with axis = \"zoom\"");
        }
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    } else if (has_zoom) {
        s.lens = default_freed_lens();
    }
}

}  // namespace

AxisKind axis_kind(EncoderAxis a) {
    switch (a) {
        case EncoderAxis::pan:
        case EncoderAxis::tilt:
        case EncoderAxis::roll:
            return AxisKind::rotary;
        case EncoderAxis::x:
        case EncoderAxis::y:
        case EncoderAxis::height:
            return AxisKind::linear;
        case EncoderAxis::zoom:
        case EncoderAxis::focus:
            return AxisKind::raw;
    }
    return AxisKind::raw;
}

std::string_view axis_name(EncoderAxis a) {
    for (const AxisSpec& s : kAxes) {
        if (s.axis == a) {
            return s.name;
        }
    }
    return "?";
}

std::uint64_t EncoderNode::range() const {
    return total_range != 0 ? total_range : std::uint64_t{1} << (8 * position.bytes);
}

std::optional<double> axis_value(const EncoderNode& n, std::uint32_t raw) {
    const std::uint64_t r = n.range();
    if (raw >= r) {
        return std::nullopt;
    }
    const double sign = n.sign < 0 ? -1.0 : 1.0;
    const AxisKind kind = axis_kind(n.axis);
    if (kind == AxisKind::raw) {
        return sign * static_cast<double>(raw) + n.offset;
    }
    std::int64_t c = raw;
    if (2 * static_cast<std::uint64_t>(c) >= r) {
        c -= static_cast<std::int64_t>(r);
    }
    if (kind == AxisKind::rotary) {
        return wrap_degrees(sign * static_cast<double>(c) * 360.0 / n.counts_per_unit + n.offset);
    }
    return sign * static_cast<double>(c) / n.counts_per_unit + n.offset;
}

std::uint32_t axis_counts(const EncoderNode& n, double value) {
    const auto r = static_cast<std::int64_t>(n.range());
    const double sign = n.sign < 0 ? -1.0 : 1.0;
    const double u = (value - n.offset) * sign;
    const AxisKind kind = axis_kind(n.axis);
    if (kind == AxisKind::raw) {
        const double c = std::clamp(std::round(u), 0.0, static_cast<double>(r - 1));
        return static_cast<std::uint32_t>(c);
    }
    const double scaled = kind == AxisKind::rotary ? u * n.counts_per_unit / 360.0 : u * n.counts_per_unit;
    // Reduce before rounding to an integer so that huge values cannot overflow.
    const double reduced = std::fmod(std::round(scaled), static_cast<double>(r));
    std::int64_t c = static_cast<std::int64_t>(reduced);
    c = ((c % r) + r) % r;
    return static_cast<std::uint32_t>(c);
}

std::vector<CanFilter> can_filters_for(const CanEncoderSettings& s) {
    std::vector<CanFilter> f;
    for (const EncoderNode& n : s.nodes) {
        f.push_back({n.cob_id, CanFrame::kMaxBaseId, false});
        f.push_back({cia406::kSdoServerBase + n.id, CanFrame::kMaxBaseId, false});
        f.push_back({cia406::kHeartbeatBase + n.id, CanFrame::kMaxBaseId, false});
        f.push_back({cia406::kEmcyBase + n.id, CanFrame::kMaxBaseId, false});
    }
    if (s.sync == SyncMode::sync && s.send_sync.ns == 0) {
        f.push_back({cia406::kSyncId, CanFrame::kMaxBaseId, false});
    }
    return f;
}

SlcanEncoderSettings slcan_encoder_settings_from(config::Table& t) {
    skip_source_identity(t);
    SlcanEncoderSettings s;
    SerialSettings line;
    line.baud = 115200;
    line.parity = Parity::none;
    s.port = serial_settings_from(t, line);
    s.bitrate = static_cast<int>(t.integer("bitrate", 500000, 10000, 1000000));
    if (slcan::bitrate_code(s.bitrate) < 0) {
        t.fail("bitrate",
               "expected one of the slcan bit rates 10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000, "
               "1000000, got " +
                   std::to_string(s.bitrate));
    }
    s.timestamps = t.boolean("timestamps", false);
    s.listen_only = t.boolean("listen_only", false);
    s.status_poll = Duration::from_ms(static_cast<double>(t.integer("status_poll_ms", 1000, 0, 60000)));
    read_common(t, s, s.listen_only);
    t.finish();
    return s;
}

SocketCanEncoderSettings socketcan_encoder_settings_from(config::Table& t) {
    skip_source_identity(t);
    SocketCanEncoderSettings s;
    s.interface = t.require_string("interface");
    if (s.interface.empty() || s.interface.size() > 15 || s.interface.find('/') != std::string::npos ||
        s.interface.find(' ') != std::string::npos) {
        t.fail("interface", "expected a network interface name of 1..15 characters, e.g. \"can0\"");
    }
    read_common(t, s, false);
    t.finish();
    return s;
}

std::unique_ptr<TrackingSource> make_canopen_slcan(const std::string& name, config::Table& settings) {
    return std::make_unique<SlcanEncoderSource>(name, slcan_encoder_settings_from(settings));
}

std::unique_ptr<TrackingSource> make_canopen_socketcan(const std::string& name, config::Table& settings) {
    return std::make_unique<SocketCanEncoderSource>(name, socketcan_encoder_settings_from(settings));
}

// ---------------------------------------------------------------------------------------------
// CanOpenMaster

CanOpenMaster::CanOpenMaster(const CanEncoderSettings& settings, SamplePublisher& publisher,
                             std::function<bool(const CanFrame&)> send)
    : settings_(settings), publisher_(publisher), send_(std::move(send)) {
    for (const EncoderNode& n : settings_.nodes) {
        Node node;
        node.cfg = n;
        nodes_.push_back(node);
    }
}

bool CanOpenMaster::can_send() const {
    if (settings_.nmt_start != NmtStartMode::none) {
        return true;
    }
    for (const Node& n : nodes_) {
        if (n.cfg.cyclic_timer_ms != 0 || n.cfg.read_scaling) {
            return true;
        }
    }
    return false;
}

void CanOpenMaster::on_open(MonoInstant now) {
    round_sync_.reset();
    all_start_pending_ = false;
    next_sync_ = now;
    for (Node& n : nodes_) {
        n.fresh = false;
        n.sdo.clear();
        n.sdo_in_flight = false;
        n.start_pending = false;
        n.last_tpdo = MonoInstant{};
    }
    // Every node's SDO transfers go out first, then the starts (one broadcast with "all").
    defer_start_ = true;
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
        configure(i, now);
    }
    defer_start_ = false;
    maybe_start(now);
}

void CanOpenMaster::configure(std::size_t i, MonoInstant now) {
    Node& n = nodes_[i];
    n.last_config = now;
    const bool was_in_flight = n.sdo_in_flight && !n.sdo.empty();
    const PendingSdo in_flight = was_in_flight ? n.sdo.front() : PendingSdo{};
    n.sdo.clear();
    n.sdo_in_flight = false;
    if (n.cfg.cyclic_timer_ms != 0) {
        n.sdo.push_back({false, cia406::kCyclicTimer, n.cfg.cyclic_timer_ms, 2});
    }
    if (n.cfg.read_scaling) {
        n.sdo.push_back({true, cia406::kUnitsPerRevolution, 0, 0});
        n.sdo.push_back({true, cia406::kTotalRange, 0, 0});
    }
    n.start_pending = settings_.nmt_start != NmtStartMode::none;
    if (settings_.nmt_start == NmtStartMode::all) {
        all_start_pending_ = true;
    }
    // A boot-up that crossed our request on the bus: the node may still answer it (SDO answers
    // carry no transaction id), so the same request stays in flight, its timeout resending it if
    // the node lost it, rather than going out twice and drawing a second answer to nothing.
    if (was_in_flight && !n.sdo.empty() && n.sdo.front() == in_flight) {
        n.sdo_in_flight = true;
        return;
    }
    n.sdo_attempts = 0;
    send_next_sdo(i, now);
}

void CanOpenMaster::send_next_sdo(std::size_t i, MonoInstant now) {
    Node& n = nodes_[i];
    if (n.sdo.empty()) {
        n.sdo_in_flight = false;
        maybe_start(now);
        return;
    }
    const PendingSdo& p = n.sdo.front();
    const CanFrame f = p.upload ? cia406::sdo_upload(n.cfg.id, p.index, 0)
                                : cia406::sdo_download(n.cfg.id, p.index, 0, p.value, p.size);
    (void)send_(f);
    n.sdo_in_flight = true;
    n.sdo_sent = now;
    ++n.sdo_attempts;
}

void CanOpenMaster::sdo_done(std::size_t i, MonoInstant now) {
    Node& n = nodes_[i];
    if (!n.sdo.empty()) {
        n.sdo.erase(n.sdo.begin());
    }
    n.sdo_in_flight = false;
    n.sdo_attempts = 0;
    send_next_sdo(i, now);
}

void CanOpenMaster::maybe_start(MonoInstant now) {
    (void)now;
    if (defer_start_) {
        return;
    }
    if (settings_.nmt_start == NmtStartMode::each) {
        for (Node& n : nodes_) {
            if (n.start_pending && n.sdo.empty() && !n.sdo_in_flight) {
                (void)send_(cia406::nmt(cia406::NmtCommand::start, n.cfg.id));
                events_.add(Event::nmt_starts);
                n.start_pending = false;
            }
        }
    } else if (settings_.nmt_start == NmtStartMode::all && all_start_pending_) {
        for (const Node& n : nodes_) {
            if (!n.sdo.empty() || n.sdo_in_flight) {
                return;
            }
        }
        (void)send_(cia406::nmt(cia406::NmtCommand::start, 0));
        events_.add(Event::nmt_starts);
        all_start_pending_ = false;
        for (Node& n : nodes_) {
            n.start_pending = false;
        }
    }
}

MonoInstant CanOpenMaster::on_idle(MonoInstant now) {
    MonoInstant next = now + kIdleStep;
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
        Node& n = nodes_[i];
        if (n.sdo_in_flight && now - n.sdo_sent >= kSdoTimeout) {
            if (n.sdo_attempts < kSdoAttempts) {
                send_next_sdo(i, now);  // the same request again
            } else {
                events_.add(Event::sdo_timeouts);
                sdo_done(i, now);
            }
        }
        if (settings_.restart_after.ns > 0 && can_send()) {
            const MonoInstant last = std::max(n.last_tpdo, n.last_config);
            if (now - last >= settings_.restart_after) {
                events_.add(Event::restarts);
                configure(i, now);
            }
        }
    }
    if (settings_.sync == SyncMode::sync && settings_.send_sync.ns > 0) {
        if (now >= next_sync_) {
            (void)send_(cia406::sync());
            on_sync(now);
            next_sync_ = next_sync_ + settings_.send_sync;
            if (next_sync_ < now) {
                next_sync_ = now + settings_.send_sync;
            }
        }
        next = std::min(next, next_sync_);
    }
    return next;
}

void CanOpenMaster::on_frame(const CanFrame& f, MonoInstant received) {
    if (f.extended || f.remote) {
        rejected_.add(Reason::unknown_cob_id);
        return;
    }
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
        if (nodes_[i].cfg.cob_id == f.id) {
            last_node_frame_ = received;
            on_tpdo(i, f, received);
            return;
        }
    }
    if (f.id == cia406::kSyncId) {
        if (settings_.sync == SyncMode::sync && settings_.send_sync.ns == 0) {
            on_sync(received);
        }
        return;  // another SYNC producer's frame: not an error
    }
    const cia406::CobId c = cia406::classify(f.id);
    std::size_t i = nodes_.size();
    for (std::size_t k = 0; k < nodes_.size(); ++k) {
        if (c.node != 0 && nodes_[k].cfg.id == c.node) {
            i = k;
        }
    }
    if (i == nodes_.size()) {
        rejected_.add(Reason::unknown_cob_id);
        return;
    }
    Node& n = nodes_[i];
    switch (c.function) {
        case cia406::Function::sdo_response:
            last_node_frame_ = received;
            on_sdo(i, f, received);
            return;
        case cia406::Function::heartbeat: {
            last_node_frame_ = received;
            if (f.length != 1) {
                rejected_.add(Reason::bad_heartbeat);
                return;
            }
            const std::uint8_t state = f.data[0] & 0x7F;
            if (state == static_cast<std::uint8_t>(cia406::NmtState::boot_up)) {
                events_.add(Event::boot_ups);
                configure(i, received);  // a node that booted is pre-operational: set it up again
            } else if (state != static_cast<std::uint8_t>(cia406::NmtState::operational) &&
                       settings_.nmt_start != NmtStartMode::none && n.sdo.empty() && !n.sdo_in_flight &&
                       !n.start_pending && received - n.last_config >= kNotOperationalGap) {
                events_.add(Event::restarts);
                configure(i, received);
            }
            return;
        }
        case cia406::Function::emcy:
            last_node_frame_ = received;
            events_.add(Event::emergencies);
            return;
        default:
            rejected_.add(Reason::unknown_cob_id);
            return;
    }
}

void CanOpenMaster::on_sdo(std::size_t i, const CanFrame& f, MonoInstant now) {
    Node& n = nodes_[i];
    const std::optional<cia406::Sdo> s = cia406::decode_sdo(f, true);
    if (!s) {
        rejected_.add(Reason::bad_sdo);
        return;
    }
    if (!n.sdo_in_flight || n.sdo.empty() || s->index != n.sdo.front().index || s->subindex != 0) {
        rejected_.add(Reason::bad_sdo);  // an answer to nothing we asked
        return;
    }
    const PendingSdo& p = n.sdo.front();
    switch (s->kind) {
        case cia406::Sdo::Kind::abort:
            events_.add(Event::sdo_aborts);
            break;
        case cia406::Sdo::Kind::download_response:
            if (p.upload) {
                rejected_.add(Reason::bad_sdo);
                return;
            }
            break;
        case cia406::Sdo::Kind::upload_response:
            if (!p.upload) {
                rejected_.add(Reason::bad_sdo);
                return;
            }
            if (s->value == 0) {
                rejected_.add(Reason::bad_sdo);  // zero steps per revolution / range: unusable
                break;
            }
            if (p.index == cia406::kUnitsPerRevolution) {
                n.cfg.counts_per_unit = static_cast<double>(s->value);
            } else {
                n.cfg.total_range = std::min<std::uint64_t>(s->value, std::uint64_t{1} << (8 * n.cfg.position.bytes));
            }
            events_.add(Event::scaling_read);
            break;
        default:
            rejected_.add(Reason::bad_sdo);
            break;
    }
    sdo_done(i, now);
}

void CanOpenMaster::on_tpdo(std::size_t i, const CanFrame& f, MonoInstant received) {
    Node& n = nodes_[i];
    const std::optional<std::uint32_t> raw = cia406::decode_position(f, n.cfg.position);
    if (!raw) {
        rejected_.add(Reason::tpdo_short);
        return;
    }
    const std::optional<double> v = axis_value(n.cfg, *raw);
    if (!v) {
        rejected_.add(Reason::beyond_range);
        return;
    }
    n.last_tpdo = received;
    if (settings_.sync == SyncMode::sync) {
        n.value = v;
        if (!round_sync_) {
            return;  // between a complete round and the next SYNC: held for the next sample
        }
        n.fresh = true;
        if (std::all_of(nodes_.begin(), nodes_.end(), [](const Node& k) { return k.fresh; })) {
            publish(received, round_sync_);
            round_sync_.reset();
        }
        return;
    }
    const bool again = n.fresh;  // a second TPDO before the set is complete: the set ends here
    n.value = v;
    n.fresh = true;
    if (again) {
        // Published with the others held; this value also opens the next set, so a node that
        // is faster than (or alone beside a silent) other still gives a sample per TPDO.
        publish(received, std::nullopt);
        n.fresh = true;
    } else if (std::all_of(nodes_.begin(), nodes_.end(), [](const Node& k) { return k.fresh; })) {
        publish(received, std::nullopt);
    }
}

void CanOpenMaster::on_sync(MonoInstant t) {
    if (round_sync_) {
        const bool any = std::any_of(nodes_.begin(), nodes_.end(), [](const Node& k) { return k.fresh; });
        if (any) {
            MonoInstant newest;
            for (const Node& k : nodes_) {
                if (k.fresh) {
                    newest = std::max(newest, k.last_tpdo);
                }
            }
            publish(newest, round_sync_);
        }
    }
    for (Node& k : nodes_) {
        k.fresh = false;
    }
    round_sync_ = t;
}

void CanOpenMaster::publish(MonoInstant received, std::optional<MonoInstant> sample_time) {
    for (const Node& n : nodes_) {
        if (!n.value) {
            for (Node& k : nodes_) {
                k.fresh = false;
            }
            return;  // not every axis has reported yet
        }
    }
    tracking::PanTiltRoll ptr;
    tracking::TrackingSample s;
    bool has_zoom = false;
    std::uint64_t stale = 0;
    for (Node& n : nodes_) {
        if (!n.fresh) {
            ++stale;
        }
        n.fresh = false;
        const double v = *n.value;
        switch (n.cfg.axis) {
            case EncoderAxis::pan:
                ptr.pan = tracking::deg_to_rad(v);
                break;
            case EncoderAxis::tilt:
                ptr.tilt = tracking::deg_to_rad(v);
                break;
            case EncoderAxis::roll:
                ptr.roll = tracking::deg_to_rad(v);
                break;
            case EncoderAxis::x:
                s.pose.position.x = v;
                break;
            case EncoderAxis::y:
                s.pose.position.y = v;
                break;
            case EncoderAxis::height:
                s.pose.position.z = v;
                break;
            case EncoderAxis::zoom:
                s.zoom_raw = v;
                has_zoom = true;
                break;
            case EncoderAxis::focus:
                s.focus_raw = v;
                break;
        }
    }
    if (stale != 0) {
        events_.add(Event::stale_axes, stale);
    }
    s.pose.orientation = tracking::orientation_from_ptr(ptr);
    if (has_zoom && !settings_.lens.empty()) {
        bool clamped = false;
        s.hfov = settings_.lens.hfov_for_zoom(s.zoom_raw, &clamped);
        if (clamped) {
            events_.add(Event::lens_clamped);
        }
    }
    publisher_.publish(s, received, sample_time);
}

void CanOpenMaster::fill_health(SourceHealth& h) const {
    rejected_.fill(h.rejected);
    events_.fill(h.events);
}

// ---------------------------------------------------------------------------------------------
// canopen-slcan

void slcan_frame_times(MonoInstant read_time, std::span<const std::optional<std::uint32_t>> stamps, bool use_stamps,
                       std::span<MonoInstant> out) {
    const std::optional<std::uint32_t> last = stamps.empty() ? std::nullopt : stamps.back();
    MonoInstant previous;
    for (std::size_t i = 0; i < stamps.size() && i < out.size(); ++i) {
        MonoInstant t = read_time;
        if (use_stamps && last && stamps[i]) {
            const std::uint32_t back =
                (*last % slcan::kTimestampModulus + slcan::kTimestampModulus - *stamps[i] % slcan::kTimestampModulus) %
                slcan::kTimestampModulus;
            if (back <= 1000) {
                t = read_time - Duration{static_cast<std::int64_t>(back) * 1'000'000};
            }
        }
        t = std::max(t, previous);
        previous = t;
        out[i] = t;
    }
}

SlcanEncoderSource::SlcanEncoderSource(std::string name, SlcanEncoderSettings settings)
    : name_(std::move(name)),
      settings_(std::move(settings)),
      publisher_(settings_.timing, settings_.mount),
      master_(settings_, publisher_, [this](const CanFrame& f) { return send_frame(f); }),
      link_(settings_.port, *this) {
    batch_.reserve(64);
    batch_stamps_.reserve(64);
    batch_times_.reserve(64);
    outstanding_.reserve(64);
}

SlcanEncoderSource::~SlcanEncoderSource() {
    link_.stop();
}

void SlcanEncoderSource::start() {
    publisher_.restart_timing();
    link_.start();
}

void SlcanEncoderSource::stop() {
    link_.stop();
}

void SlcanEncoderSource::command(SerialLink& link, std::string_view text, Sent what, MonoInstant now) {
    if (link.write(std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(text.data()), text.size()))) {
        outstanding_.push_back({what, now});
    }
}

bool SlcanEncoderSource::send_frame(const CanFrame& f) {
    const std::string line = slcan::encode_frame(f);
    const std::size_t before = outstanding_.size();
    command(link_, line, Sent::transmit, now_monotonic());
    return outstanding_.size() > before;
}

void SlcanEncoderSource::open_adapter(SerialLink& link, MonoInstant now) {
    outstanding_.clear();
    consecutive_bels_ = 0;
    restart_at_.reset();
    // Closed first: an adapter left open refuses S and Z. A closed one answers C with BEL, which
    // is expected and not counted.
    command(link, slcan::kClose, Sent::close, now);
    command(link, slcan::bitrate_command(slcan::bitrate_code(settings_.bitrate)), Sent::setup, now);
    if (settings_.timestamps) {
        command(link, slcan::kTimestampsOn, Sent::setup, now);
    }
    command(link, settings_.listen_only ? slcan::kListenOnly : slcan::kOpen, Sent::open, now);
    opened_at_ = now;
    next_status_ = now + settings_.status_poll;
    master_.on_open(now);
}

void SlcanEncoderSource::on_open(SerialLink& link) {
    splitter_.reset();
    batch_.clear();
    batch_stamps_.clear();
    open_adapter(link, now_monotonic());
}

void SlcanEncoderSource::on_close(SerialLink& link) {
    const std::string_view c = slcan::kClose;
    (void)link.write(std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(c.data()), c.size()));
}

void SlcanEncoderSource::on_reply(bool ok, MonoInstant now) {
    Sent what = Sent::transmit;
    if (!outstanding_.empty()) {
        what = outstanding_.front().what;
        outstanding_.erase(outstanding_.begin());
    }
    if (ok) {
        consecutive_bels_ = 0;
        return;
    }
    if (what == Sent::close) {
        return;  // the channel was closed already
    }
    rejected_.add(Reason::bel);
    ++consecutive_bels_;
    if ((what == Sent::setup || what == Sent::open || consecutive_bels_ >= kBelsBeforeRestart) && !restart_at_) {
        restart_at_ = now + kAdapterRestartDelay;
    }
}

void SlcanEncoderSource::on_line(const slcan::Line& l) {
    if (l.garbage != 0) {
        rejected_.add(Reason::garbage, l.garbage);
    }
    using K = slcan::Line::Kind;
    switch (l.kind) {
        case K::frame:
            batch_.push_back(l.frame);
            batch_stamps_.push_back(l.timestamp_ms);
            return;
        case K::ok:
        case K::transmit_ok:
        case K::version:
        case K::serial_number:
            on_reply(true, now_monotonic());
            return;
        case K::status:
            on_reply(true, now_monotonic());
            if ((l.value & slcan::status::kBusError) != 0) {
                events_.add(Event::bus_errors);
                if (!restart_at_) {
                    restart_at_ = now_monotonic();  // bus-off recovery: close and reopen the channel
                }
            }
            if ((l.value & slcan::status::kErrorPassive) != 0) {
                events_.add(Event::error_passive);
            }
            return;
        case K::reject:
            switch (l.reject) {
                case slcan::Reject::bad_hex:
                    rejected_.add(Reason::bad_hex);
                    break;
                case slcan::Reject::wrong_length:
                    rejected_.add(Reason::wrong_length);
                    break;
                case slcan::Reject::bad_id:
                    rejected_.add(Reason::bad_id);
                    break;
                case slcan::Reject::bad_timestamp:
                    rejected_.add(Reason::bad_timestamp);
                    break;
                default:
                    rejected_.add(Reason::malformed);
                    break;
            }
            return;
        default:
            rejected_.add(Reason::malformed);  // a host command does not come from an adapter
            return;
    }
}

void SlcanEncoderSource::on_bytes(std::span<const std::uint8_t> bytes, MonoInstant read_time) {
    batch_.clear();
    batch_stamps_.clear();
    splitter_.feed(bytes, [&](const slcan::SlcanSplitter::Token& t) {
        switch (t.kind) {
            case slcan::SlcanSplitter::Token::Kind::bel:
                on_reply(false, read_time);
                break;
            case slcan::SlcanSplitter::Token::Kind::overlong:
                rejected_.add(Reason::malformed);
                break;
            case slcan::SlcanSplitter::Token::Kind::line:
                on_line(slcan::parse_line(t.text));
                break;
        }
    });
    if (batch_.empty()) {
        return;
    }
    batch_times_.resize(batch_.size());
    slcan_frame_times(read_time, batch_stamps_, settings_.timestamps, batch_times_);
    for (std::size_t i = 0; i < batch_.size(); ++i) {
        frames_received_.fetch_add(1, std::memory_order_relaxed);
        link_.mark_data();
        master_.on_frame(batch_[i], batch_times_[i]);
    }
    batch_.clear();
    batch_stamps_.clear();
}

std::optional<MonoInstant> SlcanEncoderSource::on_idle(SerialLink& link, MonoInstant now) {
    while (!outstanding_.empty() && now - outstanding_.front().at >= kReplyTimeout) {
        outstanding_.erase(outstanding_.begin());
    }
    if (restart_at_ && now >= *restart_at_) {
        events_.add(Event::adapter_restarts);
        open_adapter(link, now);
    } else if (settings_.restart_after.ns > 0) {
        // Nothing at all from the bus for twice the node restart time: the adapter itself may be
        // stuck (bus-off without status polling): close and reopen it.
        const Duration silence{std::max<std::int64_t>(2 * settings_.restart_after.ns, 2'000'000'000)};
        const MonoInstant last = std::max(master_.last_node_frame(), opened_at_);
        if (now - last >= silence) {
            events_.add(Event::adapter_restarts);
            open_adapter(link, now);
        }
    }
    MonoInstant next = master_.on_idle(now);
    if (settings_.status_poll.ns > 0) {
        if (now >= next_status_) {
            command(link, slcan::kStatus, Sent::status, now);
            next_status_ = now + settings_.status_poll;
        }
        next = std::min(next, next_status_);
    }
    if (restart_at_) {
        next = std::min(next, *restart_at_);
    }
    return next;
}

void SlcanEncoderSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth SlcanEncoderSource::health() const {
    SourceHealth h;
    h.frames_received = frames_received_.load(std::memory_order_relaxed);
    publisher_.fill_health(h);
    rejected_.fill(h.rejected);
    events_.fill(h.events);
    master_.fill_health(h);
    link_.fill_health(h);
    return h;
}

// ---------------------------------------------------------------------------------------------
// canopen-socketcan

SocketCanEncoderSource::SocketCanEncoderSource(std::string name, SocketCanEncoderSettings settings)
    : name_(std::move(name)),
      settings_(std::move(settings)),
      publisher_(settings_.timing, settings_.mount),
      master_(settings_, publisher_, [this](const CanFrame& f) {
          if (socket_ && socket_->write(f)) {
              return true;
          }
          events_.add(Event::write_errors);
          return false;
      }) {}

SocketCanEncoderSource::~SocketCanEncoderSource() {
    stop();
}

std::string SocketCanEncoderSource::device_error() const {
    return status_.error();
}

bool SocketCanEncoderSource::try_open() {
    try {
        SocketCanOptions o;
        o.interface = settings_.interface;
        o.filters = can_filters_for(settings_);
        o.error_frames = true;
        socket_ = std::make_unique<SocketCan>(o);
    } catch (const DeviceError& e) {
        status_.set_error(e.what());
        return false;
    }
    status_.set_error("");
    if (opened_once_) {
        events_.add(Event::reconnects);
    }
    opened_once_ = true;
    status_.set(DeviceStatus::State::waiting_data);
    master_.on_open(now_monotonic());
    return true;
}

void SocketCanEncoderSource::start() {
    if (thread_.joinable()) {
        return;
    }
    publisher_.restart_timing();
    stop_requested_.store(false, std::memory_order_relaxed);
    opened_once_ = false;
    status_.set(DeviceStatus::State::waiting_device);
    (void)try_open();
    thread_ = std::thread([this] { run(); });
}

void SocketCanEncoderSource::stop() {
    if (!thread_.joinable()) {
        return;
    }
    stop_requested_.store(true, std::memory_order_relaxed);
    thread_.join();
    socket_.reset();
    status_.set(DeviceStatus::State::stopped);
}

void SocketCanEncoderSource::run() {
    std::uint64_t fallbacks_seen = 0;
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        if (!socket_) {
            const MonoInstant retry_at = now_monotonic() + Duration::from_ms(kRetryMs);
            while (!stop_requested_.load(std::memory_order_relaxed) && now_monotonic() < retry_at) {
                std::this_thread::sleep_for(std::chrono::milliseconds(kPollTimeoutMs));
            }
            if (!stop_requested_.load(std::memory_order_relaxed) && try_open()) {
                fallbacks_seen = 0;
            }
            continue;
        }
        const MonoInstant now = now_monotonic();
        const MonoInstant next = master_.on_idle(now);
        const std::int64_t ms = (next - now_monotonic()).ns / 1'000'000;
        const int timeout = static_cast<int>(std::clamp<std::int64_t>(ms, 0, kPollTimeoutMs));
        CanRead r;
        const CanReadStatus st = socket_->read(r, timeout);
        if (socket_->timestamp_fallbacks() != fallbacks_seen) {
            events_.add(Event::timestamp_fallbacks, socket_->timestamp_fallbacks() - fallbacks_seen);
            fallbacks_seen = socket_->timestamp_fallbacks();
        }
        switch (st) {
            case CanReadStatus::timeout:
                break;
            case CanReadStatus::frame:
                frames_received_.fetch_add(1, std::memory_order_relaxed);
                status_.set(DeviceStatus::State::running);
                master_.on_frame(r.frame, r.received);
                break;
            case CanReadStatus::error_frame:
                if ((r.error_class & CAN_ERR_BUSOFF) != 0) {
                    events_.add(Event::bus_off);
                }
                if ((r.error_class & (CAN_ERR_CRTL | CAN_ERR_TX_TIMEOUT)) != 0) {
                    events_.add(Event::controller_errors);
                }
                if ((r.error_class & (CAN_ERR_PROT | CAN_ERR_ACK | CAN_ERR_BUSERROR)) != 0) {
                    events_.add(Event::bus_errors);
                }
                if ((r.error_class & CAN_ERR_RESTARTED) != 0) {
                    master_.on_open(now_monotonic());  // the controller restarted after bus-off
                }
                break;
            case CanReadStatus::closed:
                events_.add(Event::device_lost);
                status_.set_error("CAN interface " + settings_.interface + ": went down or away (" +
                                  std::error_code(socket_->last_error(), std::system_category()).message() + ")");
                status_.set(DeviceStatus::State::waiting_device);
                socket_.reset();
                break;
            case CanReadStatus::error:
                events_.add(Event::read_errors);
                std::this_thread::sleep_for(std::chrono::milliseconds(kPollTimeoutMs));
                break;
        }
    }
}

void SocketCanEncoderSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth SocketCanEncoderSource::health() const {
    SourceHealth h;
    h.frames_received = frames_received_.load(std::memory_order_relaxed);
    publisher_.fill_health(h);
    master_.fill_health(h);
    events_.fill(h.events);
    h.state = status_.state_text();
    return h;
}

}  // namespace vset::drivers
