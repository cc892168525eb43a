#include "bench/accuracy/report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>

#include "tracking/camera.hpp"

namespace vset::bench {

namespace {
const SteadyClock::time_point g_start = SteadyClock::now();
}

double angle_between(const glm::dquat& a, const glm::dquat& b) {
    const glm::dquat d = glm::conjugate(a) * b;
    return 2.0 * std::atan2(glm::length(glm::dvec3(d.x, d.y, d.z)), std::abs(d.w));
}

double angle_to_reference_px(double angle_rad) {
    return tracking::rad_to_deg(angle_rad) / kReferenceHfovDeg * kReferenceWidthPx;
}

double elapsed_ns(SteadyClock::time_point a, SteadyClock::time_point b) {
    return static_cast<double>(std::chrono::duration_cast<std::chrono::nanoseconds>(b - a).count());
}

double percentile_sorted(const std::vector<double>& sorted, double p) {
    if (sorted.empty()) {
        return 0.0;
    }
    const auto n = static_cast<double>(sorted.size());
    const auto rank = static_cast<std::size_t>(std::ceil(p / 100.0 * n));
    return sorted[std::clamp<std::size_t>(rank, 1, sorted.size()) - 1];
}

Stats summarize(std::vector<double> v) {
    Stats s;
    s.count = v.size();
    if (v.empty()) {
        return s;
    }
    std::sort(v.begin(), v.end());
    double sum = 0.0;
    for (double x : v) {
        sum += x;
    }
    s.mean = sum / static_cast<double>(v.size());
    s.median = percentile_sorted(v, 50.0);
    s.p90 = percentile_sorted(v, 90.0);
    s.p99 = percentile_sorted(v, 99.0);
    s.p999 = percentile_sorted(v, 99.9);
    s.max = v.back();
    return s;
}

Stats time_fields(const std::function<void()>& field, int fields) {
    field();  // builds the buffers
    return time_calls(fields, field);
}

std::string fixed(double v, int decimals) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
    return buf;
}

std::string ms(double ns) {
    return fixed(ns * 1e-6, 2);
}

void progress(const std::string& what) {
    std::cerr << "vset-accuracy [" << fixed(elapsed_ns(g_start, SteadyClock::now()) * 1e-9, 1) << " s]: " << what
              << std::endl;
}

}  // namespace vset::bench
