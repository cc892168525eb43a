#include "drivers/source_settings.hpp"

#include <stdexcept>
#include <string>

#include "config/reader.hpp"

namespace vset::drivers {

SourceTiming source_timing_from(config::Table& t) {
    SourceTiming s;
    s.latency = Duration::from_ms(t.number("latency_ms", 0.0, 0.0, 1000.0));
    const std::string rate = t.string("sample_rate", "");
    if (!rate.empty()) {
        try {
            s.sample_rate = parse_rate(rate);
        } catch (const std::invalid_argument& e) {
            t.fail("sample_rate",
                   std::string("expected the device's send rate, e.g. \"29.97\" or \"25\": ") + e.what());
        }
    }
    return s;
}

tracking::MountTransform source_mount_from(config::Table& t) {
    if (auto m = t.table("mount")) {
        return tracking::mount_transform_from(*m);
    }
    return {};
}

SerialSettings serial_settings_from(config::Table& t, const SerialSettings& defaults) {
    SerialSettings s = defaults;
    s.path = t.require_string("device");
    if (s.path.empty()) {
        t.fail("device", "expected the serial device path, e.g. \"/dev/ttyUSB0\"");
    }
    s.baud = static_cast<int>(t.integer("baud", defaults.baud, 9600, 230400));
    if (!baud_supported(s.baud)) {
        t.fail("baud",
               "expected a standard rate: 9600, 19200, 38400, 57600, 115200 or 230400, got " + std::to_string(s.baud));
    }
    const char* fallback_parity = defaults.parity == Parity::none   ? "none"
                                  : defaults.parity == Parity::even ? "even"
                                                                    : "odd";
    const std::string parity = t.choice("parity", fallback_parity, {"odd", "none", "even"});
    s.parity = parity == "none" ? Parity::none : parity == "even" ? Parity::even : Parity::odd;
    s.data_bits = static_cast<int>(t.integer("data_bits", defaults.data_bits, 7, 8));
    s.stop_bits = static_cast<int>(t.integer("stop_bits", defaults.stop_bits, 1, 2));
    return s;
}

void skip_source_identity(config::Table& t) {
    (void)t.string("type", "");
    (void)t.string("name", "");
}

}  // namespace vset::drivers
