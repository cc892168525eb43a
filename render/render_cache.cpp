#include "render/render_cache.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>

#include <glm/geometric.hpp>

namespace vset::render {

namespace {

// The index of the field pixel a world point (or, at infinity, a direction) falls in for `rays`'
// camera; -1 outside the field or behind the camera.
int pixel_of(const FieldRays& rays, const glm::dvec3& p, bool at_infinity) {
    const std::optional<glm::dvec2> uv =
        at_infinity ? tracking::project_direction(rays.k, rays.orientation, p)
                    : tracking::project_point(rays.k, tracking::Pose{rays.eye, rays.orientation}, p);
    if (!uv) {
        return -1;
    }
    const double field_v = rays.interlaced ? (uv->y - rays.parity) / 2.0 : uv->y;
    if (!(uv->x >= 0.0 && uv->x < rays.width && field_v >= 0.0 && field_v < rays.rows)) {
        return -1;
    }
    return static_cast<int>(field_v) * rays.width + static_cast<int>(uv->x);
}

}  // namespace

RenderCache::RenderCache(const GltfSet& set, int budget) : set_(&set), budget_(1) {
    set_budget(budget);
}

void RenderCache::set_budget(int budget) {
    if (budget < 1) {
        throw std::invalid_argument("render cache: the budget must be at least one pixel per field");
    }
    budget_ = budget;
}

void RenderCache::trace(const GltfSet& set, const FieldRays& rays, int pixel, Sample& s) const {
    const int col = pixel % rays.width;
    const int row = pixel / rays.width;
    const glm::dvec3 d = rays.direction(col, row);
    float t = 0.f;
    s.colour = set.display(set.radiance(rays.eye, d, rays.seed(col, row), &t));
    const glm::dvec3 unit = glm::normalize(d);
    s.at_infinity = std::isfinite(t) ? 0 : 1;
    s.point = s.at_infinity != 0 ? glm::vec3(unit) : glm::vec3(rays.eye + static_cast<double>(t) * unit);
    s.valid = 1;
}

template <typename Wanted>
void RenderCache::pick_evenly(int count, Wanted wanted) {
    const int take = std::min(count, budget_ - static_cast<int>(trace_list_.size()));
    if (take <= 0) {
        return;
    }
    const int end = static_cast<int>(trace_list_.size()) + take;
    int seen = 0;
    for (std::size_t i = 0; i < next_.size() && static_cast<int>(trace_list_.size()) < end; ++i) {
        if (traced_[i] == 0 && wanted(next_[i])) {
            // The k-th of `count` is taken when k * take / count steps to the next integer.
            if (static_cast<long long>(seen) * take / count != static_cast<long long>(seen + 1) * take / count) {
                trace_list_.push_back(static_cast<int>(i));
                traced_[i] = 1;
            }
            ++seen;
        }
    }
}

void RenderCache::render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity,
                                cv::Mat& out, cv::Mat* depth_out) {
    const FieldRays rays(camera, format, parity);
    const int width = rays.width;
    const int rows = rays.rows;
    const int n = width * rows;
    out.create(rows, 3 * width, CV_32FC1);
    if (depth_out != nullptr) {
        depth_out->create(rows, width, CV_32FC1);
    }
    stats_ = CacheFieldStats{};
    const bool full = width != width_ || rows != rows_;
    if (full) {
        samples_.assign(static_cast<std::size_t>(n), Sample{});
        next_.assign(static_cast<std::size_t>(n), Sample{});
        depth_.assign(static_cast<std::size_t>(n), 0.f);
        traced_.assign(static_cast<std::size_t>(n), 0);
        next_filled_.assign(static_cast<std::size_t>(n), 0);
        recovered_rows_.assign(static_cast<std::size_t>(rows), 0);
        trace_list_.reserve(static_cast<std::size_t>(n));
    }

    trace_list_.clear();
    if (full) {
        stats_.full = true;
        for (int i = 0; i < n; ++i) {
            trace_list_.push_back(i);
        }
    } else {
        // Reproject: every sample of the last field into the pixel it falls in, nearest first.
        std::fill(depth_.begin(), depth_.end(), std::numeric_limits<float>::infinity());
        std::fill(traced_.begin(), traced_.end(), 0);
        for (Sample& s : next_) {
            s.valid = 0;
        }
        for (const Sample& s : samples_) {
            const int j = s.valid != 0 ? pixel_of(rays, s.point, s.at_infinity != 0) : -1;
            if (j < 0) {
                continue;
            }
            // Points at infinity lose to every surface.
            const float depth = s.at_infinity != 0 ? std::numeric_limits<float>::max()
                                                   : static_cast<float>(glm::distance(glm::dvec3(s.point), rays.eye));
            const auto pj = static_cast<std::size_t>(j);
            if (depth < depth_[pj]) {
                depth_[pj] = depth;
                next_[pj] = s;
            }
        }
        // A hole whose view ray meets a surface the last field had a sample of (a crack between
        // reprojected samples, not a surface coming into view) takes that sample: one view ray,
        // no shading.
        const GltfSet& traced_set = *set_;
        cv::parallel_for_(cv::Range(0, rows), [&](const cv::Range& range) {
            for (int r = range.start; r < range.end; ++r) {
                for (int c = 0; c < width; ++c) {
                    Sample& hole = next_[static_cast<std::size_t>(r * width + c)];
                    if (hole.valid != 0) {
                        continue;
                    }
                    const glm::dvec3 d = glm::normalize(rays.direction(c, r));
                    const double t = traced_set.hit_distance(rays.eye, d);
                    const bool sky = !std::isfinite(t);
                    const glm::dvec3 p = sky ? d : rays.eye + t * d;
                    const int last = pixel_of(last_rays_, p, sky);
                    if (last < 0) {
                        continue;
                    }
                    const Sample& old = samples_[static_cast<std::size_t>(last)];
                    // Same surface: the old sample and the point are as far from the old eye,
                    // within 3 % (the sample lies up to a pixel off the point).
                    const double old_depth = glm::distance(glm::dvec3(old.point), last_rays_.eye);
                    const double new_depth = glm::distance(p, last_rays_.eye);
                    const bool same = old.valid != 0 && (old.at_infinity != 0) == sky &&
                                      (sky || std::abs(old_depth - new_depth) < 0.03 * new_depth);
                    if (same) {
                        hole = old;
                        hole.point = glm::vec3(p);
                        ++recovered_rows_[static_cast<std::size_t>(r)];
                    }
                }
            }
        });
        for (int& k : recovered_rows_) {
            stats_.recovered += k;
            k = 0;
        }
        // The holes left first, evenly spread when they are more than the budget.
        int holes = 0;
        for (const Sample& s : next_) {
            holes += s.valid == 0 ? 1 : 0;
        }
        stats_.holes = holes;
        stats_.reprojected = n - holes - stats_.recovered;
        pick_evenly(holes, [](const Sample& s) { return s.valid == 0; });
        std::vector<int>& list = trace_list_;
        // Then the refresh: every stride-th pixel from a phase that moves on each field (the
        // following phases too when traced holes leave the budget unspent).
        const int left = budget_ - static_cast<int>(list.size());
        if (left > 0) {
            const int stride = std::max(1, n / left);
            int phase = static_cast<int>(refresh_phase_ % static_cast<std::uint32_t>(stride));
            for (int k = 0; k < stride && static_cast<int>(list.size()) < budget_; ++k) {
                for (int i = phase; i < n && static_cast<int>(list.size()) < budget_; i += stride) {
                    if (traced_[static_cast<std::size_t>(i)] == 0) {
                        list.push_back(i);
                        traced_[static_cast<std::size_t>(i)] = 1;
                    }
                }
                phase = (phase + 1) % stride;
            }
            refresh_phase_ = static_cast<std::uint32_t>(phase);
        }
    }
    stats_.traced = static_cast<int>(trace_list_.size());

    const GltfSet& set = *set_;
    cv::parallel_for_(cv::Range(0, static_cast<int>(trace_list_.size())), [&](const cv::Range& range) {
        for (int i = range.start; i < range.end; ++i) {
            const int pixel = trace_list_[static_cast<std::size_t>(i)];
            trace(set, rays, pixel, next_[static_cast<std::size_t>(pixel)]);
        }
    });

    // Holes left untraced show the nearest reprojected or traced pixel of the row.
    cv::parallel_for_(cv::Range(0, rows), [&](const cv::Range& range) {
        for (int r = range.start; r < range.end; ++r) {
            Sample* row = next_.data() + static_cast<std::size_t>(r) * static_cast<std::size_t>(width);
            float* red = out.ptr<float>(r);
            float* green = red + width;
            float* blue = green + width;
            int* next_filled = next_filled_.data() + static_cast<std::size_t>(r) * static_cast<std::size_t>(width);
            int next = width;  // none to the right
            for (int c = width - 1; c >= 0; --c) {
                next = row[c].valid != 0 ? c : next;
                next_filled[c] = next;
            }
            int last = -1;  // the last filled pixel to the left
            for (int c = 0; c < width; ++c) {
                if (row[c].valid != 0) {
                    last = c;
                    continue;
                }
                const int right = next_filled[c];
                const int from = last < 0 ? right : right >= width ? last : (c - last <= right - c ? last : right);
                // Shown, not kept: the pixel stays a hole for the next field.
                const bool any = from >= 0 && from < width;
                row[c].colour = any ? row[from].colour : glm::vec3(0.f);
                next_filled[c] = any ? from : -1;  // whose depth it shows
            }
            for (int c = 0; c < width; ++c) {
                red[c] = row[c].colour.r;
                green[c] = row[c].colour.g;
                blue[c] = row[c].colour.b;
            }
            if (depth_out != nullptr) {
                float* z = depth_out->ptr<float>(r);
                for (int c = 0; c < width; ++c) {
                    const int from = row[c].valid != 0 ? c : next_filled[c];
                    const Sample* s = from >= 0 ? &row[from] : nullptr;
                    z[c] = s == nullptr || s->at_infinity != 0
                               ? std::numeric_limits<float>::infinity()
                               : static_cast<float>(glm::dot(glm::dvec3(s->point) - rays.eye, rays.rot[1]));
                }
            }
        }
    });
    if (!full) {
        stats_.filled = stats_.holes - std::min(stats_.holes, budget_);
    }
    std::swap(samples_, next_);
    last_rays_ = rays;
    width_ = width;
    rows_ = rows;
}

}  // namespace vset::render
