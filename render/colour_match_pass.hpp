// The colour_match effect as a row pass (render/pipeline.hpp): the live element's black and white
// points mapped onto the set's (render/colour_match.hpp), and, with a white probe in the scene, a
// per-field realism report against the thesis's detection thresholds.
//
// The probe ([colour] white_point, probe_radius_m): the world point of the white reference, a
// white card where the talent stands in the studio and the set's diffuse white at the same place.
// Each field the pass measures, over the square the probe's sphere covers in the picture, the
// keyed live element's white (unpremultiplied, where it is opaque: the card is in front of the
// screen) before matching and the set behind it; at the start of the next field (so the rows need
// no lock) it judges the matched live white against the set's (render::realism) and counts the
// fields whose difference the thesis's observers would detect. With `adapt`, the measured whites
// also become the map's white references, the field after (FieldColourMatch: an unsound
// measurement keeps the map and is counted). A probe out of view, behind the camera, or with too
// few opaque live pixels is counted as unmeasured and judges nothing.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/video_format.hpp"
#include "render/colour_match.hpp"
#include "render/pipeline.hpp"

namespace vset::render {

struct RealismStats {
    std::uint64_t judged = 0;                   // fields whose probe was measured and judged
    std::uint64_t unmeasured = 0;               // probe out of view, behind the camera, hidden
    std::uint64_t no_live_white = 0;            // probe in view, but too few opaque live pixels there
    std::uint64_t intensity_detectable = 0;     // of the judged
    std::uint64_t chromaticity_detectable = 0;  // of the judged
    std::uint64_t adopted = 0;                  // adapt: measurements that became the map
    std::uint64_t rejected = 0;                 // adapt: unsound measurements (the map was kept)
    RealismReport last;                         // the last judged field's
};

class ColourMatchPass final : public RowPass {
public:
    // Throws std::invalid_argument (ColourMatch) for unsound references, or a probe radius not > 0.
    ColourMatchPass(const ColourReferences& refs, const std::optional<ColourProbe>& probe, const VideoFormat& format);

    std::string_view name() const override;
    std::string describe() const override;
    void begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) override;
    void run(const KeyedRow& row) const override;
    std::string status() const override;

    const RealismStats& realism_stats() const { return stats_; }
    const ColourMatch& match() const { return field_.match(); }

private:
    // The probe's square in the field this field: rows [row0, row1), columns [col0, col1).
    struct Window {
        bool active = false;
        int row0 = 0, row1 = 0, col0 = 0, col1 = 0;
    };
    // One row's sums over the window (written only by the thread running that row).
    struct RowSums {
        double live[3] = {0, 0, 0};
        int live_n = 0;
        double set[3] = {0, 0, 0};
        int set_n = 0;
    };
    Window place(const tracking::CameraState& camera, int parity) const;
    void judge();

    FieldColourMatch field_;
    std::optional<ColourProbe> probe_;
    VideoFormat format_;
    Window window_;
    mutable std::vector<RowSums> sums_;
    RealismStats stats_;
    bool detectable_ = false;  // the last judged field's verdict, to log its changes
    bool started_ = false;     // a field has begun: the next begin_field judges its probe
};

}  // namespace vset::render
