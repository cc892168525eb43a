// Genlock end to end: the simulated camera runs on its own clock (fast and late against this
// host's), the daemon locks its field clock to the camera's capture stamps, and from then on
// each field's instant is the camera's own, with no field skipped or doubled.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/video_format.hpp"
#include "process.hpp"
#include "sim/sim_camera_input.hpp"

namespace vset {
namespace {

TEST(Genlock, TheFieldClockLocksToAnUnlockedCameraWithoutSkippingAField) {
    const std::string dir = testing::make_temp_dir("genlock");
    const std::string cfg = dir + "/genlock.toml";
    testing::write_file(cfg,
                        "[video]\nformat = \"486i59.94\"\n"  // small fields: the camera keeps up on 2 cores
                        "[timing]\nreference = \"video\"\nmax_lag_fields = 30\n"
                        "[input]\ntype = \"sim\"\nclock_ppm = 100.0\nclock_phase_ms = 6.0\n"
                        "[run]\nfield_log = \"" +
                            dir + "/fields.jsonl\"\n");
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "10"}, 90);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("genlock video: locked"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("0 skipped"), std::string::npos) << r.out;

    const VideoFormat fmt = *find_format("486i59.94");
    const sim::CameraFieldClock camera(fmt.field_rate(), sim::CameraClockError{100.0, 6.0});
    std::ifstream in(dir + "/fields.jsonl");
    std::string line;
    std::vector<nlohmann::json> fields;
    while (std::getline(in, line)) {
        fields.push_back(nlohmann::json::parse(line));
    }
    ASSERT_GE(fields.size(), 400u);
    // Until its first field arrives the daemon counts fields its own way; the camera's numbering
    // then replaces it once, at a frame boundary. From there on: consecutive fields (the lock
    // slews, it never jumps) with alternating parity.
    std::size_t first = 0;
    while (first < fields.size() && !fields[first]["video"].get<bool>()) {
        ++first;
    }
    ASSERT_LT(first, 120u);
    for (std::size_t i = first + 1; i < fields.size(); ++i) {
        EXPECT_EQ(fields[i]["field"].get<std::int64_t>(), fields[i - 1]["field"].get<std::int64_t>() + 1) << i;
        EXPECT_NE(fields[i]["parity"].get<int>(), fields[i - 1]["parity"].get<int>()) << i;
    }
    // The last two seconds: locked, so each field's instant is the camera's capture of it.
    std::size_t with_video = 0;
    const std::size_t last = std::min<std::size_t>(fields.size(), 120);
    for (std::size_t i = fields.size() - last; i < fields.size(); ++i) {
        const std::int64_t n = fields[i]["field"].get<std::int64_t>();
        const std::int64_t err = fields[i]["capture_ns"].get<std::int64_t>() - camera.capture_instant(n).ns;
        EXPECT_LT(std::llabs(err), 300'000) << "field " << n << ": " << err << " ns off the camera";
        with_video += fields[i]["video"].get<bool>() ? 1 : 0;
    }
    EXPECT_GE(with_video + 5, last);  // the camera's own fields, not repeats
}

}  // namespace
}  // namespace vset
