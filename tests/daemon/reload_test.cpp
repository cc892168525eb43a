// Live reload (daemon/reload.hpp): which changed keys are found, which apply live and which need
// a restart, and a reloader beside a running field loop (in process, no devices): a valid file's
// live keys reach the loop between fields, restart keys are named and not applied, a broken file
// is refused with the loader's message and changes nothing; and the loop's side of the swap does
// not allocate.
#include "daemon/reload.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "config/diff.hpp"
#include "config/reader.hpp"
#include "daemon/field_loop.hpp"
#include "daemon/live_control.hpp"
#include "daemon/notify.hpp"
#include "daemon/status_snapshot.hpp"
#include "process.hpp"
#include "tests/alloc/counting_malloc.hpp"

namespace vset::daemon {
namespace {

using Keys = std::vector<std::string>;

Keys diff(const std::string& before, const std::string& after) {
    return config::changed_keys(before, after);
}

TEST(ChangedKeys, NamesEachChangedAddedAndRemovedKey) {
    const std::string base =
        "[video]\nformat = \"720p50\"\n[timing]\ntracking_offset_ms = 1.0\nstarve_after_ms = 50\n"
        "[[source]]\ntype = \"freed-udp\"\nport = 40000\n[[source]]\ntype = \"freed-udp\"\nport = 40001\n";
    EXPECT_TRUE(diff(base, base).empty());
    // Comments, order and whitespace are not changes.
    EXPECT_TRUE(diff(base,
                     "# edited\n[timing]\nstarve_after_ms = 50\ntracking_offset_ms = 1.0\n[video]\nformat = "
                     "\"720p50\"\n[[source]]\ntype = \"freed-udp\"\nport = 40000\n[[source]]\ntype = "
                     "\"freed-udp\"\nport = 40001\n")
                    .empty());
    EXPECT_EQ(
        diff(base,
             "[video]\nformat = \"720p50\"\n[timing]\ntracking_offset_ms = 2.5\n"
             "interpolation = \"nearest\"\n[[source]]\ntype = \"freed-udp\"\nport = 40000\n"
             "latency_ms = 12\n[[source]]\ntype = \"freed-udp\"\nport = 40001\n"),
        (Keys{"source[0].latency_ms", "timing.interpolation", "timing.tracking_offset_ms", "timing.starve_after_ms"}));
    // A whole source added or removed; a table that appears.
    EXPECT_EQ(diff(base, base + "[[source]]\ntype = \"hid\"\n"), Keys{"source[2]"});
    EXPECT_EQ(diff(base + "[[source]]\ntype = \"hid\"\n", base), Keys{"source[2]"});
    EXPECT_EQ(diff(base, base + "[render.keyer]\ngain = 2.0\n"), Keys{"render"});
    // An array of values compares whole; a type change (integer to float) is a change.
    EXPECT_EQ(diff("a = [1, 2]\nb = 3\n", "a = [1, 2, 3]\nb = 3.0\n"), (Keys{"a", "b"}));
    // NaN is the same NaN; inline tables and arrays of them compare deeply.
    EXPECT_TRUE(diff("x = nan\ny = [{a = 1}, {b = [nan]}]\n", "x = nan\ny = [{a = 1}, {b = [nan]}]\n").empty());
    EXPECT_EQ(diff("y = [{a = 1}]\n", "y = [{a = 2}]\n"), Keys{"y[0].a"});
    // Not TOML: one empty key (a restart key, never applied).
    EXPECT_EQ(diff(base, "[timing\n"), Keys{""});
}

TEST(ReloadPlan, LiveKeysAndRestartKeys) {
    for (const char* k :
         {"render.keyer.gain", "render.budget.p99_ms", "render.scene", "render", "scene:scene.effects",
          "scene:colour.live_white", "scene:", "timing.tracking_offset_ms", "timing.starve_after_ms",
          "timing.interpolation", "timing.max_lag_fields", "source[0].latency_ms", "source[12].latency_ms"}) {
        EXPECT_TRUE(live_key(k)) << k;
    }
    for (const char* k : {"video.format",
                          "video",
                          "timing.video_delay_fields",
                          "timing.reference",
                          "timing.camera_source",
                          "timing",
                          "input.type",
                          "input.device",
                          "sink[0].path",
                          "sink[1]",
                          "source[0].port",
                          "source[0].type",
                          "source[0]",
                          "source[0].latency",
                          "source[x].latency_ms",
                          "source[1].fusion.sigma",
                          "control.listen",
                          "fusion.method",
                          "latency.reference",
                          "run.duration_s",
                          "sim.freed[0].port",
                          "tracking_output[0].port",
                          "grid.rows",
                          "renderer",
                          ""}) {
        EXPECT_FALSE(live_key(k)) << k;
    }
}

TEST(ReloadPlan, RestartKeysAreNotAppliedAndStayReported) {
    // Since the start: the format and a latency; since the last reload: only the latency.
    ReloadPlan p = plan_reload({"video.format", "source[0].latency_ms", "render.keyer.gain"}, {"source[0].latency_ms"});
    EXPECT_EQ(p.live, Keys{"source[0].latency_ms"});
    EXPECT_EQ(p.restart, Keys{"video.format"});
    EXPECT_FALSE(p.render);  // the keyer was applied by an earlier reload
    p = plan_reload({"render.keyer.gain"}, {"render.keyer.gain"});
    EXPECT_TRUE(p.render);
    EXPECT_TRUE(p.restart.empty());
    p = plan_reload({"scene:scene.effects"}, {"scene:scene.effects"});
    EXPECT_TRUE(p.render);
    p = plan_reload({}, {});
    EXPECT_TRUE(p.live.empty() && p.restart.empty() && !p.render);
}

TEST(ReloadPlan, AReplacedSourceNeedsARestartLatencyAndAll) {
    // Another device in the same place (type or name changed, or added): its latency is not
    // applied to the running device.
    ReloadPlan p = plan_reload({"source[1].type", "source[1].latency_ms", "source[0].latency_ms"},
                               {"source[1].type", "source[1].latency_ms", "source[0].latency_ms"});
    EXPECT_EQ(p.live, Keys{"source[0].latency_ms"});
    EXPECT_EQ(p.restart, (Keys{"source[1].type", "source[1].latency_ms"}));
    p = plan_reload({"source[0].name", "source[0].latency_ms"}, {"source[0].latency_ms"});
    EXPECT_TRUE(p.live.empty());
    EXPECT_EQ(p.restart, (Keys{"source[0].name", "source[0].latency_ms"}));
    p = plan_reload({"source[2]"}, {"source[2]"});
    EXPECT_TRUE(p.live.empty());
    EXPECT_EQ(p.restart, Keys{"source[2]"});
}

TEST(ReloadPlan, SceneFileKeysArePrefixed) {
    const std::string a = "[render]\nscene = \"s.toml\"\n";
    const std::optional<std::string> sa = "[scene]\neffects = []\n";
    const std::optional<std::string> sb = "[scene]\neffects = [\"colour_match\"]\n";
    EXPECT_EQ(changed_config_keys(a, a, sa, sb), Keys{"scene:scene.effects"});
    EXPECT_TRUE(changed_config_keys(a, a, sa, sa).empty());
    EXPECT_EQ(changed_config_keys(a, a, std::nullopt, sb), Keys{"scene:"});
    EXPECT_EQ(changed_config_keys(a, "", sa, sa), Keys{"render"});
}

// A daemon without devices: a field loop on its own thread at 576i50, a status board, a
// reloader on the config file.
struct RunningLoop {
    explicit RunningLoop(const std::string& file)
        : text(config::read_config_file(file)), studio(load_studio(*config::Document::parse_string(text, file))) {
        loop = std::make_unique<FieldLoop>(studio, notifier);
        loop->publish_status_to(&board, Duration::from_ms(10));
        reloader = std::make_unique<Reloader>(file, text, studio, *loop, notifier);
        reloader->start(hup);
        thread = std::thread([this] { loop->run(stop); });
        // Fields flow before anything is asked of it.
        for (int i = 0; i < 500 && board.latest().delivered < 2; ++i) {
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
    }
    ~RunningLoop() {
        reloader->stop();
        stop = true;
        thread.join();
    }
    std::vector<std::string> pass_names() {
        // The board is published every 10 ms: wait for one after the reload's field.
        std::vector<std::string> names;
        const std::uint64_t seen = board.latest().delivered;
        for (int i = 0; i < 500 && board.latest().delivered < seen + 3; ++i) {
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        for (const PassView& p : board.latest().passes) {
            names.push_back(p.name);
        }
        return names;
    }

    std::string text;
    Studio studio;
    Notifier notifier;
    StatusBoard board;
    std::unique_ptr<FieldLoop> loop;
    std::unique_ptr<Reloader> reloader;
    std::atomic<bool> stop{false};
    std::atomic<bool> hup{false};
    std::thread thread;
};

const std::string kScene =
    "[colour]\nlive_black = [0.03, 0.025, 0.04]\nlive_white = [0.85, 0.8, 0.7]\nset_black = [0.01, 0.012, 0.008]\n"
    "set_white = [0.9, 0.88, 0.86]\n";

std::string config_text(const std::string& timing, const std::string& video = "576i50") {
    return "[video]\nformat = \"" + video + "\"\n[timing]\n" + timing + "[render]\nscene = \"scene.toml\"\n";
}

TEST(Reloader, AppliesLiveKeysNamesRestartKeysAndRefusesABrokenFile) {
    const std::string dir = testing::make_temp_dir("reload");
    const std::string file = dir + "/vsetd.toml";
    testing::write_file(dir + "/scene.toml", "[scene]\neffects = []\n" + kScene);
    testing::write_file(file, config_text("tracking_offset_ms = 0.0\n"));
    RunningLoop r(file);
    ASSERT_GE(r.board.latest().delivered, 2u) << "the field loop did not run";
    EXPECT_TRUE(r.pass_names().empty());

    // Nothing changed.
    ReloadOutcome o = r.reloader->reload();
    EXPECT_EQ(o.result, "unchanged") << o.message;
    EXPECT_EQ(o.field, -1);

    // A live key, a scene effect and a restart key at once: the live ones apply, the format not.
    testing::write_file(dir + "/scene.toml", "[scene]\neffects = [\"colour_match\"]\n" + kScene);
    testing::write_file(file, config_text("tracking_offset_ms = 4.5\nstarve_after_ms = 70\n", "720p50"));
    o = r.reloader->reload();
    EXPECT_EQ(o.result, "needs_restart") << o.message;
    EXPECT_EQ(o.needs_restart, Keys{"video.format"});
    EXPECT_EQ(o.applied, (Keys{"timing.starve_after_ms", "timing.tracking_offset_ms", "scene:scene.effects"}));
    EXPECT_GE(o.field, 0);
    EXPECT_NE(o.message.find("needs a restart: video.format"), std::string::npos) << o.message;
    EXPECT_EQ(r.pass_names(), Keys{"colour_match"});
    ReloadStatus st = r.reloader->status();
    EXPECT_EQ(st.tracking_offset_ms, 4.5);
    EXPECT_EQ(st.starve_after_ms, 70.0);
    EXPECT_EQ(r.board.latest().format, "576i50");  // still what it started with

    // Broken: out of range. Refused with the loader's message; nothing changes.
    testing::write_file(file, config_text("tracking_offset_ms = 5000\n"));
    o = r.reloader->reload();
    EXPECT_EQ(o.result, "refused");
    EXPECT_NE(o.message.find(file + ":"), std::string::npos) << o.message;
    EXPECT_NE(o.message.find("'timing.tracking_offset_ms'"), std::string::npos) << o.message;
    EXPECT_TRUE(o.applied.empty());
    st = r.reloader->status();
    EXPECT_EQ(st.tracking_offset_ms, 4.5);
    EXPECT_EQ(r.pass_names(), Keys{"colour_match"});
    // Broken: not TOML; and an unknown key in the scene file.
    testing::write_file(file, "[timing\n");
    EXPECT_EQ(r.reloader->reload().result, "refused");
    testing::write_file(file, config_text("tracking_offset_ms = 1.0\n"));
    testing::write_file(dir + "/scene.toml", "[scene]\neffects = []\nshine = 1\n" + kScene);
    o = r.reloader->reload();
    EXPECT_EQ(o.result, "refused");
    EXPECT_NE(o.message.find("scene.shine"), std::string::npos) << o.message;
    EXPECT_EQ(r.reloader->status().tracking_offset_ms, 4.5);

    // Fixed, and the format back to what runs: everything applies.
    testing::write_file(dir + "/scene.toml", "[scene]\neffects = []\n" + kScene);
    o = r.reloader->reload();
    EXPECT_EQ(o.result, "applied") << o.message;
    EXPECT_TRUE(r.pass_names().empty());
    st = r.reloader->status();
    EXPECT_EQ(st.tracking_offset_ms, 1.0);
    EXPECT_EQ(st.requests, 6u);
    EXPECT_EQ(st.refused, 3u);
    EXPECT_EQ(st.applied, 2u);
    ASSERT_TRUE(st.last);
    EXPECT_EQ(st.last->result, "applied");
    // The signal's flag: the thread reloads by itself and clears it.
    testing::write_file(file, config_text("tracking_offset_ms = -2.0\n"));
    r.hup = true;
    for (int i = 0; i < 500 && r.reloader->status().requests < 7; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    EXPECT_FALSE(r.hup);
    st = r.reloader->status();
    EXPECT_EQ(st.requests, 7u);
    EXPECT_EQ(st.tracking_offset_ms, -2.0);
    // Stopped: refused, never waiting.
    r.reloader->stop();
    EXPECT_EQ(r.reloader->reload().result, "refused");
}

TEST(FieldLoopSwap, TakesALiveChangeAtAFrameStartWithoutAllocating) {
    if (!testing::allocation_counting_available()) {
        GTEST_SKIP() << "this build cannot replace the allocator (sanitizers)";
    }
    const std::string dir = testing::make_temp_dir("reload");
    testing::write_file(dir + "/scene.toml", "[scene]\neffects = []\n" + kScene);
    testing::write_file(dir + "/colour.toml", "[scene]\neffects = [\"colour_match\"]\n" + kScene);
    // No STATUS= line during the test (it builds strings once per status_interval_s).
    const std::string text = config_text("") + "[run]\nstatus_interval_s = 3600\n";
    const auto doc = config::Document::parse_string(text, dir + "/vsetd.toml");
    Studio studio = load_studio(*doc);
    Notifier notifier;
    FieldLoop loop(studio, notifier);
    std::atomic<bool> stop{false};
    std::thread thread([&] { loop.run(stop); });
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // past the first fields

    // Built off the loop, as the reloader does: another scene (a row pass) and other trims.
    render::RenderSettings settings = studio.render;
    settings.scene = render::load_scene(dir + "/colour.toml");
    auto change = std::make_unique<LiveChange>();
    change->pipeline = std::make_unique<RenderPipeline>(settings, studio.format);
    change->pipeline->warm_up(studio.format);
    change->timing.tracking_offset_ms = 3.0;
    const RenderPipeline* built = change->pipeline.get();
    std::unique_ptr<LiveChange> done;
    std::uint64_t allocations = 0;
    std::uint64_t largest = 0;
    {
        const testing::CountingScope scope;
        EXPECT_EQ(loop.offer(std::move(change)), nullptr);
        for (int i = 0; i < 5000 && !done; ++i) {
            done = loop.take_applied();
            std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
        // A few fields with the new pipeline.
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
        allocations = scope.allocations();
        largest = scope.largest();
    }
    stop = true;
    thread.join();
    ASSERT_NE(done, nullptr) << "the loop never took the change";
    EXPECT_GE(done->applied_field, 0);
    ASSERT_NE(done->pipeline, nullptr) << "the replaced pipeline must come back, to be destroyed off the loop";
    EXPECT_NE(done->pipeline.get(), built);
    EXPECT_EQ(loop.pipeline().compositor.pass_names(), Keys{"colour_match"});
    EXPECT_EQ(&loop.pipeline(), built);
    if (loop.stats().skipped > 0) {
        GTEST_SKIP() << "the loop fell behind (a loaded machine) and logged it, which allocates";
    }
    EXPECT_EQ(allocations, 0u) << "largest " << largest << " bytes";
}

TEST(FieldLoopSwap, ALiveChangeTakenWithAReloadAppliesToTheNewCompositor) {
    const std::string dir = testing::make_temp_dir("reload-live");
    testing::write_file(dir + "/scene.toml", "[scene]\neffects = []\n" + kScene);
    const std::string text = config_text("") + "[run]\nduration_s = 0.1\n";
    const auto doc = config::Document::parse_string(text, dir + "/vsetd.toml");
    Studio studio = load_studio(*doc);
    Notifier notifier;
    FieldLoop loop(studio, notifier);
    LiveMailbox mailbox;
    LiveSettings initial;
    initial.keyer = studio.render.keyer;
    initial.latency = studio.configured_latency;
    loop.take_live_settings_from(&mailbox, initial);

    // Both wait at the first frame start: a reloaded pipeline (its own keyer gain) and a live
    // keyer change made after the reload was offered.
    render::RenderSettings reloaded = studio.render;
    reloaded.keyer.gain = 0.5f;
    auto change = std::make_unique<LiveChange>();
    change->pipeline = std::make_unique<RenderPipeline>(reloaded, studio.format);
    change->latency_shift.assign(studio.sources.size(), Duration{0});
    const RenderPipeline* built = change->pipeline.get();
    EXPECT_EQ(loop.offer(std::move(change)), nullptr);
    LiveSettings live = initial;
    live.keyer.gain = 3.0f;
    live.keyer_changed = true;
    live.sequence = 1;
    mailbox.post(live);

    const std::atomic<bool> stop{false};
    loop.run(stop);  // [run] duration_s
    ASSERT_EQ(&loop.pipeline(), built) << "the reload was not swapped in";
    EXPECT_EQ(mailbox.applied(), 1u);
    EXPECT_FLOAT_EQ(loop.pipeline().compositor.keyer().settings().gain, 3.0f)
        << "the live change went to the compositor the reload replaced";
    ASSERT_NE(loop.take_applied(), nullptr);
}

}  // namespace
}  // namespace vset::daemon
