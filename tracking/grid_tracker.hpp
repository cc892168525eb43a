// Pattern-grid tracking: the camera's pose and field of view from the grid seen in one field.
//
// Per field:
//  1. Prepare (working scale, settings.scale or coarser with auto_scale): shrink the 4:2:2 planes
//     by area averaging, decode the rows to linear RGB (RowCodec), project each pixel onto the
//     ink -> paper axis of the board's two greens (the detection channel: 64 at ink, 192 at paper,
//     headroom for uneven light), and key the same rows with the keyer's matte function.
//  2. Detect: the ArUco markers (cv::aruco::detectMarkers, parameters tuned for this clean,
//     high-contrast channel); markers named twice are dropped; the ChArUco corners they name,
//     predicted from the homographies of each corner's two neighbour markers (or by
//     cv::aruco::interpolateCornersCharuco); sub-pixel refinement (cv::cornerSubPix) with a
//     window fitted to the paper margin between the corner and its markers, on the working
//     picture and then on the full-resolution field (decoding only the windows); corners whose
//     window the matte says is talent are dropped.
//  3. Fit, in frame coordinates: undistortion (the lens's k1, k2), a spread subset (max_points),
//     RANSAC on the board -> image homography (points on the talent the matte missed, corners in
//     the wrong place), the field of view in closed form from the homography when the lens does
//     not give it, both planar pose solutions (IPPE) each refined by Levenberg-Marquardt
//     (jointly with the focal length when it is estimated), the better one or, when the data
//     cannot tell them apart (the fronto-parallel ambiguity), the one nearer the previous field,
//     and the covariance sigma^2 (J^T J)^-1 from the residuals.
// Everything that cannot give a trustworthy pose returns "lost" with a reason, never a guess.
//
// Image coordinates are the frame coordinates of tracking/camera.hpp: a field's rows are mapped to
// frame rows (field row r of parity p is frame row 2r + p), so both fields share one camera model.
// Interlaced fields are vertically aliased (every other row, sampled through a one-row aperture):
// expect about 0.4 frame rows RMS of vertical corner error from a sharp picture.
//
// Not thread-safe: one thread tracks (it keeps the previous field for continuity and its buffers).
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

#include <glm/vec2.hpp>
#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/video_format.hpp"
#include "tracking/camera.hpp"
#include "tracking/grid_board.hpp"

