// Live adjustments (daemon/live_control.hpp) through the in-process control server: a studio
// loaded from a real config (no device opened), the loop's side of the mailbox taken the way the
// field loop takes it, and the file written back by save.
#include <sys/stat.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <map>
#include <optional>
#include <string>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "config/reader.hpp"
#include "daemon/control_server.hpp"
#include "daemon/live_control.hpp"
#include "daemon/studio.hpp"
#include "process.hpp"
#include "render/governor.hpp"
#include "tests/alloc/counting_malloc.hpp"

namespace vset::daemon {
namespace {

using nlohmann::json;

// Comments and key order on purpose: save must keep them.
constexpr const char* kConfig = R"(# the studio
[video]
format = "720p59.94"

[[source]]
name = "head"
type = "freed-udp"
bind = "127.0.0.1"
port = 1
latency_ms = 2.0    # measured at commissioning

[[source]]
name = "crane"
type = "freed-udp"
bind = "127.0.0.1"
port = 2

[render.keyer]
backing = [0.06, 0.42, 0.09]   # the backing
gain = 1.2
black_clip = 0.02
)";

Studio studio_of(const std::string& text, const std::string& name) {
    const auto doc = config::Document::parse_string(text, name);
    return load_studio(*doc);
}

ControlSettings settings(const std::string& token = "") {
    ControlSettings c;
    c.enabled = true;
    std::string why;
    c.listen = *parse_control_address("127.0.0.1:0", why);
    c.token = token;
    return c;
}

// A daemon's control side without its field loop: the test takes from the mailbox as the loop does.
struct Fixture {
    std::string file;
    Studio studio;
    StatusBoard board;
    LiveMailbox mailbox;
    LiveControl live;
    LiveSettings loop;  // what the loop runs with
    ControlServer server;
    httplib::Client client;
    Fixture(const std::string& text, const std::string& config_file, const std::string& token = "")
        : file(config_file),
          studio(studio_of(text, config_file)),
          live(studio, text, config_file, mailbox),
          loop(live.initial()),
          server(settings(token), studio, board, nullptr, &live),
          client("127.0.0.1", (server.start(), server.address().port)) {
        client.set_read_timeout(5, 0);
    }
    httplib::Result post(const std::string& key, const std::string& body, const httplib::Headers& h = {}) {
        return client.Post("/control/" + key, h, body, "application/json");
    }
    json status() { return json::parse(client.Get("/status")->body); }
};

TEST(LiveControl, ListsTheKeysWithTheConfigsValues) {
    Fixture f(kConfig, "");
    const auto r = f.client.Get("/control");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200);
    const json j = json::parse(r->body);
    std::map<std::string, json> values;
    for (const auto& k : j["keys"]) {
        values[k["key"]] = k["value"];
        EXPECT_TRUE(k["saved"].get<bool>());
    }
    EXPECT_EQ(values.at("render.keyer.gain"), 1.2);
    EXPECT_EQ(values.at("render.keyer.black_clip"), 0.02);
    EXPECT_EQ(values.at("render.keyer.white_clip"), 1.0);  // the default
    EXPECT_EQ(values.at("render.keyer.backing"), json::parse("[0.06, 0.42, 0.09]"));
    EXPECT_EQ(values.at("source.head.latency_ms"), 2.0);
    EXPECT_EQ(values.at("source.crane.latency_ms"), 0.0);
    EXPECT_EQ(values.at("render.background.map_step"), 8);
    // No path, no device, no keyer type: only values of these keys can change.
    EXPECT_EQ(values.count("render.keyer.clean_plate"), 0u);
    EXPECT_EQ(values.count("render.keyer.type"), 0u);
    EXPECT_FALSE(j["can_save"].get<bool>());  // built from text, no file
    const auto one = f.client.Get("/control/source.head.latency_ms");
    ASSERT_TRUE(one);
    EXPECT_EQ(json::parse(one->body)["value"], 2.0);
}

