// Modbus encoder heads: the register map (which registers hold which axis, and how their counts
// become degrees, metres or raw lens counts), and the Modbus frames themselves (RTU with its
// CRC-16, TCP's MBAP header). Pure: no I/O, no clocks, so it is tested by hand-computed vectors
// and fuzzed; drivers/modbus_source.hpp polls a device through libmodbus with it, the simulated
// device (sim/modbus_device.hpp) encodes the ground truth through it, vset-decode prints captures
// with it.
//
// Register map config: one sub-table per axis the device reports, in the [[source]] table (or in
// [[sim.modbus]]); at least one axis. Axes: pan, tilt, roll (angles), height, x, y (linear: height
// is the camera's Z, x and y a track dolly's position), zoom, focus (raw lens counts):
//   [source.pan]
//   address = 0                 required, 0..65535: the register's PDU address, counted from 0
//                               (register 40001 in the old 1-based "4xxxx" notation is 0)
//   function = "holding"        "holding" (read with function 3) or "input" (function 4)
//   bits = 16                   16 (one register) or 32 (two consecutive registers)
//   word_order = "high-first"   32 bits only: "high-first" (the first register holds the high
//                               16 bits, Modbus's own big-endian order) or "low-first"
//   signed = false              two's complement when true
//   counts_per_rev = 65536      angles, required: encoder counts per revolution (> 0; fractional
//                               for a geared head)
//   counts_per_metre = 10000    height, x, y, required: encoder counts per metre (> 0)
//   wrap = true                 angles: the angle is taken modulo one revolution and mapped to
//                               (-180, 180] degrees (single-turn encoders, and multi-turn ones
//                               whose total range is a whole number of revolutions, wrap at
//                               that range without a jump); false: counts / counts_per_rev
//                               turns, unbounded
//   offset_deg = 0.0            angles: added after scaling (the angle at encoder count 0),
//   offset_m = 0.0              linear axes: the same in metres,
//   offset_counts = 0.0         zoom, focus: the same in counts
//   direction = 1               1 or -1: -1 when the encoder counts the other way
// An axis value is therefore   direction * counts / counts_per_unit + offset   (angles: then
// wrapped). Two axes may not share a register.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace vset::config {
class Table;
}

namespace vset::drivers::modbus {

enum class Axis : std::uint8_t { pan, tilt, roll, height, x, y, zoom, focus };
constexpr std::size_t kAxisCount = 8;
constexpr std::array<Axis, kAxisCount> kAllAxes = {Axis::pan, Axis::tilt, Axis::roll, Axis::height,
                                                   Axis::x,   Axis::y,    Axis::zoom, Axis::focus};

enum class AxisKind : std::uint8_t { angle, linear, raw };

std::string_view axis_name(Axis a);  // "pan", ..., the config sub-table's name
AxisKind axis_kind(Axis a);
// The physical unit's name in output: "deg", "m", "" (raw counts).
std::string_view axis_unit(Axis a);

enum class Function : std::uint8_t { holding = 3, input = 4 };
enum class WordOrder : std::uint8_t { high_first, low_first };

// The largest number of registers one read request may ask for (Modbus application protocol).
constexpr int kMaxReadRegisters = 125;

struct AxisMap {
    Axis axis = Axis::pan;
    Function function = Function::holding;
    std::uint16_t address = 0;
    int bits = 16;  // 16 or 32
    WordOrder word_order = WordOrder::high_first;
    bool is_signed = false;
    double counts_per_unit = 1.0;  // per revolution, per metre, or 1 (raw)
    bool wrap = true;              // angles only
    double offset = 0.0;           // degrees, metres or counts
    int direction = 1;             // +1 or -1

    int words() const { return bits / 16; }
    // Smallest and largest count the register(s) can hold.
    std::int64_t min_count() const;
    std::int64_t max_count() const;
};

// One read request of a poll: `count` registers from `address` with `function`.
struct Block {
    Function function = Function::holding;
    std::uint16_t address = 0;
    std::uint16_t count = 0;
    bool operator==(const Block&) const = default;
};

struct RegisterMap {
    std::vector<AxisMap> axes;  // the mapped axes, in kAllAxes order
    std::vector<Block> blocks;  // the requests one poll makes, holding before input, by address

    const AxisMap* find(Axis a) const;
    bool has(Axis a) const { return find(a) != nullptr; }
};

// The requests that read every mapped register: per function, axes sorted by address are merged
// into one block while the next one starts at most `max_gap` registers after the block's end and
// the block stays within kMaxReadRegisters. Overlapping axes are not checked here.
std::vector<Block> plan_blocks(const std::vector<AxisMap>& axes, int max_gap);

// Reads the axis sub-tables (and finishes each) from a [[source]] or [[sim.modbus]] table, and
// plans the blocks with `max_gap`. Throws config::ConfigError at the offending key: no axis,
// a missing scale, a 32-bit value at 65535, two axes sharing a register, ...
RegisterMap register_map_from(config::Table& t, int max_gap);

// The count in an axis's register(s): words[0..words()) as read, in register order.
std::int64_t counts_from_words(const AxisMap& m, std::span<const std::uint16_t> words);
// The axis value (degrees, metres, counts) for a count.
double value_from_counts(const AxisMap& m, std::int64_t counts);
// The inverse, for the simulated device: the nearest count for a value, reduced into one
// revolution for wrapping angles ([0, counts_per_rev) unsigned, about 0 signed) and saturated to
// the register's range (`*saturated` set when it had to be).
std::int64_t counts_from_value(const AxisMap& m, double value, bool* saturated = nullptr);
// The register words for a count (two's complement for negatives), in register order.
void words_from_counts(const AxisMap& m, std::int64_t counts, std::span<std::uint16_t> out);

// Axis values decoded from a poll (or from one response in a capture).
struct AxisValues {
    std::array<double, kAxisCount> value{};
    std::array<bool, kAxisCount> present{};

