// Latency estimation for the running studio: every source that measures orientation is compared
// with a reference source (the frame-synchronous pattern tracker, or the one named in the config)
// by cross-correlating their angular velocities (tracking/latency_estimator.hpp).
//
// The field loop feeds samples (cheap, no allocation); a thread of this monitor estimates every
// few seconds, logs each source's estimate with its uncertainty when it changes, and, when the
// config asks for it, hands an accepted estimate back to the field loop as a correction of that
// source's stamps (so commissioning needs no pan-fast-and-stop ritual).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "tracking/latency_estimator.hpp"
#include "tracking/sample.hpp"

namespace vset::daemon {

struct LatencySettings {
    std::string reference;        // source name; empty: the first grid source, else none
    double interval_s = 5.0;      // how often each source is estimated
    double window_s = 10.0;       // the newest stretch compared
    double max_lag_ms = 200.0;    // latencies searched, +-
    bool apply = false;           // replace the configured latency by the estimate once it is sure
    double apply_below_ms = 0.1;  // ... sure: sigma under this
};

struct LatencyReport {
    std::string source;
    bool has_estimate = false;
    Duration configured;                 // the source's latency_ms
    Duration applied;                    // correction applied to its stamps so far (apply = true)
    tracking::LatencyEstimate estimate;  // the newest, relative to configured + applied
    const char* why_not = "not estimated yet";
};

class LatencyMonitor {
public:
    // `names`: the sources in config order; `reference`: index of the reference source;
    // `measured[i]`: whether source i is estimated (it reports orientation, it is not the reference).
    LatencyMonitor(const LatencySettings& settings, std::vector<std::string> names, std::vector<Duration> configured,
                   std::size_t reference, const std::vector<bool>& measured);
    ~LatencyMonitor();
    LatencyMonitor(const LatencyMonitor&) = delete;
    LatencyMonitor& operator=(const LatencyMonitor&) = delete;

    // Field loop thread: one drained sample of source i (lost samples are ignored).
    void feed(std::size_t source, const tracking::TrackingSample& s);
    // Field loop thread: the correction to subtract from source i's stamps (0 unless applied).
    Duration correction(std::size_t source) const {
        return Duration{corrections_[source].load(std::memory_order_relaxed)};
    }
    void start();
    void stop();
    // Any thread: the newest report of every estimated source.
    std::vector<LatencyReport> reports() const;
    // One estimation pass now (the thread's work; tests call it directly).
    void estimate_all();

private:
    void run();

    LatencySettings settings_;
    std::vector<std::string> names_;
    std::size_t reference_;
    std::vector<std::unique_ptr<tracking::LatencyEstimator>> estimators_;  // null: not estimated
    std::unique_ptr<std::atomic<std::int64_t>[]> corrections_;
    mutable std::mutex mutex_;  // reports_
    std::vector<LatencyReport> reports_;
    std::thread thread_;
    std::mutex wake_mutex_;
    std::condition_variable wake_;
    bool stop_ = false;
};

}  // namespace vset::daemon
