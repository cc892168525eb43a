// The per-source health line the daemon logs.
#include "daemon/source_monitor.hpp"

#include <gtest/gtest.h>

namespace vset::daemon {
namespace {

TEST(SourceMonitor, HealthLineGivesRateAgeAndWhatChanged) {
    drivers::SourceHealth before;
    before.samples_accepted = 100;
    before.rejected["bad checksum"] = 3;
    before.events["reconnects"] = 1;
    drivers::SourceHealth now = before;
    now.state = "running";
    now.samples_accepted = 100 + 599;  // 10 s at 59.9 samples/s
    now.rejected["bad checksum"] = 5;
    now.rejected["camera id mismatch"] = 1;
    now.last_sample = MonoInstant{1'000'000'000};
    const std::string line =
        health_line("crane", now, before, Duration::from_seconds(10.0), MonoInstant{1'004'000'000});
    EXPECT_EQ(line,
              "source \"crane\": running, 59.90 samples/s, last sample 4 ms ago, rejected: bad checksum 2, camera id "
              "mismatch 1");  // reconnects did not change: not mentioned
}

TEST(SourceMonitor, HealthLineBeforeAnySample) {
    drivers::SourceHealth h;
    h.state = "waiting for device";
    h.events["device lost"] = 1;
    h.queue_overflows = 7;
    EXPECT_EQ(health_line("hid", h, {}, Duration::from_seconds(2.0), MonoInstant{5}),
              "source \"hid\": waiting for device, 0.00 samples/s, no sample yet, events: device lost 1, queue "
              "overflows 7");
}

}  // namespace
}  // namespace vset::daemon
