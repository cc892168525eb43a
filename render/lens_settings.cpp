#include "render/lens_settings.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "tracking/camera.hpp"

namespace vset::render {

DepthOfFieldSettings depth_of_field_settings_from(config::Table& t) {
    DepthOfFieldSettings s;
    s.f_number = t.number("f_number", s.f_number, 0.7, 64.0);
    s.sensor_width_mm = t.number("sensor_width_mm", s.sensor_width_mm, 1.0, 100.0);
    s.focus_m = t.number("focus_m", s.focus_m, 0.05, 10000.0);
    s.max_blur_px = t.number("max_blur_px", s.max_blur_px, 1.0, 128.0);
    s.levels = static_cast<int>(t.integer("levels", s.levels, 1, 8));
    s.resolution = static_cast<int>(t.integer("resolution", s.resolution, 1, 4));
    if (s.resolution == 3) {
        t.fail("resolution", "must be 1, 2 or 4");
    }
    t.finish();
    return s;
}

std::pair<double, double> LensDistortionSettings::coefficients(double hfov) const {
    if (points.size() == 1) {
        return {points[0].k1, points[0].k2};
    }
    const double deg = tracking::rad_to_deg(hfov);
    if (!(deg > points.front().hfov_deg)) {  // NaN: the narrow end
        return {points.front().k1, points.front().k2};
    }
    if (deg >= points.back().hfov_deg) {
        return {points.back().k1, points.back().k2};
    }
    const auto hi = std::upper_bound(points.begin(), points.end(), deg,
                                     [](double d, const DistortionPoint& p) { return d < p.hfov_deg; });
    const auto lo = hi - 1;
    const double t = (deg - lo->hfov_deg) / (hi->hfov_deg - lo->hfov_deg);
    return {lo->k1 + t * (hi->k1 - lo->k1), lo->k2 + t * (hi->k2 - lo->k2)};
}

bool distortion_is_fold_free(double k1, double k2, double max_distorted_radius) {
    // Walk r_u out from the centre until its image passes the corner; the slope must stay positive.
    const double step = max_distorted_radius / 2000.0;
    for (double r = 0.0; r < 100.0 * max_distorted_radius; r += step) {
        const double r2 = r * r;
        if (1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2 <= 0.0) {
            return false;
        }
        if (r * (1.0 + k1 * r2 + k2 * r2 * r2) >= max_distorted_radius) {
            return true;
        }
    }
    return false;  // the image never reaches the corner: the whole raster folds onto a disc
}

double corner_radius(double hfov, double aspect) {
    const double x = std::tan(0.5 * hfov);
    return x * std::sqrt(1.0 + aspect * aspect);
}

namespace {

void check_fold(config::Table& t, const std::string& key, double hfov_deg, double k1, double k2) {
    if (!distortion_is_fold_free(k1, k2, corner_radius(tracking::deg_to_rad(hfov_deg), 0.75))) {
        char buf[200];
        std::snprintf(buf, sizeof buf,
                      "k1 = %g, k2 = %g fold the picture over before the corner of a 4:3 raster at %g deg (the "
                      "distorted radius stops growing with the undistorted one): not a lens",
                      k1, k2, hfov_deg);
        t.fail(key, buf);
    }
}

}  // namespace

LensDistortionSettings lens_distortion_settings_from(config::Table& t) {
    LensDistortionSettings s;
    s.map_step = static_cast<int>(t.integer("map_step", s.map_step, 1, 64));
    s.hfov_tolerance_deg = t.number("hfov_tolerance_deg", s.hfov_tolerance_deg, 0.0, 1.0);
    std::vector<config::Table> points = t.tables("point");
    if (points.empty()) {
        s.points[0].k1 = t.number("k1", 0.0, -2.0, 2.0);
        s.points[0].k2 = t.number("k2", 0.0, -2.0, 2.0);
        s.max_hfov_deg = t.number("max_hfov_deg", s.max_hfov_deg, 1.0, 170.0);
        check_fold(t, t.has("k2") ? "k2" : "k1", s.max_hfov_deg, s.points[0].k1, s.points[0].k2);
        t.finish();
        return s;
    }
    for (const char* key : {"k1", "k2", "max_hfov_deg"}) {
        if (t.has(key)) {
            t.fail(key, "is for constant coefficients; with [[lens_distortion.point]] each point gives its own");
        }
    }
    s.points.clear();
    for (config::Table& p : points) {
        DistortionPoint d;
        d.hfov_deg = p.require_number("hfov_deg", 0.1, 170.0);
        d.k1 = p.number("k1", 0.0, -2.0, 2.0);
        d.k2 = p.number("k2", 0.0, -2.0, 2.0);
        if (!s.points.empty() && d.hfov_deg <= s.points.back().hfov_deg) {
            p.fail("hfov_deg", "must be greater than the point before's (the table runs from narrow to wide)");
        }
        check_fold(p, p.has("k2") ? "k2" : "k1", d.hfov_deg, d.k1, d.k2);
        p.finish();
        s.points.push_back(d);
    }
    t.finish();
    return s;
}

}  // namespace vset::render
