// Ascension Flock of Birds over RS-232: a magnetic tracker whose sensor ("bird") sits on the
// camera (shared/reference/protocols.md; the byte codec is drivers/flock_of_birds.hpp).
//
// Config ([[source]] table):
//   type = "flock-of-birds", name = "..."   (read by the caller)
//   device = "/dev/ttyUSB0"      required; a /dev/serial/by-id link survives re-plugging best
//   baud = 38400                 9600, 19200, 38400, 57600, 115200 or 230400 (the Flock's switches)
//   parity = "none"              "none", "odd" or "even"; the Flock talks 8N1 (or 8N2)
//   data_bits = 8, stop_bits = 1
//   mode = "stream"              "stream": '@' on every open (and 'B', which ends the stream, on
//                                stop()); "poll": a 'B' point request every poll_interval_ms
//   poll_interval_ms = 10        1..1000, poll mode only
//   record = "position-angles"   "position-angles" ('Y') or "position-quaternion" (']'): the
//                                record format, sent to every bird on every open
//   quaternion_sense = "sensor-to-transmitter"   position-quaternion only: what the four numbers
//                                rotate. "transmitter-to-sensor" takes the conjugate (some Flocks
//                                and drivers, e.g. VRPN's invertQuaternion, use that sense)
//   scaling = "standard"         "standard" (36 inch full scale, the standard transmitter) or
//                                "extended" (144 inch, the extended-range transmitter)
//   birds = []                   group mode: the bus addresses (1..14) of the birds that report,
//                                e.g. [1, 2, 3]; the Flock then sends every bird's record, each
//                                followed by its address byte. Empty: one bird, group mode off.
//   camera_bird = 0              group mode: the address of the bird on the camera (required,
//                                one of birds); the other birds' records are counted ("other
//                                birds") and ignored
//   reconfigure_after_ms = 1000  100..60000: no record for this long while the device is open
//                                (a Flock that was power-cycled behind its USB adapter forgets
//                                everything) -> the setup commands are sent again ("reconfigured")
//   latency_ms, sample_rate, [source.mount]: drivers/source_settings.hpp. The Flock measures at
//                                about 103.3 Hz on its own crystal, not the studio reference:
//                                leave sample_rate off. [source.mount] places the transmitter in
//                                the studio and the camera on the sensor (below)
//
// On every open the source sends (shared/reference/protocols.md):
//   one bird:    'Y' or ']', then 'P' 35 0 (group mode off), then '@' in stream mode
//   group mode:  for each bird 0xF0+address and 'Y' or ']', then 'P' 35 1, then '@' in stream mode
// The hemisphere and every other setting stay as set on the unit (the Flock's default hemisphere
// is forward, X >= 0: keep the sensor in front of the transmitter, or set it on the unit).
//
// Axes. The Flock reports the sensor in its transmitter's frame: X forward, Y right, Z down
// (right-handed), inches; azimuth turns about Z (positive: X towards Y, i.e. to the right seen
// from above), elevation about Y (positive: nose up), roll about X (positive: right side down),
// applied as R = Rz(azimuth) Ry(elevation) Rx(roll); at zero angles the sensor's axes are the
// transmitter's. vset's frames are X right, Y forward, Z up (tracking/camera.hpp). The same
// change of axes C maps both the transmitter frame and the sensor frame:
//   C = [[0,1,0],[1,0,0],[0,0,-1]]  (det +1: a half turn about (1,1,0)/sqrt 2)
//   position (metres)  p = C p_flock * 0.0254 = (y, x, -z) * 0.0254
//   orientation        R = C R_flock C = Rz(-azimuth) Rx(elevation) Ry(roll)
//                        = orientation_from_ptr(pan = azimuth, tilt = elevation, roll = roll)
//   quaternion         q = (w, C (x, y, z)) = (w, y, x, -z)   (C is a proper rotation)
// So the device report is the sensor's pose in the transmitter frame in vset axes; [source.mount]
// then puts the transmitter in the studio (base) and the camera on the sensor (camera_position,
// camera_rotation_deg in the sensor's x right, y forward, z up), applied by the SamplePublisher.
//
// The byte stream is framed by the phasing bit (flock::RecordScanner). Rejections counted by
// reason: "discarded bytes" (every byte outside a complete record: garbage, a record that lost
// its phasing bit, the bytes of a record cut short), "phasing errors" (a record cut short by the
// next phasing bit: a truncated record or a stray high bit), "truncated records" (a record cut off
// because the device went away), "wrong address" (group mode: an address byte that is not one of
// birds), "bad quaternion" (|q| more than 0.01 from 1). Events: "other birds", "reconfigured".
// A record is stamped with CLOCK_MONOTONIC right after the read() that completed it. The
// protocol has no checksum: a record cut short and followed by bytes without the phasing bit
// (line noise, a record that lost its phasing bit) can complete into one wrong record, which only
// the group-mode address and the quaternion norm can catch.
//
// The device may be missing or vanish and return: drivers/serial_link.hpp.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "drivers/flock_of_birds.hpp"
#include "drivers/named_counters.hpp"
#include "drivers/sample_publisher.hpp"
#include "drivers/serial_link.hpp"
#include "drivers/serial_port.hpp"
#include "drivers/source.hpp"
#include "drivers/source_settings.hpp"
#include "tracking/camera.hpp"
#include "tracking/mount.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

