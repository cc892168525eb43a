#include "drivers/freed_profile.hpp"

#include <algorithm>
#include <cmath>

#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

constexpr double kSignedCentre = 0x80000;
constexpr std::uint32_t kMax24 = 0xFFFFFF;

struct Range {
    double lo;
    double hi;
};

// The zoom counts each profile's devices send from wide to tele (protocols.md).
Range zoom_range(FreedProfile p) {
    switch (p) {
        case FreedProfile::sony:
            return {0.0, 0x7AC0};
        case FreedProfile::panasonic:
            return {0x555, 0xFFF};
        case FreedProfile::stype:
            return {0.0, 0xFFFFFF};
        case FreedProfile::signed_center:
            return {-kSignedCentre, kSignedCentre - 1};
        case FreedProfile::generic:
        case FreedProfile::zcam:
            break;
    }
    return {0.0, 0x10000};
}

std::uint32_t to_field(double v) {
    return static_cast<std::uint32_t>(std::clamp(std::lround(v), 0L, static_cast<long>(kMax24)));
}

}  // namespace

const char* freed_profile_name(FreedProfile p) {
    switch (p) {
        case FreedProfile::generic:
            return "generic";
        case FreedProfile::sony:
            return "sony";
        case FreedProfile::panasonic:
            return "panasonic";
        case FreedProfile::zcam:
            return "z-cam";
        case FreedProfile::stype:
            return "stype";
        case FreedProfile::signed_center:
            return "signed";
    }
    return "generic";
}

std::optional<FreedProfile> freed_profile_from_name(std::string_view name) {
    for (const FreedProfile p : {FreedProfile::generic, FreedProfile::sony, FreedProfile::panasonic, FreedProfile::zcam,
                                 FreedProfile::stype, FreedProfile::signed_center}) {
        if (name == freed_profile_name(p)) {
            return p;
        }
    }
    if (name == "ncam") {
        return FreedProfile::stype;
    }
    return std::nullopt;
}

FreedLensReading read_lens_fields(FreedProfile p, const freed::D1& m) {
    FreedLensReading r;
    r.zoom = static_cast<double>(m.zoom);
    r.focus = static_cast<double>(m.focus);
    switch (p) {
        case FreedProfile::generic:
        case FreedProfile::stype:
            break;
        case FreedProfile::sony:
            r.iris_fstop = static_cast<double>(m.spare & 0x0FFF) / 100.0;
            r.counter = static_cast<unsigned>(m.spare >> 12);
            break;
        case FreedProfile::panasonic:
            r.iris_raw = m.spare;
            break;
        case FreedProfile::zcam:
            r.focal_length_mm = static_cast<double>(m.zoom) / 100.0;
            r.focus_m = static_cast<double>(m.focus) / 10.0 / 1000.0;
            r.zoom = *r.focal_length_mm;
            r.focus = *r.focus_m;
            r.iris_fstop = static_cast<double>(m.spare & 0x0FFF) / 100.0;
            r.counter = static_cast<unsigned>(m.spare >> 12);
            break;
        case FreedProfile::signed_center:
            r.zoom -= kSignedCentre;
            r.focus -= kSignedCentre;
            break;
    }
    return r;
}

void write_lens_fields(FreedProfile p, double zoom, double focus, unsigned counter, double iris_fstop, freed::D1& m) {
    const auto iris = static_cast<std::uint16_t>(std::clamp(std::lround(iris_fstop * 100.0), 0L, 0xFFFL));
    const auto nibble = static_cast<std::uint16_t>((counter & 0xF) << 12);
    switch (p) {
        case FreedProfile::generic:
        case FreedProfile::stype:
        case FreedProfile::panasonic:
            m.zoom = to_field(zoom);
            m.focus = to_field(focus);
            if (p == FreedProfile::panasonic) {
                m.spare = iris;
            }
            break;
        case FreedProfile::sony:
            m.zoom = to_field(zoom);
            m.focus = to_field(focus);
            m.spare = static_cast<std::uint16_t>(nibble | iris);
            break;
        case FreedProfile::zcam:
            m.zoom = to_field(zoom * 100.0);
            m.focus = to_field(focus * 1000.0 * 10.0);
            m.spare = static_cast<std::uint16_t>(nibble | iris);
            break;
        case FreedProfile::signed_center:
            m.zoom = to_field(zoom + kSignedCentre);
            m.focus = to_field(focus + kSignedCentre);
            break;
    }
}

tracking::LensTable default_lens_for(FreedProfile p) {
    if (p == FreedProfile::zcam) {
        return {};
    }
    const Range r = zoom_range(p);
    return tracking::LensTable({r.lo, r.hi}, {tracking::deg_to_rad(60.0), tracking::deg_to_rad(5.0)});
}

}  // namespace vset::drivers
