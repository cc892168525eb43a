#include "core/histogram.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace vset {

DurationHistogram::DurationHistogram(Duration resolution, Duration limit) : resolution_ns_(resolution.ns) {
    if (resolution.ns <= 0 || limit.ns < resolution.ns) {
        throw std::invalid_argument("histogram needs a positive resolution no larger than its limit");
    }
    bins_.assign(static_cast<std::size_t>(limit.ns / resolution.ns) + 1, 0);
}

void DurationHistogram::record(Duration d) {
    const std::int64_t ns = std::max<std::int64_t>(d.ns, 0);
    const auto bin = std::min<std::size_t>(static_cast<std::size_t>(ns / resolution_ns_), bins_.size() - 1);
    ++bins_[bin];
    ++count_;
    max_ns_ = std::max(max_ns_, ns);
    sum_ns_ += static_cast<long double>(ns);
}

Duration DurationHistogram::percentile(double p) const {
    if (count_ == 0) {
        return Duration{0};
    }
    const auto rank =
        static_cast<std::uint64_t>(std::ceil(std::clamp(p, 0.0, 100.0) / 100.0 * static_cast<double>(count_)));
    std::uint64_t seen = 0;
    for (std::size_t i = 0; i < bins_.size(); ++i) {
        seen += bins_[i];
        if (seen >= std::max<std::uint64_t>(rank, 1)) {
            if (i == bins_.size() - 1) {
                return Duration{max_ns_};
            }
            return Duration{std::min(static_cast<std::int64_t>(i + 1) * resolution_ns_, max_ns_)};
        }
    }
    return Duration{max_ns_};
}

void DurationHistogram::clear() {
    std::fill(bins_.begin(), bins_.end(), 0);
    count_ = 0;
    max_ns_ = 0;
    sum_ns_ = 0;
}

}  // namespace vset
