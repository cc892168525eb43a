// Per-field sink costs on the field loop: what consume() takes (copying one field into a frame
// buffer) and what the writer thread spends packing a 1080 frame to UYVY.
#include <cstdint>
#include <thread>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/image.hpp"
#include "core/video_format.hpp"
#include "sinks/packing.hpp"
#include "sinks/raw.hpp"

namespace {

using namespace vset;

// 1080i59.94 fields into a raw sink writing to /dev/null: the field loop's share (copying the
// field into a frame buffer). After each frame the clock stops until the writer has taken it, so
// every measured field is really copied instead of dropped.
void BM_RawSinkConsume1080iField(benchmark::State& state) {
    const VideoFormat f = *find_format("1080i59.94");
    sinks::RawSink sink("bench", "/dev/null");
    sink.open(f);
    VideoField field;
    field.interlaced = true;
    field.image.create(f.width, f.field_height());
    field.image.fill(100, 120, 140);
    const cv::Mat matte(f.field_height(), f.width, CV_8UC1, cv::Scalar(255));
    std::int64_t n = 0;
    for (auto _ : state) {
        field.index = n;
        field.parity = f.parity_of_field(n);
        sink.consume(field, matte);
        if (++n % 2 == 0) {
            state.PauseTiming();
            while (sink.health().frames_written < static_cast<std::uint64_t>(n / 2)) {
                std::this_thread::yield();
            }
            state.ResumeTiming();
        }
    }
    sink.close();
    state.SetItemsProcessed(state.iterations());
    state.counters["dropped"] = static_cast<double>(sink.health().frames_dropped);
}
BENCHMARK(BM_RawSinkConsume1080iField);

void BM_PackUyvy1080Frame(benchmark::State& state) {
    Image422 frame;
    frame.create(1920, 1080);
    frame.fill(100, 120, 140);
    std::vector<std::uint8_t> out(2u * 1920u * 1080u);
    for (auto _ : state) {
        sinks::pack_422(frame, sinks::PackedFormat::uyvy, out.data(), 2u * 1920u);
        benchmark::DoNotOptimize(out.data());
    }
    state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_PackUyvy1080Frame);

// NV12 for the V4L2 sink: a woven 1080i frame, each field's chroma subsampled on its own.
void BM_PackNv12Interlaced1080Frame(benchmark::State& state) {
    Image422 frame;
    frame.create(1920, 1080);
    frame.fill(100, 120, 140);
    std::vector<std::uint8_t> out(1920u * 1080u * 3u / 2u);
    sinks::Nv12Scratch scratch;
    for (auto _ : state) {
        sinks::pack_nv12(frame, sinks::ChromaSiting::interlaced, out.data(), 1920u, scratch);
        benchmark::DoNotOptimize(out.data());
    }
    state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_PackNv12Interlaced1080Frame);

}  // namespace
