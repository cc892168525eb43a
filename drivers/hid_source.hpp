// USB HID trackers through hidapi (its hidraw backend): input reports laid out as the config
// says (drivers/hid_report.hpp), one camera sample per report.
//
// Config ([[source]] table):
//   type = "hid", name = "..."   (read by the caller)
//   device = "/dev/hidraw2"      the hidraw node; or, surviving re-plugging and re-enumeration:
//   vendor_id = 0x1234           with product_id, and optionally serial, to find the device
//   product_id = 0x5678
//   serial = "A1B2"              optional
//   report_id, [source.fields]   the report layout (drivers/hid_report.hpp)
//   latency_ms, sample_rate, [source.mount]   drivers/source_settings.hpp
//   [source.lens]                zoom -> hfov (tracking/lens.hpp); absent: hfov not reported
//
// A missing or vanished device is not an error: the state is "waiting for device" and the I/O
// thread retries every kRetryMs; events count "device lost" and "reconnects". Reports are
// stamped with CLOCK_MONOTONIC right after hid_read returns (hidraw has no kernel stamps). With
// a timestamp field in the layout, a sample's instant is instead the device's counter mapped to
// that clock (tracking/device_clock.hpp; the fit starts afresh on every (re)connection), minus
// latency_ms; events then add the map's ("device clock resets", ...).
// Rejections: "wrong report id", "short report", "not a finite number".
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "drivers/device_status.hpp"
#include "drivers/hid_report.hpp"
#include "drivers/named_counters.hpp"
#include "drivers/sample_publisher.hpp"
#include "drivers/source.hpp"
#include "tracking/device_clock.hpp"
#include "tracking/lens.hpp"

namespace vset::drivers {

struct HidSourceSettings {
    std::string device;  // a hidraw path; empty: find by vendor/product (and serial)
    std::uint16_t vendor_id = 0;
    std::uint16_t product_id = 0;
    std::string serial;
    hid::Layout layout;
    SourceTiming timing;
    tracking::MountTransform mount;
    tracking::LensTable lens;  // empty: hfov not reported
};

HidSourceSettings hid_source_settings_from(config::Table& t);

// The sample a report's values describe: pose in the device's frame, hfov through `lens` when
// zoom is reported and the table is not empty.
tracking::TrackingSample sample_from_hid(const hid::Values& v, const tracking::LensTable& lens);

class HidSource final : public TrackingSource {
public:
    static constexpr int kReadTimeoutMs = 20;
    static constexpr int kRetryMs = 500;

    HidSource(std::string name, HidSourceSettings settings);
    ~HidSource() override;
    HidSource(const HidSource&) = delete;
    HidSource& operator=(const HidSource&) = delete;

    const std::string& name() const override { return name_; }
    void start() override;  // never throws for the device: see above
    void stop() override;
    void drain(std::vector<tracking::TrackingSample>& out) override { publisher_.drain(out); }
    SourceHealth health() const override;
    std::string device_error() const;
    // The device clock's current skew against the host's (ppm, + fast); 0 without a timestamp
    // field or before the first report. Any thread.
    double device_clock_skew_ppm() const { return clock_health_.skew_ppm(); }

    // One report as read (the I/O thread's step, public so a test can feed reports).
    void handle_report(std::span<const std::uint8_t> report, MonoInstant read_time);

private:
    enum class Event : std::uint8_t { device_lost, reconnects };

    void run();
    void restart_device_clock();

    std::string name_;
    HidSourceSettings settings_;
    SamplePublisher publisher_;
    std::thread thread_;
    std::atomic<bool> stop_requested_{false};
    DeviceStatus status_;
    std::atomic<std::uint64_t> frames_received_{0};
    NamedCounters rejected_{"wrong report id", "short report", "not a finite number"};
    NamedCounters events_{"device lost", "reconnects"};
    // I/O thread only (engaged with a timestamp field):
    std::optional<tracking::CounterWidener> widener_;
    std::optional<tracking::DeviceClockMap> clock_;
    tracking::DeviceClockHealth clock_health_;
};

std::unique_ptr<TrackingSource> make_hid_source(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
