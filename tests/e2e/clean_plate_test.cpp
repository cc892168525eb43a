// The clean-plate keyer in the daemon: `vsetd --capture-clean-plate` averages fields of the
// configured input (the empty screen) into a plate file, the config names it, and the daemon keys
// with it. Judged on an empty, unevenly lit screen, which the plate keys clean (the composite is
// the set alone, as with no input at all) while the linear keyer leaves the darker corners partly
// opaque.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "process.hpp"
#include "y4m_reader.hpp"

namespace vset {
namespace {

// A locked-off simulated camera on an empty screen (the talent far behind the camera).
std::string config(const std::string& format, const std::string& input, const std::string& keyer) {
    return "[video]\nformat = \"" + format + "\"\n[input]\ntype = \"" + input +
           "\"\n[input.scene]\ntalent_position = [0.0, -50.0, 0.0]\nunevenness = 0.4\n"
           "[sim.move]\nperiod_s = 10\n[[sim.move.key]]\nt_s = 0\npan_deg = 0\ntilt_deg = 0\nx_m = 0\ny_m = 0\n"
           "z_m = 1.6\nhfov_deg = 40\n[render.keyer]\nbacking = [0.06, 0.42, 0.09]\n" +
           keyer;
}

struct Program {
    cv::Mat luma;  // the last frame both of whose fields had live video (or, without any, the last)
    bool had_video = false;
};

// Runs the daemon for 1.5 s; the field log says which fields had live video (the simulated camera
// shares the machine, so under load some fields go without), and the Y4M holds every field
// delivered in order, two per frame.
Program run_for(const std::string& dir, const std::string& name, const std::string& text) {
    const std::string cfg = dir + "/" + name + ".toml";
    testing::write_file(cfg, text);
    const std::string y4m = dir + "/" + name + ".y4m";
    const std::string log = dir + "/" + name + ".jsonl";
    const auto r = testing::run(
        {testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "1.5", "--output", y4m, "--field-log", log},
        60);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    std::vector<bool> video;
    std::ifstream in(log);
    for (std::string line; std::getline(in, line);) {
        video.push_back(nlohmann::json::parse(line)["video"].get<bool>());
    }
    const testing::Y4mFile file = testing::read_y4m(y4m);
    std::filesystem::remove(y4m);
    Program p;
    for (std::size_t f = 0; f < file.y.size(); ++f) {
        const bool both = 2 * f + 1 < video.size() && video[2 * f] && video[2 * f + 1];
        if (both || (!p.had_video && f + 1 == file.y.size())) {
            p.luma = file.y[f];
            p.had_video = p.had_video || both;
        }
    }
    return p;
}

// The share of pixels whose luma differs by more than `codes` code values.
double share_off(const cv::Mat& a, const cv::Mat& b, int codes) {
    cv::Mat d;
    cv::absdiff(a, b, d);
    return static_cast<double>(cv::countNonZero(d > codes)) / static_cast<double>(d.total());
}

TEST(CleanPlate, CapturedByTheDaemonItKeysTheEmptyUnevenScreenClean) {
    const std::string dir = testing::make_temp_dir("plate");
    const std::string plate = dir + "/plate.png";
    const std::string keyed = "type = \"clean_plate\"\nclean_plate = \"plate.png\"\n";
    const std::string cfg = dir + "/capture.toml";
    testing::write_file(cfg, config("486i59.94", "sim", keyed));

    // Before the capture the config names a plate that is not there: a config error naming it.
    auto check = testing::run({testing::binary("daemon/vsetd"), "--check-config", cfg});
    EXPECT_EQ(check.exit_code, 78);
    EXPECT_NE(check.err.find("clean_plate"), std::string::npos) << check.err;
    EXPECT_NE(check.err.find("no such file"), std::string::npos) << check.err;

    const auto capture = testing::run(
        {testing::binary("daemon/vsetd"), "--config", cfg, "--capture-clean-plate", plate, "--plate-fields", "16"}, 60);
    ASSERT_EQ(capture.exit_code, 0) << capture.err;
    EXPECT_NE(capture.err.find("16 fields averaged"), std::string::npos) << capture.err;
    EXPECT_NE(capture.err.find("0.00 % of pixels not screen-like"), std::string::npos) << capture.err;
    ASSERT_TRUE(std::filesystem::exists(plate));

    check = testing::run({testing::binary("daemon/vsetd"), "--check-config", cfg});
    EXPECT_EQ(check.exit_code, 0) << check.err;
    // A plate of another raster than the format's is refused, naming both.
    const std::string other = dir + "/other.toml";
    testing::write_file(other, config("720p59.94", "sim", keyed));
    check = testing::run({testing::binary("daemon/vsetd"), "--check-config", other});
    EXPECT_EQ(check.exit_code, 78);
    EXPECT_NE(check.err.find("720 x 486"), std::string::npos) << check.err;
    EXPECT_NE(check.err.find("1280 x 720"), std::string::npos) << check.err;

    const Program plate_keyed = run_for(dir, "plate", config("486i59.94", "sim", keyed));
    const Program no_input = run_for(dir, "set", config("486i59.94", "none", ""));
    const Program linear = run_for(dir, "linear", config("486i59.94", "sim", "gain = 1.0\nblack_clip = 0.0\n"));
    ASSERT_TRUE(plate_keyed.had_video);
    ASSERT_TRUE(linear.had_video);
    ASSERT_FALSE(no_input.luma.empty());
    EXPECT_FALSE(no_input.had_video);
    // Sensor noise through the keyer stays within a few code values; a corner the linear keyer
    // leaves partly opaque is visibly darker than the set.
    const double plate_off = share_off(plate_keyed.luma, no_input.luma, 3);
    const double linear_off = share_off(linear.luma, no_input.luma, 3);
    std::printf("pixels more than 3 code values off the set: clean plate %.3f %%, linear %.3f %%\n", 100.0 * plate_off,
                100.0 * linear_off);
    EXPECT_LT(plate_off, 0.005);
    EXPECT_GT(linear_off, 0.02);
}

}  // namespace
}  // namespace vset