TEST(LiveControl, AcceptedChangesReachTheLoopAndTheStatus) {
    Fixture f(kConfig, "");
    LiveSettings empty;
    EXPECT_FALSE(f.mailbox.take(empty)) << "nothing was posted";
    auto r = f.post("render.keyer.gain", R"({"value": 2.5})");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(json::parse(r->body)["sequence"], 1);
    r = f.post("source.crane.latency_ms", "7.25");  // a bare value works too
    ASSERT_EQ(r->status, 200) << r->body;
    r = f.post("render.background.map_step", "16");
    ASSERT_EQ(r->status, 200) << r->body;

    // The loop takes all three at once (the newest settings, the flags of every change kept).
    ASSERT_TRUE(f.mailbox.take(f.loop));
    EXPECT_FLOAT_EQ(f.loop.keyer.gain, 2.5f);
    EXPECT_FLOAT_EQ(f.loop.keyer.black_clip, 0.02f);  // the others as configured
    EXPECT_EQ(f.loop.latency[0], Duration::from_ms(2.0));
    EXPECT_EQ(f.loop.latency[1], Duration::from_ms(7.25));
    EXPECT_TRUE(f.loop.keyer_changed);
    EXPECT_TRUE(f.loop.quality_changed);
    ASSERT_FALSE(f.loop.ladder.empty());
    EXPECT_EQ(f.loop.ladder.front().map_step, 16);
    // The ladder is the one the config would give with map_step = 16.
    render::RenderSettings expected = f.studio.render;
    expected.scene.background.map_step = 16;
    ASSERT_EQ(f.loop.ladder.size(), render::quality_ladder(expected).size());
    EXPECT_EQ(f.loop.ladder.back().map_step, render::quality_ladder(expected).back().map_step);
    EXPECT_EQ(f.loop.sequence, 3u);
    EXPECT_FALSE(f.mailbox.take(f.loop)) << "taken once";
    f.mailbox.applied(f.loop.sequence);

    const json s = f.status();
    EXPECT_EQ(s["control"]["values"]["render.keyer.gain"], 2.5);
    EXPECT_EQ(s["control"]["values"]["source.crane.latency_ms"], 7.25);
    EXPECT_EQ(s["control"]["accepted"], 3);
    EXPECT_EQ(s["control"]["applied"], 3);
    EXPECT_EQ(s["control"]["unsaved"].size(), 3u);
    const std::string metrics = f.client.Get("/metrics")->body;
    EXPECT_NE(metrics.find("\nvset_control_value{key=\"render.keyer.gain\"} 2.5\n"), std::string::npos) << metrics;
    EXPECT_NE(metrics.find("\nvset_control_changes_total{result=\"accepted\"} 3\n"), std::string::npos);

    // A later keyer-only change: its flags only.
    ASSERT_EQ(f.post("render.keyer.spill", "0.5")->status, 200);
    ASSERT_TRUE(f.mailbox.take(f.loop));
    EXPECT_TRUE(f.loop.keyer_changed);
    EXPECT_FALSE(f.loop.quality_changed);
    EXPECT_FLOAT_EQ(f.loop.keyer.gain, 2.5f);
    EXPECT_FLOAT_EQ(f.loop.keyer.spill, 0.5f);
}

