// Each tracking source's health, watched from its own thread so the field loop never waits on
// it: a state change ("running" -> "waiting for device") is logged within kCheckInterval, and
// every `interval` one line per source gives the measured sample rate, the last sample's age, and
// the rejections and events since the previous line.
#pragma once

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "drivers/source.hpp"

namespace vset::daemon {

// One health line: `source "NAME": STATE, R samples/s, last sample A ms ago[, rejected: ...]
// [, events: ...]`, with counts as differences between `before` (taken `dt` earlier) and `now`.
std::string health_line(const std::string& name, const drivers::SourceHealth& now, const drivers::SourceHealth& before,
                        Duration dt, MonoInstant at);

class SourceMonitor {
public:
    static constexpr double kCheckIntervalS = 0.25;

    // `sources` must outlive the monitor. interval_s <= 0: state changes only.
    SourceMonitor(const std::vector<std::unique_ptr<drivers::TrackingSource>>& sources, double interval_s);
    ~SourceMonitor();
    SourceMonitor(const SourceMonitor&) = delete;
    SourceMonitor& operator=(const SourceMonitor&) = delete;

    void start();
    void stop();

private:
    void run();

    const std::vector<std::unique_ptr<drivers::TrackingSource>>& sources_;
    double interval_s_;
    std::thread thread_;
    std::mutex mutex_;
    std::condition_variable wake_;
    bool stop_ = false;
};

}  // namespace vset::daemon
