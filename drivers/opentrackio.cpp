#include "drivers/opentrackio.hpp"

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <stdexcept>

#include <nlohmann/json.hpp>

namespace vset::drivers::opentrackio {

namespace {

std::uint16_t be16(const std::uint8_t* p) {
    return static_cast<std::uint16_t>(p[0] << 8 | p[1]);
}
std::uint32_t be32(const std::uint8_t* p) {
    return static_cast<std::uint32_t>(p[0]) << 24 | static_cast<std::uint32_t>(p[1]) << 16 |
           static_cast<std::uint32_t>(p[2]) << 8 | p[3];
}

std::uint64_t fnv1a(std::span<const std::uint8_t> bytes) {
    std::uint64_t h = 0xcbf29ce484222325ULL;
    for (const std::uint8_t b : bytes) {
        h ^= b;
        h *= 0x100000001b3ULL;
    }
    return h;
}

}  // namespace

std::string_view encoding_name(std::uint8_t encoding) {
    if (encoding == static_cast<std::uint8_t>(Encoding::json)) {
        return "json";
    }
    if (encoding == static_cast<std::uint8_t>(Encoding::cbor)) {
        return "cbor";
    }
    return encoding >= 0x80 ? "vendor" : "unknown";
}

std::string_view checksum_variant_name(ChecksumVariant v) {
    switch (v) {
        case ChecksumVariant::standard:
            return "fletcher16";
        case ChecksumVariant::swapped:
            return "fletcher16-swapped";
        case ChecksumVariant::mod255:
            return "fletcher16-mod255";
    }
    return "fletcher16";
}

bool parse_checksum_variant(std::string_view name, ChecksumVariant& out) {
    for (const ChecksumVariant v : {ChecksumVariant::standard, ChecksumVariant::swapped, ChecksumVariant::mod255}) {
        if (name == checksum_variant_name(v)) {
            out = v;
            return true;
        }
    }
    return false;
}

std::uint16_t checksum(std::span<const std::uint8_t> header14, std::span<const std::uint8_t> payload,
                       ChecksumVariant v) {
    const unsigned m = v == ChecksumVariant::mod255 ? 255u : 256u;
    unsigned sum1 = 0;
    unsigned sum2 = 0;
    for (const auto part : {header14, payload}) {
        for (const std::uint8_t b : part) {
            sum1 = (sum1 + b) % m;
            sum2 = (sum2 + sum1) % m;
        }
    }
    if (v == ChecksumVariant::swapped) {
        return static_cast<std::uint16_t>(sum1 << 8 | sum2);
    }
    return static_cast<std::uint16_t>(sum2 << 8 | sum1);
}

std::string_view reject_reason(Reject r) {
    switch (r) {
        case Reject::none:
            return "none";
        case Reject::short_header:
            return "short header";
        case Reject::bad_identifier:
            return "bad identifier";
        case Reject::length_mismatch:
            return "length mismatch";
        case Reject::bad_checksum:
            return "bad checksum";
        case Reject::unsupported_encoding:
            return "unsupported encoding";
        case Reject::vendor_encoding:
            return "vendor-specific encoding";
    }
    return "unknown";
}

ParsedDatagram parse_datagram(std::span<const std::uint8_t> bytes, ChecksumVariant v) {
    ParsedDatagram d;
    if (bytes.size() < kHeaderSize) {
        d.reject = Reject::short_header;
        return d;
    }
    const std::uint8_t* b = bytes.data();
    Header& h = d.header;
    h.reserved = b[4];
    h.encoding = b[5];
    h.sequence = be16(b + 6);
    h.segment_offset = be32(b + 8);
    const std::uint16_t length_field = be16(b + 12);
    h.last_segment = (length_field & 0x8000) != 0;
    h.payload_length = length_field & 0x7FFF;
    h.checksum = be16(b + 14);
    if (!std::equal(kIdentifier.begin(), kIdentifier.end(), b)) {
        d.reject = Reject::bad_identifier;
        return d;
    }
    if (bytes.size() - kHeaderSize != h.payload_length) {
        d.reject = Reject::length_mismatch;
        return d;
    }
    d.payload = bytes.subspan(kHeaderSize, h.payload_length);
    if (checksum(bytes.first(14), d.payload, v) != h.checksum) {
        d.reject = Reject::bad_checksum;
        return d;
    }
    if (h.encoding >= 0x80) {
        d.reject = Reject::vendor_encoding;
    } else if (h.encoding != static_cast<std::uint8_t>(Encoding::json) &&
               h.encoding != static_cast<std::uint8_t>(Encoding::cbor)) {
        d.reject = Reject::unsupported_encoding;
    }
    return d;
}

std::vector<std::uint8_t> encode_datagram(std::uint8_t encoding, std::uint16_t sequence, std::uint32_t offset,
                                          bool last, std::span<const std::uint8_t> payload, ChecksumVariant v) {
    if (payload.size() > kMaxSegmentPayload) {
        throw std::invalid_argument("OpenTrackIO segment payload of " + std::to_string(payload.size()) +
                                    " bytes exceeds the 15-bit length field");
    }
    std::vector<std::uint8_t> out(kHeaderSize + payload.size());
    std::copy(kIdentifier.begin(), kIdentifier.end(), out.begin());
    out[4] = 0;
    out[5] = encoding;
    out[6] = static_cast<std::uint8_t>(sequence >> 8);
    out[7] = static_cast<std::uint8_t>(sequence);
    out[8] = static_cast<std::uint8_t>(offset >> 24);
    out[9] = static_cast<std::uint8_t>(offset >> 16);
    out[10] = static_cast<std::uint8_t>(offset >> 8);
    out[11] = static_cast<std::uint8_t>(offset);
    const auto length_field = static_cast<std::uint16_t>((last ? 0x8000u : 0u) | payload.size());
    out[12] = static_cast<std::uint8_t>(length_field >> 8);
    out[13] = static_cast<std::uint8_t>(length_field);
    std::copy(payload.begin(), payload.end(), out.begin() + kHeaderSize);
    const std::uint16_t sum = checksum(std::span<const std::uint8_t>(out.data(), 14), payload, v);
    out[14] = static_cast<std::uint8_t>(sum >> 8);
    out[15] = static_cast<std::uint8_t>(sum);
    return out;
}

std::vector<std::vector<std::uint8_t>> encode_segments(std::uint8_t encoding, std::uint16_t sequence,
                                                       std::span<const std::uint8_t> payload, std::size_t max_segment,
                                                       ChecksumVariant v) {
    if (max_segment == 0 || max_segment > kMaxSegmentPayload) {
        throw std::invalid_argument("OpenTrackIO segment size must be 1.." + std::to_string(kMaxSegmentPayload));
    }
    std::vector<std::vector<std::uint8_t>> out;
    std::size_t at = 0;
    do {
        const std::size_t n = std::min(max_segment, payload.size() - at);
        const bool last = at + n == payload.size();
        out.push_back(
            encode_datagram(encoding, sequence, static_cast<std::uint32_t>(at), last, payload.subspan(at, n), v));
        at += n;
    } while (at < payload.size());
    return out;
}

// ---- DuplicateFilter ----

bool DuplicateFilter::repeated(std::span<const std::uint8_t> datagram) {
    const std::uint64_t h = fnv1a(datagram);
    const auto size = static_cast<std::uint32_t>(datagram.size());
    for (std::size_t i = 0; i < count_; ++i) {
        if (hashes_[i] == h && sizes_[i] == size) {
            return true;
        }
    }
    hashes_[next_] = h;
    sizes_[next_] = size;
    next_ = (next_ + 1) % kWindow;
    count_ = std::min(count_ + 1, kWindow);
    return false;
}

void DuplicateFilter::clear() {
    count_ = 0;
    next_ = 0;
}

// ---- Reassembler ----

std::string_view Reassembler::status_name(Status s) {
    switch (s) {
        case Status::complete:
            return "complete";
        case Status::pending:
            return "pending";
        case Status::duplicate:
            return "duplicate segment";
        case Status::stale:
            return "stale segment";
        case Status::overlapping:
            return "overlapping segment";
        case Status::out_of_range:
            return "segment out of range";
        case Status::too_large:
            return "payload too large";
        case Status::bad_segment:
            return "bad segment";
    }
    return "unknown";
}

Reassembler::Reassembler(std::size_t max_payload) : max_payload_(std::max<std::size_t>(max_payload, 1)) {}

bool Reassembler::recent(std::uint16_t sequence) const {
    for (std::size_t i = 0; i < recent_count_; ++i) {
        if (recent_[i] == sequence) {
            return true;
        }
    }
    return false;
}

void Reassembler::finish(std::uint16_t sequence) {
    recent_[recent_next_] = sequence;
    recent_next_ = (recent_next_ + 1) % kRecent;
    recent_count_ = std::min(recent_count_ + 1, kRecent);
    reset_buffers();
    active_ = false;
}

void Reassembler::reset_buffers() {
    std::fill(covered_.begin(), covered_.begin() + static_cast<std::ptrdiff_t>(std::min(high_, covered_.size())), 0);
    high_ = 0;
    received_ = 0;
    segments_ = 0;
    total_.reset();
}

bool Reassembler::flush() {
    if (!active_) {
        return false;
    }
    finish(sequence_);
    return true;
}

Reassembler::Outcome Reassembler::add(const ParsedDatagram& d) {
    const Header& h = d.header;
    Outcome o;
    o.sequence = h.sequence;
    o.encoding = h.encoding;
    const bool continues = active_ && h.sequence == sequence_;
    // A single-segment payload is whole by itself: never stale, so a sender that does not advance
    // its sequence number still gets through (an identical repeat is DuplicateFilter's to catch).
    const bool whole = h.segment_offset == 0 && h.last_segment;
    if (!continues && !whole && recent(h.sequence)) {
        o.status = Status::stale;  // a late piece of a payload already completed or abandoned
        return o;
    }
    if (active_ && !continues) {
        o.abandoned = true;
        o.abandoned_sequence = sequence_;
        finish(sequence_);
    }
    const std::uint64_t offset = h.segment_offset;
    const std::uint64_t length = d.payload.size();
    const std::uint64_t end = offset + length;
    if (end > max_payload_) {
        if (active_) {
            o.abandoned = true;
            o.abandoned_sequence = sequence_;
        }
        finish(h.sequence);  // later segments of it are stale, not the start of a new payload
        o.status = Status::too_large;
        return o;
    }
    if (length == 0 && !h.last_segment) {
        o.status = Status::bad_segment;
        return o;
    }
    if (!active_ && offset == 0 && h.last_segment) {
        // A single-segment payload, the usual case: no copy.
        o.status = Status::complete;
        o.payload = d.payload;
        o.segments = 1;
        finish(h.sequence);
        return o;
    }
    if (!active_) {
        reset_buffers();
        active_ = true;
        sequence_ = h.sequence;
        encoding_ = h.encoding;
    }
    if (h.encoding != encoding_) {
        o.status = Status::bad_segment;
        return o;
    }
    if (total_ && end > *total_) {
        o.status = Status::out_of_range;
        return o;
    }
    if (h.last_segment && ((total_ && end != *total_) || high_ > end)) {
        o.status = Status::out_of_range;
        return o;
    }
    const auto from = static_cast<std::size_t>(offset);
    const auto to = static_cast<std::size_t>(end);
    if (buffer_.size() < to) {
        buffer_.resize(to);
        covered_.resize(to, 0);
    }
    std::size_t already = 0;
    for (std::size_t i = from; i < to; ++i) {
        already += covered_[i];
    }
    if (already != 0) {
        const bool same = already == length && std::equal(d.payload.begin(), d.payload.end(), buffer_.begin() + from);
        o.status = same ? Status::duplicate : Status::overlapping;
        return o;
    }
    std::copy(d.payload.begin(), d.payload.end(), buffer_.begin() + static_cast<std::ptrdiff_t>(from));
    std::fill(covered_.begin() + static_cast<std::ptrdiff_t>(from), covered_.begin() + static_cast<std::ptrdiff_t>(to),
              1);
    received_ += static_cast<std::size_t>(length);
    high_ = std::max(high_, to);
    ++segments_;
    if (h.last_segment) {
        total_ = to;
    }
    if (total_ && received_ == *total_) {
        o.status = Status::complete;
        o.payload = std::span<const std::uint8_t>(buffer_.data(), *total_);
        o.segments = segments_;
        finish(sequence_);
        return o;
    }
    o.status = Status::pending;
    return o;
}

// ---- Payload reading ----

namespace {

using nlohmann::json;

class Fields {
public:
    std::string error;

