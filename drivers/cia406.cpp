#include "drivers/cia406.hpp"

namespace vset::drivers::cia406 {
namespace {

void put_u16(CanFrame& f, std::size_t at, std::uint16_t v) {
    f.data[at] = static_cast<std::uint8_t>(v & 0xFF);
    f.data[at + 1] = static_cast<std::uint8_t>(v >> 8);
}

void put_u32(CanFrame& f, std::size_t at, std::uint32_t v) {
    for (std::size_t i = 0; i < 4; ++i) {
        f.data[at + i] = static_cast<std::uint8_t>((v >> (8 * i)) & 0xFF);
    }
}

std::uint32_t get_le(const CanFrame& f, std::size_t at, std::size_t n) {
    std::uint32_t v = 0;
    for (std::size_t i = 0; i < n; ++i) {
        v |= static_cast<std::uint32_t>(f.data[at + i]) << (8 * i);
    }
    return v;
}

CanFrame sdo_frame(std::uint32_t cob, std::uint8_t command, std::uint16_t index, std::uint8_t subindex) {
    CanFrame f;
    f.id = cob;
    f.length = 8;
    f.data[0] = command;
    put_u16(f, 1, index);
    f.data[3] = subindex;
    return f;
}

std::uint32_t mask_bytes(std::uint32_t v, std::uint8_t size) {
    return size >= 4 ? v : v & ((1u << (8 * size)) - 1u);
}

// The value of an expedited initiate frame (download request or upload response).
void read_expedited(const CanFrame& f, Sdo& s, Sdo::Kind expedited_kind) {
    const std::uint8_t c = f.data[0];
    const bool expedited = (c & 0x02) != 0;
    const bool size_given = (c & 0x01) != 0;
    if (!expedited) {
        s.kind = Sdo::Kind::segmented;
        s.value = size_given ? get_le(f, 4, 4) : 0;
        return;
    }
    s.kind = expedited_kind;
    s.size = size_given ? static_cast<std::uint8_t>(4 - ((c >> 2) & 0x03)) : 4;
    s.value = get_le(f, 4, s.size);
}

}  // namespace

CanFrame nmt(NmtCommand command, std::uint8_t node) {
    CanFrame f;
    f.id = kNmtId;
    f.length = 2;
    f.data[0] = static_cast<std::uint8_t>(command);
    f.data[1] = node;
    return f;
}

std::string_view nmt_command_name(std::uint8_t command) {
    switch (command) {
        case 0x01:
            return "start";
        case 0x02:
            return "stop";
        case 0x80:
            return "enter pre-operational";
        case 0x81:
            return "reset node";
        case 0x82:
            return "reset communication";
        default:
            return "";
    }
}

CanFrame heartbeat(std::uint8_t node, NmtState state) {
    CanFrame f;
    f.id = kHeartbeatBase + node;
    f.length = 1;
    f.data[0] = static_cast<std::uint8_t>(state);
    return f;
}

std::string_view nmt_state_name(std::uint8_t state) {
    switch (state & 0x7F) {  // bit 7 is the toggle bit of the older node guarding
        case 0x00:
            return "boot-up";
        case 0x04:
            return "stopped";
        case 0x05:
            return "operational";
        case 0x7F:
            return "pre-operational";
        default:
            return "";
    }
}

CanFrame sync() {
    CanFrame f;
    f.id = kSyncId;
    return f;
}

CanFrame sdo_download(std::uint8_t node, std::uint16_t index, std::uint8_t subindex, std::uint32_t value,
                      std::uint8_t size) {
    size = size < 1 ? 1 : size > 4 ? 4 : size;
    // ccs 1 (initiate download), n = 4 - size unused bytes, e = 1 (expedited), s = 1 (size given).
    CanFrame f =
        sdo_frame(kSdoClientBase + node, static_cast<std::uint8_t>(0x20 | (4 - size) << 2 | 0x03), index, subindex);
    put_u32(f, 4, mask_bytes(value, size));
    return f;
}

CanFrame sdo_upload(std::uint8_t node, std::uint16_t index, std::uint8_t subindex) {
    return sdo_frame(kSdoClientBase + node, 0x40, index, subindex);  // ccs 2: initiate upload
}

CanFrame sdo_download_response(std::uint8_t node, std::uint16_t index, std::uint8_t subindex) {
    return sdo_frame(kSdoServerBase + node, 0x60, index, subindex);  // scs 3
}

CanFrame sdo_upload_response(std::uint8_t node, std::uint16_t index, std::uint8_t subindex, std::uint32_t value,
                             std::uint8_t size) {
    size = size < 1 ? 1 : size > 4 ? 4 : size;
    // scs 2 (initiate upload), n, e = 1, s = 1.
    CanFrame f =
        sdo_frame(kSdoServerBase + node, static_cast<std::uint8_t>(0x40 | (4 - size) << 2 | 0x03), index, subindex);
    put_u32(f, 4, mask_bytes(value, size));
    return f;
}

CanFrame sdo_abort(std::uint8_t node, bool from_server, std::uint16_t index, std::uint8_t subindex,
                   std::uint32_t code) {
    CanFrame f = sdo_frame((from_server ? kSdoServerBase : kSdoClientBase) + node, 0x80, index, subindex);
    put_u32(f, 4, code);
    return f;
}

std::optional<Sdo> decode_sdo(const CanFrame& f, bool from_server) {
    if (f.remote || f.length != 8) {
        return std::nullopt;
    }
    Sdo s;
    s.index = static_cast<std::uint16_t>(get_le(f, 1, 2));
    s.subindex = f.data[3];
    const int cs = f.data[0] >> 5;
    if (cs == 4) {
        s.kind = Sdo::Kind::abort;
        s.abort_code = get_le(f, 4, 4);
        return s;
    }
    if (from_server) {
        switch (cs) {
            case 3:
                s.kind = Sdo::Kind::download_response;
                break;
            case 2:
                read_expedited(f, s, Sdo::Kind::upload_response);
                break;
            case 0:
            case 1:
            case 5:
            case 6:
                s.kind = Sdo::Kind::segmented;
                break;
            default:
                s.kind = Sdo::Kind::unknown;
                break;
        }
    } else {
        switch (cs) {
            case 1:
                read_expedited(f, s, Sdo::Kind::download_request);
                break;
            case 2:
                s.kind = Sdo::Kind::upload_request;
                break;
            case 0:
            case 3:
            case 5:
            case 6:
                s.kind = Sdo::Kind::segmented;
                break;
            default:
                s.kind = Sdo::Kind::unknown;
                break;
        }
    }
    return s;
}

CanFrame emergency(std::uint8_t node, const Emergency& e) {
    CanFrame f;
    f.id = kEmcyBase + node;
    f.length = 8;
    put_u16(f, 0, e.error_code);
    f.data[2] = e.error_register;
    for (std::size_t i = 0; i < e.vendor.size(); ++i) {
        f.data[3 + i] = e.vendor[i];
    }
    return f;
}

std::optional<Emergency> decode_emergency(const CanFrame& f) {
    if (f.remote || f.length < 3) {
        return std::nullopt;
    }
    Emergency e;
    e.error_code = static_cast<std::uint16_t>(get_le(f, 0, 2));
    e.error_register = f.data[2];
    for (std::size_t i = 3; i < f.length; ++i) {
        e.vendor[i - 3] = f.data[i];
    }
    return e;
}

std::optional<std::uint32_t> decode_position(const CanFrame& f, const PositionMapping& m) {
    if (f.remote || m.bytes < 1 || m.bytes > 4 || static_cast<std::size_t>(m.offset) + m.bytes > f.length) {
        return std::nullopt;
    }
    return get_le(f, m.offset, m.bytes);
}

CanFrame position_pdo(std::uint32_t cob_id, std::uint32_t position, const PositionMapping& m) {
    CanFrame f;
    f.id = cob_id;
    const std::size_t end = static_cast<std::size_t>(m.offset) + m.bytes;
    f.length = static_cast<std::uint8_t>(end > CanFrame::kMaxLength ? CanFrame::kMaxLength : end);
    for (std::size_t i = 0; i < m.bytes && m.offset + i < CanFrame::kMaxLength; ++i) {
        f.data[m.offset + i] = static_cast<std::uint8_t>((position >> (8 * i)) & 0xFF);
    }
    return f;
}

CobId classify(std::uint32_t id) {
    CobId c;
    if (id > CanFrame::kMaxBaseId) {
        return c;
    }
    const std::uint32_t base = id & 0x780;  // the 4-bit function code
    const auto node = static_cast<std::uint8_t>(id & 0x7F);
    if (id == kNmtId) {
        c.function = Function::nmt;
        return c;
    }
    if (id == kSyncId) {
        c.function = Function::sync;
        return c;
    }
    if (id == kTimeId) {
        c.function = Function::time;
        return c;
    }
    if (node == 0) {
        return c;
    }
    c.node = node;
    switch (base) {
        case 0x080:
            c.function = Function::emcy;
            break;
        case 0x180:
        case 0x280:
        case 0x380:
        case 0x480:
            c.function = Function::tpdo;
            c.pdo = static_cast<int>((base - 0x180) / 0x100) + 1;
            break;
        case 0x200:
        case 0x300:
        case 0x400:
        case 0x500:
            c.function = Function::rpdo;
            c.pdo = static_cast<int>((base - 0x200) / 0x100) + 1;
            break;
        case 0x580:
            c.function = Function::sdo_response;
            break;
        case 0x600:
            c.function = Function::sdo_request;
            break;
        case 0x700:
            c.function = Function::heartbeat;
            break;
        default:
            c.node = 0;
            break;
    }
    return c;
}

std::string_view function_name(Function f) {
    switch (f) {
        case Function::nmt:
            return "nmt";
        case Function::sync:
            return "sync";
        case Function::emcy:
            return "emcy";
        case Function::time:
            return "time";
        case Function::tpdo:
            return "tpdo";
        case Function::rpdo:
            return "rpdo";
        case Function::sdo_response:
            return "sdo_response";
        case Function::sdo_request:
            return "sdo_request";
        case Function::heartbeat:
            return "heartbeat";
        case Function::other:
            return "other";
    }
    return "other";
}

}  // namespace vset::drivers::cia406