    bool has(Axis a) const { return present[static_cast<std::size_t>(a)]; }
    double get(Axis a) const { return value[static_cast<std::size_t>(a)]; }
    void set(Axis a, double v) {
        value[static_cast<std::size_t>(a)] = v;
        present[static_cast<std::size_t>(a)] = true;
    }
};

// Decodes every axis of `map` read with `function` whose registers all lie in `registers`
// (register i is at address start + i); returns how many it decoded.
std::size_t decode_axes(const RegisterMap& map, Function function, std::uint16_t start,
                        std::span<const std::uint16_t> registers, AxisValues& out);

// ---------------------------------------------------------------------------------------------
// Frames. A PDU is function code + data; RTU puts slave address in front and CRC-16 behind (low
// byte first), TCP puts the 7-byte MBAP header in front (transaction, protocol 0, length, unit).

namespace fc {
constexpr std::uint8_t kReadCoils = 1;
constexpr std::uint8_t kReadDiscreteInputs = 2;
constexpr std::uint8_t kReadHolding = 3;
constexpr std::uint8_t kReadInput = 4;
constexpr std::uint8_t kWriteCoil = 5;
constexpr std::uint8_t kWriteRegister = 6;
constexpr std::uint8_t kWriteCoils = 15;
constexpr std::uint8_t kWriteRegisters = 16;
constexpr std::uint8_t kExceptionBit = 0x80;
}  // namespace fc

// Modbus's CRC-16 (polynomial 0xA001 reflected, initial 0xFFFF); on the wire low byte first.
std::uint16_t crc16(std::span<const std::uint8_t> bytes);
// True when the last two bytes are the CRC of the ones before (at least 4 bytes).
bool crc_ok(std::span<const std::uint8_t> frame);
// Appends the CRC of `frame` to it.
void append_crc(std::vector<std::uint8_t>& frame);
// "illegal function", "illegal data address", ... for exception codes 1..11; "" otherwise.
std::string_view exception_name(std::uint8_t code);

enum class FrameKind : std::uint8_t { request, response, exception };

// One frame: the function codes 1..6, 15, 16 and exception responses are understood.
struct Frame {
    FrameKind kind = FrameKind::request;
    std::uint8_t slave = 0;     // RTU slave address or TCP unit id
    std::uint8_t function = 0;  // without the exception bit
    std::uint16_t address = 0;  // requests (and write responses): the first register/coil
    std::uint16_t count = 0;    // read requests and multiple writes: how many; single writes: the value
    std::uint8_t exception_code = 0;
    std::span<const std::uint8_t> data;  // read responses: the data bytes after the byte count
    std::size_t length = 0;              // whole frame, RTU CRC included

    // A read response's data as registers (FC 3, 4), big-endian pairs.
    std::vector<std::uint16_t> registers() const;
};

// What a stream decoder knows about the exchange so far: the last read request, so that a
// response to it is preferred when two framings are both possible.
struct PendingRequest {
    std::uint8_t slave = 0;
    std::uint8_t function = 0;
    std::uint16_t address = 0;
    std::uint16_t count = 0;
};

enum class ScanStatus : std::uint8_t {
    frame,      // a frame with a good CRC starts here
    need_more,  // a frame may start here, but not all of its candidate bytes are in yet
    no_frame,   // no frame starts here: skip one byte
};

struct ScanResult {
    ScanStatus status = ScanStatus::no_frame;
    Frame frame;
    // no_frame: the length of the longest candidate that fitted but failed its CRC (0: none, or
    // the bytes cannot start a frame); need_more: the longest candidate length.
    std::size_t candidate = 0;
};

// Which frames a scanner accepts: a server reads requests only; a capture holds both.
enum class Direction : std::uint8_t { requests, responses, both };

// Tries to read one RTU frame at the start of `bytes`: each framing the slave address (0..247)
// and function code allow (a read request is 8 bytes, its response 5 + byte count, an exception
// 5, ...) is checked against its CRC-16. `at_end`: no more bytes will come (need_more becomes
// no_frame). A response to `pending` is tried first.
ScanResult scan_rtu(std::span<const std::uint8_t> bytes, Direction direction, const PendingRequest* pending,
                    bool at_end);

// Reads an RTU read-holding/input response's registers for a request; nullopt when `frame` is no
// such response or does not answer `request` (slave, function, count).
std::optional<std::vector<std::uint16_t>> response_registers(const Frame& frame, const PendingRequest& request);

// An RTU read request (function 3 or 4) with its CRC.
std::vector<std::uint8_t> rtu_read_request(std::uint8_t slave, Function function, std::uint16_t address,
                                           std::uint16_t count);

// The MBAP header of one Modbus TCP ADU.
struct Mbap {
    std::uint16_t transaction = 0;
    std::uint16_t protocol = 0;
    std::uint16_t length = 0;  // unit id + PDU
    std::uint8_t unit = 0;
};

enum class TcpReject : std::uint8_t { none, too_short, wrong_length, bad_protocol, bad_pdu };
std::string_view tcp_reject_reason(TcpReject r);  // "too short", "wrong length", ...

struct TcpResult {
    TcpReject reject = TcpReject::none;
    Mbap header;
    Frame frame;  // kind and fields as for RTU; length is the whole ADU
};

// Parses one whole ADU (one datagram record of a capture): header, protocol id 0, a length field
// that matches, and a PDU of one of the understood forms (`direction` as for scan_rtu; a read
// request's PDU is 5 bytes, its response's 2 + byte count).
TcpResult parse_tcp_adu(std::span<const std::uint8_t> adu, Direction direction);

}  // namespace vset::drivers::modbus
