#include "drivers/named_counters.hpp"

namespace vset::drivers {

NamedCounters::NamedCounters(std::initializer_list<const char*> names)
    : names_(names), counters_(std::make_unique<std::atomic<std::uint64_t>[]>(names.size())) {
    for (std::size_t i = 0; i < names_.size(); ++i) {
        counters_[i].store(0, std::memory_order_relaxed);
    }
}

void NamedCounters::fill(std::map<std::string, std::uint64_t>& out) const {
    for (std::size_t i = 0; i < names_.size(); ++i) {
        if (const std::uint64_t n = counters_[i].load(std::memory_order_relaxed); n != 0) {
            out[names_[i]] += n;
        }
    }
}

}  // namespace vset::drivers
