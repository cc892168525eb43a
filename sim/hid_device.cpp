#include "sim/hid_device.hpp"

#include <fcntl.h>
#include <linux/uhid.h>
#include <poll.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "config/reader.hpp"
#include "sim/sample_random.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {

HidDeviceSettings hid_device_settings_from(config::Table& t) {
    HidDeviceSettings s;
    if (t.has("rate")) {
        const std::string r = t.string("rate", "");
        try {
            s.rate = parse_rate(r);
        } catch (const std::invalid_argument& e) {
            t.fail("rate", e.what());
        }
        if (s.rate.value() > 1000.0) {
            t.fail("rate", "expected at most 1000 reports per second, got " + r);
        }
    }
    s.vendor_id = static_cast<std::uint16_t>(t.integer("vendor_id", s.vendor_id, 1, 0xFFFF));
    s.product_id = static_cast<std::uint16_t>(t.integer("product_id", s.product_id, 1, 0xFFFF));
    s.serial = t.string("serial", s.serial);
    s.layout = drivers::hid::layout_from(t);
    s.noise_angle_deg = t.number("noise_angle_deg", 0.0, 0.0, 10.0);
    s.noise_position_mm = t.number("noise_position_mm", 0.0, 0.0, 1000.0);
    s.seed = static_cast<std::uint64_t>(t.integer("seed", 1, 0, INT64_MAX));
    s.drop_probability = t.number("drop_probability", 0.0, 0.0, 1.0);
    s.latency_ms = t.number("latency_ms", 0.0, 0.0, 1000.0);
    s.clock_ppm = t.number("clock_ppm", 0.0, -1000.0, 1000.0);
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    }
    t.finish();
    return s;
}

std::vector<std::uint8_t> hid_report_descriptor(std::uint8_t report_id, std::size_t size) {
    std::vector<std::uint8_t> d = {
        0x06, 0x00, 0xFF,  // Usage Page (vendor defined 0xFF00)
        0x09, 0x01,        // Usage (1)
        0xA1, 0x01,        // Collection (Application)
    };
    if (report_id != 0) {
        d.insert(d.end(), {0x85, report_id});  // Report ID
    }
    d.insert(d.end(),
             {
                 0x15, 0x00,        // Logical Minimum (0)
                 0x26, 0xFF, 0x00,  // Logical Maximum (255)
                 0x75, 0x08,        // Report Size (8 bits)
                 0x96,              // Report Count (16-bit argument follows)
                 static_cast<std::uint8_t>(size & 0xFF), static_cast<std::uint8_t>(size >> 8), 0x09, 0x01,  // Usage (1)
                 0x81, 0x02,  // Input (Data, Variable, Absolute)
                 0xC0,        // End Collection
             });
    return d;
}

HidDevice::HidDevice(CameraScript script, HidDeviceSettings settings)
    : script_(std::move(script)), settings_(std::move(settings)), clock_(settings_.rate) {}

HidDevice::~HidDevice() {
    stop();
}

