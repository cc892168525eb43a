// The one small interface every simulated device implements, and the table of device kinds by
// the name used in the config ([[sim.freed]], [[sim.flock]], ...). Every device is fed by the same
// ground-truth CameraScript and speaks its real bytes over its real transport.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "sim/camera_script.hpp"

namespace vset::config {
class Table;
}

namespace vset::sim {

class SimulatedDevice {
public:
    virtual ~SimulatedDevice() = default;
    // Starts the device's thread; throws std::runtime_error naming the device on failure.
    virtual void start() = 0;
    virtual void stop() = 0;  // idempotent
    // One line for logs: what it is and where it speaks ("FreeD D1 to 127.0.0.1:40000 at 59.94/s").
    virtual std::string describe() const = 0;
    // One line for the end-of-run summary: what it sent and the faults it injected.
    virtual std::string summary() const = 0;
};

struct SimDeviceInfo {
    std::string kind;  // [[sim.<kind>]]
    std::string description;
    // Reads the device's table (throwing config::ConfigError at the offending key, finish()ed)
    // and builds it unstarted; may open its transport (a pty, a socket) and throw
    // std::runtime_error.
    std::function<std::unique_ptr<SimulatedDevice>(const CameraScript& script, config::Table& settings)> make;
};

const std::vector<SimDeviceInfo>& sim_devices();
const SimDeviceInfo* find_sim_device(const std::string& kind);

}  // namespace vset::sim
