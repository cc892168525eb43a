// A fixed set of named event counters: bumped by a source's I/O thread, read by any thread, and
// reported in SourceHealth under their names (only those that are not zero).
#pragma once

#include <atomic>
#include <cstdint>
#include <initializer_list>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace vset::drivers {

class NamedCounters {
public:
    // Counter i is called names[i]; index with an enum whose values follow the list.
    NamedCounters(std::initializer_list<const char*> names);

    template <typename Index>
    void add(Index i, std::uint64_t n = 1) {
        counters_[static_cast<std::size_t>(i)].fetch_add(n, std::memory_order_relaxed);
    }
    template <typename Index>
    std::uint64_t value(Index i) const {
        return counters_[static_cast<std::size_t>(i)].load(std::memory_order_relaxed);
    }
    // Adds every non-zero counter to `out` under its name.
    void fill(std::map<std::string, std::uint64_t>& out) const;
    std::size_t size() const { return names_.size(); }

private:
    std::vector<const char*> names_;
    std::unique_ptr<std::atomic<std::uint64_t>[]> counters_;
};

}  // namespace vset::drivers
