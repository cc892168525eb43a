#include "sim/freed_sender.hpp"
#include "sim/sim_device.hpp"

namespace vset::sim {

const std::vector<SimDeviceInfo>& sim_devices() {
    static const std::vector<SimDeviceInfo> table = {
        {"freed", "FreeD D1 over UDP", make_freed_sender},
    };
    return table;
}

const SimDeviceInfo* find_sim_device(const std::string& kind) {
    for (const auto& d : sim_devices()) {
        if (d.kind == kind) {
            return &d;
        }
    }
    return nullptr;
}

}  // namespace vset::sim