TEST(LiveControl, RejectedValuesNameTheKeyAndChangeNothing) {
    Fixture f(kConfig, "");
    ASSERT_EQ(f.post("render.keyer.white_clip", "0.52")->status, 200);
    LiveSettings taken;
    ASSERT_TRUE(f.mailbox.take(taken));
    struct Case {
        const char* key;
        const char* body;
        const char* message;  // part of the error
    };
    for (const Case& c : {
             Case{"render.keyer.gain", "20", "render.keyer.gain: expected a number from 0.1 to 10, got 20"},
             Case{"render.keyer.gain", "\"high\"", "render.keyer.gain: expected a number from 0.1 to 10, got a string"},
             Case{"render.keyer.white_clip", "0.06", "render.keyer.white_clip: expected a number from 0.5 to 1"},
             // A rule between two keys, checked with the other's value now (white_clip 0.52).
             Case{"render.keyer.black_clip", "0.5",
                  "render.keyer.black_clip (white_clip): needs 0 <= black_clip and black_clip + 0.05 <= white_clip"},
             Case{"render.keyer.backing", "[0.1, 0.1, 0.1]", "G - max(R, B) >= 0.02"},
             Case{"render.keyer.backing", "[0.1, 0.5]", "render.keyer.backing"},
             Case{"source.head.latency_ms", "-1", "source.head.latency_ms: expected a number from 0 to 1000"},
             Case{"render.background.map_step", "2.5", "render.background.map_step: expected an integer"},
             Case{"render.background.map_step", "0", "render.background.map_step"},
             Case{"render.keyer.gain", "{\"v\": 1}", "no \"value\""},
             Case{"render.keyer.gain", "{\"value\": {}}", "expected a number"},
             Case{"render.keyer.gain", "not json", "not JSON"},
         }) {
        const auto r = f.post(c.key, c.body);
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 400) << c.key << " = " << c.body;
        EXPECT_NE(json::parse(r->body)["error"].get<std::string>().find(c.message), std::string::npos)
            << c.key << " = " << c.body << ": " << r->body;
    }
    for (const char* key : {"render.keyer.clean_plate", "render.keyer.type", "source.nobody.latency_ms",
                            "source.head.device", "video.format", "control.listen"}) {
        const auto r = f.post(key, "\"/etc/shadow\"");
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 404) << key;
        EXPECT_EQ(f.client.Get(std::string("/control/") + key)->status, 404) << key;
    }
    EXPECT_FALSE(f.mailbox.take(taken)) << "a refused value reached the loop";
    const json s = f.status();
    EXPECT_EQ(s["control"]["values"]["render.keyer.gain"], 1.2);
    EXPECT_EQ(s["control"]["values"]["render.keyer.white_clip"], 0.52);
    EXPECT_EQ(s["control"]["values"]["render.keyer.black_clip"], 0.02);
    EXPECT_EQ(s["control"]["values"]["source.head.latency_ms"], 2.0);
    EXPECT_EQ(s["control"]["values"]["render.background.map_step"], 8);
    EXPECT_EQ(s["control"]["accepted"], 1);
    EXPECT_EQ(s["control"]["rejected"], 10);  // the two bodies that were no value never reached it
    EXPECT_EQ(s["control"]["unsaved"], json::array({"render.keyer.white_clip"}));
    // The refused black_clip left the rule with the old one: 0.4 is fine under 0.52.
    EXPECT_EQ(f.post("render.keyer.black_clip", "0.4")->status, 200);
}

TEST(LiveControl, ChangesNeedTheToken) {
    const std::string token = "live-token-0123456789";
    Fixture f(kConfig, "", token);
    for (const auto& h : {httplib::Headers{}, httplib::Headers{{"Authorization", "Bearer wrong-token-0123456789"}}}) {
        auto r = f.post("render.keyer.gain", "2", h);
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 401);
        r = f.client.Post("/save", h, "", "application/json");
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 401);
        EXPECT_EQ(f.client.Get("/control", h)->status, 401);
    }
    LiveSettings taken;
    EXPECT_FALSE(f.mailbox.take(taken));
    const httplib::Headers ok{{"Authorization", "Bearer " + token}};
    const auto r = f.post("render.keyer.gain", "2", ok);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_TRUE(f.mailbox.take(taken));
    EXPECT_FLOAT_EQ(taken.keyer.gain, 2.f);
}

TEST(LiveControl, SaveRefusesTheBuiltInConfig) {
    Fixture f(kConfig, "");
    ASSERT_EQ(f.post("render.keyer.gain", "2")->status, 200);
    const auto r = f.client.Post("/save", "", "application/json");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 409);
    EXPECT_NE(r->body.find("built-in config"), std::string::npos) << r->body;
}

