// The field budget, made automatic (the thesis's "time budget": keep several algorithms of
// different cost for the same task and switch between them to hold the frame rate).
//
// The pipeline's quality knobs, each with its measured cost in the accuracy table, are put on a
// ladder: level 0 is the configuration as written; each level above gives up one more step of
// quality, the cheapest loss first. The governor watches the per-field render time; when the
// 99th percentile over a window of fields exceeds the budget (a share of the field period) it
// steps down the ladder, and when it has stayed well under the budget for a while it steps back
// up. Every change is reported with its reason; it never skips a field to do it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "config/reader.hpp"
#include "core/histogram.hpp"
#include "core/time.hpp"

namespace vset::render {

struct RenderSettings;

struct BudgetSettings {
    bool enabled = false;     // opt-in for now (see the README)
    double share = 0.8;       // of the field period: the p99 render time to stay under
    int window_fields = 120;  // fields per measurement (about 2 s at 59.94)
    double headroom = 0.6;    // step back up when the window's p99 is under headroom * budget
    int settle_fields = 600;  // at least this long at a level before stepping back up
};

// Reads [render.budget]: enabled, share 0.1..1, window_fields 20..10000, headroom 0.1..0.95
// (below 1: hysteresis), settle_fields 0..1e6. Calls finish().
BudgetSettings budget_settings_from(config::Table& budget);

// One rung: every knob the governor may turn, at this level's value.
struct QualityLevel {
    std::string name;           // what this level gave up, for the journal ("as configured" at 0)
    int map_step = 8;           // render.background.map_step
    int shadow_resolution;      // [shadow] resolution (1, 2, 4, 8)
    int shadow_levels;          // [shadow] levels (1..8)
    int reflection_resolution;  // [reflection] resolution (1, 2, 4, 8); 0 without the reflection
    // The ray-traced set ([background] type = "gltf"); 0 for the other backgrounds.
    int light_samples = 0;     // per area light and pixel
    int indirect_samples = 0;  // diffuse interreflection rays per pixel (0: off)
    int cache_budget = 0;      // pixels traced per field by the render cache (0: no cache)
    int dof_levels = 0;        // [depth_of_field] levels (1..8); 0 without the depth of field
    int dof_resolution = 0;    // [depth_of_field] resolution (1, 2, 4)
};

// The ladder for `settings`: level 0 as configured, then, as far as each knob can go, fewer
// shadow levels, two depth-of-field levels, a coarser panorama lookup grid, a coarser shadow,
// reflection and depth of field, a still coarser grid, one shadow level, the coarsest reflection,
// one depth-of-field level. For a ray-traced set (which has no lookup grid) the grid's rungs are
// replaced by the set's own, cheapest loss first (accuracy table, section 10): a quarter of the
// indirect rays (at least 4), 4 light samples, no indirect light, 1 light sample, then, with the
// render cache, half and a quarter of its budget. Knobs
// of effects the scene does not use are not on it.
std::vector<QualityLevel> quality_ladder(const RenderSettings& settings);

class FieldBudgetGovernor {
public:
    // `levels`: the ladder's size (>= 1).
    FieldBudgetGovernor(const BudgetSettings& settings, Duration field_period, int levels);

    struct Decision {
        int level = 0;         // the level to render the next field at
        bool changed = false;  // this field's record moved it
        Duration p99{0};       // the window's p99 that decided (when changed)
    };
    // One field's render time; O(1), no allocation.
    Decision record(Duration render_time);

    int level() const { return level_; }
    Duration budget() const { return budget_; }
    std::uint64_t steps_down() const { return steps_down_; }
    std::uint64_t steps_up() const { return steps_up_; }

private:
    BudgetSettings settings_;
    Duration budget_;
    int levels_;
    int level_ = 0;
    int in_window_ = 0;
    std::int64_t at_level_ = 0;  // fields rendered at the current level
    DurationHistogram window_;
    std::uint64_t steps_down_ = 0;
    std::uint64_t steps_up_ = 0;
};

}  // namespace vset::render
