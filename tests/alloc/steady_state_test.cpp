// Issue 10: the steady state allocates nothing per field. After a warm-up cycle of fields (both
// parities, the whole camera move), FieldCompositor::process must not touch the heap, for every
// background, keyer and effect the daemon can build: an allocation per field is a page fault, a
// lock in malloc shared with the device threads, and a slow leak waiting to happen.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "core/video_format.hpp"
#include "counting_malloc.hpp"
#include "render/compositor.hpp"
#include "render/keyers.hpp"
#include "render/settings.hpp"
#include "sim/camera_script.hpp"
#include "sim/synthetic_camera.hpp"

namespace vset {
namespace {

using testing::CountingScope;

// The [render] table of a daemon config naming `scene` (relative to the source tree).
render::RenderSettings settings_of_scene(const std::string& scene) {
    const auto doc = config::Document::parse_string("[render]\nscene = \"" + scene + "\"\n", "<alloc test>");
    config::Table root = doc->root();
    config::Table t = *root.table("render");
    return render::render_settings_from(t, VSET_SOURCE_DIR);
}

struct LiveFields {
    std::vector<VideoField> fields;
    std::vector<tracking::CameraState> cameras;
};

// `count` fields spread over the default move (pans, a zoom from 40 to 20 deg, a dolly), both
// parities, with the cameras that filmed them.
LiveFields live_fields(const VideoFormat& format, int count) {
    const sim::CameraScript script = sim::CameraScript::default_move();
    const TickClock clock(format.field_rate());
    const auto per_loop = static_cast<std::int64_t>(std::ceil(script.period_s() * format.field_rate().value()));
    const std::int64_t n0 = clock.first_tick_at_or_after(100'000'000'000);
    sim::SyntheticCamera camera(format);
    LiveFields out;
    for (int i = 0; i < count; ++i) {
        // Odd steps keep both parities in the set.
        const std::int64_t n = n0 + per_loop * i / count + (i % 2);
        const MonoInstant capture{clock.instant_ns(n)};
        VideoField f;
        camera.render_field(script, n, capture, f);
        out.cameras.push_back(script.at(capture));
        out.fields.push_back(std::move(f));
    }
    return out;
}

struct Counts {
    std::uint64_t own = 0;
    std::uint64_t library = 0;
    std::uint64_t largest = 0;
};

// Allocations of `cycles` passes over the live fields after one warm-up pass.
Counts steady_allocations(render::FieldCompositor& comp, const LiveFields& live, int cycles) {
    VideoField out;
    cv::Mat matte;
    for (std::size_t i = 0; i < live.fields.size(); ++i) {
        comp.process(live.fields[i], live.cameras[i], out, matte);
    }
    CountingScope scope;
    for (int c = 0; c < cycles; ++c) {
        for (std::size_t i = 0; i < live.fields.size(); ++i) {
            comp.process(live.fields[i], live.cameras[i], out, matte);
        }
    }
    return {scope.own(), scope.library(), scope.largest()};
}

// Our code must not allocate; what OpenCV's functions take inside is reported, not judged.
void report(const std::string& label, const Counts& c, int fields) {
    EXPECT_EQ(c.own, 0u) << label << ": our code allocated " << c.own << " times in " << fields
                         << " fields, the largest " << c.largest
                         << " bytes (VSET_ALLOC_TRACE=N prints where the first N come from)";
    std::printf("%s: %.1f allocations per field inside OpenCV/TBB functions, %.1f by our code\n", label.c_str(),
                static_cast<double>(c.library) / fields, static_cast<double>(c.own) / fields);
    ::testing::Test::RecordProperty("library_allocations_per_field", std::to_string(c.library / fields));
}

class SteadyState : public ::testing::Test {
protected:
    void SetUp() override {
        if (!testing::allocation_counting_available()) {
            GTEST_SKIP() << "this build's allocator cannot be replaced (a sanitizer build)";
        }
    }
};

TEST_F(SteadyState, TheCounterSeesTheAllocationsItMustCatch) {
    // The test is only worth anything if the replaced malloc sees operator new and cv::Mat
    // (cv::fastMalloc, through posix_memalign), on this thread and on OpenCV's pool, and
    // attributes them to the code that asked.
    {
        CountingScope scope;
        auto* v = new std::vector<int>(1000);
        cv::Mat m(64, 64, CV_32FC3);
        cv::parallel_for_(cv::Range(0, 8), [](const cv::Range& r) {
            for (int i = r.start; i < r.end; ++i) {
                cv::Mat scratch(32, 32, CV_8UC1);
                scratch.setTo(i);
            }
        });
        delete v;
        EXPECT_GE(scope.own(), 2u + 8u);
        EXPECT_EQ(scope.allocations(), scope.own() + scope.library());
        EXPECT_GE(scope.largest(), 64u * 64u * 3u * sizeof(float));
    }
    {
        // Scratch inside an OpenCV function, into an output that already has its size: the
        // library's, not ours.
        cv::Mat src(540, 960, CV_8UC1, cv::Scalar(7));
        cv::Mat dst(540, 960, CV_8UC1);
        const cv::Matx33d h(1.0, 0.01, 3.0, 0.002, 1.0, 2.0, 1e-6, 0.0, 1.0);
        cv::warpPerspective(src, dst, h, dst.size());
        CountingScope scope;
        cv::warpPerspective(src, dst, h, dst.size());
        EXPECT_EQ(scope.own(), 0u);
        EXPECT_GT(scope.library(), 0u);
    }
}

// One scene variant: a label, the settings, the format to run at.
struct Variant {
    std::string name;  // the test's name
    std::string label;
    render::RenderSettings settings;
    std::string format = "1080i59.94";
    int fields = 16;
};

void PrintTo(const Variant& v, std::ostream* os) {
    *os << v.label << " at " << v.format;
}

std::vector<Variant> variants() {
    std::vector<Variant> out;
    const render::RenderSettings example = settings_of_scene("config/scenes/example.toml");
    {
        Variant v{"Panorama", "panorama, no effects (the fused key and over)", example};
        v.settings.scene.effects.clear();
        out.push_back(v);
    }
    // Each of the example scene's effects alone, with that scene's settings for it.
    for (const render::Effect e : {render::Effect::depth_of_field, render::Effect::lens_distortion,
                                   render::Effect::garbage_matte, render::Effect::occlusion, render::Effect::shadow,
                                   render::Effect::reflection, render::Effect::colour_match}) {
        Variant v{"Panorama_" + std::string(render::effect_name(e)),
                  "panorama + " + std::string(render::effect_name(e)), example};
        v.settings.scene.effects = {e};
        out.push_back(v);
    }
    {
        Variant v{"ExampleScene", "panorama, the example scene as shipped", example};
        out.push_back(v);
    }
    {
        Variant v{"Panorama_BinaryKeyer", "panorama, binary keyer", example};
        v.settings.scene.effects.clear();
        v.settings.keyer.type = render::KeyerType::binary;
        out.push_back(v);
    }
    {
        Variant v{"StillScene", "still image set with two shadow modes", settings_of_scene("config/scenes/still.toml")};
        v.format = "720p59.94";
        out.push_back(v);
    }
    {
        // Ray traced: a small format and a render cache, so the test stays short.
        Variant v{"GltfScene_RenderCache", "glTF set, render cache",
                  settings_of_scene("config/scenes/studio_gltf.toml")};
        v.settings.scene.background.cache_budget = 4000;
        v.format = "486i59.94";
        v.fields = 8;
        out.push_back(v);
    }
    return out;
}

class SteadyStateOf : public SteadyState, public ::testing::WithParamInterface<Variant> {};

TEST_P(SteadyStateOf, FieldCompositorAllocatesNothingPerField) {
    const Variant& v = GetParam();
    const VideoFormat format = *find_format(v.format);
    const LiveFields live = live_fields(format, v.fields);
    render::FieldCompositor comp(v.settings, format);
    report(v.label, steady_allocations(comp, live, 2), 2 * v.fields);
}

INSTANTIATE_TEST_SUITE_P(Scenes, SteadyStateOf, ::testing::ValuesIn(variants()),
                         [](const ::testing::TestParamInfo<Variant>& p) { return p.param.name; });

TEST_F(SteadyState, CleanPlateKeyerAllocatesNothingPerField) {
    const VideoFormat format = *find_format("1080i59.94");
    const LiveFields live = live_fields(format, 8);
    render::RenderSettings settings = settings_of_scene("config/scenes/example.toml");
    settings.scene.effects.clear();
    settings.keyer.type = render::KeyerType::clean_plate;
    // Any plate of the right raster will do: what is measured is the keyer's per-field work.
    const render::CleanPlate plate = render::clean_plate_from_fields(live.fields, format.matrix);
    render::FieldCompositor comp(settings, format, render::make_panorama(settings.scene.background),
                                 render::RowPasses{}, &plate);
    report("clean-plate keyer", steady_allocations(comp, live, 2), 16);
}

}  // namespace
}  // namespace vset
