// FreeD D1 over UDP: one D1 message per datagram (shared/reference/protocols.md).
//
// Config ([[source]] table):
//   type = "freed-udp", name = "..."   (read by the caller)
//   bind = "127.0.0.1"                  IPv4 address to listen on ("0.0.0.0": every interface)
//   port = 40000                        1..65535
//   allowed_senders = ["127.0.0.1"]     optional: only these IPv4 senders (others counted)
//   camera_id, latency_ms, sample_rate, [source.lens], [source.mount]: drivers/freed_sample.hpp
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/named_counters.hpp"
#include "drivers/source.hpp"
#include "drivers/udp_listener.hpp"
#include "tracking/arrival_dejitter.hpp"
#include "tracking/lens.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

struct FreedUdpSettings : FreedCommonSettings {
    std::string bind = "127.0.0.1";
    std::uint16_t port = 40000;                // 0 (not allowed in config): the kernel picks one, see bound_port()
    std::vector<std::string> allowed_senders;  // IPv4; empty: every sender
};

// Reads the settings from a [[source]] table (including its [source.lens] and [source.mount]
// sub-tables) and calls finish() on all; throws config::ConfigError at the offending key.
FreedUdpSettings freed_udp_settings_from(config::Table& t);

class FreedUdpSource final : public TrackingSource {
public:
    static constexpr std::size_t kQueueCapacity = FreedPublisher::kQueueCapacity;
    // Big enough to tell an over-long FreeD datagram ("wrong length") from a stray large one.
    static constexpr std::size_t kReceiveBuffer = 512;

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
    std::uint16_t bound_port() const { return listener_.bound_port(); }
    // Accepted samples whose zoom lay outside the lens table (their hfov is clamped).
    std::uint64_t lens_clamped() const { return publisher_.lens_clamped(); }
    const FreedUdpSettings& settings() const { return settings_; }

    // Rejection reasons, in the order of rejected_'s names.
    enum class Reason : std::uint8_t {
        wrong_length,
        wrong_type,
        bad_checksum,
        camera_mismatch,
        sender_not_allowed,
        too_large,
    };

private:
    void handle_datagram(const Datagram& d);  // the I/O thread
    void reject(Reason r) { rejected_.add(r); }

    std::string name_;
    FreedUdpSettings settings_;
    FreedPublisher publisher_;
    NamedCounters rejected_{"wrong length",       "wrong message type", "bad checksum",
                            "camera id mismatch", "sender not allowed", "datagram too large"};
    UdpListener listener_;  // last: its thread stops before the members it calls into go
};

// The registry's factory for type "freed-udp".
std::unique_ptr<TrackingSource> make_freed_udp(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
