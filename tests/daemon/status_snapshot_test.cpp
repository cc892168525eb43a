// The status renderings (daemon/status_snapshot.hpp) from a known snapshot: the Prometheus text
// line for line, read back by the Prometheus Python client's own parser, and the JSON parsed back.
#include "daemon/status_snapshot.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <map>
#include <set>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "process.hpp"
#include "tests/alloc/counting_malloc.hpp"

namespace vset::daemon {
namespace {

using nlohmann::json;

StatusSnapshot known() {
    StatusSnapshot s;
    s.version = "0.1.0";
    s.config = "/etc/vset/vsetd.toml";
    s.pid = 42;
    s.uptime_s = 12.5;
    s.snapshot_age_ms = 20.0;
    FieldLoopStatus& l = s.loop;
    l.published = MonoInstant{1'000'000'000};
    l.format = "1080i59.94";
    l.field_rate_hz = 59.94;
    l.field_period_ms = 16.683;
    l.delivered = 1234;
    l.late = 3;
    l.skipped = 2;
    l.video_missing = 1;
    l.tracking_held = 5;
    l.tracking_starved = 1;
    l.tracking_empty = 7;
    l.prediction_bounded = 0;
    l.first_index = 100;
    l.last_index = 1333;
    l.cost = {1234, 6.17, 5.25, 6.0, 7.5, 11.0, 12.0, 5.0};
    l.render = {1234, 4.5, 3.5, 4.0, 5.0, 9.0, 10.0, 3.6};
    l.pan_deg = 12.5;
    l.hfov_deg = 40.0;
    l.z_m = 1.5;
    l.genlock.kind = ReferenceKind::video;
    l.genlock.state = GenlockState::locked;
    l.genlock.phase_error = Duration{-1500};
    l.genlock.frequency_offset_ppm = 3.25;
    l.genlock.lock_time = Duration::from_seconds(2.5);
    l.genlock.losses = 1;
    l.genlock.outliers = 4;
    const std::string event = "locked after 2.50 s";
    event.copy(l.genlock.event.data(), l.genlock.event.size() - 1);
    l.filter = true;
    FusionSourceView head{"head", tracking::axis_orientation | tracking::axis_hfov | tracking::axis_focus, {}};
    head.status.degraded = false;
    head.status.accepted = 700;
    head.status.gated = 2;
    FusionSourceView grid{"grid", tracking::axis_position | tracking::axis_hfov, {}};
    grid.status.degraded = false;
    grid.status.accepted = 300;
    FusionSourceView pedestal{"pedestal", tracking::axis_height, {}};
    pedestal.status.degraded = true;
    pedestal.status.degraded_reason = "failing the gate";
    pedestal.status.gated = 9;
    l.fusion_sources = {head, grid, pedestal};
    l.orientation_sources = 0b001;
    l.position_sources = 0b010;
    l.hfov_sources = 0b011;
    l.focus_sources = 0b001;
    l.budget_enabled = true;
    l.budget_ms = 13.35;
    l.level = 1;
    l.levels = 4;
    l.level_name = "fewer shadow levels";
    l.steps_down = 1;
    l.passes = {{"shadow", "shadow: 1200 of 1234 fields cast"}, {"colour_match", "realism: 100 fields judged"}};
    l.has_realism = true;
    l.realism.judged = 100;
    l.realism.unmeasured = 3;
    l.realism.intensity_detectable = 7;
    l.realism.last.intensity_error_percent = -2.5;
    l.realism.last.mired_shift = 4.0;

    SourceView h;
    h.name = "head";
    h.health.state = "running";
    h.health.frames_received = 800;
    h.health.samples_accepted = 790;
    h.health.rejected = {{"bad checksum", 3}, {"wrong \"length\"\n", 1}};
    h.health.events = {{"reconnects", 2}};
    h.rate_hz = 59.94;
    h.last_sample_age_ms = 12.0;
    h.verdict = "ok";
    LatencyReport r;
    r.source = "head";
    r.has_estimate = true;
    r.configured = Duration::from_ms(2.0);
    r.estimate.latency = Duration{250'000};
    r.estimate.sigma = Duration{50'000};
    h.latency = r;
    SourceView g;
    g.name = "grid";
    g.health.state = "waiting for video";
    g.verdict = "down";
    s.sources = {h, g};
    drivers::VideoInputHealth in;
    in.fields_captured = 1300;
    in.fields_missing = 2;
    in.frames_dropped = 3;
    in.signal_losses = 1;
    in.reopens = 4;
    in.signal_lost = true;
    in.state = "running";
    s.input = InputView{"sim-camera", in};
    SinkView k{"program", {}};
    k.health.frames_written = 600;
    k.health.frames_dropped = 1;
    k.health.frames_filled = 5;
    k.health.state = "writing out.y4m";
    s.sinks = {k};
    TrackingOutputView o{"freed-out", {}};
    o.health.published = 1234;
    o.health.sent = 1230;
    o.health.dropped = {{"queue full", 4}};
    o.health.state = "running";
    s.tracking_outputs = {o};
    ReloadStatus reload;
    reload.requests = 3;
    reload.applied = 1;
    reload.refused = 1;
    ReloadOutcome last;
    last.time = "2026-12-25T13:24:23Z";
    last.result = "needs_restart";
    last.message = "applied source[0].latency_ms from field 900; needs a restart: video.format";
    last.applied = {"source[0].latency_ms"};
    last.needs_restart = {"video.format"};
    last.field = 900;
    reload.last = last;
    reload.tracking_offset_ms = 1.5;
    reload.starve_after_ms = 80.0;
    reload.interpolation = "nearest";
    reload.max_lag_fields = 6;
    reload.source_latency_ms = {{"head", 15.0}, {"grid", 0.0}};
    s.reload = reload;
    return s;
}

bool contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

TEST(PrometheusText, KnownSnapshotLines) {
    const std::string t = prometheus_text(known());
    EXPECT_TRUE(contains(t,
                         "# HELP vset_fields_delivered_total Fields handed to the sinks.\n"
                         "# TYPE vset_fields_delivered_total counter\n"
                         "vset_fields_delivered_total 1234\n"))
        << t;
    EXPECT_TRUE(contains(t, "\nvset_fields_late_total 3\n"));
    EXPECT_TRUE(contains(t,
                         "# TYPE vset_reloads_total counter\n"
                         "vset_reloads_total{result=\"applied\"} 1\n"
                         "vset_reloads_total{result=\"refused\"} 1\n"
                         "vset_reloads_total{result=\"nothing_applied\"} 1\n"))
        << t;
    EXPECT_TRUE(contains(t, "\nvset_fields_skipped_total 2\n"));
    EXPECT_TRUE(contains(t, "\nvset_tracking_fields_total{status=\"empty\"} 7\n"));
    EXPECT_TRUE(contains(t,
                         "# TYPE vset_field_cost_seconds summary\n"
                         "vset_field_cost_seconds{quantile=\"0.5\"} 0.00525\n"
                         "vset_field_cost_seconds{quantile=\"0.9\"} 0.006\n"
                         "vset_field_cost_seconds{quantile=\"0.99\"} 0.0075\n"
                         "vset_field_cost_seconds{quantile=\"0.999\"} 0.011\n"
                         "vset_field_cost_seconds_sum 6.17\n"
                         "vset_field_cost_seconds_count 1234\n"))
        << t;
    EXPECT_TRUE(contains(t, "\nvset_genlock_state{reference=\"video\",state=\"locked\"} 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_genlock_state{reference=\"video\",state=\"holdover\"} 0\n"));
    EXPECT_TRUE(contains(t, "\nvset_genlock_phase_error_seconds -1.5e-06\n"));
    EXPECT_TRUE(contains(t, "\nvset_genlock_events_total{event=\"loss\"} 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_fusion_drives{source=\"grid\",axis=\"position\"} 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_fusion_drives{source=\"head\",axis=\"position\"} 0\n"));
    EXPECT_TRUE(contains(t, "\nvset_fusion_drives{source=\"grid\",axis=\"hfov\"} 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_fusion_degraded{source=\"pedestal\"} 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_fusion_samples_total{source=\"pedestal\",outcome=\"gated\"} 9\n"));
    EXPECT_TRUE(contains(t, "\nvset_budget_level 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_realism_fields_total{outcome=\"intensity_detectable\"} 7\n"));
    EXPECT_TRUE(contains(t, "\nvset_realism_intensity_error_percent -2.5\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_up{source=\"head\"} 1\nvset_source_up{source=\"grid\"} 0\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_healthy{source=\"head\"} 1\nvset_source_healthy{source=\"grid\"} 0\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_samples_total{source=\"head\"} 790\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_rejected_total{source=\"head\",reason=\"bad checksum\"} 3\n"));
    // Label values escape quotes, backslashes and line feeds.
    EXPECT_TRUE(contains(t, "\nvset_source_rejected_total{source=\"head\",reason=\"wrong \\\"length\\\"\\n\"} 1\n"))
        << t;
    EXPECT_TRUE(contains(t, "\nvset_source_events_total{source=\"head\",event=\"reconnects\"} 2\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_rate_hertz{source=\"head\"} 59.94\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_last_sample_age_seconds{source=\"head\"} 0.012\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_last_sample_age_seconds{source=\"grid\"} +Inf\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_latency_seconds{source=\"head\",kind=\"configured\"} 0.002\n"));
    EXPECT_TRUE(contains(t, "\nvset_source_latency_seconds{source=\"head\",kind=\"estimate\"} 0.00025\n"));
    EXPECT_TRUE(contains(t, "\nvset_input_fields_total{input=\"sim-camera\",outcome=\"missing\"} 2\n"));
    EXPECT_TRUE(contains(t, "\nvset_input_frames_dropped_total{input=\"sim-camera\"} 3\n"));
    EXPECT_TRUE(contains(t, "\nvset_input_signal_lost{input=\"sim-camera\"} 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_input_signal_losses_total{input=\"sim-camera\"} 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_input_reopens_total{input=\"sim-camera\"} 4\n"));
    EXPECT_TRUE(contains(t, "\nvset_sink_frames_total{sink=\"program\",outcome=\"filled\"} 5\n"));
    EXPECT_TRUE(contains(t, "\nvset_sink_frames_total{sink=\"program\",outcome=\"dropped\"} 1\n"));
    EXPECT_TRUE(contains(t, "\nvset_tracking_output_dropped_total{output=\"freed-out\",reason=\"queue full\"} 4\n"));
}

// The format's grouping rule: one HELP and one TYPE per family, before its samples, and every
// sample belongs to the family last declared (a summary's _sum and _count too).
void expect_well_grouped(const std::string& t, int min_samples) {
    std::istringstream in(t);
    std::string line;
    std::set<std::string> families;
    std::string current;
    std::string current_type;
    int samples = 0;
    while (std::getline(in, line)) {
        ASSERT_FALSE(line.empty());
        if (line.starts_with("# HELP ")) {
            const std::string name = line.substr(7, line.find(' ', 7) - 7);
            EXPECT_TRUE(families.insert(name).second) << "family declared twice: " << name;
            EXPECT_TRUE(name.starts_with("vset_")) << name;
            current = name;
            continue;
        }
        if (line.starts_with("# TYPE ")) {
            EXPECT_EQ(line.substr(7, current.size() + 1), current + " ") << line;
            current_type = line.substr(8 + current.size());
            continue;
        }
        ++samples;
        const std::string name = line.substr(0, line.find_first_of("{ "));
        const bool ok =
            name == current || (current_type == "summary" && (name == current + "_sum" || name == current + "_count"));
        EXPECT_TRUE(ok) << line << " under family " << current;
    }
    EXPECT_GE(samples, min_samples);
}

TEST(PrometheusText, EveryFamilyDeclaredOnceBeforeItsSamples) {
    expect_well_grouped(prometheus_text(known()), 90);
    expect_well_grouped(prometheus_text(StatusSnapshot{}), 30);
}

// The Prometheus Python client's parser reads the same samples back (an independent reader).
TEST(PrometheusText, PythonClientParsesEverySample) {
    if (std::system("/usr/bin/python3 -c 'import prometheus_client' > /dev/null 2>&1") != 0) {
        GTEST_SKIP() << "Debian's python3-prometheus-client is not installed (vset.sh installs it)";
    }
    const std::string dir = testing::make_temp_dir("metrics");
    const std::string text = prometheus_text(known());
    testing::write_file(dir + "/metrics.txt", text);
    const auto r = testing::run({"/bin/sh", "-c",
                                 std::string("/usr/bin/python3 ") + VSET_SOURCE_DIR +
                                     "/tests/daemon/parse_metrics.py < " + dir + "/metrics.txt"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    std::istringstream in(r.out);
    std::string line;
    std::map<std::string, json> by_key;  // name + labels -> sample
    int n = 0;
    while (std::getline(in, line)) {
        const json j = json::parse(line);
        by_key[j.at("name").get<std::string>() + j.at("labels").dump()] = j;
        ++n;
    }
    int lines = 0;
    std::istringstream t(text);
    while (std::getline(t, line)) {
        lines += line.starts_with('#') ? 0 : 1;
    }
    EXPECT_EQ(n, lines);
    EXPECT_EQ(by_key.at("vset_fields_delivered_total{}").at("value"), 1234.0);
    EXPECT_EQ(by_key.at("vset_fields_delivered_total{}").at("type"), "counter");
    EXPECT_EQ(by_key.at("vset_field_cost_seconds{\"quantile\":\"0.99\"}").at("value"), 0.0075);
    EXPECT_EQ(by_key.at("vset_field_cost_seconds{\"quantile\":\"0.99\"}").at("type"), "summary");
    EXPECT_EQ(
        by_key.at("vset_source_rejected_total{\"reason\":\"wrong \\\"length\\\"\\n\",\"source\":\"head\"}").at("value"),
        1.0);
    EXPECT_EQ(by_key.at("vset_source_last_sample_age_seconds{\"source\":\"grid\"}").at("value"), "+Inf");
    EXPECT_EQ(by_key.at("vset_genlock_phase_error_seconds{}").at("value"), -1.5e-6);
}

TEST(StatusJson, KnownSnapshotParsesBack) {
    const json j = json::parse(status_json(known()).dump());
    // The groups, in the documented order.
    const nlohmann::ordered_json ordered = status_json(known());
    std::vector<std::string> order;
    for (const auto& item : ordered.items()) {
        order.push_back(item.key());
    }
    EXPECT_EQ(order, (std::vector<std::string>{"daemon", "video", "fields", "tracking", "genlock", "fusion", "render",
                                               "sources", "input", "sinks", "tracking_outputs", "control", "preview",
                                               "reload"}));
    EXPECT_TRUE(j["control"].is_null()) << "no live adjustments in this snapshot";
    EXPECT_TRUE(j["preview"].is_null()) << "no preview in this snapshot";
    EXPECT_EQ(j["daemon"]["pid"], 42);
    EXPECT_EQ(j["daemon"]["config"], "/etc/vset/vsetd.toml");
    EXPECT_EQ(j["video"]["format"], "1080i59.94");
    EXPECT_EQ(j["fields"]["delivered"], 1234);
    EXPECT_EQ(j["fields"]["late"], 3);
    EXPECT_EQ(j["fields"]["cost_ms"]["p99"], 7.5);
    EXPECT_EQ(j["fields"]["render_ms"]["p50"], 3.5);
    EXPECT_EQ(j["tracking"]["empty"], 7);
    EXPECT_EQ(j["tracking"]["camera"]["pan_deg"], 12.5);
    EXPECT_EQ(j["genlock"]["state"], "locked");
    EXPECT_EQ(j["genlock"]["reference"], "video");
    EXPECT_EQ(j["genlock"]["phase_error_us"], -1.5);
    EXPECT_EQ(j["genlock"]["lock_time_s"], 2.5);
    EXPECT_EQ(j["genlock"]["last_event"], "locked after 2.50 s");
    EXPECT_EQ(j["fusion"]["method"], "filter");
    EXPECT_EQ(j["fusion"]["drives"]["orientation"], json::array({"head"}));
    EXPECT_EQ(j["fusion"]["drives"]["position"], json::array({"grid"}));
    EXPECT_EQ(j["fusion"]["drives"]["hfov"], json::array({"head", "grid"}));
    EXPECT_EQ(j["fusion"]["sources"][2]["degraded"], true);
    EXPECT_EQ(j["fusion"]["sources"][2]["degraded_reason"], "failing the gate");
    EXPECT_TRUE(j["fusion"]["sources"][0]["degraded_reason"].is_null());
    EXPECT_EQ(j["fusion"]["sources"][2]["observes"], json::array({"height"}));
    EXPECT_EQ(j["fusion"]["sources"][0]["observes"], json::array({"orientation", "hfov", "focus"}));
    EXPECT_EQ(j["render"]["budget"]["level"], 1);
    EXPECT_EQ(j["render"]["budget"]["max_level"], 3);
    EXPECT_EQ(j["render"]["budget"]["level_name"], "fewer shadow levels");
    EXPECT_EQ(j["render"]["passes"][0]["status"], "shadow: 1200 of 1234 fields cast");
    EXPECT_EQ(j["render"]["realism"]["judged"], 100);
    EXPECT_EQ(j["render"]["realism"]["last"]["intensity_error_percent"], -2.5);
    EXPECT_EQ(j["render"]["realism"]["last"]["mired_shift"], 4.0);
    ASSERT_EQ(j["sources"].size(), 2u);
    EXPECT_EQ(j["sources"][0]["name"], "head");
    EXPECT_EQ(j["sources"][0]["health"], "ok");
    EXPECT_EQ(j["sources"][0]["rate_hz"], 59.94);
    EXPECT_EQ(j["sources"][0]["rejected"]["bad checksum"], 3);
    EXPECT_EQ(j["sources"][0]["rejected"]["wrong \"length\"\n"], 1);
    EXPECT_EQ(j["sources"][0]["events"]["reconnects"], 2);
    EXPECT_EQ(j["sources"][0]["latency"]["estimate_ms"], 0.25);
    EXPECT_DOUBLE_EQ(j["sources"][0]["latency"]["sigma_ms"].get<double>(), 0.05);
    EXPECT_EQ(j["sources"][0]["latency"]["configured_ms"], 2.0);
    EXPECT_EQ(j["sources"][1]["health"], "down");
    EXPECT_EQ(j["sources"][1]["state"], "waiting for video");
    EXPECT_TRUE(j["sources"][1]["last_sample_age_ms"].is_null());
    EXPECT_TRUE(j["sources"][1]["latency"].is_null());
    EXPECT_EQ(j["input"]["fields_captured"], 1300);
    EXPECT_EQ(j["input"]["frames_dropped"], 3);
    EXPECT_EQ(j["input"]["signal_lost"], true);
    EXPECT_EQ(j["input"]["reopens"], 4);
    EXPECT_EQ(j["sinks"][0]["frames_written"], 600);
    EXPECT_EQ(j["sinks"][0]["frames_filled"], 5);
    EXPECT_EQ(j["sinks"][0]["state"], "writing out.y4m");
    EXPECT_EQ(j["tracking_outputs"][0]["dropped"]["queue full"], 4);
    const json& r = j["reload"];
    EXPECT_EQ(r["requests"], 3);
    EXPECT_EQ(r["applied"], 1);
    EXPECT_EQ(r["refused"], 1);
    EXPECT_EQ(r["last"]["result"], "needs_restart");
    EXPECT_EQ(r["last"]["time"], "2026-12-25T13:24:23Z");
    EXPECT_EQ(r["last"]["applied"], json::array({"source[0].latency_ms"}));
    EXPECT_EQ(r["last"]["needs_restart"], json::array({"video.format"}));
    EXPECT_EQ(r["last"]["field"], 900);
    EXPECT_EQ(r["in_effect"]["tracking_offset_ms"], 1.5);
    EXPECT_EQ(r["in_effect"]["starve_after_ms"], 80.0);
    EXPECT_EQ(r["in_effect"]["interpolation"], "nearest");
    EXPECT_EQ(r["in_effect"]["max_lag_fields"], 6);
    EXPECT_EQ(r["in_effect"]["source_latency_ms"], (json{{"head", 15.0}, {"grid", 0.0}}));
}

// The field loop's per-source health and the memory figure: rendered where docs/status.md says,
// null or absent when unknown.
TEST(StatusJson, FieldHealthAndMemory) {
    StatusSnapshot s = known();
    s.rss_kb = 171532;
    s.rss_peak_kb = 175020;
    FieldHealth h;
    h.state = FieldHealthState::degraded;
    h.since_field = 1015;
    h.degradations = 2;
    h.recoveries = 1;
    h.newest_sample = MonoInstant{9'900'000'000};
    h.newest_sample_field = 1010;
    h.last_degraded = {1015, MonoInstant{10'000'000'000}, MonoInstant{9'900'000'000}, 1010};
    h.last_recovered = {900, MonoInstant{8'000'000'000}, MonoInstant{7'995'000'000}, 900};
    h.longest_outage_fields = 40;
    s.sources[0].field_health = h;
    const json j = json::parse(status_json(s).dump());
    EXPECT_EQ(j["daemon"]["rss_kb"], 171532);
    EXPECT_EQ(j["daemon"]["rss_peak_kb"], 175020);
    const json& f = j["sources"][0]["field_health"];
    EXPECT_EQ(f["state"], "degraded");
    EXPECT_EQ(f["since_field"], 1015);
    EXPECT_EQ(f["degradations"], 2);
    EXPECT_EQ(f["recoveries"], 1);
    EXPECT_EQ(f["newest_sample_field"], 1010);
    EXPECT_EQ(f["last_degraded"]["field"], 1015);
    EXPECT_EQ(f["last_degraded"]["at_ns"], 10'000'000'000);
    EXPECT_EQ(f["last_degraded"]["newest_sample_field"], 1010);
    EXPECT_DOUBLE_EQ(f["last_degraded"]["sample_age_ms"].get<double>(), 100.0);
    EXPECT_DOUBLE_EQ(f["last_recovered"]["sample_age_ms"].get<double>(), 5.0);
    EXPECT_EQ(f["longest_outage_fields"], 40);
    EXPECT_TRUE(j["sources"][1]["field_health"].is_null());
    const std::string t = prometheus_text(s);
    EXPECT_TRUE(contains(t, "\nvset_resident_memory_bytes 175648768\n")) << t;
    EXPECT_TRUE(contains(t, "\nvset_source_degradations_total{source=\"head\"} 2\n")) << t;
    EXPECT_FALSE(contains(t, "vset_source_degradations_total{source=\"grid\"}"));  // no field health yet

    const json never = json::parse(status_json(known()).dump());
    EXPECT_TRUE(never["daemon"]["rss_kb"].is_null());
    EXPECT_FALSE(contains(prometheus_text(known()), "vset_resident_memory_bytes"));
}

TEST(StatusJson, SingleSourceAndNothingYet) {
    StatusSnapshot s;
    s.loop.camera_source = "head";
    const json j = json::parse(status_json(s).dump());
    EXPECT_EQ(j["fusion"], (json{{"method", "single"}, {"camera_source", "head"}}));
    EXPECT_TRUE(j["render"]["realism"].is_null());
    EXPECT_TRUE(j["input"].is_null());
    EXPECT_EQ(j["sources"], json::array());
    EXPECT_TRUE(j["genlock"]["lock_time_s"].is_null());  // never locked
    EXPECT_TRUE(j["reload"].is_null());                  // no reloader
    const std::string t = prometheus_text(s);
    EXPECT_FALSE(contains(t, "vset_fusion_"));
    EXPECT_FALSE(contains(t, "vset_realism_"));
    EXPECT_FALSE(contains(t, "vset_source_"));
    EXPECT_FALSE(contains(t, "vset_reloads_"));
}

TEST(SourceVerdict, RunningRecentOkElseDegradedOrDown) {
    drivers::SourceHealth h;
    h.state = "running";
    EXPECT_EQ(source_verdict(h, 10.0, 100.0, false), "ok");
    EXPECT_EQ(source_verdict(h, 100.0, 100.0, false), "ok");  // at the threshold
    EXPECT_EQ(source_verdict(h, 100.5, 100.0, false), "degraded");
    EXPECT_EQ(source_verdict(h, -1.0, 100.0, false), "degraded");  // running, no sample yet
    EXPECT_EQ(source_verdict(h, 10.0, 100.0, true), "degraded");   // the fusion ignores it
    h.state = "waiting for device";
    EXPECT_EQ(source_verdict(h, 10.0, 100.0, false), "down");
}

// What the field loop does between fields: refill the staging copy (numbers, the level's name
// from the ladder, pass texts of similar length) and publish it. After the first publication the
// published copy has the capacity, so it allocates nothing.
TEST(StatusBoard, SteadyStatePublicationDoesNotAllocate) {
    StatusBoard board;
    FieldLoopStatus& st = board.staging();
    st = known().loop;
    st.level_name.reserve(128);
    ASSERT_TRUE(board.try_publish());
    const std::string ladder[] = {"as configured", "fewer shadow levels", "map_step 16"};
    testing::CountingScope scope;
    for (int field = 0; field < 600; ++field) {
        st.delivered = static_cast<std::uint64_t>(field);
        st.cost.p99_ms = 5.0 + field * 0.01;
        st.level_name = ladder[field % 3];
        st.fusion_sources[1].status.accepted = static_cast<std::uint64_t>(field);
        st.genlock.phase_error = Duration{field};
        ASSERT_TRUE(board.try_publish());
    }
    EXPECT_EQ(scope.allocations(), 0u);
    EXPECT_EQ(board.latest().delivered, 599u);
    EXPECT_EQ(board.latest().level_name, "map_step 16");  // field 599: ladder[599 % 3]
    // The counter sees allocations at all: a longer name than the capacity allocates.
    st.level_name = std::string(200, 'x');
    ASSERT_TRUE(board.try_publish());
    EXPECT_GT(scope.allocations(), 0u);
}

TEST(StatusBoard, PublishesTheStagingCopy) {
    StatusBoard board;
    EXPECT_EQ(board.latest().delivered, 0u);
    board.staging().delivered = 7;
    board.staging().level_name = "as configured";
    EXPECT_EQ(board.latest().delivered, 0u);  // not yet published
    ASSERT_TRUE(board.try_publish());
    EXPECT_EQ(board.latest().delivered, 7u);
    EXPECT_EQ(board.latest().level_name, "as configured");
    board.staging().delivered = 8;
    EXPECT_EQ(board.latest().delivered, 7u);
}

}  // namespace
}  // namespace vset::daemon
