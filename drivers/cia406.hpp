// CANopen (CiA 301) as an encoder head uses it, with the encoder profile CiA 406
// (shared/reference/protocols.md): network management, the cyclic position PDO, expedited SDO
// transfers for the few objects a master sets or reads, heartbeat / boot-up and emergency
// messages. Frames are drivers/can_frame.hpp; every multi-byte CANopen value is little-endian.
//
// COB-IDs of the predefined connection set (node id 1..127):
//   0x000 NMT (data: command, node; node 0 addresses every node)   0x080 SYNC
//   0x080 + node EMCY        0x180 / 0x280 / 0x380 / 0x480 + node TPDO1..4
//   0x200 / 0x300 / 0x400 / 0x500 + node RPDO1..4
//   0x580 + node SDO server -> client    0x600 + node SDO client -> server
//   0x700 + node heartbeat / boot-up (1 byte: NMT state, 0x00 boot-up)
// Encoders vary: the TPDO's COB-ID and the position's place in it are settings (PositionMapping),
// the defaults being TPDO1 = 0x180 + node with the position in bytes 0..3.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

#include "drivers/can_frame.hpp"

namespace vset::drivers::cia406 {

constexpr std::uint8_t kMaxNode = 127;

constexpr std::uint32_t kNmtId = 0x000;
constexpr std::uint32_t kSyncId = 0x080;
constexpr std::uint32_t kEmcyBase = 0x080;
constexpr std::uint32_t kTimeId = 0x100;
constexpr std::uint32_t kTpdo1Base = 0x180;
constexpr std::uint32_t kSdoServerBase = 0x580;  // responses, server (node) -> client
constexpr std::uint32_t kSdoClientBase = 0x600;  // requests, client (master) -> server
constexpr std::uint32_t kHeartbeatBase = 0x700;

// Objects of the encoder profile (CiA 406).
constexpr std::uint16_t kOperatingParameters = 0x6000;  // U16
constexpr std::uint16_t kUnitsPerRevolution = 0x6001;   // U32, measuring steps per revolution
constexpr std::uint16_t kTotalRange = 0x6002;           // U32, total measuring range in steps
constexpr std::uint16_t kPreset = 0x6003;               // U32
constexpr std::uint16_t kPositionValue = 0x6004;        // U32, PDO-mappable
constexpr std::uint16_t kSpeed = 0x6030;                // I16
constexpr std::uint16_t kCyclicTimer = 0x6200;          // U16, TPDO period in ms (0: off)

// ---- NMT ----
enum class NmtCommand : std::uint8_t {
    start = 0x01,
    stop = 0x02,
    enter_pre_operational = 0x80,
    reset_node = 0x81,
    reset_communication = 0x82,
};
// NMT command frame: COB-ID 0, data `command node` (node 0: all nodes).
CanFrame nmt(NmtCommand command, std::uint8_t node);
// "start", "stop", "enter pre-operational", "reset node", "reset communication", or empty.
std::string_view nmt_command_name(std::uint8_t command);

enum class NmtState : std::uint8_t { boot_up = 0x00, stopped = 0x04, operational = 0x05, pre_operational = 0x7F };
// Heartbeat (or boot-up, state boot_up) frame: COB-ID 0x700 + node, 1 byte.
CanFrame heartbeat(std::uint8_t node, NmtState state);
// "boot-up", "stopped", "operational", "pre-operational", or empty.
std::string_view nmt_state_name(std::uint8_t state);

CanFrame sync();  // COB-ID 0x080, no data

// ---- SDO (expedited transfers only: at most 4 bytes) ----
// Abort codes (CiA 301).
namespace abort_code {
constexpr std::uint32_t kTimeout = 0x05040000;
constexpr std::uint32_t kBadCommand = 0x05040001;
constexpr std::uint32_t kReadOnly = 0x06010002;
constexpr std::uint32_t kNoObject = 0x06020000;
constexpr std::uint32_t kLengthMismatch = 0x06070010;
constexpr std::uint32_t kNoSubindex = 0x06090011;
constexpr std::uint32_t kValueRange = 0x06090030;
}  // namespace abort_code

struct Sdo {
    enum class Kind : std::uint8_t {
        download_request,   // client: write `value` (`size` bytes, 1..4) to index/subindex
        upload_request,     // client: read index/subindex
        download_response,  // server: the write is done
        upload_response,    // server: `value`, `size` bytes (1..4; 4 when the server leaves it open)
        abort,              // either side: `abort_code`
        segmented,          // a segmented or block transfer (not used here; `value` = announced size)
        unknown,            // a command specifier this codec does not know
    };
    Kind kind = Kind::unknown;
    std::uint16_t index = 0;
    std::uint8_t subindex = 0;
    std::uint32_t value = 0;
    std::uint8_t size = 0;
    std::uint32_t abort_code = 0;
};

// Client -> server (COB-ID 0x600 + node).
CanFrame sdo_download(std::uint8_t node, std::uint16_t index, std::uint8_t subindex, std::uint32_t value,
                      std::uint8_t size);
CanFrame sdo_upload(std::uint8_t node, std::uint16_t index, std::uint8_t subindex);
// Server -> client (COB-ID 0x580 + node).
CanFrame sdo_download_response(std::uint8_t node, std::uint16_t index, std::uint8_t subindex);
CanFrame sdo_upload_response(std::uint8_t node, std::uint16_t index, std::uint8_t subindex, std::uint32_t value,
                             std::uint8_t size);
// An abort, from the server (`from_server`, COB-ID 0x580 + node) or the client (0x600 + node).
CanFrame sdo_abort(std::uint8_t node, bool from_server, std::uint16_t index, std::uint8_t subindex, std::uint32_t code);

// Decodes an SDO frame's 8 data bytes; `from_server` says which direction's command
// specifiers apply (COB-ID 0x580 + node: true). nullopt when the frame is not 8 data bytes.
std::optional<Sdo> decode_sdo(const CanFrame& frame, bool from_server);

// ---- EMCY ----
struct Emergency {
    std::uint16_t error_code = 0;  // 0x0000: error reset / no error
    std::uint8_t error_register = 0;
    std::array<std::uint8_t, 5> vendor{};
};
CanFrame emergency(std::uint8_t node, const Emergency& e);
// nullopt when the frame has fewer than 3 data bytes (the code and the register).
std::optional<Emergency> decode_emergency(const CanFrame& frame);

// ---- The position PDO ----
struct PositionMapping {
    std::uint8_t offset = 0;  // first data byte of the position
    std::uint8_t bytes = 4;   // 1..4, little-endian, unsigned
};
// The position, or nullopt when the frame is remote or too short for the mapping.
std::optional<std::uint32_t> decode_position(const CanFrame& frame, const PositionMapping& m);
// A TPDO carrying `position` (its low `m.bytes` bytes) at the mapping's offset; the frame is
// offset + bytes long.
CanFrame position_pdo(std::uint32_t cob_id, std::uint32_t position, const PositionMapping& m);

// ---- Classifying a base-format COB-ID by the predefined connection set ----
enum class Function : std::uint8_t { nmt, sync, emcy, time, tpdo, rpdo, sdo_response, sdo_request, heartbeat, other };
struct CobId {
    Function function = Function::other;
    std::uint8_t node = 0;  // 1..127 where the function has one
    int pdo = 0;            // 1..4 for tpdo / rpdo
};
CobId classify(std::uint32_t id);
// "nmt", "sync", "emcy", "time", "tpdo", "rpdo", "sdo_response", "sdo_request", "heartbeat", "other".
std::string_view function_name(Function f);

}  // namespace vset::drivers::cia406
