#include "render/colour_match_pass.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "core/log.hpp"
#include "render/scene.hpp"
#include "render/video_polygon.hpp"

namespace vset::render {

namespace {

// An opaque live pixel: the card is in front of the screen; edges and the screen are left out.
constexpr float kOpaque = 0.98f;
// Fewer samples than this do not measure a white.
constexpr int kMinSamples = 4;

std::string report_text(const RealismReport& r) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "%+.1f %% luminance, %+.1f mired (%s)", r.intensity_error_percent, r.mired_shift,
                  r.intensity_detectable || r.chromaticity_detectable ? "detectable" : "not detectable");
    return buf;
}

}  // namespace

ColourMatchPass::ColourMatchPass(const ColourReferences& refs, const std::optional<ColourProbe>& probe,
                                 const VideoFormat& format)
    : field_(ColourMatch(refs)), probe_(probe), format_(format) {
    if (probe_ && !(probe_->radius_m > 0.0 && std::isfinite(probe_->radius_m))) {
        throw std::invalid_argument("colour_match: probe_radius_m must be > 0");
    }
    if (probe_) {
        sums_.resize(static_cast<std::size_t>(std::max(0, format.field_height())));
    }
}

std::string_view ColourMatchPass::name() const {
    return effect_name(Effect::colour_match);
}

std::string ColourMatchPass::describe() const {
    const ColourReferences& r = field_.match().references();
    std::string d = "live white against the set's: " + report_text(realism(r.live_white, r.set_white)) +
                    " before matching, " + report_text(realism(field_.match().map(r.live_white), r.set_white)) +
                    " after";
    if (probe_) {
        char buf[160];
        std::snprintf(buf, sizeof buf, "; judged every field at the white probe (%.2f, %.2f, %.2f) m%s",
                      probe_->point.x, probe_->point.y, probe_->point.z,
                      probe_->adapt ? ", which also sets the white references" : "");
        d += buf;
    }
    return d;
}

ColourMatchPass::Window ColourMatchPass::place(const tracking::CameraState& camera, int parity) const {
    Window w;
    if (!probe_ || !camera_usable(camera) || sums_.empty()) {
        return w;
    }
    const tracking::Intrinsics k = intrinsics_of(camera, format_);
    const glm::dvec3 forward = glm::normalize(camera.pose.orientation) * glm::dvec3(0.0, 1.0, 0.0);
    const double depth = glm::dot(probe_->point - camera.pose.position, forward);
    const auto uv = tracking::project_point(k, camera.pose, probe_->point);
    if (!uv || !(depth > probe_->radius_m)) {
        return w;
    }
    const double radius_u = k.fx * probe_->radius_m / depth;
    const double radius_v = k.fy * probe_->radius_m / depth;
    const FieldLines lines = field_lines(format_, parity);
    // Pixel centres inside the square: column c at u = c + 0.5, field row r at v = a (r + 0.5) + b.
    const auto clamp = [](double v, int hi) { return static_cast<int>(std::clamp(v, 0.0, static_cast<double>(hi))); };
    w.col0 = clamp(std::ceil(uv->x - radius_u - 0.5), format_.width);
    w.col1 = clamp(std::floor(uv->x + radius_u - 0.5) + 1.0, format_.width);
    const double r_lo = (uv->y - radius_v - lines.b) / lines.a - 0.5;
    const double r_hi = (uv->y + radius_v - lines.b) / lines.a - 0.5;
    const int rows = static_cast<int>(sums_.size());
    w.row0 = clamp(std::ceil(r_lo), rows);
    w.row1 = clamp(std::floor(r_hi) + 1.0, rows);
    w.active = w.col1 > w.col0 && w.row1 > w.row0;
    return w;
}

