// Per-field compositor: the background (panorama or light field) for the field's camera and parity, the
// scene's set passes on it (the lens's depth of field and distortion), linear key of
// the live field, the scene's row passes (render/pipeline.hpp), premultiplied "over" in linear
// light, encode back to 4:2:2.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/row_codec.hpp"
#include "core/video_format.hpp"
#include "render/background.hpp"
#include "render/keyer.hpp"
#include "render/keyers.hpp"
#include "render/panorama.hpp"
#include "render/pipeline.hpp"
#include "render/settings.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

struct StageTimes {
    std::int64_t background_ns = 0;     // background render
    std::int64_t key_composite_ns = 0;  // decode, key, row passes, over, encode
};

class FieldCompositor {
public:
    // Builds (or loads) the background and the scene's passes; throws on a bad image or setting.
    FieldCompositor(const RenderSettings& settings, const VideoFormat& format);
    // Same, with an already built background (tests, tools, shared panoramas).
    FieldCompositor(const RenderSettings& settings, const VideoFormat& format, Panorama background);
    // Same, with the row passes given instead of built from the scene, and the clean plate the
    // clean-plate keyer needs (read only for [render.keyer] type = "clean_plate"; null: the
    // settings' clean_plate).
    FieldCompositor(const RenderSettings& settings, const VideoFormat& format, Panorama background, RowPasses passes,
                    const CleanPlate* clean_plate = nullptr);
    // Any background (not null), the scene's passes or the given ones.
    FieldCompositor(const RenderSettings& settings, const VideoFormat& format, std::unique_ptr<Background> background);
    FieldCompositor(const RenderSettings& settings, const VideoFormat& format, std::unique_ptr<Background> background,
                    RowPasses passes, const CleanPlate* clean_plate = nullptr);

    // `live.image` must be format.width x format.field_height(). Writes `out` (same index,
    // parity, interlacing and capture instant as `live`; image allocated only on first use or a
    // size change) and `matte` (CV_8UC1 field raster, 255 = opaque talent). Out-of-range parity
    // values are treated as 1; progressive formats always render parity 0.
    void process(const VideoField& live, const tracking::CameraState& camera, VideoField& out, cv::Mat& matte);
    StageTimes last_times() const { return times_; }

    // Last rendered background after the set passes, row-planar (see Panorama::render_planar).
    // Without set passes the field loop samples the set row by row and never keeps it whole, so
    // this renders the last field's set on demand (the same rows; allocates: not for the field
    // loop).
    const cv::Mat& background() const;
    Background& background_source() { return *source_; }
    const Background& background_source() const { return *source_; }
    const LinearKeyer& keyer() const { return keyer_; }
    const VideoFormat& format() const { return format_; }
    // The names of the row passes built, in the order they run; empty: the fused key-and-over.
    std::vector<std::string> pass_names() const;
    const RowPasses& passes() const { return passes_; }
    // The set passes built from the scene (every constructor builds them from settings.scene), in
    // the order they run on the rendered set; empty: the set as rendered.
    std::vector<std::string> set_pass_names() const;
    const SetPasses& set_passes() const { return set_passes_; }
    // Renders from the next field on at `level` of the field budget's ladder (between fields:
    // a pass that changes is rebuilt here, so this may allocate).
    void set_quality(const QualityLevel& level);
    // Keys from the next field on with `settings` (already validated: keyer_settings_from), of the
    // same keyer type as built; the clean plate stays the one given at construction. Between
    // fields: the binary or clean-plate keyer is rebuilt here (allocates once).
    void set_keyer(const KeyerSettings& settings);

private:
    // Key into rows, run the passes, then composite; otherwise the fused linear key-and-over.
    bool general_path() const { return row_keyer_ != nullptr || !passes_.empty(); }

    VideoFormat format_;
    std::unique_ptr<Background> source_;
    LinearKeyer keyer_;
    RowCodec codec_;
    std::unique_ptr<Keyer> row_keyer_;               // binary or clean plate; null: the linear keyer_ (fused)
    std::shared_ptr<const CleanPlate> plate_owner_;  // keeps clean_plate_ alive when it came from the settings
    const CleanPlate* clean_plate_ = nullptr;        // the row keyer's plate, for set_keyer()
    RowPasses passes_;
    SetPasses set_passes_;
    mutable cv::Mat background_;
    mutable bool background_stale_ = false;  // the last field's set was sampled by rows only
    cv::Mat set_depth_;                      // the background's depth, kept only when a pass reads it
    bool want_depth_ = false;                // some row or set pass wants_set_depth()
    std::vector<float> background_scratch_;  // the background's per-band rows
    cv::Mat previous_matte_;                 // the last field's matte, for passes that cast it (the shadow)
    // The last field's foreground and alpha at foreground_step_ (PreviousField), kept only when a
    // pass asks for it (the reflection); allocated when the step changes.
    void update_foreground_step();  // and want_depth_
    int foreground_step_ = 0;
    cv::Mat previous_foreground_;
    bool have_previous_foreground_ = false;
    cv::Mat no_foreground_;  // always empty
    cv::Mat no_depth_;       // empty: the set passes' depth when none is rendered
    // Per band: live R, G, B, out R, G, B, encode scratch (3 rows); with passes or a row keyer
    // also foreground R, G, B, alpha and shadow.
    std::vector<float> scratch_;
    std::size_t band_floats_ = 0;
    StageTimes times_;
};

}  // namespace vset::render
