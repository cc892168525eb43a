#include "tracking/lens.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include "config/reader.hpp"
#include "tracking/camera.hpp"

namespace vset::tracking {

namespace {

// Wide enough for unsigned 24-bit counts and for hubs that report them signed around zero.
constexpr double kCountLimit = 16777216.0;
constexpr std::size_t kMaxEntries = 4096;

// Linear interpolation over the table (x[i], y[i]) whose x is strictly increasing when read in
// order, or when read backwards if `reversed`; clamped at the ends. Index arithmetic instead of a
// reversed copy keeps the per-field call allocation-free.
double interpolate(const std::vector<double>& xv, const std::vector<double>& yv, bool reversed, double x,
                   bool* clamped) {
    const std::size_t n = xv.size();
    auto at = [&](const std::vector<double>& v, std::size_t i) { return reversed ? v[n - 1 - i] : v[i]; };
    bool outside = false;
    double y = 0.0;
    if (std::isnan(x) || x <= at(xv, 0)) {
        outside = std::isnan(x) || x < at(xv, 0);
        y = at(yv, 0);
    } else if (x >= at(xv, n - 1)) {
        outside = x > at(xv, n - 1);
        y = at(yv, n - 1);
    } else {
        // Bisect for the segment x[lo] <= x < x[hi]; the checks above guarantee it is inside.
        std::size_t lo = 0;
        std::size_t hi = n - 1;
        while (hi - lo > 1) {
            const std::size_t mid = lo + (hi - lo) / 2;
            if (at(xv, mid) <= x) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        const double x0 = at(xv, lo);
        const double x1 = at(xv, hi);
        const double u = (x - x0) / (x1 - x0);
        y = at(yv, lo) + (at(yv, hi) - at(yv, lo)) * u;
    }
    if (clamped) {
        *clamped = outside;
    }
    return y;
}

}  // namespace

LensTable::LensTable(std::vector<double> zoom_counts, std::vector<double> hfov_rad)
    : zoom_(std::move(zoom_counts)), hfov_(std::move(hfov_rad)) {
    if (zoom_.size() != hfov_.size()) {
        throw std::invalid_argument("lens table: " + std::to_string(zoom_.size()) + " zoom entries but " +
                                    std::to_string(hfov_.size()) + " field-of-view entries");
    }
    if (zoom_.size() < 2) {
        throw std::invalid_argument("lens table: needs at least 2 entries");
    }
    for (std::size_t i = 0; i < zoom_.size(); ++i) {
        if (!std::isfinite(zoom_[i]) || (i > 0 && !(zoom_[i] > zoom_[i - 1]))) {
            throw std::invalid_argument("lens table: zoom counts must be finite and strictly increasing (entry " +
                                        std::to_string(i) + ")");
        }
        if (!(hfov_[i] > 0.0 && hfov_[i] < std::numbers::pi)) {
            throw std::invalid_argument(
                "lens table: field of view must lie strictly between 0 and 180 degrees (entry " + std::to_string(i) +
                ")");
        }
    }
    const bool increasing = hfov_[1] > hfov_[0];
    for (std::size_t i = 1; i < hfov_.size(); ++i) {
        if (increasing ? !(hfov_[i] > hfov_[i - 1]) : !(hfov_[i] < hfov_[i - 1])) {
            throw std::invalid_argument("lens table: field of view must be strictly monotonic (entry " +
                                        std::to_string(i) + ")");
        }
    }
}

double LensTable::hfov_for_zoom(double zoom_counts, bool* clamped) const {
    if (empty()) {
        // 0 is the TrackingSample convention for "not reported".
        if (clamped) {
            *clamped = false;
        }
        return 0.0;
    }
    return interpolate(zoom_, hfov_, false, zoom_counts, clamped);
}

double LensTable::zoom_for_hfov(double hfov_rad, bool* clamped) const {
    if (empty()) {
        if (clamped) {
            *clamped = false;
        }
        return 0.0;
    }
    // Wide-to-narrow tables (the usual case) decrease in field of view: read them backwards.
    return interpolate(hfov_, zoom_, hfov_.back() < hfov_.front(), hfov_rad, clamped);
}

// Reads only `zoom` and `hfov_deg`; the caller owns the table and calls finish() on it, so a lens
// table may carry further keys that another reader handles.
LensTable lens_table_from(config::Table& t) {
    const std::vector<double> zoom = t.numbers("zoom", 2, kMaxEntries, -kCountLimit, kCountLimit);
    std::vector<double> hfov_deg = t.numbers("hfov_deg", 2, kMaxEntries, 0.0, 180.0);
    if (hfov_deg.size() != zoom.size()) {
        t.fail("hfov_deg", "expected as many entries as 'zoom' (" + std::to_string(zoom.size()) + "), got " +
                               std::to_string(hfov_deg.size()));
    }
    for (std::size_t i = 1; i < zoom.size(); ++i) {
        if (!(zoom[i] > zoom[i - 1])) {
            t.fail("zoom", "expected strictly increasing counts, but entry " + std::to_string(i) + " (" +
                               std::to_string(zoom[i]) + ") does not exceed the one before it");
        }
    }
    const bool increasing = hfov_deg[1] > hfov_deg[0];
    for (std::size_t i = 0; i < hfov_deg.size(); ++i) {
        if (!(hfov_deg[i] > 0.0 && hfov_deg[i] < 180.0)) {
            t.fail("hfov_deg", "expected degrees strictly between 0 and 180, but entry " + std::to_string(i) + " is " +
                                   std::to_string(hfov_deg[i]));
        }
        if (i > 0 && (increasing ? !(hfov_deg[i] > hfov_deg[i - 1]) : !(hfov_deg[i] < hfov_deg[i - 1]))) {
            t.fail("hfov_deg", "expected a strictly monotonic field of view, but entry " + std::to_string(i) +
                                   " breaks the direction set by the first two");
        }
    }
    std::vector<double> hfov_rad(hfov_deg.size());
    std::transform(hfov_deg.begin(), hfov_deg.end(), hfov_rad.begin(), deg_to_rad);
    return LensTable(zoom, std::move(hfov_rad));
}

}  // namespace vset::tracking