void ColourMatchPass::judge() {
    RowSums total;
    for (int r = window_.row0; r < window_.row1; ++r) {
        const RowSums& s = sums_[static_cast<std::size_t>(r)];
        for (int c = 0; c < 3; ++c) {
            total.live[c] += s.live[c];
            total.set[c] += s.set[c];
        }
        total.live_n += s.live_n;
        total.set_n += s.set_n;
    }
    if (total.set_n < kMinSamples) {
        ++stats_.unmeasured;
        return;
    }
    if (total.live_n < kMinSamples) {
        ++stats_.no_live_white;
        return;
    }
    const auto mean = [](const double* sum, int n) {
        return Rgb{static_cast<float>(sum[0] / n), static_cast<float>(sum[1] / n), static_cast<float>(sum[2] / n)};
    };
    const Rgb live = mean(total.live, total.live_n);
    const Rgb set = mean(total.set, total.set_n);
    if (probe_->adapt) {
        ColourReferences refs = field_.match().references();
        refs.live_white = live;
        refs.set_white = set;
        if (field_.update(refs)) {
            ++stats_.adopted;
        } else {
            ++stats_.rejected;
        }
    }
    const RealismReport report = realism(field_.match().map(live), set);
    if (!report.valid) {
        ++stats_.unmeasured;
        return;
    }
    ++stats_.judged;
    stats_.intensity_detectable += report.intensity_detectable ? 1 : 0;
    stats_.chromaticity_detectable += report.chromaticity_detectable ? 1 : 0;
    stats_.last = report;
    const bool detectable = report.intensity_detectable || report.chromaticity_detectable;
    if (detectable != detectable_ || stats_.judged == 1) {
        // Only on a change of verdict: a few lines a show, not one per field.
        (detectable ? log::warning : log::notice)("colour_match: the live white at the probe is " +
                                                  report_text(report) + " against the set's");
    }
    detectable_ = detectable;
}

void ColourMatchPass::begin_field(const tracking::CameraState& camera, int parity, const PreviousField&) {
    if (!probe_) {
        return;
    }
    if (started_) {  // the field before's probe
        if (window_.active) {
            judge();
        } else {
            ++stats_.unmeasured;
        }
    }
    started_ = true;
    window_ = place(camera, parity);
    for (int r = window_.row0; r < window_.row1; ++r) {
        sums_[static_cast<std::size_t>(r)] = RowSums{};
    }
}

void ColourMatchPass::run(const KeyedRow& row) const {
    if (window_.active && row.row >= window_.row0 && row.row < window_.row1) {
        RowSums& s = sums_[static_cast<std::size_t>(row.row)];
        for (int c = window_.col0; c < window_.col1; ++c) {
            const float a = row.alpha[c];
            if (a >= kOpaque && a <= 1.5f) {
                s.live[0] += row.fg_r[c] / a;
                s.live[1] += row.fg_g[c] / a;
                s.live[2] += row.fg_b[c] / a;
                ++s.live_n;
            }
            if (std::isfinite(row.bg_r[c]) && std::isfinite(row.bg_g[c]) && std::isfinite(row.bg_b[c])) {
                s.set[0] += row.bg_r[c];
                s.set[1] += row.bg_g[c];
                s.set[2] += row.bg_b[c];
                ++s.set_n;
            }
        }
    }
    field_.match().apply(row.fg_r, row.fg_g, row.fg_b, row.alpha, row.width);
}

std::string ColourMatchPass::status() const {
    if (!probe_) {
        return {};
    }
    const auto pct = [&](std::uint64_t n) {
        return stats_.judged > 0 ? 100.0 * static_cast<double>(n) / static_cast<double>(stats_.judged) : 0.0;
    };
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "realism: %llu fields judged (%.0f %% intensity, %.0f %% chromaticity detectable), %llu unmeasured",
                  static_cast<unsigned long long>(stats_.judged), pct(stats_.intensity_detectable),
                  pct(stats_.chromaticity_detectable),
                  static_cast<unsigned long long>(stats_.unmeasured + stats_.no_live_white));
    std::string s = buf;
    if (stats_.judged > 0) {
        s += ", last " + report_text(stats_.last);
    }
    return s;
}

}  // namespace vset::render
