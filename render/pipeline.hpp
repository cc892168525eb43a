// The per-field pipeline's optional stages, built from the scene.
//
// FieldCompositor runs: background -> [set passes] -> key -> [row passes] -> over -> encode. The
// set passes work on the whole rendered set of the field (the lens's depth of field and
// distortion: they need neighbouring rows) before any row is keyed. The row passes
// are what the scene's effects need; each works on one field row of the keyed live element
// (premultiplied foreground and alpha) and the set behind it, in linear light, before they
// are composited. A scene without effects builds none, and the compositor then runs its fused
// key-and-over loop: an effect that is not asked for is never constructed and costs nothing.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/governor.hpp"
#include "render/scene.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

// One field row, planar: all pointers hold `width` floats and are writable.
struct KeyedRow {
    int row = 0;  // field row
    int width = 0;
    float* fg_r = nullptr;  // premultiplied live foreground
    float* fg_g = nullptr;
    float* fg_b = nullptr;
    float* alpha = nullptr;
    float* bg_r = nullptr;  // the set behind the talent
    float* bg_g = nullptr;
    float* bg_b = nullptr;
    // The shadow the talent casts on the screen, from a keyer that separates it (the clean-plate
    // keyer), else null: the composite is fg + (1 - alpha) * (1 - shadow) * bg.
    float* shadow = nullptr;
    // The set's depth along the row (Background::depth_row: metres along the optical axis,
    // +infinity where the set shows nothing), when a pass asks for it (RowPass::wants_set_depth),
    // else null.
    const float* set_depth = nullptr;
};

// What the compositor kept of the field before this one, for passes that work one field late.
struct PreviousField {
    // The composited matte: CV_8UC1 at the field raster, 255 = opaque; empty before the first field.
    const cv::Mat& matte;
    // The composited premultiplied foreground and alpha (clamped to 0..1), CV_32FC4 (r, g, b, a)
    // of field rows x ceil(width / foreground_step) columns, each the mean of foreground_step
    // field pixels (the last of a row: of those left); empty before the first field, after a
    // change of step, and when no pass asks for it (RowPass::previous_foreground_step).
    const cv::Mat& foreground;
    int foreground_step = 0;
};

class RowPass {
public:
    virtual ~RowPass() = default;
    // The effect's name (render::effect_name), for logs and the status.
    virtual std::string_view name() const = 0;
    // What the pass found in its settings worth a line in the journal at start; may be empty.
    virtual std::string describe() const { return {}; }
    // What the status line should say about the fields so far; empty: nothing. Between fields.
    virtual std::string status() const { return {}; }
    // Once per field, before any row and never concurrently with run(): the field's camera, its
    // parity (0 for progressive formats) and what the compositor kept of the field before (see
    // PreviousField), for passes that need the whole live element before any row is composited
    // (the shadow, the reflection: one field late by design).
    virtual void begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) {
        static_cast<void>(camera);
        static_cast<void>(parity);
        static_cast<void>(previous);
    }
    // The column step at which this pass wants the previous field's foreground (PreviousField::
    // foreground): 1, 2, 4 or 8; 0 (the default): not wanted, and the compositor keeps none.
    virtual int previous_foreground_step() const { return 0; }
    // Whether run() reads KeyedRow::set_depth; the compositor fills it only when a pass does.
    virtual bool wants_set_depth() const { return false; }
    // One row; called from several threads at once for different rows.
    virtual void run(const KeyedRow& row) const = 0;
    // This pass at another rung of the field budget's quality ladder (render/governor.hpp), built
    // between fields; null when the level changes nothing of this pass.
    virtual std::unique_ptr<RowPass> at_quality(const QualityLevel& level) const {
        static_cast<void>(level);
        return nullptr;
    }
};

using RowPasses = std::vector<std::unique_ptr<RowPass>>;

// A pass over the whole rendered set of one field, before the key: what the live lens does to the
// picture (depth of field, distortion), which needs more than one row. Run on the field thread,
// once per field; it may use OpenCV's pool inside.
class SetPass {
public:
    virtual ~SetPass() = default;
    virtual std::string_view name() const = 0;
    virtual std::string describe() const { return {}; }
    // Whether run() reads the set's depth; the compositor renders it only when some pass does.
    virtual bool wants_set_depth() const { return false; }
    // `planar_set`: the field's set as render_background_planar leaves it (CV_32FC1, field rows of
    // 3 * width floats: R, then G, then B; linear light), changed in place (a pass may swap the
    // Mat with a buffer of its own of the same size). `depth`: the set's depth (CV_32FC1, field
    // rows x width, Background::depth_row) when any pass asks for it and the background has
    // depth, else empty (a background without depth: +infinity everywhere); a pass that
    // moves pixels moves their depth with them, so the row passes see the depth of what they get.
    // Never throws; allocates only on the first field.
    virtual void run(cv::Mat& planar_set, cv::Mat& depth, const tracking::CameraState& camera, int parity) = 0;
    // This pass at another rung of the quality ladder (RowPass::at_quality); null: unchanged.
    virtual std::unique_ptr<SetPass> at_quality(const QualityLevel& level) const {
        static_cast<void>(level);
        return nullptr;
    }
};

using SetPasses = std::vector<std::unique_ptr<SetPass>>;

// A pass's status line part: "<name>: <done> of <fields> fields <verb>", then the reasons that
// counted anything ("; skipped: edge-on 2, degenerate 1"); empty before the first field.
struct StatusCount {
    const char* reason;
    std::uint64_t count;
};
std::string pass_status(std::string_view name, std::uint64_t fields, std::uint64_t done, std::string_view verb,
                        std::initializer_list<StatusCount> skipped);

// The row's foreground and alpha (clamped to 0..1) as PreviousField::foreground keeps them: each
// output pixel the mean of `step` columns, interleaved r, g, b, a (ceil(width / step) pixels).
void store_foreground_row(const KeyedRow& row, int step, float* out);

// The passes `scene` asks for, in pipeline order; none for a scene without effects. Throws
// std::invalid_argument when an effect cannot be built from what the scene gives it.
RowPasses build_row_passes(const Scene& scene, const VideoFormat& format);
// Likewise the set passes (render/depth_of_field.hpp, render/lens_distortion.hpp). With
// `lens_in_background` (the background casts its grid through the distortion,
// Background::takes_lens_distortion) the scene's lens_distortion builds no remap pass: one or the
// other, never both.
SetPasses build_set_passes(const Scene& scene, const VideoFormat& format, bool lens_in_background = false);

}  // namespace vset::render
