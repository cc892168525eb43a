#include "drivers/freed_serial.hpp"
#include "drivers/freed_udp.hpp"
#include "drivers/source.hpp"

namespace vset::drivers {

const std::vector<DriverInfo>& drivers() {
    static const std::vector<DriverInfo> table = {
        {"freed-udp", "FreeD D1 over UDP", make_freed_udp},
        {"freed-serial", "FreeD D1 over a serial line", make_freed_serial},
    };
    return table;
}

const DriverInfo* find_driver(const std::string& type) {
    for (const auto& d : drivers()) {
        if (d.type == type) {
            return &d;
        }
    }
    return nullptr;
}

}  // namespace vset::drivers
