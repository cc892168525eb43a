#include "drivers/can_encoder_source.hpp"
#include "drivers/flock_source.hpp"
#include "drivers/freed_serial.hpp"
#include "drivers/freed_udp.hpp"
#include "drivers/grid_source.hpp"
#include "drivers/hid_source.hpp"
#include "drivers/modbus_source.hpp"
#include "drivers/opentrackio_source.hpp"
#include "drivers/source.hpp"

namespace vset::drivers {

namespace {

using namespace tracking;
// An encoder head reports pan/tilt/roll and the lens; the camera's position is its mount's (a
// tripod or pedestal base), so it observes every axis unless [source.fusion] says otherwise.
constexpr AxisMask kHead = kAllAxes;
constexpr AxisMask kPose = axis_orientation | axis_position;

}  // namespace

const std::vector<DriverInfo>& drivers() {
    static const std::vector<DriverInfo> table = {
        {"freed-udp", "FreeD D1 over UDP", make_freed_udp, kAllAxes},
        {"freed-serial", "FreeD D1 over a serial line", make_freed_serial, kAllAxes},
        {"canopen-slcan", "CANopen CiA 406 encoders through an slcan (Lawicel) serial CAN adapter", make_canopen_slcan,
         kHead},
        {"canopen-socketcan", "CANopen CiA 406 encoders on a SocketCAN interface", make_canopen_socketcan, kHead},
        {"hid", "USB HID tracker through hidapi (report layout from the config)", make_hid_source,
         kPose | axis_hfov | axis_focus},
        {"modbus-tcp", "Modbus TCP encoder head (polled holding/input registers)", make_modbus_tcp, kHead},
        {"modbus-rtu", "Modbus RTU encoder head on a serial line (polled holding/input registers)", make_modbus_rtu,
         kHead},
        {"flock-of-birds", "Ascension Flock of Birds magnetic tracker over RS-232", make_flock_of_birds, kPose, true},
        {"opentrackio", "OpenTrackIO (SMPTE RIS OSVP) over UDP, unicast or multicast", make_opentrackio, kAllAxes},
        {"grid", "pattern-grid tracking: the camera from the two-tone grid on the backing in the live video",
         make_grid_source, kPose | axis_hfov},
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