enum class FlockMode : std::uint8_t { stream, poll };
enum class QuaternionSense : std::uint8_t { sensor_to_transmitter, transmitter_to_sensor };

struct FlockSettings {
    SerialSettings port = default_port();  // path required; 38400 8N1 by default
    FlockMode mode = FlockMode::stream;
    Duration poll_interval = Duration::from_ms(10.0);
    flock::RecordFormat format = flock::RecordFormat::position_angles;
    QuaternionSense quaternion_sense = QuaternionSense::sensor_to_transmitter;
    flock::PositionScale scale = flock::PositionScale::standard;
    std::vector<std::uint8_t> birds;  // empty: one bird, no group mode
    std::uint8_t camera_bird = 0;     // group mode only
    Duration reconfigure_after = Duration::from_ms(1000.0);
    SourceTiming timing;
    tracking::MountTransform mount;

    bool group_mode() const { return !birds.empty(); }
    std::size_t record_bytes() const { return flock::record_bytes(format, group_mode()); }
    static SerialSettings default_port();
};

// Reads the settings from a [[source]] table (and its [source.mount]) and calls finish(); throws
// config::ConfigError at the offending key.
FlockSettings flock_settings_from(config::Table& t);

// What the source sends on every open (and on a reconfigure), as documented above.
std::vector<std::uint8_t> flock_setup_commands(const FlockSettings& s);

// The Flock's transmitter frame to vset axes (see the header comment).
glm::dvec3 position_from_flock(double x_in, double y_in, double z_in);
glm::dquat orientation_from_flock_angles(double azimuth_deg, double elevation_deg, double roll_deg);
glm::dquat orientation_from_flock_quaternion(double w, double x, double y, double z, QuaternionSense sense);
// The sensor's pose in the transmitter frame, in vset axes and metres (the device report).
tracking::Pose pose_from_record(const flock::Record& r, QuaternionSense sense);

class FlockSource final : public TrackingSource, private SerialProtocol {
public:
    FlockSource(std::string name, FlockSettings settings);
    ~FlockSource() override;
    FlockSource(const FlockSource&) = delete;
    FlockSource& operator=(const FlockSource&) = delete;

    const std::string& name() const override { return name_; }
    // Tries the device once (non-blocking) and starts the I/O thread. Does not throw when the
    // device is missing: the state is then "waiting for device". No-op if running.
    void start() override;
    void stop() override;
    void drain(std::vector<tracking::TrackingSample>& out) override;  // one consumer thread only
    SourceHealth health() const override;

    std::string device_error() const { return link_.device_error(); }
    const FlockSettings& settings() const { return settings_; }

    enum class Reason : std::uint8_t { discarded, phasing, truncated, wrong_address, bad_quaternion };
    enum class Event : std::uint8_t { other_birds, reconfigured };

private:
    void on_open(SerialLink& link) override;
    void on_bytes(std::span<const std::uint8_t> bytes, MonoInstant read_time) override;
    std::optional<MonoInstant> on_idle(SerialLink& link, MonoInstant now) override;
    void on_close(SerialLink& link) override;
    void send_setup(SerialLink& link, MonoInstant now);
    void on_record(std::span<const std::uint8_t> bytes, MonoInstant read_time);

    std::string name_;
    FlockSettings settings_;
    SamplePublisher publisher_;
    flock::RecordScanner scanner_;  // I/O thread only
    MonoInstant next_poll_;         // I/O thread only
    MonoInstant last_record_;       // I/O thread only: newest record, or the last setup
    std::atomic<std::uint64_t> frames_received_{0};
    NamedCounters rejected_{"discarded bytes", "phasing errors", "truncated records", "wrong address",
                            "bad quaternion"};
    NamedCounters events_{"other birds", "reconfigured"};
    SerialLink link_;  // last: its thread calls the members above
};

// The registry's factory for type "flock-of-birds".
std::unique_ptr<TrackingSource> make_flock_of_birds(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
