#include "sim/freed_serial_device.hpp"

namespace vset::sim {
namespace {

constexpr std::uint8_t kD0 = 0xD0;

}  // namespace

FreedSerialDevice::FreedSerialDevice(const FreedSender& sender, FreedSerialDeviceOptions options)
    : sender_(sender),
      options_(options),
      period_{options.rate.den * 1'000'000'000 / options.rate.num},
      pty_("simulated serial FreeD head", *this, options_.link) {}

FreedSerialDevice::~FreedSerialDevice() {
    pty_.stop();
}

FreedSerialDeviceCounters FreedSerialDevice::counters() const {
    FreedSerialDeviceCounters c;
    c.commands = commands_.load(std::memory_order_relaxed);
    c.bad_commands = bad_commands_.load(std::memory_order_relaxed);
    c.frames = frames_.load(std::memory_order_relaxed);
    c.garbage = garbage_.load(std::memory_order_relaxed);
    c.write_errors = pty_.write_errors();
    return c;
}

std::vector<std::int64_t> FreedSerialDevice::sent() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return sent_;
}

void FreedSerialDevice::on_plug() {
    input_.clear();
    streaming_.store(false, std::memory_order_relaxed);
}

void FreedSerialDevice::send_frame(PtyDevice& device) {
    if (options_.garbage_bytes > 0) {
        std::vector<std::uint8_t> noise(options_.garbage_bytes);
        for (std::size_t i = 0; i < noise.size(); ++i) {
            const auto b = static_cast<std::uint8_t>((next_k_ * 37 + static_cast<std::int64_t>(i) * 11 + 5) & 0xFF);
            noise[i] = b == drivers::freed::kD1Type ? 0x00 : b;
        }
        if (device.write(noise)) {
            garbage_.fetch_add(noise.size(), std::memory_order_relaxed);
        }
    }
    const FreedSample s = sender_.sample(next_k_);
    // Held across the write, so sent() never misses a frame the daemon already has.
    std::lock_guard<std::mutex> lock(mutex_);
    if (device.write(s.bytes)) {
        frames_.fetch_add(1, std::memory_order_relaxed);
        sent_.push_back(next_k_);
    }
    ++next_k_;
}

// Parses D0 commands out of what the daemon wrote.
void FreedSerialDevice::on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) {
    input_.insert(input_.end(), bytes.begin(), bytes.end());
    std::size_t pos = 0;
    const std::uint8_t my_camera = sender_.settings().camera_id;
    while (pos < input_.size()) {
        if (input_[pos] != kD0) {
            ++pos;
            continue;
        }
        if (input_.size() - pos < 4) {
            break;
        }
        const std::span<const std::uint8_t> cmd(input_.data() + pos, 4);
        if (drivers::freed::checksum(cmd.first(3)) != cmd[3]) {
            bad_commands_.fetch_add(1, std::memory_order_relaxed);
            ++pos;
            continue;
        }
        pos += 4;
        commands_.fetch_add(1, std::memory_order_relaxed);
        if (cmd[1] != my_camera && cmd[1] != drivers::freed::kAnyCamera) {
            continue;
        }
        switch (cmd[2]) {
            case 0x00:
                streaming_.store(false, std::memory_order_relaxed);
                break;
            case 0x01:
                if (!streaming_.load(std::memory_order_relaxed)) {
                    next_k_ = 0;
                    next_send_ = now_monotonic();
                }
                streaming_.store(true, std::memory_order_relaxed);
                break;
            case drivers::freed::kD1Type:
                send_frame(device);
                break;
            default:
                break;
        }
    }
    input_.erase(input_.begin(), input_.begin() + static_cast<std::ptrdiff_t>(pos));
}

MonoInstant FreedSerialDevice::on_tick(MonoInstant now, PtyDevice& device) {
    if (!streaming_.load(std::memory_order_relaxed)) {
        return now + Duration::from_ms(10.0);
    }
    if (now >= next_send_) {
        send_frame(device);
        next_send_ = next_send_ + period_;
        if (next_send_ < now) {
            next_send_ = now + period_;
        }
    }
    return next_send_;
}

}  // namespace vset::sim
