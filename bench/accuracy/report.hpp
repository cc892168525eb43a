// What every table of vset-accuracy shares: the clock, nearest-rank statistics, number formats
// and progress lines.
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>

#include "tracking/camera.hpp"

namespace vset::sim {
struct SceneSettings;
}
namespace vset::render {
struct KeyerSettings;
}

namespace vset::bench {

// A camera at `position` (metres) turned by pan and tilt with a horizontal field of view, in
// degrees (the tables' views).
inline tracking::CameraState camera_at(const glm::dvec3& position, double pan_deg, double tilt_deg, double hfov_deg) {
    tracking::CameraState c;
    c.pose.position = position;
    c.pose.orientation =
        tracking::orientation_from_ptr({tracking::deg_to_rad(pan_deg), tracking::deg_to_rad(tilt_deg), 0.0});
    c.hfov = tracking::deg_to_rad(hfov_deg);
    return c;
}

using SteadyClock = std::chrono::steady_clock;

double elapsed_ns(SteadyClock::time_point a, SteadyClock::time_point b);

struct Stats {
    std::size_t count = 0;
    double mean = 0.0;
    double median = 0.0;
    double p90 = 0.0;
    double p99 = 0.0;
    double p999 = 0.0;
    double max = 0.0;
};

// Runs `call` `runs` times and summarises the nanoseconds each took.
template <class Call>
Stats time_calls(int runs, Call&& call);

// Nearest-rank percentile of sorted values: the smallest value with at least p% at or below it.
double percentile_sorted(const std::vector<double>& sorted, double p);
Stats summarize(std::vector<double> v);
// One field's work timed: `fields` calls of `field` (ns each) after one that builds the buffers.
Stats time_fields(const std::function<void()>& field, int fields = 30);

std::string fixed(double v, int decimals);

template <class Call>
Stats time_calls(int runs, Call&& call) {
    std::vector<double> ns;
    ns.reserve(static_cast<std::size_t>(runs));
    for (int i = 0; i < runs; ++i) {
        const auto t0 = SteadyClock::now();
        call();
        ns.push_back(elapsed_ns(t0, SteadyClock::now()));
    }
    return summarize(std::move(ns));
}

// The pixel scale of the pose tables: a 5 degree (long-lens) view across 1920 pixels.
inline constexpr double kReferenceHfovDeg = 5.0;
inline constexpr double kReferenceWidthPx = 1920.0;
// The rotation angle between two unit quaternions (radians), stable near zero where acos is not.
double angle_between(const glm::dquat& a, const glm::dquat& b);
// An angle as pixels of the reference view.
double angle_to_reference_px(double angle_rad);
// Milliseconds from nanoseconds, two decimals.
std::string ms(double ns);

// Progress on stderr, with the seconds since the program started, so a slow stage is easy to spot.
void progress(const std::string& what);

// The tables in their own files.
// Section 5: pattern-grid tracking (bench/accuracy/grid_table.cpp).
void grid_table(std::ostream& md);
// Section 6: fusion of tracking sources at the field instant (bench/accuracy/fusion_table.cpp).
void fusion_table(std::ostream& md);
// Section 7: the keyers side by side, and FFmpeg's chromakey (bench/accuracy/keyer_table.cpp).
void keyer_table(std::ostream& md, const sim::SceneSettings& scene, const render::KeyerSettings& configured);
// Section 8: the scene effects' quality knobs against their cost (bench/accuracy/effects_table.cpp).
void effects_table(std::ostream& md, const sim::SceneSettings& scene);
// Its occlusion rows alone (`--only occlusion`).
void occlusion_table(std::ostream& md);
// Section 9: the light field background against a direct render (bench/accuracy/light_field_table.cpp).
void light_field_table(std::ostream& md);
// Section 10: the ray-traced polygonal set's light samples and mirror against their cost
// (bench/accuracy/ray_trace_table.cpp).
void ray_trace_table(std::ostream& md);
// Section 11: the single still image background against a direct render, by camera move, depth
// plane and lookup grid (bench/accuracy/still_table.cpp).
void still_table(std::ostream& md);
// Section 12: the live lens's depth of field and distortion against their cost
// (bench/accuracy/lens_table.cpp).
void lens_table(std::ostream& md);

}  // namespace vset::bench