    bool fail(const std::string& what) {
        if (error.empty()) {
            error = what;
        }
        return false;
    }

    // The member, or nullptr when absent or null.
    static const json* member(const json& obj, const char* key) {
        const auto it = obj.find(key);
        if (it == obj.end() || it->is_null()) {
            return nullptr;
        }
        return &*it;
    }

    // Present and an object, or absent (nullptr, true); present and not an object fails.
    bool object(const json& obj, const char* key, const std::string& path, const json*& out) {
        out = member(obj, key);
        if (out != nullptr && !out->is_object()) {
            out = nullptr;
            return fail(path + key + " is not an object");
        }
        return true;
    }

    bool number(const json& obj, const char* key, const std::string& path, std::optional<double>& out) {
        const json* v = member(obj, key);
        if (v == nullptr) {
            return true;
        }
        return number_value(*v, path + key, out);
    }

    bool number_value(const json& v, const std::string& where, std::optional<double>& out) {
        if (!v.is_number()) {
            return fail(where + " is not a number");
        }
        const double d = v.get<double>();
        if (!std::isfinite(d)) {
            return fail(where + " is not finite");
        }
        out = d;
        return true;
    }

    bool required_number(const json& obj, const char* key, const std::string& path, double& out) {
        std::optional<double> v;
        if (!number(obj, key, path, v)) {
            return false;
        }
        if (!v) {
            return fail(path + key + " is missing");
        }
        out = *v;
        return true;
    }

