#include "daemon/control_settings.hpp"

#include <arpa/inet.h>
#include <sys/socket.h>
#include <sys/un.h>

#include <charconv>

#include "config/reader.hpp"

namespace vset::daemon {

bool ControlAddress::loopback() const {
    if (unix_socket || host == "localhost") {
        return true;
    }
    in_addr a4{};
    if (inet_pton(AF_INET, host.c_str(), &a4) == 1) {
        return (ntohl(a4.s_addr) >> 24) == 127;  // 127.0.0.0/8
    }
    in6_addr a6{};
    return inet_pton(AF_INET6, host.c_str(), &a6) == 1 && IN6_IS_ADDR_LOOPBACK(&a6);
}

std::string ControlAddress::text() const {
    if (unix_socket) {
        return "unix:" + path;
    }
    const bool v6 = host.find(':') != std::string::npos;
    return (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

std::optional<ControlAddress> parse_control_address(std::string_view text, std::string& why) {
    ControlAddress a;
    if (text.starts_with("unix:")) {
        a.unix_socket = true;
        a.path = std::string(text.substr(5));
        if (a.path.empty() || a.path.front() != '/') {
            why = "expected an absolute socket path after \"unix:\"";
            return std::nullopt;
        }
        if (a.path.size() >= sizeof(sockaddr_un::sun_path)) {
            why = "a Unix socket path is at most " + std::to_string(sizeof(sockaddr_un::sun_path) - 1) + " bytes";
            return std::nullopt;
        }
        return a;
    }
    const std::size_t colon = text.rfind(':');
    if (colon == std::string_view::npos) {
        why = "expected HOST:PORT, [IPV6]:PORT or unix:/path";
        return std::nullopt;
    }
    std::string_view host = text.substr(0, colon);
    const std::string_view port = text.substr(colon + 1);
    if (host.starts_with('[') && host.ends_with(']')) {
        host = host.substr(1, host.size() - 2);
        in6_addr a6{};
        if (inet_pton(AF_INET6, std::string(host).c_str(), &a6) != 1) {
            why = "\"" + std::string(host) + "\" is not an IPv6 address";
            return std::nullopt;
        }
    } else if (host != "localhost") {
        in_addr a4{};
        if (inet_pton(AF_INET, std::string(host).c_str(), &a4) != 1) {
            // Names other than localhost would need a resolver at start: numeric addresses only.
            why = "\"" + std::string(host) + "\" is not a numeric IPv4 address (or localhost, or [IPV6])";
            return std::nullopt;
        }
    }
    a.host = std::string(host);
    int p = -1;
    const auto [end, ec] = std::from_chars(port.data(), port.data() + port.size(), p);
    if (ec != std::errc{} || end != port.data() + port.size() || p < 0 || p > 65535) {
        why = "expected a port 0..65535 after the colon, got \"" + std::string(port) + "\"";
        return std::nullopt;
    }
    a.port = p;
    return a;
}

ControlSettings control_settings_from(config::Table& t) {
    ControlSettings c;
    c.enabled = t.boolean("enabled", true);
    const std::string listen = t.string("listen", kDefaultControlAddress);
    std::string why;
    const auto address = parse_control_address(listen, why);
    if (!address) {
        t.fail("listen", why);
    }
    c.listen = *address;
    c.token = t.string("token", "");
    if (!c.token.empty() && c.token.size() < kMinTokenLength) {
        t.fail("token", "expected at least " + std::to_string(kMinTokenLength) + " characters");
    }
    for (const char ch : c.token) {
        if (ch <= ' ' || ch > '~') {
            t.fail("token", "expected printable ASCII without spaces (it travels in an HTTP header)");
        }
    }
    if (c.enabled && !c.listen.loopback() && c.token.empty()) {
        t.fail("listen", "\"" + listen +
                             "\" is not a loopback address: exposing the control interface on the network needs a "
                             "token (set [control] token, at least " +
                             std::to_string(kMinTokenLength) + " characters)");
    }
    c.publish_interval_s = static_cast<double>(t.integer("publish_ms", 100, 10, 10'000)) / 1e3;
    c.preview_hz = t.number("preview_hz", c.preview_hz, 0.0, 10.0);
    t.finish();
    return c;
}

bool authorized(std::string_view header, std::string_view token) {
    constexpr std::string_view kBearer = "Bearer ";
    if (!header.starts_with(kBearer)) {
        return false;
    }
    const std::string_view given = header.substr(kBearer.size());
    // Constant time in the token's content: every byte is compared whatever differs first.
    unsigned diff = given.size() == token.size() ? 0u : 1u;
    for (std::size_t i = 0; i < token.size(); ++i) {
        diff |= static_cast<unsigned char>(token[i]) ^ static_cast<unsigned char>(i < given.size() ? given[i] : 0);
    }
    return diff == 0;
}

}  // namespace vset::daemon
