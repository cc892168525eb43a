#include "drivers/hid_source.hpp"

#include <hidapi/hidapi.h>

#include <array>
#include <chrono>
#include <cwchar>
#include <mutex>

#include "config/reader.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

// hid_init is not thread-safe; sources start from one thread, but make it once regardless.
bool hidapi_ready() {
    static std::once_flag once;
    static bool ok = false;
    std::call_once(once, [] { ok = hid_init() == 0; });
    return ok;
}

std::string narrow(const wchar_t* w) {
    std::string s;
    for (; w != nullptr && *w != 0; ++w) {
        s += *w < 0x80 ? static_cast<char>(*w) : '?';
    }
    return s;
}

std::wstring widen(const std::string& s) {
    return {s.begin(), s.end()};
}

using HidHandle = std::unique_ptr<hid_device, decltype(&hid_close)>;

}  // namespace

HidSourceSettings hid_source_settings_from(config::Table& t) {
    skip_source_identity(t);
    HidSourceSettings s;
    s.device = t.string("device", "");
    s.vendor_id = static_cast<std::uint16_t>(t.integer("vendor_id", 0, 0, 0xFFFF));
    s.product_id = static_cast<std::uint16_t>(t.integer("product_id", 0, 0, 0xFFFF));
    s.serial = t.string("serial", "");
    if (s.device.empty() && (s.vendor_id == 0 || s.product_id == 0)) {
        t.fail("device", "expected either device = \"/dev/hidrawN\" or vendor_id and product_id");
    }
    if (!s.device.empty() && (s.vendor_id != 0 || s.product_id != 0 || !s.serial.empty())) {
        t.fail("device", "expected either device or vendor_id/product_id/serial, not both");
    }
    s.layout = hid::layout_from(t);
    const SourceTiming timing = source_timing_from(t);
    s.timing = timing;
    s.mount = source_mount_from(t);
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    }
    t.finish();
    return s;
}

tracking::TrackingSample sample_from_hid(const hid::Values& v, const tracking::LensTable& lens) {
    const auto get = [&v](hid::Axis a) { return v[static_cast<std::size_t>(a)].value_or(0.0); };
    tracking::TrackingSample s;
    s.pose.position = {get(hid::Axis::x), get(hid::Axis::y), get(hid::Axis::z)};
    s.pose.orientation = tracking::orientation_from_ptr({tracking::deg_to_rad(get(hid::Axis::pan)),
                                                         tracking::deg_to_rad(get(hid::Axis::tilt)),
                                                         tracking::deg_to_rad(get(hid::Axis::roll))});
    s.zoom_raw = get(hid::Axis::zoom);
    s.focus_raw = get(hid::Axis::focus);
    if (v[static_cast<std::size_t>(hid::Axis::zoom)] && !lens.empty()) {
        s.hfov = lens.hfov_for_zoom(s.zoom_raw);
    }
    return s;
}

std::unique_ptr<TrackingSource> make_hid_source(const std::string& name, config::Table& settings) {
    return std::make_unique<HidSource>(name, hid_source_settings_from(settings));
}

HidSource::HidSource(std::string name, HidSourceSettings settings)
    : name_(std::move(name)), settings_(std::move(settings)), publisher_(settings_.timing, settings_.mount) {
    if (const auto& ts = settings_.layout.timestamp) {
        widener_.emplace(ts->bits);
        clock_.emplace(ts->clock);
    }
}

void HidSource::restart_device_clock() {
    if (clock_) {
        widener_->restart();
        clock_->restart();
    }
}

HidSource::~HidSource() {
    stop();
}

std::string HidSource::device_error() const {
    return status_.error();
}

void HidSource::start() {
    if (thread_.joinable()) {
        return;
    }
    publisher_.restart_timing();
    restart_device_clock();
    stop_requested_.store(false, std::memory_order_relaxed);
    status_.set(DeviceStatus::State::waiting_device);
    thread_ = std::thread([this] { run(); });
}

void HidSource::stop() {
    if (!thread_.joinable()) {
        return;
    }
    stop_requested_.store(true, std::memory_order_relaxed);
    thread_.join();
    status_.set(DeviceStatus::State::stopped);
}

void HidSource::handle_report(std::span<const std::uint8_t> report, MonoInstant read_time) {
    frames_received_.fetch_add(1, std::memory_order_relaxed);
    hid::Values v{};
    const hid::Reject r = hid::decode(settings_.layout, report, v);
    if (r != hid::Reject::none) {
        rejected_.add(static_cast<std::size_t>(r) - 1);  // Reject::none is not a reason
        return;
    }
    std::optional<MonoInstant> device_time;
    if (clock_) {
        if (const auto counter = hid::timestamp_counter(settings_.layout, report)) {
            device_time = clock_->map(widener_->widen(*counter), read_time);
            clock_health_.store(*clock_);
        }
    }
    publisher_.publish(sample_from_hid(v, settings_.lens), read_time, device_time);
    status_.set(DeviceStatus::State::running);
}

void HidSource::run() {
    bool opened_once = false;
    std::array<std::uint8_t, 1024> buffer{};
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        HidHandle dev(nullptr, &hid_close);
        if (!hidapi_ready()) {
            status_.set_error("hidapi: hid_init failed");
        } else if (!settings_.device.empty()) {
            dev.reset(hid_open_path(settings_.device.c_str()));
        } else {
            const std::wstring serial = widen(settings_.serial);
            dev.reset(hid_open(settings_.vendor_id, settings_.product_id,
                               settings_.serial.empty() ? nullptr : serial.c_str()));
        }
        if (!dev) {
            if (hidapi_ready()) {
                const std::string what = !settings_.device.empty()
                                             ? settings_.device
                                             : "vendor " + std::to_string(settings_.vendor_id) + " product " +
                                                   std::to_string(settings_.product_id);
                status_.set_error("HID device " + what + ": cannot open: " + narrow(hid_error(nullptr)));
            }
            status_.set(DeviceStatus::State::waiting_device);
            const MonoInstant retry_at = now_monotonic() + Duration::from_ms(kRetryMs);
            while (!stop_requested_.load(std::memory_order_relaxed) && now_monotonic() < retry_at) {
                std::this_thread::sleep_for(std::chrono::milliseconds(kReadTimeoutMs));
            }
            continue;
        }
        status_.set_error("");
        restart_device_clock();  // a re-plugged device starts its counter again
        if (opened_once) {
            events_.add(Event::reconnects);
        }
        opened_once = true;
        status_.set(DeviceStatus::State::waiting_data);
        while (!stop_requested_.load(std::memory_order_relaxed)) {
            const int n = hid_read_timeout(dev.get(), buffer.data(), buffer.size(), kReadTimeoutMs);
            if (n < 0) {
                events_.add(Event::device_lost);
                status_.set_error("HID device: read failed: " + narrow(hid_error(dev.get())));
                status_.set(DeviceStatus::State::waiting_device);
                break;
            }
            if (n > 0) {
                handle_report(std::span<const std::uint8_t>(buffer.data(), static_cast<std::size_t>(n)),
                              now_monotonic());
            }
        }
    }
}

SourceHealth HidSource::health() const {
    SourceHealth h;
    h.frames_received = frames_received_.load(std::memory_order_relaxed);
    publisher_.fill_health(h);
    rejected_.fill(h.rejected);
    events_.fill(h.events);
    clock_health_.fill(h.events);
    h.state = status_.state_text();
    return h;
}

}  // namespace vset::drivers
