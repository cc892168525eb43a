#include "render/keyers.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include <opencv2/core/hal/intrin.hpp>

namespace vset::render {

namespace {

using V4 = cv::v_float32x4;
using keying::splat;
using keying::vmax;
using keying::vmin;

constexpr int kPlatePlanes = 4;  // R, G, B, gain / d(plate)

inline float load(const float* p, float) {
    return *p;
}
inline V4 load(const float* p, const V4&) {
    return cv::v_load(p);
}
inline void store(float* p, float v) {
    *p = v;
}
inline void store(float* p, const V4& v) {
    cv::v_store(p, v);
}

// Runs `pixel(i, r, g, b, fr, fg, fb, shadow, want_shadow) -> alpha` over a row: four lanes at a
// time, then the same generic code on floats for the tail. `want_shadow` is a compile-time
// std::bool_constant, so the shadow maths is absent from rows that do not ask for it.
template <bool kShadow, class Pixel>
void run_row(const Pixel& pixel, const float* __restrict r, const float* __restrict g, const float* __restrict b,
             int width, float* __restrict fr, float* __restrict fg, float* __restrict fb, float* __restrict alpha,
             float* __restrict shadow) {
    constexpr std::bool_constant<kShadow> want_shadow{};
    int i = 0;
    for (; i + 4 <= width; i += 4) {
        V4 vr, vg, vb, vs;
        store(alpha + i,
              pixel(i, cv::v_load(r + i), cv::v_load(g + i), cv::v_load(b + i), vr, vg, vb, vs, want_shadow));
        store(fr + i, vr);
        store(fg + i, vg);
        store(fb + i, vb);
        if constexpr (kShadow) {
            store(shadow + i, vs);
        }
    }
    for (; i < width; ++i) {
        float sr, sg, sb, ss;
        alpha[i] = pixel(i, r[i], g[i], b[i], sr, sg, sb, ss, want_shadow);
        fr[i] = sr;
        fg[i] = sg;
        fb[i] = sb;
        if constexpr (kShadow) {
            shadow[i] = ss;
        }
    }
}

// The linear and binary keyers have no shadow matte: a row that asks for one gets zeros.
template <class Lanes>
void key_without_shadow(const Lanes& keyer, const float* r, const float* g, const float* b, int width, float* fr,
                        float* fg, float* fb, float* alpha, float* shadow) {
    const auto pixel = [&keyer](int, auto in_r, auto in_g, auto in_b, auto& out_r, auto& out_g, auto& out_b, auto&,
                                auto) { return keyer.key(in_r, in_g, in_b, out_r, out_g, out_b); };
    run_row<false>(pixel, r, g, b, width, fr, fg, fb, alpha, nullptr);
    if (shadow != nullptr) {
        std::fill_n(shadow, width, 0.f);
    }
}

// 1 - Y / ((1 - alpha) * Yp), clamped to [0, 1], written so that it cannot divide by 0 (opaque
// pixels, where the screen is not seen, give 0); then cored below the noise floor.
template <class V>
V shadow_matte(V alpha, V y, V y_plate, float floor, float inv_floor) {
    const V zero = splat(0.f, y);
    const V one = splat(1.f, y);
    const V seen = (one - alpha) * y_plate;  // the plate's light the key lets through
    const V s = vmin(one, vmax(zero, seen - y) / vmax(seen, splat(1e-6f, y)));
    return s * vmin(one, vmax(zero, (s - splat(floor, y)) * splat(inv_floor, y)));
}

void check_plate_image(const cv::Mat& m, const char* which) {
    if (m.empty() || m.type() != CV_32FC3 || m.cols <= 0) {
        throw std::invalid_argument(std::string("clean plate: the ") + which +
                                    " plate must be a non-empty CV_32FC3 image (linear RGB)");
    }
}

// Plate rows -> planar rows of the plate's R, G, B and gain / d(plate); returns how many pixels
// were not screen-like and took the backing instead.
std::int64_t build_planes(const cv::Mat& plate, const KeyerSettings& s, cv::Mat& planes) {
    const int w = plate.cols;
    planes.create(plate.rows, kPlatePlanes * w, CV_32FC1);
    std::int64_t substituted = 0;
    for (int row = 0; row < plate.rows; ++row) {
        const auto* in = plate.ptr<cv::Vec3f>(row);
        float* out = planes.ptr<float>(row);
        for (int x = 0; x < w; ++x) {
            const bool finite = std::isfinite(in[x][0]) && std::isfinite(in[x][1]) && std::isfinite(in[x][2]);
            float r = std::max(0.f, in[x][0]);
            float g = std::max(0.f, in[x][1]);
            float b = std::max(0.f, in[x][2]);
            if (!finite || !(g - std::max(r, b) >= kMinScreenLevel)) {
                r = s.backing.r;
                g = s.backing.g;
                b = s.backing.b;
                ++substituted;
            }
            out[x] = r;
            out[w + x] = g;
            out[2 * w + x] = b;
            out[3 * w + x] = s.gain / (g - std::max(r, b));
        }
    }
    return substituted;
}

}  // namespace

void LinearRowKeyer::key_planar_row(int, int, const float* r, const float* g, const float* b, int width, float* fg_r,
                                    float* fg_g, float* fg_b, float* alpha, float* shadow) const {
    // A local copy: its constants stay in registers (stores to the rows cannot alias it).
    const LinearKeyer keyer = keyer_;
    key_without_shadow(keyer, r, g, b, width, fg_r, fg_g, fg_b, alpha, shadow);
}

BinaryKeyer::BinaryKeyer(const KeyerSettings& s, Matrix) : settings_(s) {
    validate_keyer_settings(s);
    const float screen_level = s.backing.g - std::max(s.backing.r, s.backing.b);
    cut_ = s.threshold * screen_level / s.gain;
    spill_ = s.spill;
}

void BinaryKeyer::key_planar_row(int, int, const float* r, const float* g, const float* b, int width, float* fg_r,
                                 float* fg_g, float* fg_b, float* alpha, float* shadow) const {
    const BinaryKeyer& keyer = *this;
    key_without_shadow(keyer, r, g, b, width, fg_r, fg_g, fg_b, alpha, shadow);
}

CleanPlate clean_plate_from_fields(std::span<const VideoField> fields, Matrix matrix) {
    if (fields.empty()) {
        throw std::invalid_argument("clean plate: no fields to average");
    }
    const int w = fields.front().image.width();
    const int rows = fields.front().image.height();
    const RowCodec codec(matrix);
    cv::Mat sum[2];
    int count[2] = {0, 0};
    std::vector<float> rgb(3 * static_cast<std::size_t>(w));
    for (const VideoField& f : fields) {
        if (f.image.width() != w || f.image.height() != rows || w <= 0 || rows <= 0) {
            throw std::invalid_argument("clean plate: fields of different sizes (or empty)");
        }
        const int p = f.parity != 0 ? 1 : 0;
        if (sum[p].empty()) {
            sum[p] = cv::Mat::zeros(rows, w, CV_32FC3);
        }
        ++count[p];
        for (int row = 0; row < rows; ++row) {
            float* r = rgb.data();
            float* g = r + w;
            float* b = g + w;
            codec.decode(f.image.y.ptr<std::uint8_t>(row), f.image.cb.ptr<std::uint8_t>(row),
                         f.image.cr.ptr<std::uint8_t>(row), w, r, g, b);
            auto* acc = sum[p].ptr<cv::Vec3f>(row);
            for (int x = 0; x < w; ++x) {
                acc[x] += cv::Vec3f(r[x], g[x], b[x]);
            }
        }
    }
    CleanPlate plate;
    for (int p = 0; p < 2; ++p) {
        if (count[p] > 0) {
            sum[p] *= 1.0 / count[p];
        }
    }
    // One parity present: it serves both.
    plate.even = count[0] > 0 ? sum[0] : sum[1];
    plate.odd = count[0] > 0 ? sum[1] : cv::Mat();
    return plate;
}

CleanPlateKeyer::CleanPlateKeyer(const KeyerSettings& s, Matrix matrix, const CleanPlate& plate)
    : settings_(s), shadow_floor_(s.shadow_floor) {
    validate_keyer_settings(s);
    terms_ = key_terms(s, matrix);
    // Floor 0: no coring (the ramp is a step at 0, which only 0 itself is below).
    inv_shadow_floor_ = 1.f / std::max(s.shadow_floor, 1e-30f);
    check_plate_image(plate.even, "even");
    width_ = plate.even.cols;
    rows_ = plate.even.rows;
    substituted_ = build_planes(plate.even, s, planes_[0]);
    if (!plate.odd.empty()) {
        check_plate_image(plate.odd, "odd");
        if (plate.odd.size() != plate.even.size()) {
            throw std::invalid_argument("clean plate: the odd plate is " + std::to_string(plate.odd.cols) + " x " +
                                        std::to_string(plate.odd.rows) + ", the even one " + std::to_string(width_) +
                                        " x " + std::to_string(rows_));
        }
        substituted_ += build_planes(plate.odd, s, planes_[1]);
    }
}

const float* CleanPlateKeyer::plate_row(int parity, int field_row) const {
    const cv::Mat& m = parity != 0 && !planes_[1].empty() ? planes_[1] : planes_[0];
    return m.ptr<float>(field_row);
}

void CleanPlateKeyer::key_planar_row(int parity, int field_row, const float* r, const float* g, const float* b,
                                     int width, float* fg_r, float* fg_g, float* fg_b, float* alpha,
                                     float* shadow) const {
    if (width != width_ || field_row < 0 || field_row >= rows_) {
        throw std::invalid_argument("clean-plate keyer: row " + std::to_string(field_row) + " of width " +
                                    std::to_string(width) + " is outside the " + std::to_string(width_) + " x " +
                                    std::to_string(rows_) + " plate");
    }
    const auto w = static_cast<std::size_t>(width);
    const float* __restrict pr = plate_row(parity, field_row);
    const float* __restrict pg = pr + w;
    const float* __restrict pb = pr + 2 * w;
    const float* __restrict pk = pr + 3 * w;
    // Locals: the constants stay in registers (stores to the rows cannot alias them).
    const keying::Terms k = terms_;
    const float floor = shadow_floor_;
    const float inv_floor = inv_shadow_floor_;
    const auto pixel = [&](int i, auto vr, auto vg, auto vb, auto& fr, auto& fg, auto& fb, auto& sh, auto want_shadow) {
        const auto br = load(pr + i, vr);
        const auto bg = load(pg + i, vr);
        const auto bb = load(pb + i, vr);
        const auto a = keying::colour_difference_key(vr, vg, vb, br, bg, bb, load(pk + i, vr), k, fr, fg, fb);
        if constexpr (decltype(want_shadow)::value) {
            const auto y = splat(k.kr, vr) * vr + splat(k.kg, vr) * vg + splat(k.kb, vr) * vb;
            const auto y_plate = splat(k.kr, vr) * br + splat(k.kg, vr) * bg + splat(k.kb, vr) * bb;
            sh = shadow_matte(a, y, y_plate, floor, inv_floor);
        }
        return a;
    };
    if (shadow != nullptr) {
        run_row<true>(pixel, r, g, b, width, fg_r, fg_g, fg_b, alpha, shadow);
    } else {
        run_row<false>(pixel, r, g, b, width, fg_r, fg_g, fg_b, alpha, nullptr);
    }
}

std::unique_ptr<Keyer> make_keyer(const KeyerSettings& settings, Matrix matrix, const CleanPlate* clean_plate) {
    switch (settings.type) {
        case KeyerType::binary:
            return std::make_unique<BinaryKeyer>(settings, matrix);
        case KeyerType::clean_plate:
            if (clean_plate == nullptr) {
                throw std::invalid_argument("keyer type clean_plate needs a clean plate of the empty screen");
            }
            return std::make_unique<CleanPlateKeyer>(settings, matrix, *clean_plate);
        case KeyerType::linear:
            break;
    }
    return std::make_unique<LinearRowKeyer>(settings, matrix);
}

void key_field(const Keyer& keyer, const RowCodec& codec, const VideoField& field, cv::Mat& alpha, cv::Mat& foreground,
               cv::Mat* shadow) {
    const int w = field.image.width();
    const int rows = field.image.height();
    alpha.create(rows, w, CV_32FC1);
    foreground.create(rows, w, CV_32FC3);
    if (shadow != nullptr) {
        shadow->create(rows, w, CV_32FC1);
    }
    const auto n = static_cast<std::size_t>(w);
    std::vector<float> scratch(6 * n);
    float* r = scratch.data();
    float* g = r + n;
    float* b = g + n;
    float* fr = b + n;
    float* fg = fr + n;
    float* fb = fg + n;
    for (int row = 0; row < rows; ++row) {
        codec.decode(field.image.y.ptr<std::uint8_t>(row), field.image.cb.ptr<std::uint8_t>(row),
                     field.image.cr.ptr<std::uint8_t>(row), w, r, g, b);
        keyer.key_planar_row(field.parity, row, r, g, b, w, fr, fg, fb, alpha.ptr<float>(row),
                             shadow != nullptr ? shadow->ptr<float>(row) : nullptr);
        auto* out = foreground.ptr<cv::Vec3f>(row);
        for (int x = 0; x < w; ++x) {
            out[x] = cv::Vec3f(fr[x], fg[x], fb[x]);
        }
    }
}

}  // namespace vset::render
