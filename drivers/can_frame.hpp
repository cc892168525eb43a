// A classic CAN 2.0 frame as both CAN transports (SocketCAN, slcan serial adapters) and the
// CANopen codec (drivers/cia406.hpp) see it: an 11-bit (base) or 29-bit (extended) identifier,
// a data or remote frame, 0..8 data bytes. CAN FD is not used by CiA 406 encoders.
#pragma once

#include <array>
#include <cstdint>
#include <span>

namespace vset::drivers {

struct CanFrame {
    static constexpr std::uint32_t kMaxBaseId = 0x7FF;
    static constexpr std::uint32_t kMaxExtendedId = 0x1FFFFFFF;
    static constexpr std::uint8_t kMaxLength = 8;

    std::uint32_t id = 0;     // 0..0x7FF, or 0..0x1FFFFFFF when extended
    bool extended = false;    // 29-bit identifier
    bool remote = false;      // remote transmission request: `length` is the requested length, no data
    std::uint8_t length = 0;  // the DLC, 0..8
    std::array<std::uint8_t, kMaxLength> data{};  // bytes past `length` are zero

    std::span<const std::uint8_t> payload() const { return {data.data(), remote ? 0u : length}; }
    bool valid() const { return length <= kMaxLength && id <= (extended ? kMaxExtendedId : kMaxBaseId); }
    bool operator==(const CanFrame&) const = default;

    // A base-format data frame with the given bytes (at most 8 are used).
    static CanFrame base(std::uint32_t id, std::span<const std::uint8_t> bytes) {
        CanFrame f;
        f.id = id;
        f.length = static_cast<std::uint8_t>(bytes.size() < kMaxLength ? bytes.size() : kMaxLength);
        for (std::size_t i = 0; i < f.length; ++i) {
            f.data[i] = bytes[i];
        }
        return f;
    }
};

}  // namespace vset::drivers
