// Small raster formats and look-at cameras (sim::look_at) the render tests share, under the name
// the ray-tracing tests use (the polygon effects' tests use test:: of polygon_test_util.hpp).
#pragma once

#include <utility>

#include "core/image.hpp"
#include "polygon_test_util.hpp"
#include "render/panorama.hpp"

namespace vset::render::testing {

using sim::look_at;
using test::test_format;

// An opaque mid-grey live field (Y' 100, no chroma) of `f`: nothing keys out, the set shows only
// where a pass takes the talent away.
inline VideoField grey_live_field(const VideoFormat& f, int parity) {
    VideoField live;
    live.parity = parity;
    live.interlaced = true;
    live.image.create(f.width, f.field_height());
    live.image.y.setTo(100);
    live.image.cb.setTo(128);
    live.image.cr.setTo(128);
    return live;
}

// A panorama behind a background that cannot take the lens distortion in its grid (as the glTF
// set): a scene asking for lens_distortion builds the remap pass over it.
class PinholeOnlyBackground final : public Background {
public:
    explicit PinholeOnlyBackground(Panorama p) : p_(std::move(p)) {}
    std::string_view name() const override { return "pinhole-only panorama"; }
    void prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) override {
        p_.prepare(camera, format, parity);
    }
    void render_row(int row, float* r, float* g, float* b, float* scratch) const override {
        p_.render_row(row, r, g, b, scratch);
    }
    std::size_t scratch_floats(int width) const override { return p_.scratch_floats(width); }
    int map_step() const override { return p_.map_step(); }
    void set_map_step(int step) override { p_.set_map_step(step); }

private:
    Panorama p_;
};

}  // namespace vset::render::testing
