// Two cameras on one machine (issue 9), as vsetd@cam1 and vsetd@cam2 run them: two daemons at
// once, each with its own config, simulated head on its own UDP port, camera move (the same move,
// half a loop apart) and control socket in its own runtime directory. Each must follow its own
// camera, not the other's, and answer on its own socket.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "process.hpp"
#include "sim/camera_script.hpp"
#include "tracking/camera.hpp"

namespace vset {
namespace {

struct Instance {
    std::string name;
    std::string dir;  // stands in for /run/vset/<name> and /etc/vset/<name>.toml's folder
    std::int64_t epoch_ns = 0;
    std::string config() const { return dir + "/" + name + ".toml"; }
    std::string socket() const { return dir + "/vsetd.sock"; }
};

double angle_deg(const nlohmann::json& f, const tracking::CameraState& gt) {
    const glm::dquat q = tracking::orientation_from_ptr({tracking::deg_to_rad(f["pan_deg"].get<double>()),
                                                         tracking::deg_to_rad(f["tilt_deg"].get<double>()),
                                                         tracking::deg_to_rad(f["roll_deg"].get<double>())});
    const glm::dquat d = q * glm::inverse(gt.pose.orientation);
    return tracking::rad_to_deg(2.0 * std::atan2(glm::length(glm::dvec3(d.x, d.y, d.z)), std::abs(d.w)));
}

TEST(Instances, TwoDaemonsSideBySideEachFollowTheirOwnCamera) {
    const sim::CameraScript move = sim::CameraScript::default_move();
    const std::int64_t now_ns = now_monotonic().ns;
    // Half a loop apart: the two cameras point in different directions most of the time.
    std::vector<Instance> cams = {{"cam1", testing::make_temp_dir("cam1"), now_ns},
                                  {"cam2", testing::make_temp_dir("cam2"), now_ns - move.period_ns() / 2}};
    std::vector<int> ports = {testing::free_udp_port()};
    do {
        ports.resize(1);
        ports.push_back(testing::free_udp_port());
    } while (ports[1] == ports[0]);
    for (std::size_t k = 0; k < cams.size(); ++k) {
        const Instance& c = cams[k];
        const std::string port = std::to_string(ports[k]);
        testing::write_file(c.config(),
                            "[video]\nformat = \"486i59.94\"\n"
                            "[fusion]\nmethod = \"single\"\n"
                            "[run]\nfield_log = \"" +
                                c.dir + "/fields.jsonl\"\n[control]\nlisten = \"unix:" + c.socket() +
                                "\"\n[[source]]\nname = \"head\"\ntype = \"freed-udp\"\nbind = "
                                "\"127.0.0.1\"\nport = " +
                                port + "\nsample_rate = \"59.94\"\n[sim.move]\nepoch_ns = " +
                                std::to_string(c.epoch_ns) + "\n[[sim.freed]]\nport = " + port + "\n");
    }
    std::vector<std::unique_ptr<testing::Process>> daemons;
    for (const Instance& c : cams) {
        daemons.push_back(std::make_unique<testing::Process>(
            std::vector<std::string>{testing::binary("daemon/vsetd"), "--config", c.config(), "--duration", "4"}));
    }
    // While both run, each socket answers with its own daemon's config.
    for (const Instance& c : cams) {
        testing::ProcessResult got;
        for (int attempt = 0; attempt < 100; ++attempt) {  // until the daemon has opened its socket
            got = testing::run(
                {testing::binary("tools/vsetctl"), "--connect", "unix:" + c.socket(), "get", "daemon.config"}, 10);
            if (got.exit_code != 69) {
                break;
            }
            ::usleep(50'000);
        }
        EXPECT_EQ(got.exit_code, 0) << got.err;
        EXPECT_EQ(got.out, c.config() + "\n");
    }
    for (std::size_t k = 0; k < cams.size(); ++k) {
        const testing::ProcessResult r = daemons[k]->wait(60);
        ASSERT_EQ(r.exit_code, 0) << cams[k].name << ": " << r.err;
    }

    for (std::size_t k = 0; k < cams.size(); ++k) {
        const sim::CameraScript own = sim::CameraScript::default_move(cams[k].epoch_ns);
        const sim::CameraScript other = sim::CameraScript::default_move(cams[1 - k].epoch_ns);
        std::ifstream in(cams[k].dir + "/fields.jsonl");
        std::vector<nlohmann::json> fields;
        for (std::string line; std::getline(in, line);) {
            fields.push_back(nlohmann::json::parse(line));
        }
        // Whether two daemons on this machine keep up with the field rate is for the benchmarks;
        // here it is enough that each delivered fields, with the pose of its own camera.
        ASSERT_GE(fields.size(), 60u) << cams[k].name;
        double worst_own_deg = 0.0;
        std::size_t tracked = 0;
        std::size_t apart = 0;  // fields where the other camera is more than a degree away
        for (const auto& f : fields) {
            if (f["tracking"] != "interpolated" && f["tracking"] != "exact") {
                continue;  // the first fields, before the head was heard
            }
            ++tracked;
            const MonoInstant t{f["capture_ns"].get<std::int64_t>()};
            worst_own_deg = std::max(worst_own_deg, angle_deg(f, own.at(t)));
            apart += angle_deg(f, other.at(t)) > 1.0 ? 1 : 0;
        }
        EXPECT_GE(tracked, fields.size() * 8 / 10) << cams[k].name;
        // Within a fraction of the move's motion in one field (late samples on a busy machine), while
        // the other camera is more than a degree away.
        EXPECT_LT(worst_own_deg, 0.25) << cams[k].name;
        EXPECT_GE(apart, tracked * 9 / 10) << cams[k].name << " is not far from the other camera's";
    }
    if (!HasFailure()) {
        for (const Instance& c : cams) {
            std::filesystem::remove_all(c.dir);
        }
    }
}

}  // namespace
}  // namespace vset