TEST(LiveControl, SaveRewritesOnlyTheChangedValues) {
    const std::string dir = testing::make_temp_dir("live-save");
    const std::string path = dir + "/studio.toml";
    testing::write_file(path, kConfig);
    Fixture f(kConfig, path);
    ASSERT_EQ(f.post("render.keyer.gain", "2.5")->status, 200);
    ASSERT_EQ(f.post("render.keyer.backing", "[0.05, 0.4, 0.1]")->status, 200);
    ASSERT_EQ(f.post("render.keyer.spill", "0.75")->status, 200);        // not in the file yet
    ASSERT_EQ(f.post("source.crane.latency_ms", "4")->status, 200);      // nor this
    ASSERT_EQ(f.post("render.background.map_step", "16")->status, 200);  // nor its table
    EXPECT_EQ(testing::read_file(path), kConfig) << "nothing is written before save";
    const auto r = f.client.Post("/save", "", "application/json");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(json::parse(r->body)["files"], json::array({path}));

    std::string expected = kConfig;
    const auto replace = [&](const std::string& from, const std::string& to) {
        const std::size_t at = expected.find(from);
        ASSERT_NE(at, std::string::npos) << from;
        expected.replace(at, from.size(), to);
    };
    replace("gain = 1.2", "gain = 2.5");
    replace("backing = [0.06, 0.42, 0.09]", "backing = [0.05, 0.4, 0.1]");
    replace("[render.keyer]\n", "[render.keyer]\nspill = 0.75\n");
    replace("[[source]]\nname = \"crane\"", "[[source]]\nlatency_ms = 4.0\nname = \"crane\"");
    expected += "\n[render.background]\nmap_step = 16\n";
    EXPECT_EQ(testing::read_file(path), expected);
    // The daemon reads its own file back with the values set.
    const Studio again = studio_of(testing::read_file(path), path);
    EXPECT_FLOAT_EQ(again.render.keyer.gain, 2.5f);
    EXPECT_FLOAT_EQ(again.render.keyer.spill, 0.75f);
    EXPECT_FLOAT_EQ(again.render.keyer.backing.g, 0.4f);
    EXPECT_EQ(again.configured_latency[1], Duration::from_ms(4.0));
    EXPECT_EQ(again.render.scene.background.map_step, 16);
    EXPECT_TRUE(f.status()["control"]["unsaved"].empty());
    EXPECT_EQ(f.status()["control"]["saves"], 1);
}

