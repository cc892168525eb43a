#include "drivers/freed_serial.hpp"

#include <algorithm>
#include <stdexcept>

#include "config/reader.hpp"
#include "drivers/freed_sample.hpp"

namespace vset::drivers {

namespace freed_d0 {
std::array<std::uint8_t, 4> encode(std::uint8_t camera, std::uint8_t command) {
    std::array<std::uint8_t, 4> b{kType, camera, command, 0};
    b[3] = freed::checksum(std::span<const std::uint8_t>(b).first(3));
    return b;
}
}  // namespace freed_d0

FreedSerialSettings freed_serial_settings_from(config::Table& t) {
    skip_source_identity(t);
    FreedSerialSettings s;
    s.port = serial_settings_from(t, SerialSettings{});  // 38400 8O1
    s.mode = t.choice("mode", "stream", {"stream", "poll"}) == "poll" ? FreedSerialMode::poll : FreedSerialMode::stream;
    s.poll_interval = Duration::from_ms(static_cast<double>(t.integer("poll_interval_ms", 33, 1, 1000)));
    read_freed_common(t, s);
    t.finish();
    return s;
}

std::unique_ptr<TrackingSource> make_freed_serial(const std::string& name, config::Table& settings) {
    return std::make_unique<FreedSerialSource>(name, freed_serial_settings_from(settings));
}

FreedSerialSource::FreedSerialSource(std::string name, FreedSerialSettings settings)
    : name_(std::move(name)), settings_(std::move(settings)), publisher_(settings_), link_(settings_.port, *this) {
    pending_.reserve(4096);
}

FreedSerialSource::~FreedSerialSource() {
    link_.stop();
}

void FreedSerialSource::start() {
    publisher_.restart_timing();
    link_.start();
}

void FreedSerialSource::stop() {
    link_.stop();
}

void FreedSerialSource::send_command(SerialLink& link, std::uint8_t command) {
    (void)link.write(freed_d0::encode(settings_.camera_id, command));
}

void FreedSerialSource::on_open(SerialLink& link) {
    pending_.clear();
    next_poll_ = now_monotonic();
    if (settings_.mode == FreedSerialMode::stream) {
        send_command(link, freed_d0::kStart);
    }
}

void FreedSerialSource::on_close(SerialLink& link) {
    if (settings_.mode == FreedSerialMode::stream) {
        send_command(link, freed_d0::kStop);
    }
}

std::optional<MonoInstant> FreedSerialSource::on_idle(SerialLink& link, MonoInstant now) {
    if (settings_.mode != FreedSerialMode::poll) {
        return std::nullopt;
    }
    if (now >= next_poll_) {
        send_command(link, freed_d0::kPoll);
        next_poll_ = next_poll_ + settings_.poll_interval;
        if (next_poll_ < now) {
            next_poll_ = now + settings_.poll_interval;  // fell behind: no burst of polls
        }
    }
    return next_poll_;
}

void FreedSerialSource::on_bytes(std::span<const std::uint8_t> bytes, MonoInstant read_time) {
    pending_.insert(pending_.end(), bytes.begin(), bytes.end());
    std::size_t pos = 0;
    while (pos < pending_.size()) {
        if (pending_[pos] != freed::kD1Type) {
            const auto next =
                std::find(pending_.begin() + static_cast<std::ptrdiff_t>(pos), pending_.end(), freed::kD1Type);
            const auto skip = static_cast<std::size_t>(next - pending_.begin()) - pos;
            rejected_.add(Reason::garbage, skip);
            pos += skip;
            continue;
        }
        if (pending_.size() - pos < freed::kD1Size) {
            break;  // a frame's start: wait for the rest
        }
        const freed::DecodeResult r =
            freed::decode_d1(std::span<const std::uint8_t>(pending_).subspan(pos, freed::kD1Size));
        if (!r.ok()) {
            // Not a frame after all (a stray 0xD1): move on one byte only, so a valid frame that
            // starts inside these 29 bytes is still found.
            rejected_.add(Reason::bad_checksum);
            pos += 1;
            continue;
        }
        frames_received_.fetch_add(1, std::memory_order_relaxed);
        pos += freed::kD1Size;
        if (settings_.camera_id != freed::kAnyCamera && r.message.camera != settings_.camera_id) {
            rejected_.add(Reason::camera_mismatch);
            continue;
        }
        publisher_.publish(r.message, read_time);
        link_.mark_data();
    }
    pending_.erase(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(pos));
}

void FreedSerialSource::drain(std::vector<tracking::TrackingSample>& out) {
    publisher_.drain(out);
}

SourceHealth FreedSerialSource::health() const {
    SourceHealth h;
    h.frames_received = frames_received_.load(std::memory_order_relaxed);
    publisher_.fill_health(h);
    rejected_.fill(h.rejected);
    link_.fill_health(h);
    return h;
}

}  // namespace vset::drivers
