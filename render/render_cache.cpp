#include "render/render_cache.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <glm/matrix.hpp>

#include "core/parallel.hpp"

namespace vset::render {

namespace {

// The inverse of FieldRays::direction, with its rotation matrix (not a quaternion per sample):
// the index of the field pixel a world point (or, at infinity, a direction) falls in; -1 outside
// the field or behind the camera.
struct Projector {
    explicit Projector(const FieldRays& r) : rays(r), to_camera(glm::transpose(r.rot)) {}
    // `off`, when given, receives how far (in pixels, field rows counted as frame rows) the point
    // falls from the pixel's own ray.
    int pixel_of(const glm::dvec3& p, bool at_infinity, float* off = nullptr) const {
        const glm::dvec3 c = to_camera * (at_infinity ? p : p - rays.eye);
        if (c.y <= 1e-12) {
            return -1;
        }
        const double u = rays.k.cx + rays.k.fx * c.x / c.y;
        const double v = rays.k.cy - rays.k.fy * c.z / c.y;
        const double field_v = rays.interlaced ? (v - rays.parity) / 2.0 : v;
        if (!(u >= 0.0 && u < rays.width && field_v >= 0.0 && field_v < rays.rows)) {
            return -1;
        }
        const int col = static_cast<int>(u);
        const int row = static_cast<int>(field_v);
        if (off != nullptr) {
            // The pixel's ray: frame row 2 row + parity + 0.5 (interlaced), row + 0.5.
            const double du = u - (col + 0.5);
            const double dv = v - (rays.interlaced ? 2.0 * row + rays.parity + 0.5 : row + 0.5);
            *off = static_cast<float>(std::sqrt(du * du + dv * dv));
        }
        return row * rays.width + col;
    }
    const FieldRays& rays;
    glm::dmat3 to_camera;
};

// Contrast above which a pixel is at an edge: the largest channel difference to a 4-neighbour, in
// displayed (tone-mapped) units.
constexpr float kEdgeContrast = 0.05f;
// A sample closer than this (pixels) to its pixel's ray shows what the pixel's own ray would.
constexpr float kOnRay = 0.01f;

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

bool RenderCache::contrasts(const Sample& a, const Sample& b) {
    return b.valid != 0 &&
           (std::abs(a.colour.r - b.colour.r) > kEdgeContrast || std::abs(a.colour.g - b.colour.g) > kEdgeContrast ||
            std::abs(a.colour.b - b.colour.b) > kEdgeContrast);
}

template <typename Wanted>
void RenderCache::pick_evenly(int count, Wanted wanted) {
    // wanted(i): pixel i is of the kind being picked.
    const int take = std::min(count, budget_ - static_cast<int>(trace_list_.size()));
    if (take <= 0) {
        return;
    }
    const int end = static_cast<int>(trace_list_.size()) + take;
    int seen = 0;
    for (std::size_t i = 0; i < next_.size() && static_cast<int>(trace_list_.size()) < end; ++i) {
        if (traced_[i] == 0 && wanted(i)) {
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
        target_.assign(static_cast<std::size_t>(n), -1);
        target_depth_.assign(static_cast<std::size_t>(n), 0.f);
        target_off_.assign(static_cast<std::size_t>(n), 0.f);
        off_ray_.assign(static_cast<std::size_t>(n), 0.f);
        edge_.assign(static_cast<std::size_t>(n), 0);
        trace_list_.reserve(static_cast<std::size_t>(n));
    }

    trace_list_.clear();
    if (full) {
        stats_.full = true;
        for (int i = 0; i < n; ++i) {
            trace_list_.push_back(i);
        }
    } else {
        // Reproject: where every sample of the last field falls (in parallel), then into that
        // pixel, the nearest first.
        std::fill(depth_.begin(), depth_.end(), std::numeric_limits<float>::infinity());
        std::fill(traced_.begin(), traced_.end(), 0);
        const Projector into(rays);
        vset::parallel_for(cv::Range(0, rows), [&](const cv::Range& range) {
            const auto end = static_cast<std::size_t>(range.end) * static_cast<std::size_t>(width);
            for (auto i = static_cast<std::size_t>(range.start) * static_cast<std::size_t>(width); i < end; ++i) {
                const Sample& s = samples_[i];
                next_[i].valid = 0;
                target_[i] =
                    s.valid != 0 ? into.pixel_of(glm::dvec3(s.point), s.at_infinity != 0, &target_off_[i]) : -1;
                // Points at infinity lose to every surface.
                target_depth_[i] = s.at_infinity != 0
                                       ? std::numeric_limits<float>::max()
                                       : static_cast<float>(glm::distance(glm::dvec3(s.point), rays.eye));
            }
        });
        for (std::size_t i = 0; i < samples_.size(); ++i) {
            const int j = target_[i];
            if (j >= 0 && target_depth_[i] < depth_[static_cast<std::size_t>(j)]) {
                depth_[static_cast<std::size_t>(j)] = target_depth_[i];
                off_ray_[static_cast<std::size_t>(j)] = target_off_[i];
                next_[static_cast<std::size_t>(j)] = samples_[i];
            }
        }
        // A hole whose view ray meets a surface the last field had a sample of (a crack between
        // reprojected samples, not a surface coming into view) takes that sample: one view ray,
        // no shading.
        const GltfSet& traced_set = *set_;
        const Projector from(last_rays_);
        vset::parallel_for(cv::Range(0, rows), [&](const cv::Range& range) {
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
                    const int last = from.pixel_of(p, sky);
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
                        off_ray_[static_cast<std::size_t>(r * width + c)] = 1.f;  // the colour is a neighbour's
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
        pick_evenly(holes, [&](std::size_t i) { return next_[i].valid == 0; });
        // Then the edges: where the picture changes sharply a sample off its pixel's ray shows
        // the wrong side (most of a reprojected field's error), evenly spread.
        vset::parallel_for(cv::Range(0, rows), [&](const cv::Range& range) {
            for (int r = range.start; r < range.end; ++r) {
                int count = 0;
                for (int c = 0; c < width; ++c) {
                    const auto i = static_cast<std::size_t>(r * width + c);
                    const Sample& s = next_[i];
                    bool edge = false;
                    if (s.valid != 0 && off_ray_[i] > kOnRay) {
                        const Sample* here = next_.data() + i;
                        edge = (c > 0 && contrasts(s, here[-1])) || (c + 1 < width && contrasts(s, here[1])) ||
                               (r > 0 && contrasts(s, here[-width])) || (r + 1 < rows && contrasts(s, here[width]));
                    }
                    edge_[i] = edge ? 1 : 0;
                    count += edge ? 1 : 0;
                }
                recovered_rows_[static_cast<std::size_t>(r)] = count;
            }
        });
        for (int& k : recovered_rows_) {
            stats_.edges += k;
            k = 0;
        }
        pick_evenly(stats_.edges, [&](std::size_t i) { return edge_[i] != 0; });
        std::vector<int>& list = trace_list_;
        // Then the refresh, with what is left: a cursor that goes on from field to field through
        // every pixel in an interleaved order (every stride-th from phase 0, then from phase 1,
        // ...), so each pixel is traced again once per cycle; pixels traced already are passed.
        // A stride sharing no factor with the width, so the pixels of a phase do not line up in
        // columns (a still stripe pattern where the width is a multiple of it).
        int stride = std::max(1, (n + budget_ - 1) / budget_);
        while (stride > 1 && stride < n && std::gcd(stride, width) != 1) {
            ++stride;
        }
        if (stride != refresh_stride_ || refresh_next_ >= n) {
            refresh_stride_ = stride;
            refresh_phase_ = 0;
            refresh_next_ = 0;
        }
        for (int step = 0; step < n && static_cast<int>(list.size()) < budget_; ++step) {
            const auto i = static_cast<std::size_t>(refresh_next_);
            if (traced_[i] == 0) {
                list.push_back(refresh_next_);
                traced_[i] = 1;
            }
            refresh_next_ += stride;
            if (refresh_next_ >= n) {
                refresh_phase_ = (refresh_phase_ + 1) % stride;
                refresh_next_ = refresh_phase_;
            }
        }
    }
    stats_.traced = static_cast<int>(trace_list_.size());

    const GltfSet& set = *set_;
    vset::parallel_for(cv::Range(0, static_cast<int>(trace_list_.size())), [&](const cv::Range& range) {
        for (int i = range.start; i < range.end; ++i) {
            const int pixel = trace_list_[static_cast<std::size_t>(i)];
            trace(set, rays, pixel, next_[static_cast<std::size_t>(pixel)]);
        }
    });

    // Holes left untraced show the nearest reprojected or traced pixel of the row.
    vset::parallel_for(cv::Range(0, rows), [&](const cv::Range& range) {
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
