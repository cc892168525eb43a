// The simulated studio camera: what a real camera would see of a talent in front of a green
// backing, with the ground-truth alpha (and foreground) a keyer should recover.
//
// Scene: a flat cut-out talent standing upright on the floor, in the plane y = talent_position.y
// facing the camera (-Y). Its shape is analytic in plane coordinates (s to the right of the
// talent's centre line, h above its feet, metres): legs, torso with shoulders, arms and hands,
// neck, head with hair, a fringe of fine partly transparent strands around the top of the head,
// and a sheer scarf (white chiffon by default) hanging off the right shoulder, partly transparent beyond the
// silhouette. Every other ray sees an infinitely large green backing whose illumination varies smoothly with the world
// direction (uneven lighting). Green spill is added to the talent near its edges. Mixing is in linear light (observed =
// premultiplied fg + (1 - alpha) * backing), then the row is encoded to Y'CbCr 4:2:2 by RowCodec and sensor noise is
// added in code values.
//
// Rendering is deterministic: the same camera, parity and noise key give the same bytes.
#pragma once

#include <cstdint>
#include <vector>

#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "core/colour.hpp"
#include "core/image.hpp"
#include "core/row_codec.hpp"
#include "core/video_format.hpp"
#include "tracking/camera.hpp"

namespace vset::config {
class Table;
}

namespace vset::sim {

class CameraScript;

// Nominal figure colours (linear RGB), for tests.
struct TalentColours {
    static constexpr Rgb skin{0.45f, 0.26f, 0.19f};
    static constexpr Rgb shirt{0.05f, 0.05f, 0.08f};  // dark blue-black
    static constexpr Rgb trousers{0.09f, 0.08f, 0.07f};
    static constexpr Rgb hair{0.06f, 0.035f, 0.02f};
    static constexpr Rgb scarf{0.50f, 0.04f, 0.04f};
    static constexpr Rgb chiffon{0.60f, 0.60f, 0.60f};
};

struct SceneSettings {
    Rgb backing{0.06f, 0.42f, 0.09f};           // linear RGB of the evenly lit backing
    double unevenness = 0.12;                   // illumination spans 1 +- unevenness over the studio
    double noise_sigma = 1.2;                   // sensor noise, code values of Y' (chroma gets half)
    double spill = 0.05;                        // linear green added at the silhouette edge
    double spill_depth_m = 0.04;                // spill fades to zero this far inside the silhouette
    glm::dvec3 talent_position{0.0, 3.5, 0.0};  // the talent's feet (centre line), world metres
    double talent_height_m = 1.8;               // scales the whole figure
    double edge_softness_m = 0.003;             // alpha ramps 0 -> 1 over this width at hard edges
    double veil_alpha = 0.45;                   // opacity of the sheer scarf
    // Its colour: white chiffon by default. A saturated one (TalentColours::scarf, red) is the
    // colour-difference keyer's known hard case: mixed with the screen it reads too opaque.
    Rgb veil_colour = TalentColours::chiffon;
    std::uint64_t noise_seed = 0x5eed;
};

// Reads a scene table (the daemon's [input.scene]): backing = [r, g, b] (linear), unevenness, noise_sigma, spill,
// spill_depth_m, talent_position = [x, y, z], talent_height_m, edge_softness_m, veil_alpha, noise_seed; all optional.
// Rejects unknown keys.
SceneSettings scene_settings_from(config::Table& t);

// The talent at one point of its plane: coverage and premultiplied linear colour, before spill.
struct TalentSample {
    float alpha = 0.f;
    Rgb premultiplied;
    float body_depth_m = 0.f;  // distance inside the opaque silhouette (0 outside); drives spill
};

class SyntheticCamera {
public:
    explicit SyntheticCamera(const VideoFormat& format, const SceneSettings& scene = {});
    ~SyntheticCamera();  // out of line: Part is defined in the .cpp
    // Rows in parallel on OpenCV's pool (default), or all on the calling thread: a simulated
    // camera running beside the daemon is a device of its own and must leave the pool to the
    // field loop (OpenCV runs a second concurrent parallel_for_ serially).
    void set_parallel(bool parallel) { parallel_ = parallel; }

    const VideoFormat& format() const { return format_; }
    const SceneSettings& scene() const { return scene_; }

    // Renders the field of `parity` (0 for progressive formats) seen by `camera` into `out`
    // (width x field_height, reallocated only if the size differs). `noise_key` selects the noise
    // (use the field index). When given, `alpha` receives the ground-truth alpha (CV_32FC1) and
    // `foreground` the ground-truth premultiplied linear foreground without spill (CV_32FC3).
    // Not reentrant: one render at a time per object (it reuses its scratch rows); rows are
    // spread over cv::parallel_for_ inside.
    void render(const tracking::CameraState& camera, int parity, std::uint64_t noise_key, Image422& out,
                cv::Mat* alpha = nullptr, cv::Mat* foreground = nullptr);

    // Renders field `index` of the field clock, captured at `capture`, with the ground truth of
    // `script`; fills the VideoField's index, parity, interlaced flag and capture instant.
    void render_field(const CameraScript& script, std::int64_t index, MonoInstant capture, VideoField& out,
                      cv::Mat* alpha = nullptr, cv::Mat* foreground = nullptr);

    // Ground-truth helpers, the same functions the renderer evaluates.
    double backing_illumination(const glm::dvec3& world_direction) const;  // 1 +- unevenness
    Rgb backing_colour(const glm::dvec3& world_direction) const;           // backing * illumination
    // The talent at plane coordinates s (right of its centre line) and h (above its feet), metres.
    TalentSample talent_at(double s_m, double h_m) const;
    // World point of plane coordinates (s, h).
    glm::dvec3 talent_point(double s_m, double h_m) const;
    // The middle of the chest: opaque shirt, far from every edge.
    glm::dvec3 talent_anchor() const;

    struct Part;  // public so the row kernels in the .cpp can name it; defined there
    struct Scratch;

private:
    VideoFormat format_;
    SceneSettings scene_;
    RowCodec codec_;
    std::vector<Part> parts_;              // opaque parts in plane coordinates, scaled to the height
    std::vector<std::int8_t> noise_bank_;  // pre-generated Gaussian noise, code values
    double scale_ = 1.0;                   // talent_height_m / 1.8
    std::vector<Scratch> scratch_;         // per stripe of rows: preallocated row buffers
    bool parallel_ = true;
};

}  // namespace vset::sim
