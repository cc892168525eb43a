// [control]: where the status interface listens and who may use it (daemon/control_server.hpp),
// shared with vsetctl, which connects to the same kind of address.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>

namespace vset::config {
class Table;
}

namespace vset::daemon {

// Where the server listens (or vsetctl connects).
struct ControlAddress {
    bool unix_socket = false;
    std::string host;  // numeric IPv4 / IPv6 (no brackets), or "localhost"
    int port = 0;      // 0: any free port (logged)
    std::string path;  // the Unix socket
    bool loopback() const;
    // "127.0.0.1:8787", "[::1]:8787", "unix:/run/vset/vsetd.sock".
    std::string text() const;
};

// Parses "HOST:PORT" (a numeric IPv4 address or "localhost"), "[IPV6]:PORT" or "unix:/abs/path";
// nullopt with `why` set when it is none of them.
std::optional<ControlAddress> parse_control_address(std::string_view text, std::string& why);

inline constexpr const char* kDefaultControlAddress = "127.0.0.1:8787";
inline constexpr std::size_t kMinTokenLength = 16;

struct ControlSettings {
    bool enabled = false;  // no [control] table: off; a table: on unless enabled = false
    ControlAddress listen;
    std::string token;  // empty: none (loopback and Unix sockets only)
    // How often the field loop publishes its status (between fields).
    double publish_interval_s = 0.1;
    // The operator page's preview (daemon/preview.hpp): JPEGs of the program and the matte this
    // many times a second; 0: none.
    double preview_hz = 4.0;
};

// Reads [control]: enabled (bool, default true), listen (string, default "127.0.0.1:8787"),
// token (string of at least 16 characters; required for a non-loopback address), publish_ms
// (integer 10..10000, default 100), preview_hz (number 0..10, default 4; 0: no preview). Calls
// finish().
ControlSettings control_settings_from(config::Table& t);

// Constant-time comparison of an Authorization header with "Bearer <token>".
bool authorized(std::string_view authorization_header, std::string_view token);

}  // namespace vset::daemon