TEST(LiveControl, AReloadMakesTheFilesValuesTheLiveOnes) {
    const std::string dir = testing::make_temp_dir("live-reload");
    const std::string path = dir + "/studio.toml";
    testing::write_file(path, kConfig);
    Fixture f(kConfig, path);
    ASSERT_EQ(f.post("render.keyer.gain", "2.5")->status, 200);
    ASSERT_EQ(f.post("source.crane.latency_ms", "7.25")->status, 200);
    ASSERT_EQ(f.post("render.background.map_step", "16")->status, 200);
    ASSERT_TRUE(f.mailbox.take(f.loop));  // the loop runs them

    // The file is edited (another black_clip, the crane's latency) and reloaded, unsaved changes
    // and all: the reloader hands over what it applied.
    std::string edited = kConfig;
    edited.replace(edited.find("black_clip = 0.02"), 17, "black_clip = 0.1");
    edited.replace(edited.find("port = 2\n"), 9, "port = 2\nlatency_ms = 3.0\n");
    testing::write_file(path, edited);
    const Studio reloaded = studio_of(edited, path);
    f.live.rebase(reloaded.render, edited, std::nullopt, {Duration::from_ms(2.0), Duration::from_ms(3.0)});

    EXPECT_EQ(json::parse(f.client.Get("/control/render.keyer.gain")->body)["value"], 1.2);
    EXPECT_EQ(json::parse(f.client.Get("/control/render.keyer.black_clip")->body)["value"], 0.1);
    EXPECT_EQ(json::parse(f.client.Get("/control/source.crane.latency_ms")->body)["value"], 3.0);
    const json s = f.status();
    EXPECT_TRUE(s["control"]["unsaved"].empty()) << s["control"];
    EXPECT_EQ(s["control"]["values"]["render.background.map_step"], reloaded.render.scene.background.map_step);
    // The loop is sent the file's keyer, latencies and ladder (it ran the dropped ones).
    ASSERT_TRUE(f.mailbox.take(f.loop));
    EXPECT_TRUE(f.loop.keyer_changed);
    EXPECT_TRUE(f.loop.quality_changed);
    EXPECT_FLOAT_EQ(f.loop.keyer.gain, 1.2f);
    EXPECT_FLOAT_EQ(f.loop.keyer.black_clip, 0.1f);
    EXPECT_EQ(f.loop.latency[1], Duration::from_ms(3.0));
    ASSERT_FALSE(f.loop.ladder.empty());
    EXPECT_EQ(f.loop.ladder.front().map_step, render::quality_ladder(reloaded.render).front().map_step);

    // Nothing left to save: the file stays the reloaded one.
    auto r = f.client.Post("/save", "", "application/json");
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(testing::read_file(path), edited);
    // A later change starts from the reloaded table (its black_clip), and save writes only it.
    ASSERT_EQ(f.post("render.keyer.gain", "2.0")->status, 200);
    ASSERT_TRUE(f.mailbox.take(f.loop));
    EXPECT_FLOAT_EQ(f.loop.keyer.gain, 2.0f);
    EXPECT_FLOAT_EQ(f.loop.keyer.black_clip, 0.1f);
    r = f.client.Post("/save", "", "application/json");
    ASSERT_EQ(r->status, 200) << r->body;
    std::string expected = edited;
    expected.replace(expected.find("gain = 1.2"), 10, "gain = 2.0");
    EXPECT_EQ(testing::read_file(path), expected);
}

TEST(LiveControl, SaveNamesTheReasonWhenItCannotWrite) {
    const std::string dir = testing::make_temp_dir("live-save-blocked");
    const std::string path = dir + "/studio.toml";
    testing::write_file(path, kConfig);
    Fixture f(kConfig, path);
    ASSERT_EQ(f.post("render.keyer.gain", "2.5")->status, 200);
    // Where the new version is written first, something that is not a file (as a read-only /etc
    // under systemd's ProtectSystem=strict, this fails to open, and says why).
    ASSERT_EQ(mkdir((path + ".vsetd-save").c_str(), 0755), 0);
    const auto r = f.client.Post("/save", "", "application/json");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 500);
    EXPECT_NE(r->body.find("cannot write " + path + ".vsetd-save: Is a directory"), std::string::npos) << r->body;
    EXPECT_EQ(testing::read_file(path), kConfig);
    EXPECT_EQ(f.status()["control"]["unsaved"].size(), 1u);
}

TEST(LiveControl, SaveKeepsTheFileWhenItCannotBeWritten) {
    const std::string dir = testing::make_temp_dir("live-save-gone");
    const std::string path = dir + "/studio.toml";
    testing::write_file(path, kConfig);
    Fixture f(kConfig, path);
    ASSERT_EQ(f.post("render.keyer.gain", "2.5")->status, 200);
    // The file became something the daemon cannot edit (not TOML any more): nothing is written.
    testing::write_file(path, "this is [ not toml\n");
    const auto r = f.client.Post("/save", "", "application/json");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 500);
    EXPECT_NE(r->body.find(path), std::string::npos) << r->body;
    EXPECT_EQ(testing::read_file(path), "this is [ not toml\n");
    EXPECT_EQ(f.status()["control"]["unsaved"].size(), 1u) << "still to be saved";
}

