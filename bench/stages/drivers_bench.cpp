// Tracking drivers: decode throughput per protocol (bytes and samples per second), and the time
// from a sample's arrival on the host to its availability to the field loop.
#include <algorithm>
#include <array>
#include <cstdint>
#include <thread>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/freed_udp.hpp"
#include "drivers/hid_report.hpp"
#include "drivers/hid_source.hpp"
#include "drivers/udp_socket.hpp"

namespace {

using namespace vset;

// FreeD D1 datagram to a camera sample (decode, checksum, units, lens table).
void BM_DecodeFreedToSample(benchmark::State& state) {
    drivers::freed::D1 m;
    m.camera = 1;
    m.pan_deg = 12.5;
    m.zoom = 0x8000;
    const auto bytes = drivers::freed::encode_d1(m);
    drivers::FreedCommonSettings settings;
    settings.lens = drivers::default_freed_lens();
    for (auto _ : state) {
        benchmark::DoNotOptimize(bytes);
        const auto r = drivers::freed::decode_d1(bytes);
        auto s = drivers::sample_from_d1(r.message, settings, nullptr);
        benchmark::DoNotOptimize(s);
    }
    state.SetItemsProcessed(state.iterations());
    state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(bytes.size()));
}
BENCHMARK(BM_DecodeFreedToSample);

// A USB HID report of a 26-byte layout (six int32 axes and a uint16 zoom) to a camera sample.
void BM_DecodeHidToSample(benchmark::State& state) {
    drivers::hid::Layout layout;
    layout.report_id = 3;
    for (std::size_t a = 0; a < 6; ++a) {
        layout.fields[a] = drivers::hid::Field{a * 4, drivers::hid::FieldType::int32, 1e-4, 0.0};
    }
    layout.fields[static_cast<std::size_t>(drivers::hid::Axis::zoom)] =
        drivers::hid::Field{24, drivers::hid::FieldType::uint16, 1.0, 0.0};
    drivers::hid::Values v{};
    for (std::size_t a = 0; a < 7; ++a) {
        v[a] = 1.0 + static_cast<double>(a);
    }
    const std::vector<std::uint8_t> report = drivers::hid::encode(layout, v);
    const tracking::LensTable lens({0.0, 65535.0}, {1.0, 0.1});
    for (auto _ : state) {
        drivers::hid::Values out{};
        benchmark::DoNotOptimize(drivers::hid::decode(layout, report, out));
        auto s = drivers::sample_from_hid(out, lens);
        benchmark::DoNotOptimize(s);
    }
    state.SetItemsProcessed(state.iterations());
    state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(report.size()));
}
BENCHMARK(BM_DecodeHidToSample);

// Arrival to availability: a FreeD datagram sent on loopback to a running FreedUdpSource, from
// its kernel receive stamp to the moment drain() hands it over (the I/O thread's wake-up, the
// decode and the queue). The field loop drains once per field, so in the daemon a sample waits
// up to one field more; this is the part the drivers add. Reported as percentiles.
void BM_FreedUdpArrivalToAvailability(benchmark::State& state) {
    drivers::FreedUdpSettings s;
    s.port = 0;
    s.lens = drivers::default_freed_lens();
    drivers::FreedUdpSource src("bench", s);
    src.start();
    drivers::UdpSender tx("127.0.0.1", src.bound_port());
    drivers::freed::D1 m;
    const auto bytes = drivers::freed::encode_d1(m);
    std::vector<tracking::TrackingSample> got;
    got.reserve(16);
    std::vector<double> us;
    for (auto _ : state) {
        got.clear();
        (void)tx.send(bytes);
        MonoInstant available;
        while (got.empty()) {
            src.drain(got);
            available = now_monotonic();
        }
        const double d = static_cast<double>((available - got.front().received).ns) / 1000.0;
        us.push_back(d);
        state.SetIterationTime(d * 1e-6);
    }
    src.stop();
    std::sort(us.begin(), us.end());
    const auto pct = [&us](double p) { return us.empty() ? 0.0 : us[static_cast<std::size_t>(p * (us.size() - 1))]; };
    state.counters["median_us"] = pct(0.5);
    state.counters["p99_us"] = pct(0.99);
    state.counters["max_us"] = us.empty() ? 0.0 : us.back();
}
BENCHMARK(BM_FreedUdpArrivalToAvailability)->UseManualTime()->Iterations(2000)->Unit(benchmark::kMicrosecond);

}  // namespace