std::vector<std::uint8_t> HidDevice::report(std::int64_t k) const {
    const Keyframe truth = script_.sample_at(instant(k));
    SampleRandom rnd(settings_.seed, k);
    const double sa = settings_.noise_angle_deg;
    const double sp = settings_.noise_position_mm * 1e-3;
    using drivers::hid::Axis;
    drivers::hid::Values v{};
    const auto set = [&v](Axis a, double x) { v[static_cast<std::size_t>(a)] = x; };
    set(Axis::pan, wrap_degrees(truth.pan_deg + sa * rnd.gaussian()));
    set(Axis::tilt, truth.tilt_deg + sa * rnd.gaussian());
    set(Axis::roll, wrap_degrees(truth.roll_deg + sa * rnd.gaussian()));
    set(Axis::x, truth.x_m + sp * rnd.gaussian());
    set(Axis::y, truth.y_m + sp * rnd.gaussian());
    set(Axis::z, truth.z_m + sp * rnd.gaussian());
    set(Axis::zoom,
        settings_.lens.empty() ? truth.hfov_deg : settings_.lens.zoom_for_hfov(tracking::deg_to_rad(truth.hfov_deg)));
    set(Axis::focus, truth.focus_m);
    return drivers::hid::encode(settings_.layout, v, static_cast<std::uint32_t>(device_ticks(k) & 0xFFFF'FFFF));
}

std::int64_t HidDevice::device_ticks(std::int64_t k) const {
    if (!settings_.layout.timestamp) {
        return 0;
    }
    // ticks = t_k (1 + ppm 1e-6) hz, to the nearest tick (halves up), in exact integers (ppb).
    const Rational hz = settings_.layout.timestamp->clock.ticks_per_second;
    const int128 num =
        static_cast<int128>(instant(k).ns) * (1'000'000'000 + std::llround(settings_.clock_ppm * 1e3)) * hz.num;
    const int128 den = static_cast<int128>(1'000'000'000'000'000'000) * hz.den;
    return static_cast<std::int64_t>((num + den / 2) / den);
}

bool HidDevice::create() {
    uhid_event ev{};
    ev.type = UHID_CREATE2;
    std::snprintf(reinterpret_cast<char*>(ev.u.create2.name), sizeof ev.u.create2.name, "vset simulated tracker");
    std::snprintf(reinterpret_cast<char*>(ev.u.create2.uniq), sizeof ev.u.create2.uniq, "%s", settings_.serial.c_str());
    const std::size_t size = settings_.layout.report_size() - (settings_.layout.report_id != 0 ? 1 : 0);
    const std::vector<std::uint8_t> rd = hid_report_descriptor(settings_.layout.report_id, size);
    std::memcpy(ev.u.create2.rd_data, rd.data(), rd.size());
    ev.u.create2.rd_size = static_cast<std::uint16_t>(rd.size());
    ev.u.create2.bus = 0x03;  // BUS_USB
    ev.u.create2.vendor = settings_.vendor_id;
    ev.u.create2.product = settings_.product_id;
    created_ = ::write(fd_, &ev, sizeof ev) == static_cast<ssize_t>(sizeof ev);
    return created_;
}

void HidDevice::destroy() {
    if (created_) {
        uhid_event ev{};
        ev.type = UHID_DESTROY;
        (void)::write(fd_, &ev, sizeof ev);
        created_ = false;
    }
}

void HidDevice::start() {
    if (thread_.joinable()) {
        return;
    }
    fd_ = ::open("/dev/uhid", O_RDWR | O_CLOEXEC | O_NONBLOCK);
    if (fd_ < 0) {
        throw std::runtime_error(std::string("simulated HID tracker: cannot open /dev/uhid (") + std::strerror(errno) +
                                 "): the kernel needs uhid (CONFIG_UHID, module uhid) and access to it");
    }
    {
        std::lock_guard<std::mutex> lock(mutex_);
        if (!create()) {
            const int e = errno;
            ::close(fd_);
            fd_ = -1;
            throw std::runtime_error(std::string("simulated HID tracker: UHID_CREATE2 failed: ") + std::strerror(e));
        }
    }
    stop_.store(false, std::memory_order_relaxed);
    const Duration latency = Duration::from_ms(settings_.latency_ms);
    const std::int64_t first = clock_.first_tick_at_or_after((now_monotonic() - latency).ns);
    thread_ = std::thread([this, first] { run(first); });
}

void HidDevice::stop() {
    if (thread_.joinable()) {
        stop_.store(true, std::memory_order_relaxed);
        thread_.join();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    if (fd_ >= 0) {
        destroy();
        ::close(fd_);
        fd_ = -1;
    }
}

void HidDevice::unplug() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (fd_ >= 0) {
        destroy();
    }
}

void HidDevice::replug() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (fd_ >= 0 && !created_) {
        (void)create();
    }
}

void HidDevice::run(std::int64_t first_k) {
    const Duration latency = Duration::from_ms(settings_.latency_ms);
    for (std::int64_t k = first_k; !stop_.load(std::memory_order_relaxed); ++k) {
        const MonoInstant due = instant(k) + latency;
        while (!stop_.load(std::memory_order_relaxed) && now_monotonic() < due) {
            // Drain the kernel's events (START, OPEN, CLOSE) so its queue never fills.
            uhid_event ev{};
            while (::read(fd_, &ev, sizeof ev) > 0) {
            }
            const std::int64_t wait_ms = std::max<std::int64_t>(1, (due - now_monotonic()).ns / 1'000'000);
            std::this_thread::sleep_for(std::chrono::milliseconds(std::min<std::int64_t>(wait_ms, 5)));
        }
        SampleRandom rnd(settings_.seed ^ 0x5bd1e995ULL, k);
        if (rnd.uniform() < settings_.drop_probability) {
            dropped_.fetch_add(1, std::memory_order_relaxed);
            continue;
        }
        const std::vector<std::uint8_t> r = report(k);
        uhid_event ev{};
        ev.type = UHID_INPUT2;
        std::memcpy(ev.u.input2.data, r.data(), r.size());
        ev.u.input2.size = static_cast<std::uint16_t>(r.size());
        std::lock_guard<std::mutex> lock(mutex_);
        if (!created_) {
            continue;  // unplugged: the samples of this time are lost, as on a real cable pull
        }
        if (::write(fd_, &ev, sizeof ev) == static_cast<ssize_t>(sizeof ev)) {
            sent_.fetch_add(1, std::memory_order_relaxed);
        } else {
            errors_.fetch_add(1, std::memory_order_relaxed);
        }
    }
}

std::string HidDevice::describe() const {
    char ids[32];
    std::snprintf(ids, sizeof ids, "%04x:%04x", settings_.vendor_id, settings_.product_id);
    return std::string("USB HID tracker ") + ids + " (uhid) at " + std::to_string(settings_.rate.num) + "/" +
           std::to_string(settings_.rate.den) + " reports per second";
}

std::string HidDevice::summary() const {
    return "sent " + std::to_string(sent_.load()) + " reports, dropped " + std::to_string(dropped_.load()) +
           ", write errors " + std::to_string(errors_.load());
}

std::unique_ptr<SimulatedDevice> make_hid_device(const CameraScript& script, config::Table& settings) {
    return std::make_unique<HidDevice>(script, hid_device_settings_from(settings));
}

}  // namespace vset::sim