    bool integer(const json& obj, const char* key, const std::string& path, std::int64_t min, std::int64_t max,
                 std::optional<std::int64_t>& out) {
        const json* v = member(obj, key);
        if (v == nullptr) {
            return true;
        }
        std::int64_t i = 0;
        if (v->is_number_unsigned()) {
            const auto u = v->get<std::uint64_t>();
            if (u > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())) {
                return fail(path + key + " is out of range");
            }
            i = static_cast<std::int64_t>(u);
        } else if (v->is_number_integer()) {
            i = v->get<std::int64_t>();
        } else if (v->is_number_float()) {
            // Some writers put integers as 25.0: accept integral values.
            const double d = v->get<double>();
            if (!std::isfinite(d) || d != std::floor(d) || std::abs(d) > 9.0e15) {
                return fail(path + key + " is not an integer");
            }
            i = static_cast<std::int64_t>(d);
        } else {
            return fail(path + key + " is not an integer");
        }
        if (i < min || i > max) {
            return fail(path + key + " is out of range (" + std::to_string(min) + ".." + std::to_string(max) + ")");
        }
        out = i;
        return true;
    }

    bool required_integer(const json& obj, const char* key, const std::string& path, std::int64_t min, std::int64_t max,
                          std::int64_t& out) {
        std::optional<std::int64_t> v;
        if (!integer(obj, key, path, min, max, v)) {
            return false;
        }
        if (!v) {
            return fail(path + key + " is missing");
        }
        out = *v;
        return true;
    }

