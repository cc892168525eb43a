// Fusion end to end: a FreeD head and an OpenTrackIO tracker see the same move; the head is
// unplugged mid-run. Every field is delivered, the camera follows the ground truth throughout,
// and the daemon says which sources drive which axes and that the head went stale.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "process.hpp"
#include "sim/camera_script.hpp"
#include "tracking/camera.hpp"

namespace vset {
namespace {

TEST(Fusion, TwoTrackersFusedAndOneUnpluggedKeepsTheCameraOnTheGroundTruth) {
    const std::string dir = testing::make_temp_dir("fusion");
    const int freed_port = testing::free_udp_port();
    const int otrk_port = testing::free_udp_port();
    const std::string cfg = dir + "/fusion.toml";
    testing::write_file(cfg,
                        "[video]\nformat = \"720p59.94\"\n"
                        "[fusion]\nmethod = \"filter\"\n"
                        "[run]\nfield_log = \"" +
                            dir +
                            "/fields.jsonl\"\n"
                            "[[source]]\ntype = \"freed-udp\"\nname = \"head\"\nbind = \"127.0.0.1\"\nport = " +
                            std::to_string(freed_port) +
                            "\nsample_rate = \"59.94\"\n"
                            "[source.fusion]\nobserves = [\"orientation\", \"position\"]\n"
                            "[[source]]\ntype = \"opentrackio\"\nname = \"optical\"\nbind = \"127.0.0.1\"\nport = " +
                            std::to_string(otrk_port) +
                            "\ntimestamps = \"ptp\"\n"
                            "[source.fusion]\nobserves = [\"orientation\", \"position\"]\n"
                            "[[sim.opentrackio]]\nport = " +
                            std::to_string(otrk_port) + "\nrate = \"100\"\n");
    // The head sends for about two seconds, then is unplugged; the daemon runs for four.
    testing::Process head(
        {testing::binary("sim/vset-sim"), "--freed", "127.0.0.1:" + std::to_string(freed_port), "--duration", "2.2"});
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "4"}, 60);
    head.wait(10);
    ASSERT_EQ(r.exit_code, 0) << r.err;

    // The journal line on every change of who drives what: first both, then the optical alone.
    EXPECT_NE(r.err.find("fusion: orientation <- head+optical, position <- head+optical"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("orientation <- optical, position <- optical"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("head degraded (stale)"), std::string::npos) << r.err;
    EXPECT_NE(r.out.find("0 skipped"), std::string::npos) << r.out;

    const sim::CameraScript truth = sim::CameraScript::default_move();
    std::ifstream in(dir + "/fields.jsonl");
    std::string line;
    std::vector<nlohmann::json> fields;
    while (std::getline(in, line)) {
        fields.push_back(nlohmann::json::parse(line));
    }
    ASSERT_GE(fields.size(), 230u);
    double worst_deg = 0.0;
    double worst_mm = 0.0;
    std::size_t fused = 0;
    for (std::size_t i = 0; i < fields.size(); ++i) {
        const auto& f = fields[i];
        EXPECT_EQ(f["field"].get<std::int64_t>(), fields[0]["field"].get<std::int64_t>() + static_cast<long>(i));
        if (f["tracking"] != "fused") {
            continue;  // the first fields, before both sources were heard
        }
        ++fused;
        const tracking::CameraState gt = truth.at(MonoInstant{f["capture_ns"].get<std::int64_t>()});
        const glm::dquat q = tracking::orientation_from_ptr({tracking::deg_to_rad(f["pan_deg"].get<double>()),
                                                             tracking::deg_to_rad(f["tilt_deg"].get<double>()),
                                                             tracking::deg_to_rad(f["roll_deg"].get<double>())});
        const glm::dquat d = q * glm::inverse(gt.pose.orientation);
        const double angle =
            tracking::rad_to_deg(2.0 * std::atan2(glm::length(glm::dvec3(d.x, d.y, d.z)), std::abs(d.w)));
        const glm::dvec3 p{f["x_m"].get<double>(), f["y_m"].get<double>(), f["z_m"].get<double>()};
        if (i > 10) {
            worst_deg = std::max(worst_deg, angle);
            worst_mm = std::max(worst_mm, 1000.0 * glm::length(p - gt.pose.position));
        }
    }
    // Every field but the first few is fused, before and after the head went away.
    EXPECT_GE(fused + 12, fields.size());
    // Both trackers are exact up to their wire formats: the fused camera is on the truth.
    EXPECT_LT(worst_deg, 0.02);
    EXPECT_LT(worst_mm, 2.0);
}

}  // namespace
}  // namespace vset
