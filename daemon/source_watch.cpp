#include "daemon/source_watch.hpp"

#include <algorithm>

namespace vset::daemon {

const char* to_string(FieldHealthState s) {
    switch (s) {
        case FieldHealthState::waiting:
            return "waiting";
        case FieldHealthState::ok:
            return "ok";
        case FieldHealthState::degraded:
            return "degraded";
    }
    return "?";
}

void SourceHealthWatch::sample(MonoInstant received, std::int64_t field) {
    // Receive stamps of one source are in order, but a kernel stamp and a user-space one may not
    // be: keep the newest.
    if (h_.newest_sample.ns == 0 || received >= h_.newest_sample) {
        h_.newest_sample = received;
        h_.newest_sample_field = field;
    }
}

bool SourceHealthWatch::evaluate(std::int64_t field, MonoInstant now) {
    if (h_.newest_sample.ns == 0) {
        return false;  // waiting for the first sample
    }
    const bool fresh = now - h_.newest_sample <= stale_after_;
    const FieldHealthChange change{field, now, h_.newest_sample, h_.newest_sample_field};
    switch (h_.state) {
        case FieldHealthState::waiting:
            h_.state = FieldHealthState::ok;  // the first sample: not a recovery
            h_.since_field = field;
            return true;
        case FieldHealthState::ok:
            if (fresh) {
                return false;
            }
            h_.state = FieldHealthState::degraded;
            h_.since_field = field;
            h_.last_degraded = change;
            ++h_.degradations;
            return true;
        case FieldHealthState::degraded:
            if (!fresh) {
                return false;
            }
            h_.state = FieldHealthState::ok;
            h_.since_field = field;
            h_.last_recovered = change;
            ++h_.recoveries;
            h_.longest_outage_fields = std::max(h_.longest_outage_fields, field - h_.last_degraded.field);
            return true;
    }
    return false;
}

}  // namespace vset::daemon
