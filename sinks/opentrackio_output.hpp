// OpenTrackIO out (SMPTE RIS OSVP 1.0; shared/reference/protocols.md): the fused camera as an
// OpenTrackIO tracker would send it, one sample per field.
//
// Config ([[tracking_output]] table, type = "opentrackio"):
//   source_number = 1          1..200: the payload's sourceNumber, and the recommended multicast
//                              group 239.135.1.<source_number>
//   address = "..."            optional: another destination (unicast, or another group);
//                              absent: 239.135.1.<source_number>
//   port = 55555
//   interface = "eth0", multicast_ttl = 1, multicast_loopback = true   multicast only
//   local_address = "..."      optional: send from this address
//   encoding = "json"          "json" or "cbor"
//   sensor_width_mm = 9.59, sensor_height_mm = 5.39   the camera's active sensor (2/3" 16:9 by
//                              default), sent in the static block; the focal length is
//                              width / (2 tan(hfov / 2)), so a receiver recovers hfov exactly
//   static_interval_s = 2.0    the static block rides on the first sample and then this often
//   max_segment_bytes = 1400   payload bytes per datagram (64..32767); larger payloads are split
//
// The sample: one transform "Camera" (the world pose: metres; pan/tilt/roll degrees from
// tracking::ptr_from_orientation, roll 0 at tilt +-90, see sinks/freed_output.hpp);
// lens.pinholeFocalLength (mm) and lens.focusDistance (m, when known);
// timing: mode "internal", sampleRate = the field rate, sampleTimestamp = the field's capture
// instant on TAI (PTP time), sequenceNumber = the field index (mod 2^32; the header's sequence is
// the field index mod 2^16); the static block has the sensor size, the raster's resolution and
// make/model "vset"/"vsetd". No timecode: vset has no timecode reference yet.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "drivers/opentrackio.hpp"
#include "drivers/udp_socket.hpp"
#include "sinks/camera_output.hpp"

namespace vset::config {
class Table;
}

namespace vset::sinks {

struct OpenTrackioOutputSettings {
    std::uint32_t source_number = 1;
    drivers::opentrackio::Encoding encoding = drivers::opentrackio::Encoding::json;
    double sensor_width_mm = 9.59;
    double sensor_height_mm = 5.39;
    double static_interval_s = 2.0;
    std::size_t max_segment_bytes = 1400;
};

// The sample for one field (pure). `tai_ns` is the capture instant on TAI; the static block is
// added when `with_static`, with the raster `width` x `height`.
drivers::opentrackio::Sample opentrackio_sample_for(const PublishedCamera& c, const OpenTrackioOutputSettings& s,
                                                    std::int64_t tai_ns, Rational field_rate, bool with_static,
                                                    int width, int height);

class OpenTrackioOutput final : public QueuedCameraOutput {
public:
    OpenTrackioOutput(std::string name, OpenTrackioOutputSettings settings, drivers::UdpSenderOptions udp);
    ~OpenTrackioOutput() override;
    std::string describe() const override;
    const OpenTrackioOutputSettings& settings() const { return settings_; }
    const drivers::UdpSenderOptions& destination() const { return udp_; }

private:
    void open(const VideoFormat& format) override;
    bool transmit(const PublishedCamera& camera) override;
    void close() override;
    void fill_health(CameraOutputHealth& h) const override;

    OpenTrackioOutputSettings settings_;
    drivers::UdpSenderOptions udp_;
    std::unique_ptr<drivers::UdpSender> tx_;
    // Writer thread only:
    VideoFormat format_;
    std::optional<MonoInstant> last_static_;
};

std::unique_ptr<CameraOutput> make_opentrackio_output(std::string name, config::Table& settings);

}  // namespace vset::sinks
