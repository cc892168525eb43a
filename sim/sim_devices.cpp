#include "sim/can_encoder_device.hpp"
#include "sim/flock_device.hpp"
#include "sim/freed_sender.hpp"
#include "sim/hid_device.hpp"
#include "sim/modbus_device.hpp"
#include "sim/opentrackio_sender.hpp"
#include "sim/sim_device.hpp"

namespace vset::sim {

const std::vector<SimDeviceInfo>& sim_devices() {
    static const std::vector<SimDeviceInfo> table = {
        {"freed", "FreeD D1 over UDP", make_freed_sender},
        {"opentrackio", "OpenTrackIO (JSON or CBOR) over UDP, unicast or multicast", make_opentrackio_sender},
        {"canopen", "CANopen CiA 406 encoders: slcan adapter on a pseudo-terminal, or SocketCAN",
         make_can_encoder_device},
        {"modbus", "Modbus encoder head: a TCP server or an RTU slave on a pseudo-terminal", make_modbus_device},
        {"hid", "USB HID tracker through the kernel's uhid", make_hid_device},
        {"flock", "Ascension Flock of Birds on a pseudo-terminal", make_flock_device},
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
