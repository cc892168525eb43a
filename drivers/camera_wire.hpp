// A camera in the wire units of FreeD and OpenTrackIO: what every sender of these protocols
// shares (the simulated devices in sim/ and the daemon's tracking outputs in sinks/).
#pragma once

#include <cstdint>
#include <string>

#include "drivers/freed.hpp"
#include "drivers/freed_profile.hpp"
#include "drivers/opentrackio.hpp"
#include "tracking/camera.hpp"
#include "tracking/lens.hpp"

namespace vset::drivers {

// The pinhole focal length (mm) that gives `hfov_rad` across a sensor `sensor_width_mm` wide:
// w / (2 tan(hfov / 2)), the inverse of tracking::hfov_from_focal_length. 0 when hfov is not in
// (0, pi) or the width is not positive.
double pinhole_focal_length_mm(double hfov_rad, double sensor_width_mm);

// Writes a D1's zoom, focus and spare for a field of view, as `profile` devices send them
// (drivers/freed_profile.hpp): z-cam without a lens table sends the focal length for hfov on a
// sensor `sensor_width_mm` wide; every other case sends lens.zoom_for_hfov(hfov) (clamped to the
// table). `focus` is metres for z-cam, raw counts otherwise; `counter` (low 4 bits) and
// `iris_fstop` go where the profile keeps them.
void write_freed_lens_for_hfov(FreedProfile profile, const tracking::LensTable& lens, double sensor_width_mm,
                               double hfov_rad, double focus, unsigned counter, double iris_fstop, freed::D1& m);

namespace opentrackio {

// A pose as one OpenTrackIO transform: translation in metres, rotation as pan/tilt/roll degrees
// (tracking::ptr_from_orientation; at tilt +-90 the roll is 0 and the pan carries the rest, which
// composes back to the same orientation).
Transform transform_from_pose(const tracking::Pose& pose, std::string id);

// A TAI instant (ns since 1970-01-01 TAI) as timing.sampleTimestamp; instants before the epoch
// (a clock not set) are clamped to 0.
Timestamp timestamp_from_tai_ns(std::int64_t tai_ns);

}  // namespace opentrackio
}  // namespace vset::drivers
