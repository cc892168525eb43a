#include "render/pipeline.hpp"

#include <cstdio>
#include <stdexcept>

#include "render/colour_match.hpp"
#include "render/shadow.hpp"

namespace vset::render {

namespace {

// colour_match: the live element's black and white points onto the set's (render/colour_match.hpp).
class ColourMatchPass : public RowPass {
public:
    explicit ColourMatchPass(const ColourReferences& refs) : match_(refs) {}
    std::string_view name() const override { return effect_name(Effect::colour_match); }
    std::string describe() const override {
        const ColourReferences& r = match_.references();
        const RealismReport before = realism(r.live_white, r.set_white);
        const RealismReport after = realism(match_.map(r.live_white), r.set_white);
        const auto text = [](const RealismReport& rr) {
            char buf[160];
            std::snprintf(buf, sizeof buf, "%+.1f %% luminance, %+.1f mired (%s)", rr.intensity_error_percent,
                          rr.mired_shift,
                          rr.intensity_detectable || rr.chromaticity_detectable ? "detectable" : "not detectable");
            return std::string(buf);
        };
        return "live white against the set's: " + text(before) + " before matching, " + text(after) + " after";
    }
    void run(const KeyedRow& row) const override { match_.apply(row.fg_r, row.fg_g, row.fg_b, row.alpha, row.width); }

private:
    ColourMatch match_;
};

std::unique_ptr<RowPass> make_colour_match(const Scene& scene, const VideoFormat&) {
    if (!scene.colour) {
        throw std::invalid_argument("scene " + scene.name + ": colour_match needs the [colour] references");
    }
    return std::make_unique<ColourMatchPass>(*scene.colour);
}

std::unique_ptr<RowPass> make_shadow(const Scene& scene, const VideoFormat& format) {
    if (!scene.shadow) {
        throw std::invalid_argument("scene " + scene.name + ": shadow needs the [shadow] light");
    }
    return std::make_unique<ShadowPass>(*scene.shadow, scene.talent, format);
}

using Factory = std::unique_ptr<RowPass> (*)(const Scene& scene, const VideoFormat& format);

struct Registered {
    Effect effect;
    Factory make;
};

// One entry per effect that works on keyed rows, in pipeline order.
const Registered kRowPasses[] = {
    {Effect::shadow, make_shadow},
    {Effect::colour_match, make_colour_match},
};

}  // namespace

RowPasses build_row_passes(const Scene& scene, const VideoFormat& format) {
    RowPasses passes;
    for (const Registered& r : kRowPasses) {
        if (!scene.wants(r.effect)) {
            continue;
        }
        passes.push_back(r.make(scene, format));
    }
    return passes;
}

}  // namespace vset::render