    bool boolean(const json& obj, const char* key, const std::string& path, std::optional<bool>& out) {
        const json* v = member(obj, key);
        if (v == nullptr) {
            return true;
        }
        if (!v->is_boolean()) {
            return fail(path + key + " is not a boolean");
        }
        out = v->get<bool>();
        return true;
    }

    bool string(const json& obj, const char* key, const std::string& path, std::string& out) {
        const json* v = member(obj, key);
        if (v == nullptr) {
            return true;
        }
        if (!v->is_string()) {
            return fail(path + key + " is not a string");
        }
        out = v->get<std::string>();
        return true;
    }

    bool numbers(const json& obj, const char* key, const std::string& path, std::vector<double>& out) {
        const json* v = member(obj, key);
        if (v == nullptr) {
            return true;
        }
        if (!v->is_array()) {
            return fail(path + key + " is not an array");
        }
        std::size_t i = 0;
        for (const json& e : *v) {
            std::optional<double> d;
            if (!number_value(e, path + key + "[" + std::to_string(i++) + "]", d)) {
                return false;
            }
            out.push_back(*d);
        }
        return true;
    }

    // {num, denom}, both strictly positive.
    bool rational(const json& obj, const char* key, const std::string& path, std::optional<FrameRate>& out) {
        const json* r = nullptr;
        if (!object(obj, key, path, r)) {
            return false;
        }
        if (r == nullptr) {
            return true;
        }
        const std::string p = path + key + ".";
        FrameRate f;
        if (!required_integer(*r, "num", p, 1, std::numeric_limits<std::int64_t>::max(), f.num) ||
            !required_integer(*r, "denom", p, 1, std::numeric_limits<std::int64_t>::max(), f.denom)) {
            return false;
        }
        out = f;
        return true;
    }
};

bool read_timing(Fields& f, const json& t, Timing& out) {
    const std::string p = "timing.";
    if (!f.string(t, "mode", p, out.mode) || !f.rational(t, "sampleRate", p, out.sample_rate)) {
        return false;
    }
    const json* ts = nullptr;
    if (!f.object(t, "sampleTimestamp", p, ts)) {
        return false;
    }
    if (ts != nullptr) {
        Timestamp s;
        std::int64_t ns = 0;
        if (!f.required_integer(*ts, "seconds", p + "sampleTimestamp.", 0, std::int64_t{1} << 48, s.seconds) ||
            !f.required_integer(*ts, "nanoseconds", p + "sampleTimestamp.", 0, 999'999'999, ns)) {
            return false;
        }
        s.nanoseconds = static_cast<std::uint32_t>(ns);
        out.sample_timestamp = s;
    }
    if (!f.integer(t, "sequenceNumber", p, 0, 0xFFFFFFFFLL, out.sequence_number)) {
        return false;
    }
    const json* sync = nullptr;
    if (!f.object(t, "synchronization", p, sync)) {
        return false;
    }
    if (sync != nullptr) {
        Synchronization s;
        const std::string sp = p + "synchronization.";
        if (!f.boolean(*sync, "locked", sp, s.locked) || !f.boolean(*sync, "present", sp, s.present) ||
            !f.string(*sync, "source", sp, s.source)) {
            return false;
        }
        out.synchronization = s;
    }
    const json* tc = nullptr;
    if (!f.object(t, "timecode", p, tc)) {
        return false;
    }
    if (tc != nullptr) {
        Timecode c;
        const std::string cp = p + "timecode.";
        std::int64_t h = 0, m = 0, s = 0, fr = 0;
        if (!f.required_integer(*tc, "hours", cp, 0, 23, h) || !f.required_integer(*tc, "minutes", cp, 0, 59, m) ||
            !f.required_integer(*tc, "seconds", cp, 0, 59, s) || !f.required_integer(*tc, "frames", cp, 0, 1000, fr) ||
            !f.rational(*tc, "frameRate", cp, c.frame_rate)) {
            return false;
        }
        c.hours = static_cast<int>(h);
        c.minutes = static_cast<int>(m);
        c.seconds = static_cast<int>(s);
        c.frames = static_cast<int>(fr);
        out.timecode = c;
    }
    return true;
}

bool read_transforms(Fields& f, const json& arr, std::vector<Transform>& out) {
    if (!arr.is_array()) {
        return f.fail("transforms is not an array");
    }
    std::size_t i = 0;
    for (const json& e : arr) {
        const std::string p = "transforms[" + std::to_string(i++) + "].";
        if (!e.is_object()) {
            return f.fail(p.substr(0, p.size() - 1) + " is not an object");
        }
        Transform t;
        if (!f.string(e, "id", p, t.id)) {
            return false;
        }
        const json* tr = nullptr;
        const json* rot = nullptr;
        if (!f.object(e, "translation", p, tr) || !f.object(e, "rotation", p, rot)) {
            return false;
        }
        if (tr == nullptr) {
            return f.fail(p + "translation is missing");
        }
        if (rot == nullptr) {
            return f.fail(p + "rotation is missing");
        }
        const std::string tp = p + "translation.";
        const std::string rp = p + "rotation.";
        if (!f.required_number(*tr, "x", tp, t.x) || !f.required_number(*tr, "y", tp, t.y) ||
            !f.required_number(*tr, "z", tp, t.z) || !f.required_number(*rot, "pan", rp, t.pan_deg) ||
            !f.required_number(*rot, "tilt", rp, t.tilt_deg) || !f.required_number(*rot, "roll", rp, t.roll_deg)) {
            return false;
        }
        out.push_back(t);
    }
    return true;
}

bool read_lens(Fields& f, const json& l, Lens& out) {
    const std::string p = "lens.";
    if (!f.number(l, "pinholeFocalLength", p, out.pinhole_focal_length_mm) ||
        !f.number(l, "focusDistance", p, out.focus_distance_m) ||
        !f.number(l, "entrancePupilOffset", p, out.entrance_pupil_offset_m) || !f.number(l, "fStop", p, out.f_stop)) {
        return false;
    }
    const json* enc = nullptr;
    if (!f.object(l, "encoders", p, enc)) {
        return false;
    }
    if (enc != nullptr) {
        const std::string ep = p + "encoders.";
        if (!f.number(*enc, "focus", ep, out.encoders.focus) || !f.number(*enc, "iris", ep, out.encoders.iris) ||
            !f.number(*enc, "zoom", ep, out.encoders.zoom)) {
            return false;
        }
    }
    if (const json* dist = Fields::member(l, "distortion")) {
        if (!dist->is_array()) {
            return f.fail("lens.distortion is not an array");
        }
        std::size_t i = 0;
        for (const json& e : *dist) {
            const std::string dp = p + "distortion[" + std::to_string(i++) + "].";
            if (!e.is_object()) {
                return f.fail(dp.substr(0, dp.size() - 1) + " is not an object");
            }
            Distortion d;
            if (!f.string(e, "model", dp, d.model) || !f.numbers(e, "radial", dp, d.radial) ||
                !f.numbers(e, "tangential", dp, d.tangential) || !f.number(e, "overscan", dp, d.overscan)) {
                return false;
            }
            out.distortion.push_back(std::move(d));
        }
    }
    return true;
}

bool read_static(Fields& f, const json& s, Static& out) {
    const json* cam = nullptr;
    const json* lens = nullptr;
    if (!f.object(s, "camera", "static.", cam) || !f.object(s, "lens", "static.", lens)) {
        return false;
    }
    if (cam != nullptr) {
        const std::string p = "static.camera.";
        const json* dims = nullptr;
        const json* res = nullptr;
        if (!f.object(*cam, "activeSensorPhysicalDimensions", p, dims) ||
            !f.object(*cam, "activeSensorResolution", p, res) || !f.string(*cam, "make", p, out.make) ||
            !f.string(*cam, "model", p, out.model)) {
            return false;
        }
        if (dims != nullptr) {
            const std::string dp = p + "activeSensorPhysicalDimensions.";
            if (!f.number(*dims, "width", dp, out.sensor_width_mm) ||
                !f.number(*dims, "height", dp, out.sensor_height_mm)) {
                return false;
            }
        }
        if (res != nullptr) {
            const std::string rp = p + "activeSensorResolution.";
            if (!f.integer(*res, "width", rp, 0, 1 << 20, out.resolution_width) ||
                !f.integer(*res, "height", rp, 0, 1 << 20, out.resolution_height)) {
                return false;
            }
        }
    }
    if (lens != nullptr && !f.number(*lens, "nominalFocalLength", "static.lens.", out.nominal_focal_length_mm)) {
        return false;
    }
    return true;
}

bool read_sample(Fields& f, const json& root, Sample& out) {
    if (!root.is_object()) {
        return f.fail("the payload is not an object");
    }
    if (!f.integer(root, "sourceNumber", "", 0, 0xFFFFFFFFLL, out.source_number)) {
        return false;
    }
    const json* timing = nullptr;
    const json* lens = nullptr;
    const json* stat = nullptr;
    if (!f.object(root, "timing", "", timing) || !f.object(root, "lens", "", lens) ||
        !f.object(root, "static", "", stat)) {
        return false;
    }
    if (timing != nullptr && !read_timing(f, *timing, out.timing)) {
        return false;
    }
    if (const json* tr = Fields::member(root, "transforms");
        tr != nullptr && !read_transforms(f, *tr, out.transforms)) {
        return false;
    }
    if (lens != nullptr) {
        out.lens.emplace();
        if (!read_lens(f, *lens, *out.lens)) {
            return false;
        }
    }
    if (stat != nullptr) {
        out.static_data.emplace();
        if (!read_static(f, *stat, *out.static_data)) {
            return false;
        }
    }
    return true;
}

}  // namespace

