// The shipped config files and the daemon's config errors, through the real vsetd binary:
// every file in config/ and config/examples/ passes --check-config; the built-in default is
// config/examples/studio-sim.toml byte for byte; a broken config exits 78 with one line naming
// file:line:column, the key and what was expected, before anything is opened.
#include <arpa/inet.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "core/video_format.hpp"
#include "drivers/source.hpp"
#include "process.hpp"

namespace vset::testing {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;

constexpr int kExitConfig = 78;
const std::string kSourceDir = VSET_SOURCE_DIR;

std::string vsetd() {
    return binary("daemon/vsetd");
}

ProcessResult check_config(const std::string& path) {
    return run({vsetd(), "--check-config", path}, 60.0);
}

// The config files the project ships: config/*.toml and config/examples/*.toml, sorted.
std::vector<std::string> shipped_configs() {
    std::vector<std::string> files;
    for (const char* dir : {"/config", "/config/examples"}) {
        for (const auto& e : fs::directory_iterator(kSourceDir + dir)) {
            if (e.is_regular_file() && e.path().extension() == ".toml") {
                files.push_back(e.path().string());
            }
        }
    }
    std::sort(files.begin(), files.end());
    return files;
}

// The stderr line holding the config error: from `path` to the end of that line.
std::string error_line(const std::string& err, const std::string& path) {
    const auto at = err.find(path + ":");
    if (at == std::string::npos) {
        return {};
    }
    return err.substr(at, err.find('\n', at) - at);
}

// A UDP socket bound to 127.0.0.1 on a kernel-chosen port, held for the test's lifetime.
class BoundUdpPort {
public:
    BoundUdpPort() {
        fd_ = socket(AF_INET, SOCK_DGRAM, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        a.sin_port = 0;
        if (fd_ < 0 || bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
            ADD_FAILURE() << "cannot bind a UDP socket";
            return;
        }
        socklen_t len = sizeof a;
        getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
        port_ = ntohs(a.sin_port);
    }
    ~BoundUdpPort() {
        if (fd_ >= 0) {
            close(fd_);
        }
    }
    BoundUdpPort(const BoundUdpPort&) = delete;
    BoundUdpPort& operator=(const BoundUdpPort&) = delete;
    int port() const { return port_; }

private:
    int fd_ = -1;
    int port_ = 0;
};

class ConfigFiles : public ::testing::Test {
protected:
    void SetUp() override { dir_ = make_temp_dir("config-files"); }
    void TearDown() override {
        std::error_code ec;
        fs::remove_all(dir_, ec);
    }

    std::string write(const std::string& name, const std::string& text) {
        const std::string path = dir_ + "/" + name;
        write_file(path, text);
        return path;
    }

    // Checks `text` (written as `name`): exit 78 and, on stderr, exactly one line with
    // "<path>:<where>: <message>"; returns that line.
    std::string expect_error(const std::string& name, const std::string& text, const std::string& where,
                             const std::string& message) {
        const std::string path = write(name, text);
        const ProcessResult r = check_config(path);
        EXPECT_EQ(r.exit_code, kExitConfig) << r.out << r.err;
        EXPECT_THAT(r.err, HasSubstr(path + ":" + where + ": " + message)) << name;
        EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
        EXPECT_EQ(r.out, "");
        return error_line(r.err, path);
    }

