// Tracking drivers: decode throughput per protocol (bytes and samples per second), and the time
// from a sample's arrival on the host to its availability to the field loop.
#include <unistd.h>
#include <algorithm>
#include <array>
#include <cstdint>
#include <filesystem>
#include <thread>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/time.hpp"
#include "drivers/cia406.hpp"
#include "drivers/flock_of_birds.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/freed_serial.hpp"
#include "drivers/freed_udp.hpp"
#include "drivers/hid_report.hpp"
#include "drivers/hid_source.hpp"
#include "drivers/modbus_map.hpp"
#include "drivers/opentrackio.hpp"
#include "drivers/slcan.hpp"
#include "drivers/udp_socket.hpp"
#include "sim/camera_script.hpp"
#include "sim/freed_sender.hpp"
#include "sim/freed_serial_device.hpp"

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

// A Flock of Birds stream: 100 POSITION/ANGLES records scanned by the phasing bit and decoded.
void BM_DecodeFlockStream(benchmark::State& state) {
    namespace fob = drivers::flock;
    std::vector<std::uint8_t> stream;
    for (int i = 0; i < 100; ++i) {
        const std::array<std::int16_t, 6> words = {static_cast<std::int16_t>(i * 100), -2000, 3000, 16384, -8192, 42};
        const auto r = fob::encode_record(words, false, 0);
        stream.insert(stream.end(), r.begin(), r.end());
    }
    for (auto _ : state) {
        fob::RecordScanner scanner(fob::record_bytes(fob::RecordFormat::position_angles, false));
        double sum = 0.0;
        scanner.feed(stream, [&sum](const fob::RecordScanner::Event& e) {
            if (e.kind == fob::RecordScanner::Event::Kind::record) {
                sum +=
                    fob::decode_record(e.bytes, fob::RecordFormat::position_angles, false, fob::PositionScale::standard)
                        .azimuth_deg;
            }
        });
        benchmark::DoNotOptimize(sum);
    }
    state.SetItemsProcessed(state.iterations() * 100);
    state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(stream.size()));
}
BENCHMARK(BM_DecodeFlockStream);

// An slcan line carrying a CiA 406 TPDO: parsed and its position decoded (one axis of a sample).
void BM_DecodeSlcanTpdo(benchmark::State& state) {
    const std::string line = "t185445230100\r";
    const drivers::cia406::PositionMapping mapping;
    for (auto _ : state) {
        const auto l = drivers::slcan::parse_line(std::string_view(line).substr(0, line.size() - 1));
        auto pos = drivers::cia406::decode_position(l.frame, mapping);
        benchmark::DoNotOptimize(pos);
    }
    state.SetItemsProcessed(state.iterations());
    state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(line.size()));
}
BENCHMARK(BM_DecodeSlcanTpdo);

// A Modbus poll's registers (pan 32-bit, tilt, zoom) decoded to axes through a register map.
void BM_DecodeModbusAxes(benchmark::State& state) {
    namespace mb = drivers::modbus;
    mb::RegisterMap map;
    mb::AxisMap pan;
    pan.axis = mb::Axis::pan;
    pan.bits = 32;
    pan.is_signed = true;
    pan.counts_per_unit = 1048576;
    mb::AxisMap tilt;
    tilt.axis = mb::Axis::tilt;
    tilt.address = 2;
    tilt.is_signed = true;
    tilt.counts_per_unit = 36000;
    map.axes = {pan, tilt};
    const std::array<std::uint16_t, 3> registers = {0x0004, 0x0000, 0xFC18};
    for (auto _ : state) {
        mb::AxisValues v;
        benchmark::DoNotOptimize(mb::decode_axes(map, mb::Function::holding, 0, registers, v));
        benchmark::DoNotOptimize(v);
    }
    state.SetItemsProcessed(state.iterations());
    state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(registers.size() * 2));
}
BENCHMARK(BM_DecodeModbusAxes);

