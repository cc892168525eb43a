#include "render/governor.hpp"

#include <algorithm>
#include <stdexcept>

#include "render/settings.hpp"

namespace vset::render {

BudgetSettings budget_settings_from(config::Table& t) {
    BudgetSettings s;
    s.enabled = t.boolean("enabled", s.enabled);
    s.share = t.number("share", s.share, 0.1, 1.0);
    s.window_fields = static_cast<int>(t.integer("window_fields", s.window_fields, 20, 10000));
    s.headroom = t.number("headroom", s.headroom, 0.1, 0.95);
    s.settle_fields = static_cast<int>(t.integer("settle_fields", s.settle_fields, 0, 1'000'000));
    t.finish();
    return s;
}

std::vector<QualityLevel> quality_ladder(const RenderSettings& settings) {
    const bool shadow = settings.scene.wants(Effect::shadow) && settings.scene.shadow.has_value();
    const bool reflection = settings.scene.wants(Effect::reflection);
    QualityLevel q{"as configured", settings.scene.background.map_step, shadow ? settings.scene.shadow->resolution : 0,
                   shadow ? settings.scene.shadow->levels : 0, reflection ? settings.scene.reflection.resolution : 0};
    const bool traced = settings.scene.background.ray_traced();
    if (traced) {
        q.light_samples = settings.scene.background.gltf.light_samples;
        q.indirect_samples = settings.scene.background.gltf.indirect_samples;
        q.cache_budget = settings.scene.background.cache_budget;
    }
    const bool dof = settings.scene.wants(Effect::depth_of_field);
    if (dof) {
        q.dof_levels = settings.scene.depth_of_field.levels;
        q.dof_resolution = settings.scene.depth_of_field.resolution;
    }
    std::vector<QualityLevel> ladder{q};
    const auto push = [&](const std::string& name) {
        q.name = name;
        ladder.push_back(q);
    };
    if (traced) {
        // Section 10: indirect rays cost most per pixel, and 16 -> 4 of them loses least (RMS
        // 5.5e-3 -> 10.8e-3; fewer than 4 are noisier than none: 1 ray 29.6e-3, off 25.9e-3);
        // then the area light's samples (16 -> 4 roughly halves a field, 2.8e-3 -> 10.2e-3); the
        // indirect light itself; one sample; and with the cache its budget last (its error
        // against a converged picture grows as fewer pixels are traced again).
        if (q.indirect_samples > 4) {
            q.indirect_samples = std::max(4, q.indirect_samples / 4);
            push("indirect samples " + std::to_string(q.indirect_samples));
        }
        if (q.light_samples > 4) {
            q.light_samples = 4;
            push("light samples 4");
        }
        if (q.indirect_samples > 0) {
            q.indirect_samples = 0;
            push("indirect light off");
        }
        if (q.light_samples > 1) {
            q.light_samples = 1;
            push("light samples 1");
        }
        for (int k = 0; k < 2 && q.cache_budget >= 2; ++k) {
            q.cache_budget /= 2;
            push("cache budget " + std::to_string(q.cache_budget));
        }
    }
    // Cheapest loss first (accuracy table, sections 2 and 8): the shadow's levels cost most and
    // lose least beyond 2; the panorama grid loses little up to 32; the shadow's resolution last.
    if (shadow && q.shadow_levels > 2) {
        q.shadow_levels = 2;
        push("shadow levels 2");
    }
    // The depth of field (section 12): the costliest pass; from 3 levels to 2 its error against the
    // per-pixel blur grows by half, and the levels are most of its time.
    if (dof && q.dof_levels > 2) {
        q.dof_levels = 2;
        push("depth_of_field levels 2");
    }
    if (!traced && q.map_step < 16) {
        q.map_step = 16;
        push("map_step 16");
    }
    if (shadow && q.shadow_resolution < 8) {
        q.shadow_resolution = std::min(8, q.shadow_resolution * 2);
        push("shadow resolution 1/" + std::to_string(q.shadow_resolution));
    }
    // The reflection's resolution (section 8): from 1/2 to 1/4 it loses little of a mirror image
    // the floor shows at partial opacity.
    if (reflection && q.reflection_resolution < 4) {
        q.reflection_resolution = 4;
        push("reflection resolution 1/4");
    }
    if (dof && q.dof_resolution < 4) {
        q.dof_resolution = 4;
        push("depth_of_field resolution 1/4");
    }
    if (!traced && q.map_step < 32) {
        q.map_step = 32;
        push("map_step 32");
    }
    if (shadow && q.shadow_levels > 1) {
        q.shadow_levels = 1;
        push("shadow levels 1");
    }
    if (reflection && q.reflection_resolution < 8) {
        q.reflection_resolution = 8;
        push("reflection resolution 1/8");
    }
    if (dof && q.dof_levels > 1) {
        q.dof_levels = 1;
        push("depth_of_field levels 1");
    }
    return ladder;
}

FieldBudgetGovernor::FieldBudgetGovernor(const BudgetSettings& settings, Duration field_period, int levels)
    : settings_(settings),
      budget_{static_cast<std::int64_t>(static_cast<double>(field_period.ns) * settings.share)},
      levels_(levels),
      // 50 us bins up to four field periods: a p99 resolved well inside the budget.
      window_(Duration{50'000}, Duration{4 * std::max<std::int64_t>(field_period.ns, 1'000'000)}) {
    if (levels < 1) {
        throw std::invalid_argument("budget governor: the quality ladder needs a level");
    }
}

FieldBudgetGovernor::Decision FieldBudgetGovernor::record(Duration render_time) {
    Decision d;
    ++at_level_;
    window_.record(render_time);
    if (!settings_.enabled || ++in_window_ < settings_.window_fields) {
        d.level = level_;
        return d;
    }
    const Duration p99 = window_.percentile(99.0);
    window_.clear();
    in_window_ = 0;
    if (p99 > budget_ && level_ + 1 < levels_) {
        ++level_;
        ++steps_down_;
        d.changed = true;
    } else if (level_ > 0 && at_level_ >= settings_.settle_fields &&
               static_cast<double>(p99.ns) < settings_.headroom * static_cast<double>(budget_.ns)) {
        --level_;
        ++steps_up_;
        d.changed = true;
    }
    if (d.changed) {
        at_level_ = 0;
        d.p99 = p99;
    }
    d.level = level_;
    return d;
}

}  // namespace vset::render