PayloadResult decode_payload(std::uint8_t encoding, std::span<const std::uint8_t> payload) {
    PayloadResult r;
    try {
        json doc;
        if (encoding == static_cast<std::uint8_t>(Encoding::json)) {
            doc = json::parse(payload.begin(), payload.end(), nullptr, /*allow_exceptions=*/false);
            if (doc.is_discarded()) {
                r.error = "not valid JSON";
                return r;
            }
        } else if (encoding == static_cast<std::uint8_t>(Encoding::cbor)) {
            doc = json::from_cbor(payload.begin(), payload.end(), /*strict=*/true, /*allow_exceptions=*/false,
                                  json::cbor_tag_handler_t::ignore);
            if (doc.is_discarded()) {
                r.error = "not valid CBOR";
                return r;
            }
        } else {
            r.error = "unsupported encoding";
            return r;
        }
        Fields f;
        if (!read_sample(f, doc, r.sample)) {
            r.error = f.error;
            r.sample = Sample{};
            return r;
        }
        r.ok = true;
    } catch (const std::exception& e) {
        // allow_exceptions=false covers the parsers; this is for the unexpected (allocation).
        r = PayloadResult{};
        r.error = std::string("unreadable payload: ") + e.what();
    }
    return r;
}

// ---- Payload writing ----

