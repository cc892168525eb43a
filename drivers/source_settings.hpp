// Config settings every kind of source shares, read the same way everywhere:
//   latency_ms = 0          0..1000; a sample describes the instant it arrived minus this
//   sample_rate = "29.97"   optional: the device's regular send rate; arrivals are then stamped on
//                           a regular grid (tracking/arrival_dejitter.hpp)
//   [source.mount]          optional: where the device sits (tracking/mount.hpp)
// and, for serial devices:
//   device = "/dev/ttyUSB0" required; a /dev/serial/by-id link survives re-plugging best
//   baud, parity ("odd", "none", "even"), data_bits (7, 8), stop_bits (1, 2), defaults per driver
#pragma once

#include <optional>

#include "core/time.hpp"
#include "drivers/serial_port.hpp"
#include "tracking/mount.hpp"

namespace vset::config {
class Table;
}

namespace vset::drivers {

struct SourceTiming {
    Duration latency{0};
    std::optional<Rational> sample_rate;
};

// Reads latency_ms and sample_rate.
SourceTiming source_timing_from(config::Table& t);
// Reads [source.mount] when present (identity otherwise) and finishes it.
tracking::MountTransform source_mount_from(config::Table& t);
// Reads device, baud, parity, data_bits and stop_bits; `defaults` gives the driver's usual line.
SerialSettings serial_settings_from(config::Table& t, const SerialSettings& defaults);
// Marks "type" and "name" as read (the caller has used them to pick the driver).
void skip_source_identity(config::Table& t);

}  // namespace vset::drivers