// The scene's quality knobs: keys of the scene file, validated by its readers, saved into it.
TEST(LiveControl, SceneQualityKnobsRebuildTheLadderAndSaveIntoTheSceneFile) {
    const std::string dir = testing::make_temp_dir("live-scene");
    const std::string scene =
        "[scene]\neffects = [\"shadow\"]\n[background]\nmap_step = 8\n"
        "[shadow]\nlight_direction = [0.6, -1.0, -1.1]\nlevels = 4   # blur levels\n";
    testing::write_file(dir + "/scene.toml", scene);
    const std::string config = "[video]\nformat = \"720p59.94\"\n[render]\nscene = \"scene.toml\"\n";
    testing::write_file(dir + "/studio.toml", config);
    Fixture f(config, dir + "/studio.toml");
    const json keys = json::parse(f.client.Get("/control")->body)["keys"];
    std::map<std::string, json> values;
    for (const auto& k : keys) {
        values[k["key"]] = k["value"];
    }
    EXPECT_EQ(values.at("scene.shadow.levels"), 4);
    EXPECT_EQ(values.at("scene.shadow.resolution"), 4);  // the default
    EXPECT_EQ(values.at("scene.background.map_step"), 8);
    EXPECT_EQ(values.count("render.background.map_step"), 0u) << "the scene file has the background";
    EXPECT_EQ(values.count("scene.reflection.resolution"), 0u) << "the scene has no reflection";

    auto r = f.post("scene.shadow.levels", "9");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
    EXPECT_NE(json::parse(r->body)["error"].get<std::string>().find("scene.shadow.levels: expected an integer from 1 "
                                                                    "to 8, got 9"),
              std::string::npos)
        << r->body;
    r = f.post("scene.shadow.resolution", "3");
    EXPECT_EQ(r->status, 400) << "1, 2, 4 or 8";
    ASSERT_EQ(f.post("scene.shadow.levels", "2")->status, 200);
    ASSERT_TRUE(f.mailbox.take(f.loop));
    EXPECT_TRUE(f.loop.quality_changed);
    EXPECT_FALSE(f.loop.keyer_changed);
    render::RenderSettings expected = f.studio.render;
    expected.scene.shadow->levels = 2;
    const auto ladder = render::quality_ladder(expected);
    ASSERT_EQ(f.loop.ladder.size(), ladder.size());
    for (std::size_t i = 0; i < ladder.size(); ++i) {
        EXPECT_EQ(f.loop.ladder[i].shadow_levels, ladder[i].shadow_levels) << i;
        EXPECT_EQ(f.loop.ladder[i].name, ladder[i].name) << i;
    }
    EXPECT_EQ(f.loop.ladder.front().shadow_levels, 2);

    ASSERT_EQ(f.client.Post("/save", "", "application/json")->status, 200);
    std::string saved_scene = scene;
    saved_scene.replace(saved_scene.find("levels = 4"), 10, "levels = 2");
    EXPECT_EQ(testing::read_file(dir + "/scene.toml"), saved_scene);
    EXPECT_EQ(testing::read_file(dir + "/studio.toml"), config) << "no config key changed";
}

// The field loop's side: one atomic load per field, and a taken change allocates nothing.
TEST(LiveMailbox, TakingAllocatesNothing) {
    if (!testing::allocation_counting_available()) {
        GTEST_SKIP() << "allocation counting is not available in this build (sanitizers)";
    }
    LiveMailbox box;
    LiveSettings posted;
    posted.latency.assign(4, Duration::from_ms(1.0));
    posted.ladder.resize(3);
    posted.ladder[0].name = "a longer name than any small-string buffer holds";
    posted.sequence = 7;
    posted.keyer_changed = true;
    box.post(posted);
    LiveSettings loop;
    loop.latency.assign(4, Duration{0});
    {
        const testing::CountingScope scope;
        for (int i = 0; i < 100; ++i) {
            ASSERT_EQ(box.take(loop), i == 0);
        }
        EXPECT_EQ(scope.allocations(), 0u);
    }
    EXPECT_EQ(loop.sequence, 7u);
    EXPECT_EQ(loop.ladder.size(), 3u);
    EXPECT_TRUE(loop.keyer_changed);
}

}  // namespace
}  // namespace vset::daemon
