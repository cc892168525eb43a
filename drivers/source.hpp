// The one small interface every tracking driver implements, and the table of drivers by name.
//
// A source owns its transport and an I/O thread. The field loop only ever calls drain() and
// health(), which never block: samples cross from the I/O thread through a bounded lock-free
// queue whose overflow is counted.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "tracking/fusion.hpp"
#include "tracking/sample.hpp"

namespace vset::config {
class Table;
}

namespace vset::drivers {

// A device that cannot be opened or used: the message names the device and what went wrong.
struct DeviceError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

struct SourceHealth {
    std::uint64_t frames_received = 0;  // datagrams / frames read from the transport
    std::uint64_t samples_accepted = 0;
    std::uint64_t queue_overflows = 0;              // samples lost because the field loop fell behind
    std::map<std::string, std::uint64_t> rejected;  // reason -> count ("bad checksum", "wrong length", ...)
    // Events that are not rejections but a studio engineer wants to see ("lens clamped",
    // "timestamp relocks", "late arrivals"); only those that occurred.
    std::map<std::string, std::uint64_t> events;
    MonoInstant last_sample;  // receive time of the newest accepted sample (0: none)
    std::string state;        // "running", "waiting for device", ...
};

class TrackingSource {
public:
    virtual ~TrackingSource() = default;
    virtual const std::string& name() const = 0;
    // Opens the transport and starts the I/O thread; throws DeviceError naming the device.
    virtual void start() = 0;
    // Stops the thread and closes the transport; idempotent.
    virtual void stop() = 0;
    // Appends every sample that arrived since the last call; never blocks. `out` keeps its
    // capacity between calls so the field loop does not allocate.
    virtual void drain(std::vector<tracking::TrackingSample>& out) = 0;
    virtual SourceHealth health() const = 0;
};

// A driver: the name used in the config (`type = "freed-udp"`), a one-line description, and a
// factory that reads the source's own config table (throwing config::ConfigError on bad
// settings, before anything is opened) and builds the source unstarted.
// `observes` and `drifting` are the fusion defaults for the device kind (a source's
// [source.fusion] table overrides them): which camera axes its samples really measure.
struct DriverInfo {
    std::string type;
    std::string description;
    std::function<std::unique_ptr<TrackingSource>(const std::string& name, config::Table& settings)> make;
    tracking::AxisMask observes = tracking::kAllAxes;
    bool drifting = false;
};

// The table of drivers compiled into this build.
const std::vector<DriverInfo>& drivers();
const DriverInfo* find_driver(const std::string& type);

}  // namespace vset::drivers
