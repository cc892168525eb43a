#include "render/gltf_background.hpp"

#include <algorithm>
#include <stdexcept>

#include "render/governor.hpp"

namespace vset::render {

GltfBackground::GltfBackground(std::unique_ptr<GltfSet> set, int cache_budget) : set_(std::move(set)) {
    if (!set_) {
        throw std::invalid_argument("GltfBackground: no set");
    }
    if (cache_budget > 0) {
        cache_ = std::make_unique<RenderCache>(*set_, cache_budget);
    }
}

void GltfBackground::prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) {
    if (cache_) {
        cache_->render_planar(camera, format, parity, field_, &depth_);
    } else {
        set_->render_planar(camera, format, parity, field_, &depth_);
    }
    width_ = format.width;
}

void GltfBackground::render_row(int row, float* r, float* g, float* b, float*) const {
    const float* src = field_.ptr<float>(row);
    std::copy(src, src + width_, r);
    std::copy(src + width_, src + 2 * width_, g);
    std::copy(src + 2 * width_, src + 3 * width_, b);
}

void GltfBackground::depth_row(int row, int width, float* depth) const {
    const float* src = depth_.ptr<float>(row);
    std::copy(src, src + std::min(width, width_), depth);
}

void GltfBackground::set_quality(const QualityLevel& level) {
    if (level.light_samples <= 0) {
        return;  // a level of another background's ladder
    }
    set_->set_light_samples(level.light_samples);
    set_->set_indirect_samples(level.indirect_samples);
    if (cache_ && level.cache_budget > 0) {
        cache_->set_budget(level.cache_budget);
    }
}

std::string GltfBackground::status() const {
    if (!cache_) {
        return {};
    }
    return "render cache traced " + std::to_string(cache_->last().traced) + " pixels last field";
}

}  // namespace vset::render
