// Each tracking source's health as the field loop sees it, stamped with field indices, so "the
// source was marked degraded within N ms of going quiet and recovered within M ms of coming back"
// can be read off the daemon's own record (GET /status "sources"[i].field_health, the journal)
// instead of from a wall clock outside it.
//
// Per field, after draining a source, the loop hands the watch the receive instants of the usable
// samples it got (lost samples do not count) and then evaluates it at the field's wake-up:
//   waiting  -> ok        the first usable sample (not a recovery)
//   ok       -> degraded  the newest sample is older than stale_after (the loop's starve_after_ms,
//                         the same threshold /status's "health" verdict uses): the first field past
//                         it, so at most stale_after plus one field after the last sample
//   degraded -> ok        a sample within stale_after again (the first field that drained one)
// Fixed-size state, no allocation, never blocks: it runs inside the field loop.
#pragma once

#include <cstdint>

#include "core/time.hpp"

namespace vset::daemon {

enum class FieldHealthState : std::uint8_t { waiting, ok, degraded };
const char* to_string(FieldHealthState s);

// One state change: the field it happened at, that field's wake-up instant, and the newest usable
// sample at that moment (its receive instant and the field whose drain brought it).
struct FieldHealthChange {
    std::int64_t field = -1;  // -1: never
    MonoInstant at;
    MonoInstant newest_sample;
    std::int64_t newest_sample_field = -1;
};

struct FieldHealth {
    FieldHealthState state = FieldHealthState::waiting;
    std::int64_t since_field = -1;  // the field of the last change (-1: still waiting)
    std::uint64_t degradations = 0;
    std::uint64_t recoveries = 0;
    MonoInstant newest_sample;  // receive instant of the newest usable sample (0: none)
    std::int64_t newest_sample_field = -1;
    FieldHealthChange last_degraded;         // the most recent ok -> degraded
    FieldHealthChange last_recovered;        // the most recent degraded -> ok
    std::int64_t longest_outage_fields = 0;  // the most fields between a degradation and its recovery
};

class SourceHealthWatch {
public:
    explicit SourceHealthWatch(Duration stale_after) : stale_after_(stale_after) {}

    // A usable sample drained during `field`, received at `received`.
    void sample(MonoInstant received, std::int64_t field);
    // The state at `field`, woken at `now`; true when it changed (the caller may log it).
    bool evaluate(std::int64_t field, MonoInstant now);
    const FieldHealth& health() const { return h_; }
    Duration stale_after() const { return stale_after_; }

private:
    Duration stale_after_;
    FieldHealth h_;
};

}  // namespace vset::daemon
