// The ray-traced polygonal set as the compositor's background (render/background.hpp): each field
// is traced whole in prepare() (GltfSet::render_planar, or the render cache's), which spreads its
// rays over OpenCV's pool itself; render_row() and depth_row() hand out the traced rows.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include <opencv2/core.hpp>

#include "render/background.hpp"
#include "render/gltf_set.hpp"
#include "render/render_cache.hpp"

namespace vset::render {

class GltfBackground final : public Background {
public:
    // `cache_budget` > 0: through a RenderCache tracing that many pixels per field.
    GltfBackground(std::unique_ptr<GltfSet> set, int cache_budget);

    std::string_view name() const override { return "gltf"; }
    void prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) override;
    void render_row(int row, float* r, float* g, float* b, float* scratch) const override;
    std::size_t scratch_floats(int) const override { return 0; }
    // Every pixel is traced: no lookup grid to coarsen.
    int map_step() const override { return 1; }
    void set_map_step(int) override {}
    std::string status() const override;
    bool has_depth() const override { return true; }
    void depth_row(int row, int width, float* depth) const override;
    // The level's light_samples, indirect_samples and cache_budget (a level whose light_samples is
    // 0 is of another background's ladder and changes nothing); a budget is ignored without the cache.
    void set_quality(const QualityLevel& level) override;

    const GltfSet& set() const { return *set_; }
    const RenderCache* cache() const { return cache_.get(); }

private:
    std::unique_ptr<GltfSet> set_;
    std::unique_ptr<RenderCache> cache_;
    cv::Mat field_;  // the traced field, planar rows
    cv::Mat depth_;  // its depth, traced with it
    int width_ = 0;
};

}  // namespace vset::render
