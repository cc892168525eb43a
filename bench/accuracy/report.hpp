// What every table of vset-accuracy shares: the clock, nearest-rank statistics, number formats
// and progress lines.
#pragma once

#include <chrono>
#include <cstddef>
#include <iosfwd>
#include <string>
#include <vector>

namespace vset::bench {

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

// Nearest-rank percentile of sorted values: the smallest value with at least p% at or below it.
double percentile_sorted(const std::vector<double>& sorted, double p);
Stats summarize(std::vector<double> v);

std::string fixed(double v, int decimals);
// Milliseconds from nanoseconds, two decimals.
std::string ms(double ns);

// Progress on stderr, with the seconds since the program started, so a slow stage is easy to spot.
void progress(const std::string& what);

// The tables in their own files.
// Section 5: pattern-grid tracking (bench/accuracy/grid_table.cpp).
void grid_table(std::ostream& md);

}  // namespace vset::bench
