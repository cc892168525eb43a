// When the tracking source goes silent the field loop must go on: every field delivered, the
// last pose held, and the fields flagged once the held sample is older than starve_after_ms.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "process.hpp"

namespace vset {
namespace {

struct DaemonRun {
    std::vector<nlohmann::json> fields;
    std::string out;
};

// The head sends for about two seconds, then is unplugged; the daemon runs for four.
DaemonRun run_with_silent_head(const std::string& method) {
    const std::string dir = testing::make_temp_dir("starve");
    const int port = testing::free_udp_port();
    const std::string cfg = dir + "/starve.toml";
    testing::write_file(cfg, "[video]\nformat = \"720p59.94\"\n[timing]\nstarve_after_ms = 100\n[fusion]\nmethod = \"" +
                                 method + "\"\n[[source]]\ntype = \"freed-udp\"\nport = " + std::to_string(port) +
                                 "\nsample_rate = \"59.94\"\n[run]\nfield_log = \"" + dir + "/fields.jsonl\"\n");
    testing::Process head(
        {testing::binary("sim/vset-sim"), "--freed", "127.0.0.1:" + std::to_string(port), "--duration", "2.2"});
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "4"}, 60);
    head.wait(10);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    DaemonRun out;
    out.out = r.out;
    std::ifstream in(dir + "/fields.jsonl");
    std::string line;
    while (std::getline(in, line)) {
        out.fields.push_back(nlohmann::json::parse(line));
    }
    return out;
}

// `tracking_states`: what a tracked field says; `holding`: what a field past the newest sample
// says while the pose may still move (filter: a bounded prediction); `held`: held unchanged.
void check_silent_head(const DaemonRun& run, std::initializer_list<const char*> tracking_states, const char* holding,
                       const char* held_state) {
    const auto& fields = run.fields;
    ASSERT_GE(fields.size(), 230u);
    std::size_t tracked = 0, held = 0, starved = 0, predicted = 0;
    double held_pan = 0;
    bool pan_constant = true;
    for (std::size_t i = 0; i < fields.size(); ++i) {
        EXPECT_EQ(fields[i]["field"].get<std::int64_t>(),
                  fields[0]["field"].get<std::int64_t>() + static_cast<long>(i));
        const std::string t = fields[i]["tracking"];
        const bool is_tracked =
            std::any_of(tracking_states.begin(), tracking_states.end(), [&](const char* s) { return t == s; });
        if (is_tracked) {
            ++tracked;
            EXPECT_EQ(held + predicted, 0u) << "tracking resumed after it had stopped at field " << i;
        } else if (holding && t == holding) {
            ++predicted;
            EXPECT_EQ(held, 0u) << "a prediction after the pose was held, at field " << i;
        } else if (t == held_state) {
            if (held++ == 0) {
                held_pan = fields[i]["pan_deg"];
            }
            pan_constant = pan_constant && fields[i]["pan_deg"].get<double>() == held_pan;
        }
        if (t == held_state || (holding && t == holding)) {
            if (fields[i]["starved"].get<bool>()) {
                ++starved;
                EXPECT_GT(fields[i]["gap_ms"].get<double>(), 100.0);
            } else {
                EXPECT_LE(fields[i]["gap_ms"].get<double>(), 100.0);
            }
        }
    }
    EXPECT_GT(tracked, 30u);               // the head was heard while it sent
    EXPECT_GT(held, 60u);                  // then its last pose was held ...
    EXPECT_TRUE(pan_constant);             // ... unchanged
    EXPECT_GT(starved, 50u);               // and flagged once it was older than 100 ms
    EXPECT_LT(starved, held + predicted);  // the first 100 ms of holding are not starved yet
    EXPECT_NE(run.out.find("0 skipped"), std::string::npos) << run.out;
}

TEST(Starvation, SilentTrackerHoldsThePoseAndFlagsFieldsWithoutMissingOne) {
    // The filter predicts for at most max_prediction (50 ms, 3 fields) past the newest sample,
    // then holds the camera there.
    const DaemonRun run = run_with_silent_head("filter");
    check_silent_head(run, {"fused"}, "predicted", "bounded");
    std::size_t predicted = 0;
    for (const auto& f : run.fields) {
        predicted += f["tracking"] == "predicted" ? 1 : 0;
    }
    EXPECT_LE(predicted, 4u);  // 50 ms at 59.94
}

TEST(Starvation, ASingleSourceHoldsItsLastSample) {
    check_silent_head(run_with_silent_head("single"), {"interpolated", "exact"}, nullptr, "held");
}

}  // namespace
}  // namespace vset
