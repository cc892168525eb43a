// FreeD D1 over UDP: one D1 message per datagram (shared/reference/protocols.md).
//
// Config ([[source]] table):
//   type = "freed-udp", name = "..."   (read by the caller)
//   bind = "127.0.0.1"                  IPv4 address to listen on ("0.0.0.0": every interface)
//   port = 40000                        1..65535
//   camera_id = 255                     0..255; 255 accepts every camera
//   latency_ms = 0                      0..1000; sample.t = receive stamp - latency
//   sample_rate = "59.94"               optional: the device sends on this regular grid; samples
//                                       are stamped from it (tracking/arrival_dejitter.hpp)
//   allowed_senders = ["127.0.0.1"]     optional: only these IPv4 senders (others counted)
//   [source.lens]                       zoom = [...], hfov_deg = [...] (see tracking/lens.hpp);
//                                       absent: default_freed_lens()
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>


#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/source.hpp"
#include "tracking/arrival_dejitter.hpp"
#include "tracking/lens.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

class UdpReceiver;

struct FreedUdpSettings {
    std::string bind = "127.0.0.1";
    std::uint16_t port = 40000;  // 0 (not allowed in config): the kernel picks one, see bound_port()
    std::uint8_t camera_id = freed::kAnyCamera;
    Duration latency{0};
    std::vector<std::string> allowed_senders;  // IPv4; empty: every sender
    tracking::LensTable lens;                  // empty: hfov reported as 0 ("not reported")
    // The device's send rate, when it sends on a regular, genlocked grid (most FreeD heads send
    // at field rate): sample instants are then taken from that grid, fitted to the earliest
    // arrivals, instead of from each datagram's jittery receive time. Unset: receive time.
    std::optional<Rational> sample_rate;
};

// The generic FreeD zoom range 0..0x10000 mapped linearly to 60..5 degrees. Real lenses are far
// from linear; this only keeps an uncalibrated setup usable until a [source.lens] table is written.
tracking::LensTable default_freed_lens();

// Reads the settings from a [[source]] table (including its [source.lens] sub-table) and calls
// finish() on both; throws config::ConfigError at the offending key.
FreedUdpSettings freed_udp_settings_from(config::Table& t);

class FreedUdpSource final : public TrackingSource {
public:
    static constexpr std::size_t kQueueCapacity = FreedPublisher::kQueueCapacity;
    // Big enough to tell an over-long FreeD datagram ("wrong length") from a stray large one.
    static constexpr std::size_t kReceiveBuffer = 512;
    // How long the I/O thread waits in poll() before looking at the stop flag.
    static constexpr int kPollTimeoutMs = 20;

    FreedUdpSource(std::string name, FreedUdpSettings settings);
    ~FreedUdpSource() override;
    FreedUdpSource(const FreedUdpSource&) = delete;
    FreedUdpSource& operator=(const FreedUdpSource&) = delete;

    const std::string& name() const override { return name_; }
    // Binds (throwing DeviceError naming address:port) and starts the I/O thread; no-op if running.
    void start() override;
    void stop() override;
    // Call from one consumer thread only (single-consumer queue).
    void drain(std::vector<tracking::TrackingSample>& out) override;
    SourceHealth health() const override;

    // The bound port once started (differs from settings().port when that is 0), else 0.
    std::uint16_t bound_port() const { return bound_port_.load(std::memory_order_acquire); }
    // Accepted samples whose zoom lay outside the lens table (their hfov is clamped).
    std::uint64_t lens_clamped() const { return publisher_.lens_clamped(); }
    const FreedUdpSettings& settings() const { return settings_; }

    // Rejection reasons, in the order health() reports them.
    enum class Reason : std::uint8_t {
        wrong_length,
        wrong_type,
        bad_checksum,
        camera_mismatch,
        sender_not_allowed,
        too_large,
        count_
    };
    static const char* reason_text(Reason r);

private:
    enum class State : std::uint8_t { stopped, waiting, running, receive_error };

    void run(std::unique_ptr<UdpReceiver> rx);
    void reject(Reason r) { rejected_[static_cast<std::size_t>(r)].fetch_add(1, std::memory_order_relaxed); }

    std::string name_;
    FreedUdpSettings settings_;
    FreedPublisher publisher_;
    std::thread thread_;
    std::atomic<bool> stop_requested_{false};
    std::atomic<std::uint16_t> bound_port_{0};
    std::atomic<State> state_{State::stopped};
    std::atomic<int> last_errno_{0};
    std::atomic<std::uint64_t> frames_received_{0};
    std::array<std::atomic<std::uint64_t>, static_cast<std::size_t>(Reason::count_)> rejected_{};
};

// The registry's factory for type "freed-udp".
std::unique_ptr<TrackingSource> make_freed_udp(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