namespace vset::tracking {

// Every knob that trades accuracy for time is here (rows of docs/accuracy-vs-time.md).
struct GridTrackerSettings {
    // Working resolution of marker detection and matte: 1 / n of the frame's columns for the
    // nearest whole n (1, 0.5, 1/3, 0.25), each working pixel the mean of n field columns by as
    // many field rows as keep working pixels square (n rows of a progressive frame, n / 2 rows of
    // a field, at least one: at scale 1 an interlaced field is worked on squashed 2:1).
    double scale = 0.5;
    // After a measured field, detect at a coarser scale (down to 1/4) when that field's markers
    // were large enough to stay readable (the smaller ones 24 working pixels across); a field lost
    // at the coarser scale is measured again at `scale`.
    bool auto_scale = true;
    // Sub-pixel refinement (cv::cornerSubPix) of every ChArUco corner, with a window fitted to the
    // clean part of its squares (the paper margin between the corner and the markers). Off: the
    // corners as interpolated (with opencv_interpolation, OpenCV refines them itself with a window
    // of at most 10 working pixels).
    bool subpixel = true;
    // With scale < 1: refine the corners on the full-resolution field (decoding only the windows
    // around them), after a working-scale pass when the full-resolution window is too small
    // (under 10 pixels or 3 working pixels) to reach a corner predicted from the markers.
    bool refine_full_res = true;
    int subpixel_window = 12;  // largest half-size of a refinement window, pixels
    // Corners from the markers: cv::aruco::interpolateCornersCharuco (whose cost grows with the
    // whole board's corner count, about 1.4 ms for 30 x 15 squares), or each corner predicted
    // from the homographies of its two detected neighbour markers (OpenCV's local-homography
    // rule, minMarkers = 2, at a cost that grows with the markers seen).
    bool opencv_interpolation = false;
    int max_points = 0;          // at most this many corners, spread over the view (0: all)
    int refine_iterations = 20;  // Levenberg-Marquardt iterations of the final fit (0: closed form only)
    int min_points = 6;          // fewer usable corners than this: lost (at least 4)
    double ransac_px = 2.0;      // RANSAC inlier threshold, frame pixels
    double matte_max = 0.02;     // a corner whose refinement window has matte alpha above this is dropped
    double max_rms_px = 2.0;     // a fit with a larger RMS reprojection error is lost ("poor fit")
    // An estimated field of view whose standard deviation exceeds this fraction of it is lost
    // ("field of view not measurable": a view too square-on to the board to tell zoom from distance).
    double max_hfov_rel_sigma = 0.05;
    // Marker detection (cv::aruco::DetectorParameters): how many adaptive-threshold window sizes
    // are tried (1..3: 15, 15 + 16, 15 + 32 working pixels; each costs a threshold and contour
    // pass), and OpenCV's ArUco3 fast detection (contours searched on a picture shrunk so the
    // smallest expected marker, min_marker_fraction of the working width, is 32 pixels across).
    int threshold_windows = 1;
    bool aruco3 = false;
    double min_marker_fraction = 0.02;
    // After a measured field, detect markers only where the previous pose puts the board (its
    // outline's bounding box, grown by this fraction of the raster on each side; the whole field
    // again when that loses the grid); negative: always the whole field. Saves time only when the
    // board covers part of the picture.
    double roi_margin = -1.0;
};

// What is known of the lens this field.
struct GridLens {
    std::optional<double> hfov;  // from the lens model (zoom encoder): used, not estimated
    double k1 = 0.0;             // radial distortion, OpenCV's model on normalised coordinates
    double k2 = 0.0;
};

struct GridResult {
    const char* lost = nullptr;  // null: measured; otherwise why not (a static string)
    CameraState camera;          // pose in the world, hfov (estimated or the lens's); focus 0
    // Covariance of the error of camera.pose, row-major 6 x 6: the rotation vector (radians, world
    // axes: true orientation = exp(error) * measured) then the position (metres, world), from
    // sigma^2 (J^T J)^-1 with sigma^2 the residuals' variance; marginalised over hfov when that
    // was estimated.
    std::array<double, 36> covariance{};
    double hfov_sigma = 0.0;  // standard deviation of an estimated hfov (radians); 0 when it came from the lens
    double rms_px = 0.0;      // RMS reprojection error of the inliers, frame pixels
    int markers = 0;          // markers decoded
    int corners = 0;          // ChArUco corners found
    int masked = 0;           // corners dropped because they lie on the talent
    int inliers = 0;          // corners in the final fit
    bool ambiguous = false;   // the two planar solutions fitted about equally well
    double scale = 0.0;       // working scale of the detection (1 / n; auto_scale may go below settings.scale)
    bool roi = false;         // detected only where the previous field put the board (roi_margin)
    // Wall time of the stages, for benchmarks (steady clock, ns).
    std::int64_t prepare_ns = 0;  // decode, detection channel, matte
    std::int64_t detect_ns = 0;   // markers and corners, sub-pixel refinement
    std::int64_t markers_ns = 0;  // of detect_ns: cv::aruco::detectMarkers alone
    std::int64_t fit_ns = 0;      // RANSAC, pose, refinement, covariance
};

// One ChArUco corner of the last field, for tools and tests.
struct GridPoint {
    enum class Use : std::uint8_t {
        inlier,   // in the final fit
        outlier,  // rejected by RANSAC, by the residual test after the fit, or its refinement wandered off
        masked,   // its window lies on the talent
        unused,   // left out by max_points, or the field was lost before the fit
    };
    int id = 0;             // ChArUco corner id (GridBoard::corner_board)
    glm::dvec2 image{0.0};  // frame coordinates (camera.hpp), as seen (with the lens's distortion)
    Use use = Use::unused;
};

// The keyer's matte: n pixels of planar linear R, G, B (RowCodec::decode's output) -> alpha
// (0 backing .. 1 foreground). Called from the tracker's thread.
using MatteFunction = std::function<void(const float* r, const float* g, const float* b, int n, float* alpha)>;

class GridTracker {
public:
    // `format` gives the raster (frame size, interlace, pixel aspect) of the fields to track.
    // Without a matte function no point is masked. `board` must outlive the tracker. Throws
    // std::invalid_argument for settings outside their documented ranges.
    GridTracker(const GridBoard& board, const VideoFormat& format, const GridTrackerSettings& settings = {},
                MatteFunction matte = {});
    ~GridTracker();
    GridTracker(const GridTracker&) = delete;
    GridTracker& operator=(const GridTracker&) = delete;

    // Measures the camera from one field. Never throws for any picture content.
    GridResult track(const VideoField& field, const GridLens& lens = {});
    // Forgets the previous field (its pose resolves the planar ambiguity and places the ROI; its
    // markers choose auto_scale's scale).
    void reset();

    const GridTrackerSettings& settings() const { return settings_; }
    // The detection channel and matte of the last track() call (working scale), for tools.
    const cv::Mat& channel() const;  // CV_8UC1: 64 at ink, 192 at paper
    const cv::Mat& matte() const;    // CV_32FC1; empty without a matte function
    // The corners of the last track() call.
    const std::vector<GridPoint>& points() const;

private:
    struct Impl;
    // One attempt; `allow_roi`: detect only where the previous field's grid was.
    GridResult measure(const VideoField& field, const GridLens& lens, bool allow_roi);
    // ChArUco corners (working coordinates) predicted from the markers' homographies.
    void predict_corners(const std::vector<std::vector<cv::Point2f>>& marker_corners,
                         const std::vector<int>& marker_ids, const cv::Rect& roi, std::vector<cv::Point2f>& corners,
                         std::vector<int>& corner_ids) const;
    const GridBoard& board_;
    GridTrackerSettings settings_;
    std::unique_ptr<Impl> impl_;
};

}  // namespace vset::tracking