// An OpenTrackIO sample (one transform, lens, timing) parsed from its JSON or CBOR payload.
void BM_DecodeOpenTrackio(benchmark::State& state, drivers::opentrackio::Encoding encoding) {
    namespace otio = drivers::opentrackio;
    otio::Sample s;
    s.source_number = 1;
    s.timing.sample_timestamp = otio::Timestamp{1'700'000'000, 123'456'789};
    s.timing.sequence_number = 42;
    otio::Transform t;
    t.id = "Camera";
    t.x = 1.25;
    t.y = -2.5;
    t.z = 1.5;
    t.pan_deg = 12.5;
    t.tilt_deg = -3.25;
    t.roll_deg = 0.5;
    s.transforms.push_back(t);
    otio::Lens lens;
    lens.pinhole_focal_length_mm = 35.0;
    lens.focus_distance_m = 3.5;
    lens.f_stop = 2.8;
    s.lens = lens;
    const std::vector<std::uint8_t> payload = otio::encode_payload(s, encoding);
    for (auto _ : state) {
        auto r = otio::decode_payload(static_cast<std::uint8_t>(encoding), payload);
        benchmark::DoNotOptimize(r);
    }
    state.SetItemsProcessed(state.iterations());
    state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(payload.size()));
}
BENCHMARK_CAPTURE(BM_DecodeOpenTrackio, json, vset::drivers::opentrackio::Encoding::json);
BENCHMARK_CAPTURE(BM_DecodeOpenTrackio, cbor, vset::drivers::opentrackio::Encoding::cbor);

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

// Recovery: a serial FreeD head unplugged and plugged back in (its by-id style link follows the
// new pty), from the replug to the first sample the field loop can drain. The source retries the
// open every SerialLink::kRetryMs (500 ms), so this is at most about that plus one frame.
void BM_FreedSerialReplugToFirstSample(benchmark::State& state) {
    sim::FreedSender sender(sim::CameraScript::default_move(), sim::FreedSenderSettings{});
    sim::FreedSerialDeviceOptions o;
    o.rate = Rational{100, 1};
    sim::FreedSerialDevice head(sender, o);
    const std::string link =
        (std::filesystem::temp_directory_path() / ("vset-bench-freed-" + std::to_string(::getpid()))).string();
    std::filesystem::remove(link);
    std::filesystem::create_symlink(head.slave_path(), link);
    head.start();
    drivers::FreedSerialSettings s;
    s.port.path = link;
    s.lens = drivers::default_freed_lens();
    drivers::FreedSerialSource src("bench", s);
    src.start();
    std::vector<tracking::TrackingSample> got;
    std::vector<double> ms;
    const auto wait_for_sample = [&] {
        got.clear();
        const MonoInstant deadline = now_monotonic() + Duration::from_seconds(5.0);
        while (got.empty() && now_monotonic() < deadline) {
            src.drain(got);
            std::this_thread::sleep_for(std::chrono::microseconds(200));
        }
        return !got.empty();
    };
    (void)wait_for_sample();
    for (auto _ : state) {
        head.unplug();
        std::filesystem::remove(link);
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        src.drain(got);
        head.replug();
        std::filesystem::create_symlink(head.slave_path(), link);
        const MonoInstant replugged = now_monotonic();
        if (!wait_for_sample()) {
            state.SkipWithError("no sample within 5 s of the replug");
            break;
        }
        const double d = (now_monotonic() - replugged).ms();
        ms.push_back(d);
        state.SetIterationTime(d * 1e-3);
    }
    src.stop();
    head.stop();
    std::filesystem::remove(link);
    std::sort(ms.begin(), ms.end());
    if (!ms.empty()) {
        state.counters["median_ms"] = ms[ms.size() / 2];
        state.counters["max_ms"] = ms.back();
    }
}
BENCHMARK(BM_FreedSerialReplugToFirstSample)->UseManualTime()->Iterations(10)->Unit(benchmark::kMillisecond);

}  // namespace
