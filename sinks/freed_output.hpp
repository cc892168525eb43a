// FreeD D1 out (shared/reference/protocols.md): the fused camera as a FreeD head would send it.
//
// Config ([[tracking_output]] table), both transports:
//   camera_id = 1              0..255, the D1 camera byte
//   profile = "generic"        how zoom, focus and spare are written: generic, sony, panasonic,
//                              z-cam, stype (or ncam), signed (drivers/freed_profile.hpp)
//   raw_lens = true            when the field carries the lens source's raw encoder counts, send
//                              them unchanged: render engines calibrate their lens files against
//                              the counts of the real lens, so passing them through keeps their
//                              calibration. false (or no counts): zoom from the fused hfov.
//   [tracking_output.lens]     zoom = [...], hfov_deg = [...]: the hfov -> zoom mapping (the same
//                              table a [source.lens] reads, used backwards); absent: the profile's
//                              default (its zoom range linear over 60..5 degrees), or for z-cam
//                              the focal length (mm x100) from hfov and sensor_width_mm, exact
//   sensor_width_mm = 23.76    z-cam without a lens table
//   focus_counts = 0           the focus field when no raw focus is known (non-z-cam; z-cam sends
//                              the focus distance, mm x10)
// The spare field carries the field index mod 65536 (generic, stype, signed), or the profile's
// 4-bit counter (field index mod 16; sony, z-cam) with iris 0 (unknown).
//
// Angles: pan/tilt/roll from tracking::ptr_from_orientation (intrinsic Z-X-Y, FreeD's own
// convention), 1/32768 degree on the wire. At tilt +-90 degrees pan and roll are not separable:
// roll is sent as 0 and pan carries the combined turn, which composes back to the same
// orientation, so the packet is finite and valid and a receiver gets the right view. Positions
// are millimetres (1/64 mm on the wire, +-131 m); a position beyond that is saturated and counted
// ("position clamped").
//
// freed-udp:
//   address = "192.168.10.20"  required: IPv4 unicast, or a multicast group
//   port = 40000               1..65535 (generic; Panasonic 1111, Sony 52380, stYpe/Ncam 6301)
//   local_address = "..."      optional: send from this address
//   interface = "eth0", multicast_ttl = 1, multicast_loopback = true   multicast only
// The socket is connected, so an engine that is not listening shows up as "destination refused"
// drops instead of silence.
//
// freed-serial:
//   device = "/dev/ttyUSB0"    required; baud = 38400, parity = "odd", data_bits = 8, stop_bits = 1
// A missing or vanished device is waited for (reopened every 500 ms); fields meanwhile count as
// "no device". A line slower than the field rate (29 bytes of 11 bits: 120 fields/s at 38400
// baud, 30 at 9600) costs fields, never latency: a full output buffer drops the field
// ("device busy"); a frame is never torn unless the line stalls mid-frame for 100 ms.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>

#include "drivers/freed.hpp"
#include "drivers/freed_profile.hpp"
#include "drivers/serial_port.hpp"
#include "drivers/udp_socket.hpp"
#include "sinks/camera_output.hpp"
#include "tracking/lens.hpp"

namespace vset::config {
class Table;
}

namespace vset::sinks {

struct FreedOutputSettings {
    std::uint8_t camera_id = 1;
    drivers::FreedProfile profile = drivers::FreedProfile::generic;
    tracking::LensTable lens = drivers::default_lens_for(drivers::FreedProfile::generic);  // empty for z-cam
    double sensor_width_mm = 23.76;
    bool raw_lens = true;
    std::uint32_t focus_counts = 0;
};

struct FreedEncoded {
    drivers::freed::D1 message;
    bool position_clamped = false;  // a coordinate beyond the 24-bit range (+-131 m)
    bool raw_lens = false;          // zoom or focus came from the lens source's raw counts
};

// The D1 for one field (pure).
FreedEncoded freed_d1_for(const PublishedCamera& c, const FreedOutputSettings& s);

// Reads the keys every FreeD output has (and finishes [tracking_output.lens]).
FreedOutputSettings freed_output_settings_from(config::Table& t);

// The UDP options of a [[tracking_output]]: address (required unless `default_address` is given),
// port, local_address, interface, multicast_ttl, multicast_loopback.
drivers::UdpSenderOptions udp_output_options_from(config::Table& t, const std::string& default_address,
                                                  std::uint16_t default_port);

class FreedUdpOutput final : public QueuedCameraOutput {
public:
    FreedUdpOutput(std::string name, FreedOutputSettings settings, drivers::UdpSenderOptions udp);
    ~FreedUdpOutput() override;
    std::string describe() const override;
    const FreedOutputSettings& settings() const { return settings_; }

private:
    void open(const VideoFormat& format) override;
    bool transmit(const PublishedCamera& camera) override;
    void close() override;
    void fill_health(CameraOutputHealth& h) const override;

    FreedOutputSettings settings_;
    drivers::UdpSenderOptions udp_;
    std::unique_ptr<drivers::UdpSender> tx_;
};

class FreedSerialOutput final : public QueuedCameraOutput {
public:
    static constexpr int kRetryMs = 500;         // re-open interval while the device is missing
    static constexpr int kStallTimeoutMs = 100;  // how long a frame begun may wait for the line

    FreedSerialOutput(std::string name, FreedOutputSettings settings, drivers::SerialSettings port);
    ~FreedSerialOutput() override;
    std::string describe() const override;
    const FreedOutputSettings& settings() const { return settings_; }

private:
    void open(const VideoFormat& format) override;
    bool transmit(const PublishedCamera& camera) override;
    void idle(MonoInstant now) override;
    void close() override;
    void fill_health(CameraOutputHealth& h) const override;

    bool try_open();
    void lose_device(const std::string& why);

    FreedOutputSettings settings_;
    drivers::SerialSettings port_settings_;
    std::unique_ptr<drivers::SerialPort> port_;  // the writer thread's once started
    MonoInstant retry_at_;
    bool opened_once_ = false;
    std::atomic<bool> device_open_{false};
    mutable std::mutex error_mutex_;
    std::string error_;
};

std::unique_ptr<CameraOutput> make_freed_udp_output(std::string name, config::Table& settings);
std::unique_ptr<CameraOutput> make_freed_serial_output(std::string name, config::Table& settings);

}  // namespace vset::sinks