namespace {

// A tiny document tree, written as JSON or CBOR.
struct Node {
    enum class Kind : std::uint8_t { null, boolean, integer, number, string, array, object };
    Kind kind = Kind::null;
    bool b = false;
    std::int64_t i = 0;
    double d = 0.0;
    std::string s;
    std::vector<std::string> keys;  // object
    std::vector<Node> items;        // array elements, or object values

    static Node object() {
        Node n;
        n.kind = Kind::object;
        return n;
    }
    static Node array() {
        Node n;
        n.kind = Kind::array;
        return n;
    }
    static Node of(double v) {
        Node n;
        n.kind = Kind::number;
        n.d = v;
        return n;
    }
    static Node of_int(std::int64_t v) {
        Node n;
        n.kind = Kind::integer;
        n.i = v;
        return n;
    }
    static Node of_bool(bool v) {
        Node n;
        n.kind = Kind::boolean;
        n.b = v;
        return n;
    }
    static Node of(const std::string& v) {
        Node n;
        n.kind = Kind::string;
        n.s = v;
        return n;
    }
    Node& add(const std::string& key, Node v) {
        keys.push_back(key);
        items.push_back(std::move(v));
        return items.back();
    }
    void push(Node v) { items.push_back(std::move(v)); }
};

void write_json_string(std::string& out, const std::string& s) {
    out += '"';
    for (const char c : s) {
        const auto u = static_cast<unsigned char>(c);
        if (c == '"' || c == '\\') {
            out += '\\';
            out += c;
        } else if (u < 0x20) {
            char buf[8];
            std::snprintf(buf, sizeof buf, "\\u%04x", u);
            out += buf;
        } else {
            out += c;
        }
    }
    out += '"';
}

void write_json(std::string& out, const Node& n) {
    switch (n.kind) {
        case Node::Kind::null:
            out += "null";
            break;
        case Node::Kind::boolean:
            out += n.b ? "true" : "false";
            break;
        case Node::Kind::integer:
            out += std::to_string(n.i);
            break;
        case Node::Kind::number: {
            if (!std::isfinite(n.d)) {
                out += "null";  // JSON has no NaN or infinity; a reader rejects the member
                break;
            }
            char buf[32];
            const auto r = std::to_chars(buf, buf + sizeof buf, n.d);  // shortest round-trip form
            out.append(buf, r.ptr);
            break;
        }
        case Node::Kind::string:
            write_json_string(out, n.s);
            break;
        case Node::Kind::array:
            out += '[';
            for (std::size_t k = 0; k < n.items.size(); ++k) {
                out += k == 0 ? "" : ",";
                write_json(out, n.items[k]);
            }
            out += ']';
            break;
        case Node::Kind::object:
            out += '{';
            for (std::size_t k = 0; k < n.items.size(); ++k) {
                out += k == 0 ? "" : ",";
                write_json_string(out, n.keys[k]);
                out += ':';
                write_json(out, n.items[k]);
            }
            out += '}';
            break;
    }
}

void cbor_head(std::vector<std::uint8_t>& out, unsigned major, std::uint64_t v) {
    const auto m = static_cast<std::uint8_t>(major << 5);
    if (v < 24) {
        out.push_back(static_cast<std::uint8_t>(m | v));
        return;
    }
    int bytes = 8;
    std::uint8_t ai = 27;
    if (v <= 0xFF) {
        bytes = 1;
        ai = 24;
    } else if (v <= 0xFFFF) {
        bytes = 2;
        ai = 25;
    } else if (v <= 0xFFFFFFFFULL) {
        bytes = 4;
        ai = 26;
    }
    out.push_back(static_cast<std::uint8_t>(m | ai));
    for (int k = bytes - 1; k >= 0; --k) {
        out.push_back(static_cast<std::uint8_t>(v >> (8 * k)));
    }
}

void write_cbor(std::vector<std::uint8_t>& out, const Node& n) {
    switch (n.kind) {
        case Node::Kind::null:
            out.push_back(0xF6);
            break;
        case Node::Kind::boolean:
            out.push_back(n.b ? 0xF5 : 0xF4);
            break;
        case Node::Kind::integer:
            if (n.i >= 0) {
                cbor_head(out, 0, static_cast<std::uint64_t>(n.i));
            } else {
                cbor_head(out, 1, static_cast<std::uint64_t>(-(n.i + 1)));
            }
            break;
        case Node::Kind::number: {
            out.push_back(0xFB);
            const auto bits = std::bit_cast<std::uint64_t>(n.d);
            for (int k = 7; k >= 0; --k) {
                out.push_back(static_cast<std::uint8_t>(bits >> (8 * k)));
            }
            break;
        }
        case Node::Kind::string:
            cbor_head(out, 3, n.s.size());
            out.insert(out.end(), n.s.begin(), n.s.end());
            break;
        case Node::Kind::array:
            cbor_head(out, 4, n.items.size());
            for (const Node& e : n.items) {
                write_cbor(out, e);
            }
            break;
        case Node::Kind::object:
            cbor_head(out, 5, n.items.size());
            for (std::size_t k = 0; k < n.items.size(); ++k) {
                cbor_head(out, 3, n.keys[k].size());
                out.insert(out.end(), n.keys[k].begin(), n.keys[k].end());
                write_cbor(out, n.items[k]);
            }
            break;
    }
}

Node rational_node(const FrameRate& r) {
    Node n = Node::object();
    n.add("num", Node::of_int(r.num));
    n.add("denom", Node::of_int(r.denom));
    return n;
}

void add_number(Node& obj, const char* key, const std::optional<double>& v) {
    if (v) {
        obj.add(key, Node::of(*v));
    }
}

Node sample_node(const Sample& s) {
    Node root = Node::object();
    Node& protocol = root.add("protocol", Node::object());
    protocol.add("name", Node::of(std::string("OpenTrackIO")));
    Node version = Node::array();
    for (const int v : {1, 0, 0}) {
        version.push(Node::of_int(v));
    }
    protocol.add("version", std::move(version));
    if (s.source_number) {
        root.add("sourceNumber", Node::of_int(*s.source_number));
    }
    const Timing& t = s.timing;
    Node timing = Node::object();
    if (!t.mode.empty()) {
        timing.add("mode", Node::of(t.mode));
    }
    if (t.sample_rate) {
        timing.add("sampleRate", rational_node(*t.sample_rate));
    }
    if (t.sample_timestamp) {
        Node& ts = timing.add("sampleTimestamp", Node::object());
        ts.add("seconds", Node::of_int(t.sample_timestamp->seconds));
        ts.add("nanoseconds", Node::of_int(t.sample_timestamp->nanoseconds));
    }
    if (t.sequence_number) {
        timing.add("sequenceNumber", Node::of_int(*t.sequence_number));
    }
    if (t.synchronization) {
        Node& sync = timing.add("synchronization", Node::object());
        if (t.synchronization->locked) {
            sync.add("locked", Node::of_bool(*t.synchronization->locked));
        }
        if (t.synchronization->present) {
            sync.add("present", Node::of_bool(*t.synchronization->present));
        }
        if (!t.synchronization->source.empty()) {
            sync.add("source", Node::of(t.synchronization->source));
        }
    }
    if (t.timecode) {
        Node& tc = timing.add("timecode", Node::object());
        tc.add("hours", Node::of_int(t.timecode->hours));
        tc.add("minutes", Node::of_int(t.timecode->minutes));
        tc.add("seconds", Node::of_int(t.timecode->seconds));
        tc.add("frames", Node::of_int(t.timecode->frames));
        if (t.timecode->frame_rate) {
            tc.add("frameRate", rational_node(*t.timecode->frame_rate));
        }
    }
    if (!timing.items.empty()) {
        root.add("timing", std::move(timing));
    }
    if (!s.transforms.empty()) {
        Node arr = Node::array();
        for (const Transform& x : s.transforms) {
            Node tr = Node::object();
            if (!x.id.empty()) {
                tr.add("id", Node::of(x.id));
            }
            Node& translation = tr.add("translation", Node::object());
            translation.add("x", Node::of(x.x));
            translation.add("y", Node::of(x.y));
            translation.add("z", Node::of(x.z));
            Node& rotation = tr.add("rotation", Node::object());
            rotation.add("pan", Node::of(x.pan_deg));
            rotation.add("tilt", Node::of(x.tilt_deg));
            rotation.add("roll", Node::of(x.roll_deg));
            arr.push(std::move(tr));
        }
        root.add("transforms", std::move(arr));
    }
    if (s.lens) {
        const Lens& l = *s.lens;
        Node lens = Node::object();
        add_number(lens, "pinholeFocalLength", l.pinhole_focal_length_mm);
        add_number(lens, "focusDistance", l.focus_distance_m);
        add_number(lens, "entrancePupilOffset", l.entrance_pupil_offset_m);
        add_number(lens, "fStop", l.f_stop);
        if (l.encoders.focus || l.encoders.iris || l.encoders.zoom) {
            Node& enc = lens.add("encoders", Node::object());
            add_number(enc, "focus", l.encoders.focus);
            add_number(enc, "iris", l.encoders.iris);
            add_number(enc, "zoom", l.encoders.zoom);
        }
        if (!l.distortion.empty()) {
            Node arr = Node::array();
            for (const Distortion& d : l.distortion) {
                Node dn = Node::object();
                if (!d.model.empty()) {
                    dn.add("model", Node::of(d.model));
                }
                Node radial = Node::array();
                for (const double v : d.radial) {
                    radial.push(Node::of(v));
                }
                dn.add("radial", std::move(radial));
                if (!d.tangential.empty()) {
                    Node tangential = Node::array();
                    for (const double v : d.tangential) {
                        tangential.push(Node::of(v));
                    }
                    dn.add("tangential", std::move(tangential));
                }
                add_number(dn, "overscan", d.overscan);
                arr.push(std::move(dn));
            }
            lens.add("distortion", std::move(arr));
        }
        root.add("lens", std::move(lens));
    }
    if (s.static_data) {
        const Static& st = *s.static_data;
        Node stat = Node::object();
        Node camera = Node::object();
        if (st.sensor_width_mm || st.sensor_height_mm) {
            Node& dims = camera.add("activeSensorPhysicalDimensions", Node::object());
            add_number(dims, "width", st.sensor_width_mm);
            add_number(dims, "height", st.sensor_height_mm);
        }
        if (st.resolution_width || st.resolution_height) {
            Node& res = camera.add("activeSensorResolution", Node::object());
            if (st.resolution_width) {
                res.add("width", Node::of_int(*st.resolution_width));
            }
            if (st.resolution_height) {
                res.add("height", Node::of_int(*st.resolution_height));
            }
        }
        if (!st.make.empty()) {
            camera.add("make", Node::of(st.make));
        }
        if (!st.model.empty()) {
            camera.add("model", Node::of(st.model));
        }
        stat.add("camera", std::move(camera));
        if (st.nominal_focal_length_mm) {
            Node& lens = stat.add("lens", Node::object());
            lens.add("nominalFocalLength", Node::of(*st.nominal_focal_length_mm));
        }
        root.add("static", std::move(stat));
    }
    return root;
}

}  // namespace

