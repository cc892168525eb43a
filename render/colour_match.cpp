#include "render/colour_match.hpp"

#include "core/simd.hpp"
#include "render/row_passes_avx2.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string_view>

namespace vset::render {

namespace {

constexpr const char* kChannelNames[3] = {"r", "g", "b"};

float component(const Rgb& c, int i) {
    return i == 0 ? c.r : (i == 1 ? c.g : c.b);
}

std::string number_text(float v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", static_cast<double>(v));
    return buf;
}

// BT.709 luminance of linear RGB: the Y row of the sRGB/BT.709 RGB -> XYZ matrix.
double luminance(const Rgb& c) {
    const LumaCoefficients k = luma_coefficients(Matrix::bt709);
    return static_cast<double>(k.kr) * c.r + (1.0 - k.kr - k.kb) * c.g + static_cast<double>(k.kb) * c.b;
}

}  // namespace

// ---- References -----------------------------------------------------------------------------------

ReferenceCheck check_references(const ColourReferences& refs) {
    const struct {
        const char* name;
        const Rgb* value;
    } all[4] = {{"live_black", &refs.live_black},
                {"live_white", &refs.live_white},
                {"set_black", &refs.set_black},
                {"set_white", &refs.set_white}};
    for (const auto& ref : all) {
        for (int c = 0; c < 3; ++c) {
            const float v = component(*ref.value, c);
            if (!std::isfinite(v)) {
                return {ReferenceCheck::Fault::not_finite, ref.name, kChannelNames[c]};
            }
            if (v < 0.f) {
                return {ReferenceCheck::Fault::negative, ref.name, kChannelNames[c]};
            }
        }
    }
    // Both pairs: a white not clearly above its black (equal, inverted, or a zero channel of a
    // white over a zero black) has no meaningful gain.
    for (int c = 0; c < 3; ++c) {
        if (!(component(refs.live_white, c) - component(refs.live_black, c) > kMinReferenceRange)) {
            return {ReferenceCheck::Fault::range_too_small, "live_white", kChannelNames[c]};
        }
    }
    for (int c = 0; c < 3; ++c) {
        if (!(component(refs.set_white, c) - component(refs.set_black, c) > kMinReferenceRange)) {
            return {ReferenceCheck::Fault::range_too_small, "set_white", kChannelNames[c]};
        }
    }
    return {};
}

std::string ReferenceCheck::message(const ColourReferences& refs) const {
    const std::string where = std::string(reference) + "." + channel;
    const auto value_of = [&](const std::string& name) {
        const int c = std::string_view(channel) == "r" ? 0 : (std::string_view(channel) == "g" ? 1 : 2);
        const Rgb& v = name == "live_black"   ? refs.live_black
                       : name == "live_white" ? refs.live_white
                       : name == "set_black"  ? refs.set_black
                                              : refs.set_white;
        return component(v, c);
    };
    switch (fault) {
        case Fault::none:
            return "colour references are sound";
        case Fault::not_finite:
            return "colour references: " + where + " is not a finite number";
        case Fault::negative:
            return "colour references: " + where + " is negative (" + number_text(value_of(reference)) +
                   "); linear light starts at 0";
        case Fault::range_too_small: {
            const bool live = std::string_view(reference) == "live_white";
            const std::string black = live ? "live_black" : "set_black";
            const float w = value_of(reference);
            const float b = value_of(black);
            return "colour references: " + where + " must exceed " + black + "." + channel + " by more than " +
                   number_text(kMinReferenceRange) + " (white " + number_text(w) + ", black " + number_text(b) +
                   (w < b ? ": inverted)" : (w == b ? ": black point = white point)" : ")"));
        }
    }
    return "colour references: unknown fault";
}

// ---- ColourMatch ------------------------------------------------------------------------------------

ColourMatch::ColourMatch() : ColourMatch(ColourReferences{{0, 0, 0}, {1, 1, 1}, {0, 0, 0}, {1, 1, 1}}) {}

ColourMatch::ColourMatch(const ColourReferences& refs) : refs_(refs) {
    const ReferenceCheck check = check_references(refs);
    if (!check.ok()) {
        throw std::invalid_argument(check.message(refs));
    }
    for (int c = 0; c < 3; ++c) {
        // In double: the opaque references must land on the set's to float precision.
        const double lb = component(refs.live_black, c);
        const double lw = component(refs.live_white, c);
        const double sb = component(refs.set_black, c);
        const double sw = component(refs.set_white, c);
        const double gain = (sw - sb) / (lw - lb);
        gain_[c] = static_cast<float>(gain);
        offset_[c] = static_cast<float>(sb - gain * lb);
    }
}

std::optional<ColourMatch> ColourMatch::try_make(const ColourReferences& refs, ReferenceCheck* why) {
    const ReferenceCheck check = check_references(refs);
    if (why != nullptr) {
        *why = check;
    }
    if (!check.ok()) {
        return std::nullopt;
    }
    return ColourMatch(refs);
}

void ColourMatch::apply(float* r, float* g, float* b, const float* alpha, int width) const {
    int i = 0;
#if defined(VSET_AVX2_KERNELS)
    if (simd::avx2()) {
        i = avx2::gain_offset_row(r, g, b, alpha, width, gain_, offset_);
    }
#endif
    for (; i + 4 <= width; i += 4) {
        cv::v_float32x4 vr = cv::v_load(r + i);
        cv::v_float32x4 vg = cv::v_load(g + i);
        cv::v_float32x4 vb = cv::v_load(b + i);
        apply(vr, vg, vb, cv::v_load(alpha + i));
        cv::v_store(r + i, vr);
        cv::v_store(g + i, vg);
        cv::v_store(b + i, vb);
    }
    for (; i < width; ++i) {
        const float a = alpha[i];
        r[i] = std::max(0.f, r[i] * gain_[0] + a * offset_[0]);
        g[i] = std::max(0.f, g[i] * gain_[1] + a * offset_[1]);
        b[i] = std::max(0.f, b[i] * gain_[2] + a * offset_[2]);
    }
}

Rgb ColourMatch::map(const Rgb& c) const {
    return {std::max(0.f, c.r * gain_[0] + offset_[0]), std::max(0.f, c.g * gain_[1] + offset_[1]),
            std::max(0.f, c.b * gain_[2] + offset_[2])};
}

// ---- PatchMeter --------------------------------------------------------------------------------------

PatchMeter::PatchMeter(const PatchMeterSettings& settings) : settings_(settings) {
    if (!(settings.clip_low < settings.clip_high) || !(settings.trim >= 0.0 && settings.trim < 0.5) ||
        !(settings.max_clipped_fraction >= 0.0 && settings.max_clipped_fraction <= 1.0)) {
        throw std::invalid_argument(
            "patch meter: needs clip_low < clip_high, 0 <= trim < 0.5 and 0 <= max_clipped_fraction <= 1");
    }
}

PatchMeasurement PatchMeter::begin(const cv::Rect& region, int cols, int rows) {
    PatchMeasurement m;
    if (region.width <= 0 || region.height <= 0) {
        m.problem = "empty region";
        return m;
    }
    if ((region & cv::Rect(0, 0, cols, rows)) != region) {
        m.problem = "region outside the image";
        return m;
    }
    m.pixels = region.area();
    for (auto& s : samples_) {
        s.clear();
        s.reserve(static_cast<std::size_t>(m.pixels));  // grows only for a larger patch
    }
    clipped_ = 0;
    return m;
}

void PatchMeter::add(float r, float g, float b) {
    const float v[3] = {r, g, b};
    bool clipped = false;
    for (int c = 0; c < 3; ++c) {
        if (std::isfinite(v[c])) {
            samples_[c].push_back(v[c]);
            clipped = clipped || v[c] <= settings_.clip_low || v[c] >= settings_.clip_high;
        } else {
            clipped = true;
        }
    }
    clipped_ += clipped ? 1 : 0;
}

PatchMeasurement PatchMeter::finish(PatchMeasurement m) {
    m.clipped_fraction = static_cast<double>(clipped_) / m.pixels;
    float mean[3];
    for (int c = 0; c < 3; ++c) {
        std::vector<float>& s = samples_[c];
        const std::size_t n = s.size();
        if (n == 0) {
            m.problem = "no finite samples";
            return m;
        }
        // Drop `k` samples at each end: two partial sorts, O(n).
        std::size_t k = static_cast<std::size_t>(settings_.trim * static_cast<double>(n));
        k = std::min(k, (n - 1) / 2);
        if (k > 0) {
            std::nth_element(s.begin(), s.begin() + static_cast<std::ptrdiff_t>(k), s.end());
            std::nth_element(s.begin() + static_cast<std::ptrdiff_t>(k), s.begin() + static_cast<std::ptrdiff_t>(n - k),
                             s.end());
        }
        double sum = 0.0;
        for (std::size_t i = k; i < n - k; ++i) {
            sum += s[i];
        }
        mean[c] = static_cast<float>(sum / static_cast<double>(n - 2 * k));
    }
    m.value = Rgb{mean[0], mean[1], mean[2]};
    if (m.clipped_fraction > settings_.max_clipped_fraction) {
        m.problem = "mostly clipped";
        return m;
    }
    m.valid = true;
    return m;
}

PatchMeasurement PatchMeter::measure(const cv::Mat& rgb, const cv::Rect& region) {
    if (rgb.type() != CV_32FC3) {
        PatchMeasurement m;
        m.problem = "image is not CV_32FC3";
        return m;
    }
    PatchMeasurement m = begin(region, rgb.cols, rgb.rows);
    if (m.pixels == 0) {
        return m;
    }
    for (int y = region.y; y < region.y + region.height; ++y) {
        const float* p = rgb.ptr<float>(y) + 3 * region.x;
        for (int x = 0; x < region.width; ++x, p += 3) {
            add(p[0], p[1], p[2]);
        }
    }
    return finish(m);
}

PatchMeasurement PatchMeter::measure_planar(const cv::Mat& planar, const cv::Rect& region) {
    if (planar.type() != CV_32FC1 || planar.cols % 3 != 0) {
        PatchMeasurement m;
        m.problem = "image is not row-planar CV_32FC1 (3 * width columns)";
        return m;
    }
    const int width = planar.cols / 3;
    PatchMeasurement m = begin(region, width, planar.rows);
    if (m.pixels == 0) {
        return m;
    }
    for (int y = region.y; y < region.y + region.height; ++y) {
        const float* r = planar.ptr<float>(y);
        for (int x = region.x; x < region.x + region.width; ++x) {
            add(r[x], r[width + x], r[2 * width + x]);
        }
    }
    return finish(m);
}

PatchMeasurement PatchMeter::measure(const Image422& image, const RowCodec& codec, const cv::Rect& region) {
    PatchMeasurement m = begin(region, image.width(), image.height());
    if (m.pixels == 0) {
        return m;
    }
    // Decode from an even column (co-sited chroma) to one chroma sample past the region, so odd
    // pixels at its right edge interpolate as they do in a full-row decode.
    const int x0 = region.x & ~1;
    const int x1 = std::min(image.width(), ((region.x + region.width + 1) & ~1) + 2);
    const int n = x1 - x0;
    decoded_.resize(std::max(decoded_.size(), 3 * static_cast<std::size_t>(n)));
    float* r = decoded_.data();
    float* g = r + n;
    float* b = g + n;
    for (int y = region.y; y < region.y + region.height; ++y) {
        codec.decode(image.y.ptr<std::uint8_t>(y) + x0, image.cb.ptr<std::uint8_t>(y) + x0 / 2,
                     image.cr.ptr<std::uint8_t>(y) + x0 / 2, n, r, g, b);
        for (int x = region.x - x0; x < region.x - x0 + region.width; ++x) {
            add(r[x], g[x], b[x]);
        }
    }
    return finish(m);
}

// ---- FieldColourMatch ---------------------------------------------------------------------------------

bool FieldColourMatch::update(const ColourReferences& measured) {
    ReferenceCheck why;
    std::optional<ColourMatch> next = ColourMatch::try_make(measured, &why);
    if (!next) {
        ++rejected_degenerate_;
        last_rejection_ = why;
        return false;
    }
    match_ = *next;
    ++accepted_;
    return true;
}

bool FieldColourMatch::update_live(const PatchMeasurement& black, const PatchMeasurement& white) {
    if (!black.valid || !white.valid) {
        ++rejected_unmeasured_;
        return false;
    }
    ColourReferences refs = match_.references();
    refs.live_black = black.value;
    refs.live_white = white.value;
    return update(refs);
}

// ---- Realism ------------------------------------------------------------------------------------------

bool chromaticity_of(const Rgb& c, Chromaticity& xy) {
    // Linear sRGB / BT.709 primaries, D65 white -> CIE 1931 XYZ (IEC 61966-2-1); the Y row is the
    // BT.709 luma weights.
    const double x = 0.4124 * c.r + 0.3576 * c.g + 0.1805 * c.b;
    const double y = luminance(c);
    const double z = 0.0193 * c.r + 0.1192 * c.g + 0.9505 * c.b;
    const double sum = x + y + z;
    if (!(sum > 0.0) || !std::isfinite(sum)) {
        return false;
    }
    xy = {x / sum, y / sum};
    return true;
}

double planckian_duv(const Chromaticity& xy) {
    // Y. Ohno, "Practical Use and Calculation of CCT and Duv", LEUKOS 10(1):47-55, 2014, eq. 4-5:
    // the locus's distance from (0.292, 0.24) in CIE 1960 uv as a polynomial of the angle.
    const double d = -2.0 * xy.x + 12.0 * xy.y + 3.0;
    const double u = 4.0 * xy.x / d;
    const double v = 6.0 * xy.y / d;
    const double l_fp = std::hypot(u - 0.292, v - 0.24);
    if (!(l_fp > 0.0) || !std::isfinite(l_fp)) {
        return 0.0;
    }
    const double a = std::acos((u - 0.292) / l_fp);
    constexpr double k[7] = {-0.471106, 1.925865, -2.4243787, 1.5317403, -0.5179722, 0.0893944, -0.00616793};
    double l_bb = 0.0;
    for (int i = 6; i >= 0; --i) {
        l_bb = l_bb * a + k[i];
    }
    return l_fp - l_bb;
}

CctEstimate mccamy_cct(const Chromaticity& xy) {
    // C. S. McCamy, "Correlated color temperature as an explicit function of chromaticity
    // coordinates", Color Research & Application 17(2):142-144, 1992:
    //   n = (x - 0.3320) / (0.1858 - y),  CCT = 449 n^3 + 3525 n^2 + 6823.3 n + 5520.33 K,
    // within a few kelvin of the exact CCT near the Planckian locus from about 2000 to 12500 K.
    const double n = (xy.x - 0.3320) / (0.1858 - xy.y);
    const double k = ((449.0 * n + 3525.0) * n + 6823.3) * n + 5520.33;
    CctEstimate e;
    e.duv = planckian_duv(xy);
    e.near_locus = std::abs(e.duv) <= kMaxCctDuv;
    if (!std::isfinite(k)) {  // y at the formula's pole: far off the locus
        e.kelvin = n > 0 ? kCctMaxK : kCctMinK;
        return e;
    }
    e.kelvin = std::clamp(k, kCctMinK, kCctMaxK);
    e.in_range = k >= kCctMinK && k <= kCctMaxK;
    return e;
}

CctEstimate correlated_colour_temperature(const Rgb& linear) {
    Chromaticity xy;
    if (!chromaticity_of(linear, xy)) {
        CctEstimate none;
        none.kelvin = kCctMinK;
        return none;
    }
    return mccamy_cct(xy);
}

RealismReport realism(const Rgb& live_white, const Rgb& set_white) {
    RealismReport rep;
    const double y_live = luminance(live_white);
    const double y_set = luminance(set_white);
    Chromaticity xy_live;
    Chromaticity xy_set;
    if (!(y_live > 0.0 && y_set > 0.0 && std::isfinite(y_live) && std::isfinite(y_set)) ||
        !chromaticity_of(live_white, xy_live) || !chromaticity_of(set_white, xy_set)) {
        return rep;
    }
    rep.valid = true;
    rep.intensity_ratio = y_live / y_set;
    rep.intensity_error_percent = 100.0 * (rep.intensity_ratio - 1.0);
    rep.intensity_detectable =
        rep.intensity_ratio - 1.0 >= kBrighterDetectable || rep.intensity_ratio - 1.0 <= -kDarkerDetectable;

    const CctEstimate live = mccamy_cct(xy_live);
    const CctEstimate set = mccamy_cct(xy_set);
    rep.cct_live_k = live.kelvin;
    rep.cct_set_k = set.kelvin;
    rep.cct_reliable = live.reliable() && set.reliable();
    rep.duv_shift = live.duv - set.duv;
    rep.mired_shift = 1e6 / live.kelvin - 1e6 / set.kelvin;
    rep.chromaticity_detectable =
        rep.mired_shift <= -kBlueShiftDetectableMired || rep.mired_shift >= kRedShiftDetectableMired;
    return rep;
}

}  // namespace vset::render
