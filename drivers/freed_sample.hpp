// The one conversion from a decoded FreeD D1 message to a TrackingSample, shared by every FreeD
// transport (UDP, serial). Timestamps and the sequence number belong to the transport.
#pragma once

#include "drivers/freed.hpp"
#include "tracking/lens.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

// Fills pose, hfov (from `lens`; `*lens_clamped` set when the zoom lay outside the table), focus
// and the raw zoom/focus counts. Leaves t, received and sequence at their defaults.
tracking::TrackingSample sample_from_d1(const freed::D1& m, const tracking::LensTable& lens, bool* lens_clamped);

}  // namespace vset::drivers
