// FreeD vendor profiles: what a D1's zoom, focus and spare fields mean. FreeD leaves them to the
// vendor (shared/reference/protocols.md), so the profile is a per-source setting that feeds the
// lens model:
//
//   profile          zoom                          focus                         spare
//   generic          counts 0..0x10000             counts 0..0x10000             unused
//   sony             counts 0..0x7AC0              counts 0x1000..0xF000         bits 0-11 iris F x100,
//                                                                                bits 12-15 frame counter
//   panasonic        counts 0x555..0xFFF           counts 0x555..0xFFF           iris (raw counts)
//   z-cam            focal length, mm x100         distance, mm x10              bits 0-11 iris F x100,
//                                                                                bits 12-15 sequence
//   stype            counts 0..0xFFFFFF (also Ncam) counts 0..0xFFFFFF           unused
//   signed           counts signed around 0x80000  counts signed around 0x80000  unused
//                    (0x80000 reads as 0)
//
// The "zoom value" a [source.lens] table maps is the zoom column: counts (signed ones for
// "signed"), or the focal length in mm for z-cam. Without a table, each profile's zoom range
// maps linearly to 60..5 degrees (an uncalibrated start), except z-cam, whose focal length gives
// the field of view exactly through the sensor width: hfov = 2 atan(w / 2f).
// Ranges marked in protocols.md as vendor conventions are not confirmed per model: a lens table
// in the config overrides them.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "drivers/freed.hpp"
#include "tracking/lens.hpp"

namespace vset::drivers {

enum class FreedProfile : std::uint8_t { generic, sony, panasonic, zcam, stype, signed_center };

const char* freed_profile_name(FreedProfile p);  // "generic", "sony", "panasonic", "z-cam", "stype", "signed"
std::optional<FreedProfile> freed_profile_from_name(std::string_view name);  // also "ncam" for stype
constexpr const char* kFreedProfileNames = "generic, sony, panasonic, z-cam, stype (or ncam), signed";

// What a profile reads from the vendor-specific fields of one message.
struct FreedLensReading {
    double zoom = 0.0;                      // the value a lens table maps (see above)
    double focus = 0.0;                     // counts (signed ones for "signed"), or metres for z-cam
    std::optional<double> focal_length_mm;  // z-cam
    std::optional<double> focus_m;          // z-cam
    std::optional<double> iris_fstop;       // sony, z-cam
    std::optional<unsigned> iris_raw;       // panasonic
    std::optional<unsigned> counter;        // sony frame counter, z-cam sequence: 0..15
};

FreedLensReading read_lens_fields(FreedProfile p, const freed::D1& m);

// The inverse, for the simulator: the zoom and focus fields (and spare, given the counter and
// iris) that read back as `zoom` and `focus` (values as in FreedLensReading). Clamped to the
// 24-bit fields.
void write_lens_fields(FreedProfile p, double zoom, double focus, unsigned counter, double iris_fstop, freed::D1& m);

// The profile's zoom range mapped linearly to 60..5 degrees; empty for z-cam (the focal length
// gives the field of view).
tracking::LensTable default_lens_for(FreedProfile p);

}  // namespace vset::drivers
