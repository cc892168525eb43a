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
// The tracking grid (SceneSettings::grid, a tracking::GridBoard on the wall behind the talent):
// rays that meet the board see its ink or paper, lit by the same uneven illumination as the plain
// backing; rays that miss it see the plain backing. The pattern is box-filtered over each pixel
// (the edge profile a sensor with full fill factor records): a pixel inside one cell of the
// pattern's lattice (the lines where the print may change tone) is uniform; one that a line
// across and/or a line down crosses (an edge, a chessboard corner) gets the exact area of each
// of its cells (an analytic box filter); only pixels that several parallel lines cross (distant
// views) or that reach the plane's horizon are supersampled, with grid_samples rays.
// Effects, each computed only when the scene asks for it: radial lens distortion (every ray),
// defocus (a Gaussian blur of the board's pattern, before the talent is composited over it) and
// motion blur (render_field: the pattern averaged over the camera at several instants of the
// open shutter; the talent stays sharp).
//
// Rendering is deterministic: the same camera, parity and noise key give the same bytes.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "core/colour.hpp"
#include "core/image.hpp"
#include "core/parallel.hpp"
#include "core/row_codec.hpp"
#include "core/video_format.hpp"
#include "tracking/camera.hpp"
#include "tracking/grid_board.hpp"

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

    // The tracking grid on the backing (null: the plain backing). Not read from the scene table:
    // the daemon passes the studio's [grid] board. The board hangs on the wall behind the talent.
    std::shared_ptr<const tracking::GridBoard> grid;
    // Rays per pixel (a square number) where the analytic filter does not apply: several parallel
    // pattern lines across one pixel (a distant view), or the board plane's horizon.
    int grid_samples = 16;
    // Radial lens distortion, OpenCV's model on normalised camera coordinates: the pixel at
    // distorted (xd, yd) sees the ray of undistorted (x, y) with xd = x (1 + k1 r^2 + k2 r^4).
    double distortion_k1 = 0.0;
    double distortion_k2 = 0.0;
    double defocus_px = 0.0;  // Gaussian sigma of the grid's blur, frame pixels (0: sharp)
    // Motion blur of the grid (render_field only): the shutter is open for this fraction of the
    // field period, centred on the capture instant, sampled at shutter_samples instants.
    double shutter = 0.0;
    int shutter_samples = 8;
};

// Reads a scene table (the daemon's [input.scene]): backing = [r, g, b] (linear), unevenness, noise_sigma, spill,
// spill_depth_m, talent_position = [x, y, z], talent_height_m, edge_softness_m, veil_alpha, veil_colour, noise_seed,
// grid_samples, distortion = [k1, k2], defocus_px, shutter, shutter_samples; all optional. Rejects unknown keys.
// The grid itself is not a scene key (see SceneSettings::grid).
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
    // `script`; fills the VideoField's index, parity, interlaced flag and capture instant. With a
    // grid and shutter > 0 the grid is motion-blurred over the open shutter; the talent, alpha and
    // foreground are those of the camera at `capture`.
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
    struct GridView;

private:
    // `camera` for the talent and the backing, the grid seen from each of `grid_views` (averaged).
    void render_views(const tracking::CameraState& camera, std::span<const tracking::CameraState> grid_views,
                      int parity, std::uint64_t noise_key, Image422& out, cv::Mat* alpha, cv::Mat* foreground);
    // Adds the grid's coverage (share of the pixel on the board) and paper (share on paper) seen
    // by `view` for the frame row with top edge `v_top`, columns [u_begin, u_begin + count).
    void grid_row(const GridView& view, double v_top, int u_begin, int count, Scratch& w, float* cover,
                  float* paper) const;
    void grid_corner_row(const GridView& view, double v, int u_begin, int n, float* bx, float* by, int* kx, int* ky,
                         Scratch& w) const;
    void grid_supersample(const GridView& view, double u, double v, float& cover, float& paper) const;
    void grid_cell(int kx, int ky, float& cover, float& paper) const;
    // Undistorted normalised camera coordinates of distorted ones (the identity without distortion).
    void undistort(float xd, float yd, float& x, float& y) const;

    VideoFormat format_;
    SceneSettings scene_;
    RowCodec codec_;
    std::vector<Part> parts_;              // opaque parts in plane coordinates, scaled to the height
    std::vector<std::int8_t> noise_bank_;  // pre-generated Gaussian noise, code values
    double scale_ = 1.0;                   // talent_height_m / 1.8
    std::vector<Scratch> scratch_;         // per stripe of rows: preallocated row buffers
    bool parallel_ = true;

    // Grid lattice (lines where the printed pattern may change), per axis within one square.
    float grid_square_ = 0.f, grid_margin_ = 0.f, grid_marker_ = 0.f, grid_cell_ = 0.f;
    int grid_bits_ = 0, grid_per_square_ = 0;  // marker bits; lattice cells per square
    std::vector<float> grid_offsets_;          // per lattice class within a square: its lower edge, metres
    std::vector<float> grid_paper_;  // per lattice cell of the board, row-major: 1 paper, 0 ink; then 0 (off it)
    std::vector<float> subsample_;   // grid_samples (x, y) offsets within a pixel, n-rooks
    // Distortion: r_u / r_d over q = r_d^2 on a uniform grid (empty without distortion).
    std::vector<float> undistort_scale_;
    float undistort_inv_step_ = 0.f;
    double undistort_fold_q_ = 0.0;    // r_d^2 beyond which no ray has that distortion (clamped)
    double undistort_fold_ru2_ = 0.0;  // r_u^2 there
    int defocus_margin_ = 0;           // frame pixels rendered beyond each edge before the blur
    cv::Mat defocus_cover_, defocus_paper_, blurred_cover_, blurred_paper_;  // frame-sized scratch
    // Per-render scratch, kept so that a warm render allocates nothing of its own.
    std::vector<GridView> grid_views_;
    std::vector<tracking::CameraState> shutter_views_;
    std::vector<cv::Point3d> box_points_;
    std::vector<cv::Point2d> box_image_;
};

}  // namespace vset::sim