std::vector<std::uint8_t> encode_payload(const Sample& s, Encoding e) {
    const Node root = sample_node(s);
    if (e == Encoding::cbor) {
        std::vector<std::uint8_t> out;
        write_cbor(out, root);
        return out;
    }
    std::string text;
    write_json(text, root);
    return std::vector<std::uint8_t>(text.begin(), text.end());
}

tracking::Pose transform_pose(const Transform& t) {
    tracking::Pose p;
    p.position = glm::dvec3(t.x, t.y, t.z);
    p.orientation = tracking::orientation_from_ptr(
        {tracking::deg_to_rad(t.pan_deg), tracking::deg_to_rad(t.tilt_deg), tracking::deg_to_rad(t.roll_deg)});
    return p;
}

tracking::Pose camera_pose(const std::vector<Transform>& transforms) {
    // Rigid composition as tracking::compose (tracking/mount.hpp), written out so that the codec
    // needs only tracking/camera (the fuzzer links the codec alone).
    tracking::Pose p;
    bool first = true;
    for (const Transform& t : transforms) {
        const tracking::Pose b = transform_pose(t);
        if (first) {
            p = b;
            first = false;
            continue;
        }
        p.position = p.position + p.orientation * b.position;
        p.orientation = glm::normalize(p.orientation * b.orientation);
    }
    return p;
}

}  // namespace vset::drivers::opentrackio
