// Per-field costs of the render stages at 1080i59.94 field size (1920 x 540).
#include <benchmark/benchmark.h>

#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/time.hpp"
#include "render/compositor.hpp"
#include "render/light_field.hpp"
#include "render/settings.hpp"
#include "sim/camera_script.hpp"
#include "sim/synthetic_camera.hpp"
#include "sim/synthetic_set.hpp"

namespace {

using namespace vset;
using namespace vset::render;

const VideoFormat& format_1080i() {
    static const VideoFormat f = *find_format("1080i59.94");
    return f;
}

Panorama& studio() {
    static Panorama p = make_builtin_panorama(4096);
    return p;
}

tracking::CameraState camera_at(int n) {
    tracking::CameraState c;
    c.pose.orientation = tracking::orientation_from_ptr({0.3 + 1e-3 * n, 0.1, 0.02});
    c.hfov = 0.9;
    return c;
}

// Backing with a talent-sized block and a soft edge, so every keyer path runs.
VideoField live_field() {
    const VideoFormat& f = format_1080i();
    const ColourCodec codec(f.matrix);
    const KeyerSettings k;
    VideoField v;
    v.interlaced = true;
    v.image.create(f.width, f.field_height());
    std::vector<float> rgb(3 * static_cast<std::size_t>(f.width));
    for (int r = 0; r < f.field_height(); ++r) {
        for (int c = 0; c < f.width; ++c) {
            const float a = std::clamp((c - 700.f) / 40.f, 0.f, 1.f) * std::clamp((1300.f - c) / 40.f, 0.f, 1.f);
            float* p = &rgb[3 * static_cast<std::size_t>(c)];
            p[0] = a * 0.5f + (1 - a) * k.backing.r;
            p[1] = a * 0.3f + (1 - a) * k.backing.g;
            p[2] = a * 0.2f + (1 - a) * k.backing.b;
        }
        codec.encode_row(rgb.data(), f.width, v.image.y.ptr<std::uint8_t>(r), v.image.cb.ptr<std::uint8_t>(r),
                         v.image.cr.ptr<std::uint8_t>(r));
    }
    return v;
}

void BM_PanoramaBackground(benchmark::State& state) {
    Panorama& p = studio();
    p.set_map_step(static_cast<int>(state.range(0)));
    p.set_column_step(static_cast<int>(state.range(1)));
    cv::Mat out;
    int n = 0;
    for (auto _ : state) {
        p.render_planar(camera_at(n), format_1080i(), n & 1, out);
        ++n;
        benchmark::DoNotOptimize(out.data);
    }
    const LookupError e = measure_lookup_error(p, camera_at(0), format_1080i(), 0, p.map_step());
    state.counters["lookup_max_px"] = e.max_px;
    state.counters["lookup_rms_px"] = e.rms_px;
    p.set_map_step(8);
    p.set_column_step(1);
}
// Args: map_step, column_step.
BENCHMARK(BM_PanoramaBackground)
    ->Args({1, 1})
    ->Args({4, 1})
    ->Args({8, 1})
    ->Args({8, 2})
    ->Args({16, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The light field: 33 images of 480 x 270 along the synthetic set's track, a camera on the track
// between images. Args: interpolation (0 nearest, 1 linear), map_step, focal depth (cm; 0: none).
void BM_LightFieldBackground(benchmark::State& state) {
    static const std::vector<LightFieldImage> images = [] {
        sim::LightFieldCapture capture;
        capture.images = 33;
        return sim::capture_light_field_images(sim::SyntheticSet{}, capture);
    }();
    LightField lf(images, state.range(0) != 0 ? LightFieldInterpolation::linear : LightFieldInterpolation::nearest,
                  static_cast<int>(state.range(1)), static_cast<double>(state.range(2)) / 100.0);
    tracking::CameraState camera;
    camera.pose.position = {0.3, 0.0, 1.6};
    camera.hfov = 0.9;
    cv::Mat out;
    int n = 0;
    for (auto _ : state) {
        lf.render_planar(camera, format_1080i(), n & 1, out);
        ++n;
        benchmark::DoNotOptimize(out.data);
    }
    state.counters["MB"] = static_cast<double>(lf.bytes()) / 1e6;
}
BENCHMARK(BM_LightFieldBackground)
    ->Args({0, 8, 0})
    ->Args({1, 8, 0})
    ->Args({1, 1, 0})
    ->Args({1, 32, 0})
    ->Args({1, 8, 700})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Decode, key, over and encode of one field (the background already rendered).
void BM_KeyComposite(benchmark::State& state) {
    FieldCompositor comp(default_render_settings(), format_1080i(), studio());
    const VideoField live = live_field();
    VideoField out;
    cv::Mat matte;
    comp.process(live, camera_at(0), out, matte);
    double total = 0.0;
    for (auto _ : state) {
        comp.process(live, camera_at(0), out, matte);
        total += static_cast<double>(comp.last_times().key_composite_ns);
        state.SetIterationTime(static_cast<double>(comp.last_times().key_composite_ns) * 1e-9);
    }
    state.counters["key_composite_ms"] = benchmark::Counter(total * 1e-6, benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_KeyComposite)->Unit(benchmark::kMillisecond)->UseManualTime();

void BM_FieldCompositorProcess(benchmark::State& state) {
    FieldCompositor comp(default_render_settings(), format_1080i(), studio());
    VideoField live = live_field();
    VideoField out;
    cv::Mat matte;
    int n = 0;
    for (auto _ : state) {
        live.parity = n & 1;
        comp.process(live, camera_at(n), out, matte);
        ++n;
        benchmark::DoNotOptimize(out.image.y.data);
    }
}
BENCHMARK(BM_FieldCompositorProcess)->Unit(benchmark::kMillisecond)->UseRealTime();

// Issue 6's goal configuration (soft shadow, reflection and colour matching over the panorama)
// as the accuracy table's section 3 measures it: the studio config's render settings, live fields
// of the simulated camera's default move with their ground-truth cameras. Arg: column_step.
void BM_FieldCompositorGoal(benchmark::State& state) {
    const auto doc = config::Document::parse_file(std::string(VSET_SOURCE_DIR) + "/config/vsetd.toml");
    config::Table root = doc->root();
    std::optional<config::Table> render_table = root.table("render");
    RenderSettings settings = render_settings_from(*render_table);
    settings.scene.effects = {Effect::shadow, Effect::reflection, Effect::colour_match};
    settings.scene.colour =
        ColourReferences{{0.03f, 0.025f, 0.04f}, {0.85f, 0.80f, 0.70f}, {0.01f, 0.012f, 0.008f}, {0.90f, 0.88f, 0.86f}};
    ShadowSettings light;
    light.light_direction = {0.6, -1.0, -1.1};
    settings.scene.shadow = light;
    settings.scene.reflection.fade_m = 1.5;
    settings.scene.background.column_step = static_cast<int>(state.range(0));
    const VideoFormat& format = format_1080i();
    const sim::CameraScript script = sim::CameraScript::default_move();
    const TickClock fields(format.field_rate());
    const std::int64_t n0 = fields.first_tick_at_or_after(100'000'000'000);
    sim::SyntheticCamera camera(format);
    constexpr int kFields = 16;
    std::vector<VideoField> live(kFields);
    std::vector<tracking::CameraState> cameras;
    for (int i = 0; i < kFields; ++i) {
        const MonoInstant capture{fields.instant_ns(n0 + 7 * i)};
        camera.render_field(script, n0 + 7 * i, capture, live[static_cast<std::size_t>(i)], nullptr);
        cameras.push_back(script.at(capture));
    }
    FieldCompositor comp(settings, format, studio());
    VideoField out;
    cv::Mat matte;
    std::size_t n = 0;
    for (auto _ : state) {
        comp.process(live[n % kFields], cameras[n % kFields], out, matte);
        ++n;
        benchmark::DoNotOptimize(out.image.y.data);
    }
}
BENCHMARK(BM_FieldCompositorGoal)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
