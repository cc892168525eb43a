// Render cache for the ray-traced set (after Walter, Drettakis and Parker's render cache): for when
// tracing every pixel of every field costs more than the field period.
//
// Each pixel of the last field keeps its sample: the displayed colour and the world point its
// view ray met (or, for a ray that met nothing, its direction: a point at infinity). A new field
// starts by reprojecting every sample through the new camera into the pixel it falls in (the
// nearest sample wins a pixel: a depth test). A pixel that got none casts its view ray (one ray,
// no shading) and takes the last field's sample of the point it meets, if that sample is of the
// same surface (a crack between reprojected samples, not a surface coming into view). Then at
// most `budget` pixels are traced: first the holes no sample landed in, then the edges (a pixel
// whose sample lies off its own view ray and whose colour differs from a 4-neighbour's by more
// than 0.05 in some channel: there a sample up to a pixel off shows the wrong side, most of a
// reprojected field's error), each evenly spread when there are more than the budget; then,
// with what is left, a refresh cursor that goes on through every pixel in an interleaved order
// from field to field, so every sample is traced again once per n / budget fields. A hole left
// untraced shows the colour of its nearest sampled neighbour in the row and stays a hole (traced
// with priority) in the next field. The first field, and a field after reset() or a format
// change, traces every pixel.
//
// What reprojection cannot know is repaired only by the refresh: light that depends on the view
// (the mirror bounce), moving lights, a change of the set's samples (the field budget's rungs),
// and surfaces uncovered where the holes were filled. A reprojected sample keeps its jitter (the
// area-light samples of the pixel it was traced for), so against a full render of the same
// field it differs by two independent noises even where it is right; the accuracy table
// measures both against a converged render.
#pragma once

#include <cstdint>
#include <vector>

#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/gltf_set.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

struct CacheFieldStats {
    bool full = false;    // every pixel traced (first field, reset, format change)
    int reprojected = 0;  // pixels that received a sample of the last field
    int recovered = 0;    // holes whose view ray met a sample of the last field (a crack filled)
    int holes = 0;        // pixels that received none, even through their view ray
    int edges = 0;        // pixels at an edge of the picture whose sample is off their ray (traced next)
    int traced = 0;       // pixels traced this field (holes first, then the refresh)
    int filled = 0;       // holes left untraced, filled from a neighbour
};

class RenderCache {
public:
    // `set` must outlive the cache. `budget`: pixels traced per field once the cache is warm, >= 1.
    RenderCache(const GltfSet& set, int budget);

    // Same output as GltfSet::render_planar (CV_32FC1, field rows of planar R, G, B), and the
    // same `depth` when asked: each pixel's sample's (a filled hole's: its neighbour's).
    void render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out,
                       cv::Mat* depth = nullptr);

    // The next field traces every pixel (a cut, a set change).
    void reset() { width_ = 0; }
    int budget() const { return budget_; }
    void set_budget(int budget);  // >= 1
    const CacheFieldStats& last() const { return stats_; }

private:
    struct Sample {
        glm::vec3 colour{0.f};
        glm::vec3 point{0.f};  // world point, or the unit direction when at_infinity
        std::uint8_t at_infinity = 0;
        std::uint8_t valid = 0;  // 0: no sample (a hole)
    };
    // Both samples and their colours differ by more than the edge contrast in some channel.
    static bool contrasts(const Sample& a, const Sample& b);
    // Appends to the trace list up to `count` pixels whose sample is `wanted`, spread evenly over
    // the field, within the budget.
    template <typename Wanted>
    void pick_evenly(int count, Wanted wanted);
    void trace(const GltfSet& set, const FieldRays& rays, int pixel, Sample& s) const;

    const GltfSet* set_;
    int budget_;
    int width_ = 0;  // of the cached field; 0: nothing cached
    int rows_ = 0;
    std::vector<Sample> samples_;  // the last field's
    std::vector<Sample> next_;     // the field being built
    std::vector<float> depth_;     // the new field's depth test, distance from the eye
    std::vector<std::uint8_t> traced_;
    std::vector<int> next_filled_;     // per pixel: the next reprojected or traced pixel of its row
    std::vector<int> recovered_rows_;  // per row: a count (holes recovered, edges)
    std::vector<int> target_;          // per last-field sample: the pixel it falls in, -1: none
    std::vector<float> target_depth_;  // and its distance from the new eye
    std::vector<float> target_off_;    // and how far from that pixel's ray, pixels
    std::vector<float> off_ray_;       // per pixel: how far its sample is from its ray, pixels
    std::vector<std::uint8_t> edge_;   // per pixel: at an edge
    FieldRays last_rays_;              // the cached field's camera
    std::vector<int> trace_list_;
    int refresh_stride_ = 0;  // the refresh cursor: pixel refresh_next_ of phase refresh_phase_
    int refresh_phase_ = 0;
    int refresh_next_ = 0;
    CacheFieldStats stats_;
};

}  // namespace vset::render
