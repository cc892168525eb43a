// Latency estimation end to end: the pattern tracker in the simulated video is the time
// reference, a FreeD head reports the same move 25 ms late and is configured as if it were on
// time. The daemon's estimate of the head's latency must come out at the truth.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <regex>
#include <string>

#include "process.hpp"

namespace vset {
namespace {

TEST(LatencyE2E, TheHeadsLatencyIsFoundAgainstThePatternTracker) {
    const std::string dir = testing::make_temp_dir("latency-e2e");
    const std::string cfg = dir + "/latency.toml";
    const int port = testing::free_udp_port();
    constexpr double kTrueLatencyMs = 25.0;
    // The board seen obliquely (about the grid test's view), panning 20 deg back and forth every
    // 4 s: an RMS angular speed over the estimator's 5 deg/s, something to correlate.
    testing::write_file(cfg, R"([sim.move]
period_s = 4.0
[[sim.move.key]]
t_s = 0.0
pan_deg = 12.0
tilt_deg = 4.0
x_m = -1.2
y_m = 2.8
z_m = 1.5
hfov_deg = 40.0
[[sim.move.key]]
t_s = 2.0
pan_deg = 32.0
tilt_deg = 9.0
x_m = -1.2
y_m = 2.8
z_m = 1.5
hfov_deg = 40.0
[video]
format = "720p50"
[timing]
video_delay_fields = 3
camera_source = "grid"
max_lag_fields = 30
[fusion]
method = "single"
[latency]
reference = "grid"
interval_s = 2.0
window_s = 8.0
[grid]
[input]
type = "sim"
[[source]]
name = "grid"
type = "grid"
[[source]]
name = "head"
type = "freed-udp"
bind = "127.0.0.1"
port = )" + std::to_string(port) +
                                 R"(
sample_rate = "59.94"
latency_ms = 0.0
[[sim.freed]]
port = )" + std::to_string(port) +
                                 R"(
rate = "59.94"
latency_ms = 25.0
[render.background]
map_step = 16
[render.keyer]
backing = [0.06, 0.42, 0.09]
gain = 1.2
black_clip = 0.02
)");
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "12"}, 90);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const std::regex line(R"re(latency "head": ([-+0-9.]+) ms \+- ([0-9.]+) ms off its stamps)re");
    std::smatch m;
    ASSERT_TRUE(std::regex_search(r.out, m, line)) << r.out << r.err;
    const double estimate = std::stod(m[1].str());
    const double sigma = std::stod(m[2].str());
    std::printf("latency e2e: estimate %+.3f ms +- %.3f ms, truth %.3f ms\n", estimate, sigma, kTrueLatencyMs);
    // The grid's stamps are the field instants, exact; the head's are its receive instants, which
    // carry the sender's and the receiver's scheduling on a loaded machine: within 1 ms, or three
    // of the estimate's own sigmas when it knows it is less sure.
    EXPECT_NEAR(estimate, kTrueLatencyMs, std::max(1.0, 3.0 * sigma)) << r.out;
    EXPECT_LT(sigma, 1.0);
}

}  // namespace
}  // namespace vset
