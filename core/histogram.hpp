// Fixed-bin histogram of durations for per-field cost percentiles: O(1) per record, no
// allocation after construction, so the field loop can feed it every field.
#pragma once

#include <cstdint>
#include <vector>

#include "core/time.hpp"

namespace vset {

class DurationHistogram {
public:
    // Bins of `resolution` from 0 up to `limit`; longer durations land in an overflow bin but
    // still count toward max().
    explicit DurationHistogram(Duration resolution = Duration{10'000}, Duration limit = Duration{200'000'000});

    void record(Duration d);
    std::uint64_t count() const { return count_; }
    // The p-th percentile (0..100), resolved to the upper edge of its bin; 0 when empty.
    Duration percentile(double p) const;
    Duration max() const { return Duration{max_ns_}; }
    Duration mean() const { return Duration{count_ ? static_cast<std::int64_t>(sum_ns_ / count_) : 0}; }
    void clear();

private:
    std::int64_t resolution_ns_;
    std::vector<std::uint64_t> bins_;  // last bin: overflow
    std::uint64_t count_ = 0;
    std::int64_t max_ns_ = 0;
    long double sum_ns_ = 0;
};

}  // namespace vset
