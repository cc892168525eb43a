// The simulated USB HID tracker: a virtual HID device made through the kernel's uhid
// (/dev/uhid), whose input reports carry the ground-truth camera in the configured layout
// (drivers/hid_report.hpp), read by the daemon through hidapi on the hidraw node the kernel
// creates. Needs a kernel with uhid (CONFIG_UHID) and access to /dev/uhid: start() says clearly
// when it is missing (the kernel-in-the-loop test tier has it).
//
// Config ([[sim.hid]] table):
//   rate = "100"             reports per second
//   vendor_id = 0x1209, product_id = 0x7654, serial = "VSET0001"   what the device enumerates as
//   report_id, [sim.hid.fields]   the layout (as for the daemon's source)
//   noise_angle_deg = 0, noise_position_mm = 0   optical jitter (Gaussian sigma)
//   seed = 1, drop_probability = 0, latency_ms = 0
//   [sim.hid.lens]           hfov -> zoom for a zoom field (absent: zoom carries hfov in degrees)
//   clock_ppm = 0            with a timestamp field: how fast the device's clock runs (-1000..1000)
// Sample k describes the camera at k / rate of CLOCK_MONOTONIC and is sent at t_k + latency. A
// timestamp field (the layout gives its width and rate) carries the device clock at t_k,
// t_k * (1 + clock_ppm 1e-6) counted at its hz from CLOCK_MONOTONIC's epoch, rounded to the
// nearest tick (halves up) and wrapped to its bits.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "drivers/hid_report.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_device.hpp"
#include "tracking/lens.hpp"

namespace vset::sim {

struct HidDeviceSettings {
    Rational rate{100, 1};
    std::uint16_t vendor_id = 0x1209;  // pid.codes' test range
    std::uint16_t product_id = 0x7654;
    std::string serial = "VSET0001";
    drivers::hid::Layout layout;
    double noise_angle_deg = 0.0;
    double noise_position_mm = 0.0;
    std::uint64_t seed = 1;
    double drop_probability = 0.0;
    double latency_ms = 0.0;
    tracking::LensTable lens;
    double clock_ppm = 0.0;
};

HidDeviceSettings hid_device_settings_from(config::Table& t);

// The HID report descriptor of a vendor-defined device with one input report of `size` bytes
// (after the id, when `report_id` is not 0).
std::vector<std::uint8_t> hid_report_descriptor(std::uint8_t report_id, std::size_t size);

class HidDevice final : public SimulatedDevice {
public:
    HidDevice(CameraScript script, HidDeviceSettings settings);
    ~HidDevice() override;
    HidDevice(const HidDevice&) = delete;
    HidDevice& operator=(const HidDevice&) = delete;

    // Opens /dev/uhid and creates the device; throws std::runtime_error when uhid is missing.
    void start() override;
    void stop() override;
    std::string describe() const override;
    std::string summary() const override;

    // The report for sample k (pure).
    std::vector<std::uint8_t> report(std::int64_t k) const;
    // The device's tick count at sample k, before wrapping to the field's bits (0 without a
    // timestamp field).
    std::int64_t device_ticks(std::int64_t k) const;
    MonoInstant instant(std::int64_t k) const { return MonoInstant{clock_.instant_ns(k)}; }
    // Destroys the virtual device (the hidraw node goes away) / creates it again.
    void unplug();
    void replug();
    std::uint64_t reports_sent() const { return sent_.load(std::memory_order_relaxed); }

private:
    void run(std::int64_t first_k);
    bool create();
    void destroy();

    CameraScript script_;
    HidDeviceSettings settings_;
    TickClock clock_;
    std::mutex mutex_;  // guards fd_ writes and created_
    int fd_ = -1;
    bool created_ = false;
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<std::uint64_t> sent_{0}, dropped_{0}, errors_{0};
};

std::unique_ptr<SimulatedDevice> make_hid_device(const CameraScript& script, config::Table& settings);

}  // namespace vset::sim
