#include "render/compositor.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

#include <opencv2/core/hal/intrin.hpp>

#include "core/parallel.hpp"
#include "core/simd.hpp"
#include "render/key_over_avx2.hpp"

namespace vset::render {

namespace {

// Bands of rows processed in parallel, each with its own scratch rows (allocated once).
constexpr int kBands = 16;

// The keyed live row into planar foreground and alpha rows (the general path, with passes).
void key_row(const LinearKeyer& keyer, const float* lr, const float* lg, const float* lb, const KeyedRow& row) {
    int i = 0;
#if defined(VSET_AVX2_KERNELS)
    if (simd::avx2()) {
        i = avx2::key_row(keyer.avx2_terms(), lr, lg, lb, row.width, row.fg_r, row.fg_g, row.fg_b, row.alpha);
    }
#endif
    for (; i + 4 <= row.width; i += 4) {
        cv::v_float32x4 fr, fg, fb;
        cv::v_store(row.alpha + i, keyer.key(cv::v_load(lr + i), cv::v_load(lg + i), cv::v_load(lb + i), fr, fg, fb));
        cv::v_store(row.fg_r + i, fr);
        cv::v_store(row.fg_g + i, fg);
        cv::v_store(row.fg_b + i, fb);
    }
    for (; i < row.width; ++i) {
        row.alpha[i] = keyer.key(lr[i], lg[i], lb[i], row.fg_r[i], row.fg_g[i], row.fg_b[i]);
    }
}

// Premultiplied over of the row's foreground on its background, and the 8-bit matte. A pass may
// have left alpha outside [0, 1]; it is clamped here, once.
void over_row(const KeyedRow& row, float* orr, float* og, float* ob, std::uint8_t* m) {
    if (row.shadow != nullptr) {
        // The talent's shadow on the screen darkens the set behind it.
        for (int i = 0; i < row.width; ++i) {
            const float lit = 1.f - row.shadow[i];
            row.bg_r[i] *= lit;
            row.bg_g[i] *= lit;
            row.bg_b[i] *= lit;
        }
    }
    const auto over4 = [&](int i) __attribute__((always_inline)) {
        const cv::v_float32x4 one = cv::v_setall_f32(1.f);
        const cv::v_float32x4 a = cv::v_min(one, cv::v_max(cv::v_setzero_f32(), cv::v_load(row.alpha + i)));
        const cv::v_float32x4 t = one - a;
        cv::v_store(orr + i, cv::v_fma(t, cv::v_load(row.bg_r + i), cv::v_load(row.fg_r + i)));
        cv::v_store(og + i, cv::v_fma(t, cv::v_load(row.bg_g + i), cv::v_load(row.fg_g + i)));
        cv::v_store(ob + i, cv::v_fma(t, cv::v_load(row.bg_b + i), cv::v_load(row.fg_b + i)));
        return cv::v_trunc(cv::v_fma(a, cv::v_setall_f32(255.f), cv::v_setall_f32(0.5f)));
    };
    int i = 0;
#if defined(VSET_AVX2_KERNELS)
    if (simd::avx2()) {
        i = avx2::over_row(row.alpha, row.fg_r, row.fg_g, row.fg_b, row.bg_r, row.bg_g, row.bg_b, row.width, orr, og,
                           ob, m);
    }
#endif
    for (; i + 8 <= row.width; i += 8) {
        cv::v_pack_u_store(m + i, cv::v_pack(over4(i), over4(i + 4)));
    }
    for (; i < row.width; ++i) {
        const float a = std::clamp(row.alpha[i], 0.f, 1.f);
        const float t = 1.f - a;
        orr[i] = row.fg_r[i] + t * row.bg_r[i];
        og[i] = row.fg_g[i] + t * row.bg_g[i];
        ob[i] = row.fg_b[i] + t * row.bg_b[i];
        m[i] = static_cast<std::uint8_t>(a * 255.f + 0.5f);
    }
}

}  // namespace

FieldCompositor::FieldCompositor(const RenderSettings& settings, const VideoFormat& format)
    : FieldCompositor(settings, format, make_background(settings.scene.background)) {}

FieldCompositor::FieldCompositor(const RenderSettings& settings, const VideoFormat& format, Panorama background)
    : FieldCompositor(settings, format, std::move(background), build_row_passes(settings.scene, format)) {}

FieldCompositor::FieldCompositor(const RenderSettings& settings, const VideoFormat& format, Panorama background,
                                 RowPasses passes, const CleanPlate* clean_plate)
    : FieldCompositor(settings, format, std::make_unique<Panorama>(std::move(background)), std::move(passes),
                      clean_plate) {}

FieldCompositor::FieldCompositor(const RenderSettings& settings, const VideoFormat& format,
                                 std::unique_ptr<Background> background)
    : FieldCompositor(settings, format, std::move(background), build_row_passes(settings.scene, format)) {}

FieldCompositor::FieldCompositor(const RenderSettings& settings, const VideoFormat& format,
                                 std::unique_ptr<Background> background, RowPasses passes,
                                 const CleanPlate* clean_plate)
    : format_(format),
      source_(std::move(background)),
      keyer_(settings.keyer, format.matrix),
      codec_(format.matrix),
      passes_(std::move(passes)),
      set_passes_(build_set_passes(settings.scene, format, source_ && source_->takes_lens_distortion())) {
    if (settings.keyer.type != KeyerType::linear) {
        plate_owner_ = clean_plate != nullptr ? nullptr : settings.clean_plate;
        clean_plate_ = clean_plate != nullptr ? clean_plate : settings.clean_plate.get();
        row_keyer_ = make_keyer(settings.keyer, format.matrix, clean_plate_);
    }
    if (format.width <= 0 || format.width % 2 != 0 || format.field_height() <= 0) {
        throw std::invalid_argument("compositor: format " + format.name + " needs an even width and rows");
    }
    if (!source_) {
        throw std::invalid_argument("compositor: no background");
    }
    source_->set_map_step(settings.scene.background.map_step);
    source_->set_column_step(settings.scene.background.column_step);
    if (settings.scene.wants(Effect::lens_distortion) && source_->takes_lens_distortion()) {
        if (!settings.scene.lens_distortion) {
            throw std::invalid_argument("scene " + settings.scene.name +
                                        ": lens_distortion needs the [lens_distortion] lens");
        }
        source_->set_lens_distortion(*settings.scene.lens_distortion);  // in its grid: no remap pass
    }
    const auto w = static_cast<std::size_t>(format.width);
    // Per band: 9 rows of the fused loop, 5 more for the general path, then the set's R, G, B and
    // depth rows when the background is sampled row by row (no set pass).
    band_floats_ = (general_path() ? 14 : 9) * w + (set_passes_.empty() ? 4 * w : 0);
    scratch_.assign(band_floats_ * kBands, 0.f);
    background_.create(format.field_height(), 3 * format.width, CV_32FC1);
    background_scratch_.resize(source_->scratch_floats(format.width) * kBands);
    update_foreground_step();
}

void FieldCompositor::update_foreground_step() {
    int step = 0;
    // A background without geometry is at infinity everywhere: the set passes are told so by an
    // empty depth plane rather than one of +inf to read.
    want_depth_ = source_->has_depth() && std::any_of(set_passes_.begin(), set_passes_.end(),
                                                      [](const auto& p) { return p->wants_set_depth(); });
    for (const auto& pass : passes_) {
        want_depth_ = want_depth_ || pass->wants_set_depth();
        const int wanted = pass->previous_foreground_step();
        if (wanted > 0 && (step == 0 || wanted < step)) {
            step = wanted;
        }
    }
    if (step == foreground_step_) {
        return;
    }
    foreground_step_ = step;
    have_previous_foreground_ = false;
    if (step > 0) {
        previous_foreground_.create(format_.field_height(), (format_.width + step - 1) / step, CV_32FC4);
    } else {
        previous_foreground_.release();
    }
}

void FieldCompositor::process(const VideoField& live, const tracking::CameraState& camera, VideoField& out,
                              cv::Mat& matte) {
    const int width = format_.width;
    const int rows = format_.field_height();
    if (live.image.width() != width || live.image.height() != rows) {
        throw std::invalid_argument("compositor: live field is " + std::to_string(live.image.width()) + " x " +
                                    std::to_string(live.image.height()) + ", format " + format_.name + " needs " +
                                    std::to_string(width) + " x " + std::to_string(rows));
    }
    const int parity = format_.interlaced() ? (live.parity != 0 ? 1 : 0) : 0;

    const MonoInstant t0 = now_monotonic();
    // Without a set pass nothing needs the whole set before the rows: each band samples its rows
    // of the set into its own scratch just before keying them, so the set never goes through
    // memory as a field-sized plane (background() renders that plane only when asked).
    const bool set_by_rows = set_passes_.empty();
    background_stale_ = set_by_rows;
    if (set_by_rows) {
        source_->prepare(camera, format_, parity);
    } else {
        render_background_planar(*source_, camera, format_, parity, background_, background_scratch_,
                                 want_depth_ ? &set_depth_ : nullptr);
    }
    for (const auto& pass : set_passes_) {
        pass->run(background_, want_depth_ ? set_depth_ : no_depth_, camera, parity);
    }
    for (const auto& pass : passes_) {
        pass->begin_field(
            camera, parity,
            PreviousField{previous_matte_, have_previous_foreground_ ? previous_foreground_ : no_foreground_,
                          foreground_step_});
    }
    const MonoInstant t1 = now_monotonic();

    out.index = live.index;
    out.parity = live.parity;
    out.interlaced = live.interlaced;
    out.capture = live.capture;
    out.image.create(width, rows);
    matte.create(rows, width, CV_8UC1);

    const auto w = static_cast<std::size_t>(width);
    const bool general = general_path();
    vset::parallel_for(cv::Range(0, kBands), [&](const cv::Range& bands) {
        for (int band = bands.start; band < bands.end; ++band) {
            float* s = scratch_.data() + band_floats_ * static_cast<std::size_t>(band);
            float* __restrict lr = s;
            float* __restrict lg = s + w;
            float* __restrict lb = s + 2 * w;
            float* __restrict orr = s + 3 * w;
            float* __restrict og = s + 4 * w;
            float* __restrict ob = s + 5 * w;
            float* encode_scratch = s + 6 * w;
            float* set_row = s + band_floats_ - 4 * w;  // R, G, B, depth (set_by_rows only)
            float* background_band_scratch =
                background_scratch_.data() + source_->scratch_floats(width) * static_cast<std::size_t>(band);
            // A local copy: its constants stay in registers (stores to the rows cannot alias it).
            const LinearKeyer keyer = keyer_;
            [[maybe_unused]] const bool wide = simd::avx2();
            [[maybe_unused]] const avx2::KeyTerms key_terms = keyer.avx2_terms();
            for (int r = rows * band / kBands; r < rows * (band + 1) / kBands; ++r) {
                codec_.decode(live.image.y.ptr<std::uint8_t>(r), live.image.cb.ptr<std::uint8_t>(r),
                              live.image.cr.ptr<std::uint8_t>(r), width, lr, lg, lb);
                float* __restrict bg = set_by_rows ? set_row : background_.ptr<float>(r);
                const float* depth = nullptr;
                if (set_by_rows) {
                    source_->render_row(r, bg, bg + w, bg + 2 * w, background_band_scratch);
                    if (want_depth_) {
                        source_->depth_row(r, width, set_row + 3 * w);
                        depth = set_row + 3 * w;
                    }
                } else if (want_depth_) {
                    depth = set_depth_.ptr<float>(r);
                }
                std::uint8_t* __restrict m = matte.ptr<std::uint8_t>(r);
                if (general) {
                    KeyedRow row{r, width, s + 9 * w, s + 10 * w, s + 11 * w, s + 12 * w, bg, bg + w, bg + 2 * w};
                    row.set_depth = depth;
                    if (row_keyer_) {
                        row.shadow = row_keyer_->has_shadow_matte() ? s + 13 * w : nullptr;
                        row_keyer_->key_planar_row(parity, r, lr, lg, lb, width, row.fg_r, row.fg_g, row.fg_b,
                                                   row.alpha, row.shadow);
                    } else {
                        key_row(keyer, lr, lg, lb, row);
                    }
                    for (const auto& pass : passes_) {
                        pass->run(row);
                    }
                    if (foreground_step_ > 0) {
                        store_foreground_row(row, foreground_step_, previous_foreground_.ptr<float>(r));
                    }
                    over_row(row, orr, og, ob, m);
                    codec_.encode(orr, og, ob, width, out.image.y.ptr<std::uint8_t>(r),
                                  out.image.cb.ptr<std::uint8_t>(r), out.image.cr.ptr<std::uint8_t>(r), encode_scratch);
                    continue;
                }
                // Four pixels: key, then premultiplied over in linear light.
                const auto over4 = [&](int i) __attribute__((always_inline)) {
                    cv::v_float32x4 fr, fg, fb;
                    const cv::v_float32x4 br = cv::v_load(bg + i);
                    const cv::v_float32x4 bgg = cv::v_load(bg + w + i);
                    const cv::v_float32x4 bb = cv::v_load(bg + 2 * w + i);
                    const cv::v_float32x4 a =
                        keyer.key(cv::v_load(lr + i), cv::v_load(lg + i), cv::v_load(lb + i), fr, fg, fb);
                    const cv::v_float32x4 t = cv::v_setall_f32(1.f) - a;
                    cv::v_store(orr + i, cv::v_fma(t, br, fr));
                    cv::v_store(og + i, cv::v_fma(t, bgg, fg));
                    cv::v_store(ob + i, cv::v_fma(t, bb, fb));
                    return cv::v_trunc(cv::v_fma(a, cv::v_setall_f32(255.f), cv::v_setall_f32(0.5f)));
                };
                int i = 0;
#if defined(VSET_AVX2_KERNELS)
                if (wide) {
                    i = avx2::key_over_row(key_terms, lr, lg, lb, bg, bg + w, bg + 2 * w, width, orr, og, ob, m);
                }
#endif
                for (; i + 8 <= width; i += 8) {
                    cv::v_pack_u_store(m + i, cv::v_pack(over4(i), over4(i + 4)));
                }
                for (; i < width; ++i) {
                    float fr;
                    float fg;
                    float fb;
                    const float a = keyer.key(lr[i], lg[i], lb[i], fr, fg, fb);
                    const float t = 1.f - a;
                    orr[i] = fr + t * bg[i];
                    og[i] = fg + t * bg[w + i];
                    ob[i] = fb + t * bg[2 * w + i];
                    m[i] = static_cast<std::uint8_t>(a * 255.f + 0.5f);
                }
                codec_.encode(orr, og, ob, width, out.image.y.ptr<std::uint8_t>(r), out.image.cb.ptr<std::uint8_t>(r),
                              out.image.cr.ptr<std::uint8_t>(r), encode_scratch);
            }
        }
    });
    if (!passes_.empty()) {
        matte.copyTo(previous_matte_);  // for the passes of the next field (allocated once)
        have_previous_foreground_ = foreground_step_ > 0;
    }
    const MonoInstant t2 = now_monotonic();
    times_.background_ns = (t1 - t0).ns;
    times_.key_composite_ns = (t2 - t1).ns;
}

void FieldCompositor::set_quality(const QualityLevel& level) {
    source_->set_map_step(level.map_step);
    source_->set_quality(level);  // knobs of its own (the ray-traced set's samples)
    for (auto& pass : passes_) {
        if (auto changed = pass->at_quality(level)) {
            pass = std::move(changed);
        }
    }
    for (auto& pass : set_passes_) {
        if (auto changed = pass->at_quality(level)) {
            pass = std::move(changed);
        }
    }
    update_foreground_step();
}

void FieldCompositor::set_keyer(const KeyerSettings& settings) {
    keyer_ = LinearKeyer(settings, format_.matrix);
    if (row_keyer_) {
        row_keyer_ = make_keyer(settings, format_.matrix, clean_plate_);
    }
}

const cv::Mat& FieldCompositor::background() const {
    if (background_stale_) {
        // The rows the last field sampled band by band, again: the background is still prepared
        // for that field and render_row() depends on nothing else.
        const int width = format_.width;
        const auto w = static_cast<std::size_t>(width);
        std::vector<float> scratch(source_->scratch_floats(width));
        for (int r = 0; r < background_.rows; ++r) {
            float* o = background_.ptr<float>(r);
            source_->render_row(r, o, o + w, o + 2 * w, scratch.data());
        }
        background_stale_ = false;
    }
    return background_;
}

std::vector<std::string> FieldCompositor::set_pass_names() const {
    std::vector<std::string> names;
    for (const auto& pass : set_passes_) {
        names.emplace_back(pass->name());
    }
    return names;
}

std::vector<std::string> FieldCompositor::pass_names() const {
    std::vector<std::string> names;
    for (const auto& pass : passes_) {
        names.emplace_back(pass->name());
    }
    return names;
}

}  // namespace vset::render
