// The settings of the reflection effect: a scene file's [reflection] table (render/reflection.hpp
// has the pass). Apart from the pass so the scene can hold them without the pipeline.
#pragma once

#include "config/reader.hpp"

namespace vset::render {

struct ReflectionSettings {
    double opacity = 0.35;  // share of the talent's light the floor mirrors, 0..1
    // The reflection of a talent point h metres above the floor is (1 - h / fade_m) as strong,
    // none beyond fade_m (0: no fade).
    double fade_m = 0.0;
    // The reflective floor reaches this far (metres) from the talent's polygon towards the camera
    // (0: the whole floor).
    double extent_m = 0.0;
    double blur_px = 0.0;  // the floor's roughness: Gaussian sigma of the reflection, frame pixels
    int resolution = 2;    // the reflection is computed at 1/resolution per axis: 1, 2, 4, 8
};

inline constexpr double kMaxReflectionBlurPx = 32.0;

// Reads a scene file's [reflection] table: opacity 0..1 (0.35), fade_m 0..100 (0), extent_m 0..100
// (0), blur_px 0..32 (0), resolution 1 | 2 | 4 | 8 (2). Calls finish().
ReflectionSettings reflection_settings_from(config::Table& reflection);

// What is out of range in `s` (nullptr: nothing), the key first.
const char* reflection_problem(const ReflectionSettings& s);

}  // namespace vset::render
