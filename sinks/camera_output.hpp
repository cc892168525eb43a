// Tracking outputs: the fused, delay-compensated camera of every field re-published to other
// render engines, so this daemon can be the studio's tracking hub. One [[tracking_output]] table
// per destination:
//   type = "freed-udp"     FreeD D1 datagrams (sinks/freed_output.hpp)
//   type = "freed-serial"  FreeD D1 on a serial line (sinks/freed_output.hpp)
//   type = "opentrackio"   OpenTrackIO samples, multicast by default (sinks/opentrackio_output.hpp)
//   name = "..."           optional, defaults to the type; unique among the outputs
//
// The field loop calls publish() once per field. It never blocks and never allocates: the camera
// goes into a bounded lock-free queue and an eventfd wakes the output's writer thread, which
// encodes and sends. When the writer finds several fields queued it sends only the newest (a
// render engine wants the camera now, not a backlog), so a slow line or a stalled network costs
// fields, counted, never latency. Every field that is not sent is counted under its reason.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <boost/lockfree/spsc_queue.hpp>

#include "core/time.hpp"
#include "core/video_format.hpp"
#include "drivers/named_counters.hpp"
#include "tracking/camera.hpp"

namespace vset::config {
class Table;
}

namespace vset::sinks {

// What the field loop hands every output once per field.
struct PublishedCamera {
    std::int64_t field_index = 0;
    MonoInstant capture;                    // the instant the camera describes: the field's capture instant
    std::optional<TaiInstant> capture_tai;  // the same instant on TAI (PTP time); absent: mapped through
                                            // this host's CLOCK_TAI (drivers::tai_minus_monotonic_ns)
    tracking::CameraState camera;           // world pose, hfov (radians, > 0), focus_m (0: unknown)
    // The lens source's raw encoder counts (TrackingSample::zoom_raw / focus_raw) when the lens
    // source reports counts: a FreeD D1's zoom/focus fields, a CAN or Modbus encoder. Absent for
    // sources whose "raw" values are not counts (OpenTrackIO's normalised encoders, the grid).
    std::optional<double> zoom_raw;
    std::optional<double> focus_raw;
    bool predicted = false;  // the render ran ahead of the newest sample (counted as an event)
};

struct CameraOutputHealth {
    std::uint64_t published = 0;  // fields handed to publish()
    std::uint64_t sent = 0;       // fields sent whole (every datagram / byte handed to the kernel)
    // Fields not sent, by reason: "not running", "queue full", "superseded", "invalid camera",
    // "destination refused", "destination unreachable", "send buffer full", "send failed",
    // "no device", "device busy", "device lost", "write failed". Only reasons that occurred.
    std::map<std::string, std::uint64_t> dropped;
    // Not drops: "predicted", "position clamped", "raw lens", "static blocks", "device lost",
    // "reconnects". Only those that occurred.
    std::map<std::string, std::uint64_t> events;
    std::string state;  // "stopped", "running", "waiting for device"
    std::string error;  // why not running (the last device error), empty otherwise
};

class CameraOutput {
public:
    virtual ~CameraOutput() = default;
    virtual const std::string& name() const = 0;
    virtual const std::string& type() const = 0;
    // "OpenTrackIO JSON to 239.135.1.1:55555", for the start-up log.
    virtual std::string describe() const = 0;
    // Opens the transport and starts the writer thread; throws drivers::DeviceError naming the
    // destination. A missing serial device is not an error: it is waited for (state). Idempotent.
    virtual void start(const VideoFormat& format) = 0;
    // Stops the writer thread and closes; idempotent.
    virtual void stop() = 0;
    // Field loop thread only (single producer). Never blocks, never allocates.
    virtual void publish(const PublishedCamera& camera) = 0;
    virtual CameraOutputHealth health() const = 0;
};

// The half every output shares: the queue, the writer thread, the counters. A protocol supplies
// open/transmit/close, run on the writer thread except open (on start()'s caller). A final
// class must call stop() in its destructor: the writer thread calls its transmit().
class QueuedCameraOutput : public CameraOutput {
public:
    static constexpr std::size_t kQueueCapacity = 8;
    static constexpr int kIdleMs = 20;  // the writer looks at the stop flag (and calls idle()) this often

    ~QueuedCameraOutput() override;
    QueuedCameraOutput(const QueuedCameraOutput&) = delete;
    QueuedCameraOutput& operator=(const QueuedCameraOutput&) = delete;

    const std::string& name() const override { return name_; }
    const std::string& type() const override { return type_; }
    void start(const VideoFormat& format) override;
    void stop() override;
    void publish(const PublishedCamera& camera) override;
    CameraOutputHealth health() const override;

    enum class Drop : std::uint8_t {
        not_running,
        queue_full,
        superseded,
        invalid_camera,
        destination_refused,
        destination_unreachable,
        send_buffer_full,
        send_failed,
        no_device,
        device_busy,
        device_lost,
        write_failed,
    };
    enum class Event : std::uint8_t { predicted, position_clamped, raw_lens, static_blocks, device_lost, reconnects };

protected:
    QueuedCameraOutput(std::string name, std::string type);

    // On start(), before the writer thread exists: open the transport (throw DeviceError).
    virtual void open(const VideoFormat& format) = 0;
    // Writer thread: encode and send one field; count a drop (and return false) or return true.
    virtual bool transmit(const PublishedCamera& camera) = 0;
    // Writer thread, at least every kIdleMs: reopen a missing device, notice a vanished one.
    virtual void idle(MonoInstant now) { (void)now; }
    // After the writer thread ended.
    virtual void close() = 0;
    // Adds the transport's state and error (the base fills the counters).
    virtual void fill_health(CameraOutputHealth& h) const = 0;

    void drop(Drop reason) { drops_.add(reason); }
    void event(Event e, std::uint64_t n = 1) { events_.add(e, n); }
    // The drop reason for the errno of a failed UDP send.
    static Drop drop_for_send_errno(int e);

private:
    void run();

    std::string name_;
    std::string type_;
    int wake_fd_ = -1;  // eventfd
    boost::lockfree::spsc_queue<PublishedCamera> queue_{kQueueCapacity};
    std::thread thread_;
    std::atomic<bool> running_{false};
    std::atomic<bool> stop_requested_{false};
    std::atomic<std::uint64_t> published_{0};
    std::atomic<std::uint64_t> sent_{0};
    drivers::NamedCounters drops_{"not running",      "queue full",          "superseded",
                                  "invalid camera",   "destination refused", "destination unreachable",
                                  "send buffer full", "send failed",         "no device",
                                  "device busy",      "device lost",         "write failed"};
    drivers::NamedCounters events_{"predicted",     "position clamped", "raw lens",
                                   "static blocks", "device lost",      "reconnects"};
};

// True when every number of the camera is finite, the orientation is a unit quaternion (within
// 1e-6) and hfov is in (0, pi): what the wire encoders can represent faithfully.
bool publishable(const tracking::CameraState& c);

// One [[tracking_output]] type: its config name, a one-line description, and a factory that reads
// the rest of the table (finish() included) and builds the output unstarted.
struct CameraOutputType {
    const char* type;
    const char* description;
    std::unique_ptr<CameraOutput> (*make)(std::string name, config::Table& settings);
};
const std::vector<CameraOutputType>& camera_output_types();

// Builds an output from its [[tracking_output]] table; throws config::ConfigError at the offending
// key, before anything is opened.
std::unique_ptr<CameraOutput> make_camera_output(config::Table& settings);

}  // namespace vset::sinks