    std::string dir_;
};

// (a) Every shipped config is valid.
TEST_F(ConfigFiles, EveryShippedConfigPassesCheckConfig) {
    const std::vector<std::string> files = shipped_configs();
    for (const char* expected :
         {"/config/vsetd.toml", "/config/examples/studio-sim.toml", "/config/examples/freed-head-v4l2loopback.toml",
          "/config/examples/ntsc-486i.toml", "/config/examples/sim-separate-process.toml"}) {
        EXPECT_NE(std::find(files.begin(), files.end(), kSourceDir + expected), files.end()) << expected;
    }
    for (const auto& f : files) {
        const ProcessResult r = check_config(f);
        EXPECT_EQ(r.exit_code, 0) << f << "\n" << r.err;
        EXPECT_THAT(r.out, HasSubstr(f + ": valid (")) << f;
    }
}

// A scene file named from [render] is read by --check-config, relative to the config file, and
// a broken one fails the check with its own file and line.
TEST_F(ConfigFiles, ASceneFileIsReadByCheckConfig) {
    write("newsroom.toml", read_file(kSourceDir + "/config/scenes/example.toml"));
    const ProcessResult ok = check_config(write("studio.toml", "[render]\nscene = \"newsroom.toml\"\n"));
    EXPECT_EQ(ok.exit_code, 0) << ok.err;
    EXPECT_THAT(ok.out, HasSubstr("scene \"example\" with shadow, colour_match")) << ok.out;

    write("broken.toml", "[scene]\neffects = [\"colour_match\"]\n[colour]\nlive_black = [0.5, 0.5, 0.5]\n");
    const ProcessResult bad = check_config(write("bad.toml", "[render]\nscene = \"broken.toml\"\n"));
    EXPECT_EQ(bad.exit_code, 78);
    EXPECT_THAT(bad.err, HasSubstr("broken.toml")) << bad.err;
    EXPECT_THAT(bad.err, HasSubstr("live_white")) << bad.err;

    const ProcessResult plate = check_config(write("plate.toml", "[render.keyer]\ntype = \"clean_plate\"\n"));
    EXPECT_EQ(plate.exit_code, 78);
    EXPECT_THAT(plate.err, HasSubstr("needs the plate of the empty screen")) << plate.err;
    EXPECT_THAT(plate.err, HasSubstr("--capture-clean-plate")) << plate.err;
}

// The reference's commented-out blocks ("#key = ..." and "#[table]", no space after '#') are real
// configuration: enabling every one of them at once still gives a valid config.
TEST_F(ConfigFiles, ReferenceCommentedOutBlocksAreValidConfig) {
    const std::string text = read_file(kSourceDir + "/config/vsetd.toml");
    const std::string enabled = std::regex_replace(text, std::regex("^#([a-z\\[])", std::regex::multiline), "$1");
    ASSERT_NE(enabled, text);
    const std::string path = write("vsetd-all.toml", enabled);
    const ProcessResult r = check_config(path);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    // Everything the alternatives add is really there.
    // FreeD over UDP twice, FreeD over serial, HID, Modbus TCP, Flock of Birds, CANopen over slcan
    // and SocketCAN, OpenTrackIO, the pattern grid
    EXPECT_THAT(r.out, HasSubstr("10 tracking source(s)"));
    EXPECT_THAT(r.out, HasSubstr("4 sink(s)"));
    EXPECT_THAT(r.out, HasSubstr("6 simulated device(s)"));  // FreeD, HID, Modbus, Flock, CANopen, OpenTrackIO
}

// The reference documents every key the daemon reads, as "key =" on an active or a
// commented-out line. Keep this list in step with the parsers.
TEST_F(ConfigFiles, ReferenceDocumentsEveryKey) {
    const std::string text = read_file(kSourceDir + "/config/vsetd.toml");
    const std::vector<std::string> headers = {"[video]",
                                              "[timing]",
                                              "[run]",
                                              "[control]",
                                              "[input]",
                                              "[input.scene]",
                                              "[[source]]",
                                              "[source.lens]",
                                              "[render.background]",
                                              "[render.keyer]",
                                              "[render.budget]",
                                              "[[sink]]",
                                              "[sim.move]",
                                              "[[sim.move.key]]",
                                              "[[sim.freed]]",
                                              "[sim.freed.lens]",
                                              "[source.mount]",
                                              "[source.fields]",
                                              "[[sim.hid]]",
                                              "[sim.hid.fields]",
                                              "[sim.hid.lens]",
                                              "[source.pan]",
                                              "[source.tilt]",
                                              "[source.zoom]",
                                              "[source.height]",
                                              "[[sim.modbus]]",
                                              "[sim.modbus.pan]",
                                              "[[sim.flock]]",
                                              "[sim.flock.mount]",
                                              "[[source.node]]",
                                              "[[sim.canopen]]",
                                              "[[sim.canopen.node]]",
                                              "[[sim.opentrackio]]",
                                              "[grid]"};
    for (const auto& h : headers) {
        const std::string escaped = std::regex_replace(h, std::regex(R"([\[\].])"), R"(\$&)");
        const std::regex line("^#?" + escaped + "$", std::regex::multiline);
        EXPECT_TRUE(std::regex_search(text, line)) << "config/vsetd.toml has no table " << h;
    }
    const std::vector<std::string> keys = {
        // [video], [timing], [run], [input], [input.scene]
        "format", "video_delay_fields", "tracking_offset_ms", "interpolation", "starve_after_ms", "max_lag_fields",
        "camera_source", "duration_s", "field_log", "status_interval_s", "type", "backing", "unevenness", "noise_sigma",
        "spill", "spill_depth_m", "talent_position", "talent_height_m", "edge_softness_m", "veil_alpha", "veil_colour",
        "noise_seed",
        // [[source]] freed-udp, [source.lens]
        "name", "bind", "port", "camera_id", "latency_ms", "sample_rate", "allowed_senders", "zoom", "hfov_deg",
        // [render], [render.background], [render.keyer]
        "scene", "image", "threshold", "shadow_floor", "enabled", "share", "window_fields", "headroom", "settle_fields",
        "transfer", "width", "map_step", "gain", "black_clip", "white_clip", "desaturation",
        // [[sink]]
        "content", "queue_frames", "path", "device", "pixel_format", "field",
        // [sim.move], [[sim.move.key]], [[sim.freed]]
        "period_s", "epoch_ns", "t_s", "pan_deg", "tilt_deg", "roll_deg", "x_m", "y_m", "z_m", "focus_m", "host",
        "rate", "noise_angle_deg", "noise_position_mm", "seed", "focus_counts", "drop_probability",
        "corrupt_probability",
        // [run] health, FreeD profiles, [source.mount], hid, [[sim.hid]]
        "health_log_s", "listen", "token", "publish_ms", "profile", "sensor_width_mm", "iris_fstop", "position",
        "rotation_deg", "camera_position", "camera_rotation_deg", "vendor_id", "product_id", "serial", "report_id",
        "truncate_probability", "silence_every_s", "silence_s", "burst_length",
        // modbus-tcp, [[sim.modbus]]
        "unit_id", "poll_rate_hz", "response_timeout_ms", "max_gap_registers", "address", "function", "bits",
        "word_order", "signed", "counts_per_rev", "counts_per_metre", "wrap", "direction", "transport",
        "update_rate_hz",
        // flock-of-birds, [[sim.flock]]
        "mode", "poll_interval_ms", "record", "quaternion_sense", "scaling", "birds", "reconfigure_after_ms", "link",
        "drift_position_mm", "drift_angle_deg", "drift_period_s", "metal_point", "metal_error_mm", "metal_error_deg",
        "metal_min_distance_m", "garbage_bytes",
        // canopen-slcan, canopen-socketcan, [[sim.canopen]]
        "bitrate", "timestamps", "listen_only", "status_poll_ms", "nmt_start", "cyclic_timer_ms", "read_scaling",
        "sync", "send_sync_ms", "restart_after_ms", "axis", "id", "total_range", "cob_id", "position_offset",
        "position_bytes", "interface", "bus_bitrate", "garbage_probability",
        // opentrackio, [[sim.opentrackio]]
        "source_number", "multicast_group", "checksum", "local_address", "multicast_ttl", "multicast_loopback",
        "encoding", "transforms", "static_interval_s", "sensor_height_mm", "f_stop", "max_segment_bytes",
        "duplicate_probability", "segment_drop_probability", "reorder_probability",
        // [grid], grid
        "squares", "square_m", "marker_m", "dictionary", "origin", "right", "down", "ink", "paper", "distortion",
        "scale", "subpixel", "max_points", "refine_iterations", "min_points", "ransac_px", "matte_max", "max_rms_px",
        "use_matte", "grid_samples", "defocus_px", "shutter", "shutter_samples", "auto_scale", "refine_full_res",
        "subpixel_window", "opencv_interpolation", "max_hfov_rel_sigma", "threshold_windows", "aruco3",
        "min_marker_fraction", "roi_margin"};
    for (const auto& k : keys) {
        const std::regex line("^#?" + k + " = ", std::regex::multiline);
        EXPECT_TRUE(std::regex_search(text, line)) << "config/vsetd.toml has no line setting '" << k << "'";
    }
}

// (b) The built-in default is the example file, byte for byte.
TEST_F(ConfigFiles, PrintDefaultConfigIsStudioSimByteForByte) {
    const ProcessResult r = run({vsetd(), "--print-default-config"}, 30.0);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    const std::string file = read_file(kSourceDir + "/config/examples/studio-sim.toml");
    ASSERT_FALSE(file.empty());
    EXPECT_EQ(r.out, file);
}

// (c) Broken configs: exit 78, one stderr line with file:line:column, the key and the expectation.
TEST_F(ConfigFiles, UnknownTopLevelKey) {
    expect_error("unknown-top.toml",
                 "# a studio\n"
                 "colour = \"blue\"\n"
                 "\n"
                 "[video]\n"
                 "format = \"720p50\"\n",
                 "2:1", "'colour': unknown key (misspelt, or not valid here)");
}

TEST_F(ConfigFiles, MisspeltKeyInSource) {
    expect_error("misspelt.toml",
                 "[video]\n"
                 "format = \"720p50\"\n"
                 "\n"
                 "[[source]]\n"
                 "type = \"freed-udp\"\n"
                 "name = \"head\"\n"
                 "prot = 40000\n",
                 "7:1", "'source[0].prot': unknown key (misspelt, or not valid here)");
}

TEST_F(ConfigFiles, WrongType) {
    expect_error("wrong-type.toml",
                 "[video]\n"
                 "format = \"1080i59.94\"\n"
                 "\n"
                 "[timing]\n"
                 "video_delay_fields = \"two\"\n",
                 "5:22", "'timing.video_delay_fields': expected an integer from 0 to 16, got a string");
}

TEST_F(ConfigFiles, PortOutOfRange) {
    expect_error("port.toml",
                 "[[source]]\n"
                 "type = \"freed-udp\"\n"
                 "bind = \"0.0.0.0\"\n"
                 "port = 70000\n",
                 "4:8", "'source[0].port': expected an integer from 1 to 65535, got 70000");
}

TEST_F(ConfigFiles, UnknownVideoFormatListsTheKnownOnes) {
    const std::string line = expect_error("format.toml",
                                          "[video]\n"
                                          "format = \"1080p60\"\n",
                                          "2:10", "'video.format': expected one of ");
    EXPECT_THAT(line, HasSubstr("expected one of " + known_format_names() + ", got \"1080p60\""));
    for (const char* f : {"1080i59.94", "1080p59.94", "720p59.94", "486i59.94", "576i50", "2160p50"}) {
        EXPECT_THAT(line, HasSubstr(f));
    }
}

TEST_F(ConfigFiles, UnknownSourceTypeListsTheDrivers) {
    std::string names;
    for (const auto& d : drivers::drivers()) {
        names += (names.empty() ? "\"" : ", \"") + d.type + "\"";
    }
    const std::string line = expect_error("source-type.toml",
                                          "[[source]]\n"
                                          "name = \"head\"\n"
                                          "type = \"ndi\"\n",
                                          "3:8", "'source[0].type': unknown tracking driver \"ndi\"; this build has ");
    EXPECT_THAT(line, HasSubstr("this build has " + names));
    EXPECT_THAT(line, HasSubstr("\"freed-udp\""));
}

TEST_F(ConfigFiles, TomlSyntaxError) {
    // No key: the line names the position and toml++'s description.
    expect_error("syntax.toml",
                 "[video]\n"
                 "format = \"720p50\"\n"
                 "\n"
                 "[timing\n"
                 "video_delay_fields = 2\n",
                 "4:8", "Error while parsing table header: expected ']'");
}

TEST_F(ConfigFiles, MissingFile) {
    const std::string path = dir_ + "/no-such-file.toml";
    const ProcessResult r = check_config(path);
    EXPECT_EQ(r.exit_code, kExitConfig);
    EXPECT_THAT(r.err, HasSubstr(path + ":0:0: cannot open the config file"));
}

TEST_F(ConfigFiles, SinkWithoutPath) {
    // A missing key is located at its table's header.
    expect_error("no-path.toml",
                 "[video]\n"
                 "format = \"720p50\"\n"
                 "\n"
                 "[[sink]]\n"
                 "type = \"y4m\"\n"
                 "name = \"recording\"\n",
                 "4:1", "'sink[0].path': missing: expected a string");
    expect_error("empty-path.toml",
                 "[[sink]]\n"
                 "type = \"raw\"\n"
                 "path = \"\"\n",
                 "3:8", "'sink[0].path': must not be empty (a file, a FIFO, or \"-\" for stdout)");
    expect_error("no-device.toml",
                 "[[sink]]\n"
                 "type = \"y4m\"\n"
                 "path = \"a.y4m\"\n"
                 "\n"
                 "[[sink]]\n"
                 "type = \"v4l2\"\n",
                 "5:1", "'sink[1].device': missing: expected a string");
}

TEST_F(ConfigFiles, TwoSourcesWithTheSameName) {
    expect_error("duplicate.toml",
                 "[[source]]\n"
                 "type = \"freed-udp\"\n"
                 "name = \"head\"\n"
                 "port = 40000\n"
                 "\n"
                 "[[source]]\n"
                 "type = \"freed-udp\"\n"
                 "name = \"head\"\n"
                 "port = 40001\n",
                 "8:8", "'source[1].name': two sources are named \"head\"; names must be unique");
}

TEST_F(ConfigFiles, CameraSourceNamingNoSource) {
    expect_error("camera-source.toml",
                 "[timing]\n"
                 "video_delay_fields = 2\n"
                 "camera_source = \"crane\"\n"
                 "\n"
                 "[[source]]\n"
                 "type = \"freed-udp\"\n"
                 "name = \"head\"\n",
                 "3:17", "'timing.camera_source': no [[source]] is named \"crane\"");
}

TEST_F(ConfigFiles, ErrorsInsideNestedTables) {
    expect_error("lens.toml",
                 "[[source]]\n"
                 "type = \"freed-udp\"\n"
                 "\n"
                 "[source.lens]\n"
                 "zoom = [0, 1000, 2000]\n"
                 "hfov_deg = [50.0, 40.0]\n",
                 "6:12", "'source[0].lens.hfov_deg': expected as many entries as 'zoom' (3), got 2");
    expect_error("sim-rate.toml",
                 "[sim.move]\n"
                 "\n"
                 "[[sim.freed]]\n"
                 "rate = 50\n",
                 "4:8", "'sim.freed[0].rate': expected a string, got an integer");
    expect_error("keyer.toml",
                 "[render.keyer]\n"
                 "backing = [0.3, 0.3, 0.3]\n",
                 "2:11", "'render.keyer.backing': a green backing needs G - max(R, B) >= 0.02 (linear)");
}

// (d) --check-config opens nothing: a port already bound, a device and a directory that do not
// exist are all fine, and no output file is created.
TEST_F(ConfigFiles, CheckConfigOpensNoDevice) {
    const BoundUdpPort held;
    ASSERT_GT(held.port(), 0);
    const std::string recording = dir_ + "/recording.y4m";
    const std::string path = write("devices.toml",
                                   "[[source]]\n"
                                   "type = \"freed-udp\"\n"
                                   "name = \"head\"\n"
                                   "bind = \"127.0.0.1\"\n"
                                   "port = " +
                                       std::to_string(held.port()) +
                                       "\n"
                                       "\n"
                                       "[[sink]]\n"
                                       "type = \"v4l2\"\n"
                                       "device = \"/dev/vset-no-such-video-device\"\n"
                                       "\n"
                                       "[[sink]]\n"
                                       "type = \"y4m\"\n"
                                       "path = \"" +
                                       recording +
                                       "\"\n"
                                       "\n"
                                       "[[sink]]\n"
                                       "type = \"raw\"\n"
                                       "path = \"" +
                                       dir_ + "/no-such-dir/matte.uyvy\"\n");
    const ProcessResult r = check_config(path);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_THAT(r.out, HasSubstr("1 tracking source(s)"));
    EXPECT_THAT(r.out, HasSubstr("3 sink(s)"));
    EXPECT_FALSE(fs::exists(recording));
}

// (e) Running with a broken config fails the same way, before anything is opened: the sink's
// file is not created, and the held port would have made a start fail with 69, not 78.
TEST_F(ConfigFiles, RunWithBrokenConfigExits78BeforeOpeningAnything) {
    const BoundUdpPort held;
    ASSERT_GT(held.port(), 0);
    const std::string recording = dir_ + "/recording.y4m";
    const std::string path = write("broken-run.toml",
                                   "[video]\n"
                                   "format = \"720p50\"\n"
                                   "\n"
                                   "[[source]]\n"
                                   "type = \"freed-udp\"\n"
                                   "port = " +
                                       std::to_string(held.port()) +
                                       "\n"
                                       "\n"
                                       "[[sink]]\n"
                                       "type = \"y4m\"\n"
                                       "path = \"" +
                                       recording +
                                       "\"\n"
                                       "\n"
                                       "[run]\n"
                                       "duration_s = 1.0\n"
                                       "statuss_interval_s = 2.0\n");
    const ProcessResult checked = check_config(path);
    EXPECT_EQ(checked.exit_code, kExitConfig);
    const std::string expected = path + ":14:1: 'run.statuss_interval_s': unknown key (misspelt, or not valid here)";
    EXPECT_EQ(error_line(checked.err, path), expected);

    const ProcessResult ran = run({vsetd(), "--config", path}, 30.0);
    EXPECT_EQ(ran.exit_code, kExitConfig) << ran.out << ran.err;
    EXPECT_EQ(error_line(ran.err, path), expected) << ran.err;
    EXPECT_FALSE(fs::exists(recording));
    EXPECT_THAT(ran.err, Not(HasSubstr("starting")));
}

}  // namespace
}  // namespace vset::testing
