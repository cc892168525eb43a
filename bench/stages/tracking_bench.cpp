// Per-field tracking costs: decoding one FreeD datagram and evaluating a source's pose history.
#include <array>
#include <cstdint>

#include <benchmark/benchmark.h>

#include "drivers/freed.hpp"
#include "tracking/camera.hpp"
#include "tracking/pose_buffer.hpp"

namespace {

using namespace vset;

void BM_FreedDecode(benchmark::State& state) {
    drivers::freed::D1 m;
    m.camera = 1;
    m.pan_deg = 12.5;
    m.tilt_deg = -3.25;
    m.roll_deg = 0.5;
    m.x_mm = 1000.0;
    m.y_mm = -2500.5;
    m.z_mm = 1500.0;
    m.zoom = 0x8000;
    m.focus = 0x1000;
    const std::array<std::uint8_t, drivers::freed::kD1Size> bytes = drivers::freed::encode_d1(m);
    for (auto _ : state) {
        benchmark::DoNotOptimize(bytes);
        const auto r = drivers::freed::decode_d1(bytes);
        benchmark::DoNotOptimize(r);
    }
    state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_FreedDecode);

// A full 256-sample history at 100 Hz with a panning, tilting camera; queries fall between
// samples at field-like offsets, as the field loop's do.
void BM_PoseBufferEvaluate(benchmark::State& state, tracking::Interpolation mode) {
    tracking::PoseBuffer buffer(tracking::PoseBuffer::kDefaultCapacity);
    constexpr std::int64_t kPeriod = 10'000'000;
    for (std::size_t i = 0; i < buffer.capacity(); ++i) {
        tracking::TrackingSample s;
        s.t = MonoInstant{static_cast<std::int64_t>(i) * kPeriod};
        s.pose.position = glm::dvec3(0.01 * static_cast<double>(i), 2.0, 1.5);
        s.pose.orientation =
            tracking::orientation_from_ptr({0.01 * static_cast<double>(i), 0.002 * static_cast<double>(i), 0.0});
        s.hfov = 0.6;
        buffer.insert(s);
    }
    const std::int64_t span = buffer.newest()->t.ns;
    std::int64_t t = 0;
    for (auto _ : state) {
        t += 16'683'333;  // one 59.94 Hz field
        if (t >= span) {
            t -= span;
        }
        const tracking::PoseQuery q = buffer.evaluate(MonoInstant{t}, mode);
        benchmark::DoNotOptimize(q);
    }
    state.SetItemsProcessed(state.iterations());
}
BENCHMARK_CAPTURE(BM_PoseBufferEvaluate, nearest, vset::tracking::Interpolation::nearest);
BENCHMARK_CAPTURE(BM_PoseBufferEvaluate, linear, vset::tracking::Interpolation::linear);

}  // namespace
