#include "tools/decode_common.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

namespace vset::decode {

std::string fixed(double v, int decimals) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
    std::string s(buf);
    if (const auto dot = s.find('.'); dot != std::string::npos) {
        auto end = s.find_last_not_of('0');
        if (end == dot) {
            ++end;
        }
        s.erase(end + 1);
    }
    if (s == "-0.0") {
        s = "0.0";
    }
    return s;
}

std::string hex(std::span<const std::uint8_t> bytes, std::size_t max) {
    std::string s;
    char buf[4];
    for (std::size_t i = 0; i < bytes.size() && i < max; ++i) {
        std::snprintf(buf, sizeof buf, i == 0 ? "%02x" : " %02x", bytes[i]);
        s += buf;
    }
    if (bytes.size() > max) {
        s += " ...";
    }
    return s;
}

void emit(const std::string& line) {
    std::fwrite(line.data(), 1, line.size(), stdout);
    std::fputc('\n', stdout);
}

std::string quoted(const std::string& s) {
    std::string out = "\"";
    for (const char c : s) {
        const auto u = static_cast<unsigned char>(c);
        if (c == '"' || c == '\\') {
            out += '\\';
            out += c;
        } else if (u < 0x20) {
            char buf[8];
            std::snprintf(buf, sizeof buf, "\\u%04x", u);
            out += buf;
        } else {
            out += c;
        }
    }
    return out + "\"";
}

Reader::Reader(const std::string& path) : path_(path) {
    if (path == "-") {
        fd_ = STDIN_FILENO;
        path_ = "standard input";
    } else {
        fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
        if (fd_ < 0) {
            throw InputError("cannot open " + path + ": " + std::strerror(errno));
        }
        owned_ = true;
    }
}

Reader::~Reader() {
    if (owned_) {
        ::close(fd_);
    }
}

bool Reader::more(std::vector<std::uint8_t>& buf) {
    std::uint8_t chunk[65536];
    for (;;) {
        const ssize_t got = ::read(fd_, chunk, sizeof chunk);
        if (got > 0) {
            buf.insert(buf.end(), chunk, chunk + got);
            return true;
        }
        if (got == 0) {
            return false;
        }
        if (errno != EINTR) {
            throw InputError("cannot read " + path_ + ": " + std::strerror(errno));
        }
    }
}

void for_each_datagram(Reader& in, const std::function<void(std::uint64_t, std::span<const std::uint8_t>)>& datagram) {
    std::vector<std::uint8_t> buf;
    std::uint64_t base = 0;
    bool more = true;
    while (more) {
        more = in.more(buf);
        std::size_t pos = 0;
        while (buf.size() - pos >= 2) {
            const std::size_t length = static_cast<std::size_t>(buf[pos]) << 8 | buf[pos + 1];
            if (buf.size() - pos - 2 < length) {
                break;
            }
            datagram(base + pos + 2, std::span<const std::uint8_t>(buf.data() + pos + 2, length));
            pos += 2 + length;
        }
        buf.erase(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(pos));
        base += pos;
        std::fflush(stdout);
    }
    if (!buf.empty()) {
        std::string what = "the record at offset " + std::to_string(base) + " is cut short";
        if (buf.size() >= 2) {
            what += " (length " + std::to_string(static_cast<unsigned>(buf[0]) << 8 | buf[1]) + ", " +
                    std::to_string(buf.size() - 2) + " bytes left)";
        }
        throw InputError(in.path() + ": " + what);
    }
}

std::uint64_t for_each_chunk(Reader& in,
                             const std::function<std::size_t(std::span<const std::uint8_t>, std::uint64_t)>& scan,
                             std::vector<std::uint8_t>& tail) {
    std::vector<std::uint8_t> buf;
    std::uint64_t base = 0;
    bool more = true;
    while (more) {
        more = in.more(buf);
        const std::size_t used = scan(buf, base);
        buf.erase(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(used));
        base += used;
        std::fflush(stdout);
    }
    tail = std::move(buf);
    return base;
}

}  // namespace vset::decode
