#include "render/pipeline.hpp"

#include <algorithm>
#include <cstdio>
#include <stdexcept>

#include <opencv2/core/hal/intrin.hpp>

#include "core/simd.hpp"
#include "render/colour_match_pass.hpp"
#include "render/depth_of_field.hpp"
#include "render/garbage_matte.hpp"
#include "render/lens_distortion.hpp"
#include "render/occlusion.hpp"
#include "render/reflection.hpp"
#include "render/row_passes_avx2.hpp"
#include "render/shadow.hpp"

namespace vset::render {

namespace {

std::unique_ptr<RowPass> make_colour_match(const Scene& scene, const VideoFormat& format) {
    if (!scene.colour) {
        throw std::invalid_argument("scene " + scene.name + ": colour_match needs the [colour] references");
    }
    return std::make_unique<ColourMatchPass>(*scene.colour, scene.colour_probe, format);
}

std::unique_ptr<RowPass> make_garbage_matte(const Scene& scene, const VideoFormat& format) {
    if (!scene.garbage_matte) {
        throw std::invalid_argument("scene " + scene.name + ": garbage_matte needs the [garbage_matte] screen");
    }
    return std::make_unique<GarbageMattePass>(*scene.garbage_matte, format);
}

std::unique_ptr<RowPass> make_occlusion(const Scene& scene, const VideoFormat& format) {
    // The ray-traced set is the background with depth (Background::has_depth).
    return std::make_unique<OcclusionPass>(scene.occlusion, scene.talent, format, scene.background.ray_traced());
}

std::unique_ptr<RowPass> make_shadow(const Scene& scene, const VideoFormat& format) {
    if (!scene.shadow) {
        throw std::invalid_argument("scene " + scene.name + ": shadow needs the [shadow] light");
    }
    if (scene.shadow_modes.size() > 1) {
        return std::make_unique<ShadowModesPass>(scene.shadow_modes, scene.talent, format);
    }
    return std::make_unique<ShadowPass>(*scene.shadow, scene.talent, format);
}

std::unique_ptr<RowPass> make_reflection(const Scene& scene, const VideoFormat& format) {
    return std::make_unique<ReflectionPass>(scene.reflection, scene.talent, format);
}

using Factory = std::unique_ptr<RowPass> (*)(const Scene& scene, const VideoFormat& format);

struct Registered {
    Effect effect;
    Factory make;
};

// One entry per effect that works on keyed rows, in pipeline order.
const Registered kRowPasses[] = {
    {Effect::garbage_matte, make_garbage_matte},
    {Effect::occlusion, make_occlusion},
    {Effect::shadow, make_shadow},
    {Effect::reflection, make_reflection},
    {Effect::colour_match, make_colour_match},
};

std::unique_ptr<SetPass> make_depth_of_field(const Scene& scene, const VideoFormat& format) {
    return std::make_unique<DepthOfFieldPass>(scene.depth_of_field, format);
}

std::unique_ptr<SetPass> make_lens_distortion(const Scene& scene, const VideoFormat& format) {
    if (!scene.lens_distortion) {
        throw std::invalid_argument("scene " + scene.name + ": lens_distortion needs the [lens_distortion] lens");
    }
    return std::make_unique<LensDistortionPass>(*scene.lens_distortion, format);
}

struct RegisteredSet {
    Effect effect;
    std::unique_ptr<SetPass> (*make)(const Scene& scene, const VideoFormat& format);
};

// One entry per effect that works on the whole rendered set, in pipeline order.
const RegisteredSet kSetPasses[] = {
    {Effect::depth_of_field, make_depth_of_field},
    {Effect::lens_distortion, make_lens_distortion},
};

}  // namespace

void store_foreground_row(const KeyedRow& row, int step, float* out) {
    const auto clamp01 = [](float v) { return std::clamp(v, 0.f, 1.f); };
    if (step == 1) {
        int i = 0;
        const cv::v_float32x4 zero = cv::v_setzero_f32(), one = cv::v_setall_f32(1.f);
        for (; i + 4 <= row.width; i += 4) {
            cv::v_store_interleave(out + 4 * i, cv::v_load(row.fg_r + i), cv::v_load(row.fg_g + i),
                                   cv::v_load(row.fg_b + i),
                                   cv::v_min(one, cv::v_max(zero, cv::v_load(row.alpha + i))));
        }
        for (; i < row.width; ++i) {
            float* o = out + 4 * i;
            o[0] = row.fg_r[i];
            o[1] = row.fg_g[i];
            o[2] = row.fg_b[i];
            o[3] = clamp01(row.alpha[i]);
        }
        return;
    }
    int start = 0;
    if (step == 2) {
        // The reflection's default: pairs of pixels deinterleaved into their two members, four
        // outputs a step; the same sums and scale as the general loop below, so the same bits.
        const cv::v_float32x4 zero = cv::v_setzero_f32(), one = cv::v_setall_f32(1.f), half = cv::v_setall_f32(0.5f);
        const auto pair_mean = [&](const float* p) __attribute__((always_inline)) {
            cv::v_float32x4 even, odd;
            cv::v_load_deinterleave(p, even, odd);
            return (even + odd) * half;
        };
#if defined(VSET_AVX2_KERNELS)
        if (simd::avx2()) {
            start = avx2::pair_means_row(row.fg_r, row.fg_g, row.fg_b, row.alpha, row.width, out);
        }
#endif
        for (; start + 8 <= row.width; start += 8) {
            cv::v_store_interleave(out + 2 * start, pair_mean(row.fg_r + start), pair_mean(row.fg_g + start),
                                   pair_mean(row.fg_b + start),
                                   cv::v_min(one, cv::v_max(zero, pair_mean(row.alpha + start))));
        }
    }
    for (int x0 = start, c = start / step; x0 < row.width; x0 += step, ++c) {
        const int x1 = std::min(row.width, x0 + step);
        float r = 0.f, g = 0.f, b = 0.f, a = 0.f;
        int x = x0;
        if (x1 - x0 == step && step % 4 == 0) {
            cv::v_float32x4 vr = cv::v_setzero_f32(), vg = vr, vb = vr, va = vr;
            for (; x + 4 <= x1; x += 4) {
                vr += cv::v_load(row.fg_r + x);
                vg += cv::v_load(row.fg_g + x);
                vb += cv::v_load(row.fg_b + x);
                va += cv::v_load(row.alpha + x);
            }
            r = cv::v_reduce_sum(vr);
            g = cv::v_reduce_sum(vg);
            b = cv::v_reduce_sum(vb);
            a = cv::v_reduce_sum(va);
        }
        for (; x < x1; ++x) {
            r += row.fg_r[x];
            g += row.fg_g[x];
            b += row.fg_b[x];
            a += row.alpha[x];
        }
        const float inv = 1.f / static_cast<float>(x1 - x0);
        float* o = out + 4 * c;
        o[0] = r * inv;
        o[1] = g * inv;
        o[2] = b * inv;
        o[3] = clamp01(a * inv);
    }
}

std::string pass_status(std::string_view name, std::uint64_t fields, std::uint64_t done, std::string_view verb,
                        std::initializer_list<StatusCount> skipped) {
    if (fields == 0) {
        return {};
    }
    std::string s = std::string(name) + ": " + std::to_string(done) + " of " + std::to_string(fields) + " fields " +
                    std::string(verb);
    const char* sep = "; skipped: ";
    for (const StatusCount& c : skipped) {
        if (c.count > 0) {
            s += sep + std::string(c.reason) + " " + std::to_string(c.count);
            sep = ", ";
        }
    }
    return s;
}

RowPasses build_row_passes(const Scene& scene, const VideoFormat& format) {
    RowPasses passes;
    for (const Registered& r : kRowPasses) {
        if (!scene.wants(r.effect)) {
            continue;
        }
        passes.push_back(r.make(scene, format));
    }
    return passes;
}

SetPasses build_set_passes(const Scene& scene, const VideoFormat& format, bool lens_in_background) {
    SetPasses passes;
    for (const RegisteredSet& r : kSetPasses) {
        if (scene.wants(r.effect) && !(lens_in_background && r.effect == Effect::lens_distortion)) {
            passes.push_back(r.make(scene, format));
        }
    }
    return passes;
}

}  // namespace vset::render
