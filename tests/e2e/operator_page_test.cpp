// The operator page (GET /) in a real browser: vsetd with the simulated studio and a token, the
// page loaded in headless Chromium (tests/e2e/operator_page.py drives it over the DevTools pipe)
// with the token in its URL. The page's live numbers advance, the preview loads, and the keyer
// slider moved with the keyboard changes the daemon's keyer (read back from /status); a value
// under the daemon's range is refused with the config's message and changes nothing.
#include <signal.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <thread>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "process.hpp"

namespace vset {
namespace {

using nlohmann::json;

constexpr const char* kChromium = "/usr/bin/chromium";

TEST(OperatorPage, LiveNumbersAndAKeyerSliderInHeadlessChromium) {
    if (access(kChromium, X_OK) != 0) {
        GTEST_SKIP() << kChromium << " is not installed (Debian package chromium; ./vset.sh installs it)";
    }
    const std::string dir = testing::make_temp_dir("operator-page");
    const int tcp = testing::free_tcp_port();
    const int udp = testing::free_udp_port();
    const std::string token = "page-token-0123456789";
    const std::string cfg = dir + "/page.toml";
    testing::write_file(
        cfg,
        "[video]\nformat = \"720p59.94\"\n[input]\ntype = \"sim\"\n"
        "[[source]]\nname = \"head\"\ntype = \"freed-udp\"\nbind = \"127.0.0.1\"\nport = " +
            std::to_string(udp) +
            "\nsample_rate = \"59.94\"\n[[sim.freed]]\nhost = \"127.0.0.1\"\nport = " + std::to_string(udp) +
            "\nrate = \"59.94\"\n[render.keyer]\nbacking = [0.06, 0.42, 0.09]\ngain = 1.2\n"
            "[control]\nlisten = \"127.0.0.1:" +
            std::to_string(tcp) + "\"\ntoken = \"" + token + "\"\n");
    testing::Process daemon({testing::binary("daemon/vsetd"), "--config", cfg}, {"NOTIFY_SOCKET="});
    httplib::Client c("127.0.0.1", tcp);
    c.set_read_timeout(5, 0);
    const httplib::Headers auth{{"Authorization", "Bearer " + token}};
    bool up = false;
    for (int i = 0; i < 300 && !up; ++i) {
        const auto r = c.Get("/status", auth);
        up = r && r->status == 200 && json::parse(r->body)["fields"]["delivered"].get<std::uint64_t>() > 0;
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ASSERT_TRUE(up) << "vsetd never delivered a field";
    // The page itself needs no token (it holds no data); what it reads does.
    EXPECT_EQ(c.Get("/")->status, 200);
    EXPECT_EQ(c.Get("/status")->status, 401);
    EXPECT_EQ(c.Get("/preview/composite.jpg")->status, 401);

    const std::string url = "http://127.0.0.1:" + std::to_string(tcp) + "/#token=" + token;
    const auto run = testing::run(
        {"/usr/bin/python3", std::string(VSET_SOURCE_DIR) + "/tests/e2e/operator_page.py", kChromium, url}, 180.0);
    ASSERT_EQ(run.exit_code, 0) << run.out << run.err;
    const json page = json::parse(run.out);
    // Live numbers: the field count the page shows advances while it is open.
    EXPECT_GT(page["fields_later"].get<double>(), page["fields_first"].get<double>()) << page;
    EXPECT_EQ(page["connection"], "live");
    EXPECT_EQ(page["composite_width"], 480) << "the program preview did not load";
    EXPECT_NE(page["matte_stats"].get<std::string>().find("mean "), std::string::npos) << page;
    // Home put the slider at 0: refused with the config reader's message, the slider back at 1.2.
    EXPECT_EQ(page["slider_type"], "range");
    EXPECT_EQ(page["slider_before"], 1.2);
    EXPECT_EQ(page["refused_message"], "render.keyer.gain: expected a number from 0.1 to 10, got 0");
    EXPECT_EQ(page["slider_after_refusal"], 1.2);
    // End put it at its top: the daemon's keyer has it now.
    const double top = page["slider_after"];
    EXPECT_GT(top, 1.2);
    const json s = json::parse(c.Get("/status", auth)->body);
    EXPECT_EQ(s["control"]["values"]["render.keyer.gain"], top) << s["control"];
    EXPECT_EQ(s["control"]["accepted"], 1);
    EXPECT_EQ(s["control"]["rejected"], 1);
    EXPECT_EQ(s["control"]["unsaved"], json::array({"render.keyer.gain"}));

    daemon.send_signal(SIGTERM);
    const testing::ProcessResult d = daemon.wait(20.0);
    EXPECT_EQ(d.exit_code, 0) << d.err;
}

}  // namespace
}  // namespace vset
