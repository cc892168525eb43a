// vset-decode: prints captured device bytes as one JSON line per message, in physical units, so a
// capture can be read by eye and replayed by the regression tests (tests/decode), gpsd style.
// Each protocol lives in tools/decode_<protocol>.cpp; this file parses the options and holds the
// table of protocols.
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "tools/decode_common.hpp"
#include "tools/decoders.hpp"

namespace {

using namespace vset::decode;

constexpr int kExitOk = 0;
constexpr int kExitInput = 1;
constexpr int kExitUsage = 2;

const std::vector<const Protocol*>& protocols() {
    static const std::vector<const Protocol*> table = {
        &kFreedProtocol, &kSlcanProtocol,  &kCandumpProtocol,     &kFlockProtocol,
        &kHidProtocol,   &kModbusProtocol, &kOpenTrackioProtocol,
    };
    return table;
}

std::string known_protocols() {
    std::string s;
    for (const Protocol* p : protocols()) {
        s += (s.empty() ? "" : ", ") + std::string(p->name);
    }
    return s;
}

void print_usage() {
    std::string text =
        "usage: vset-decode --protocol PROTOCOL [--input FILE|-] [--format FORMAT] [--profile PROFILE]\n"
        "                   [--config FILE]\n"
        "\n"
        "Reads captured device bytes and prints one JSON line per message.\n"
        "\n"
        "  --protocol PROTOCOL  the device protocol (below)\n"
        "  --input FILE         the capture; \"-\" (the default) reads standard input\n"
        "  --format FORMAT      how the capture is framed; per protocol (below)\n"
        "  --profile PROFILE    the vendor's meaning of vendor-specific fields; per protocol\n"
        "  --config FILE        a TOML file with the protocol's settings, for protocols that need\n"
        "                       them (a register map, a report layout); per protocol\n"
        "  --help               this text\n"
        "\n"
        "Exit status: 0 success, 1 unreadable input (missing file, read error, a datagram record cut\n"
        "short, an unreadable --config), 2 usage error.\n"
        "\n"
        "Protocols:\n";
    for (const Protocol* p : protocols()) {
        text += "  " + std::string(p->name) + ": " + p->summary + "\n";
    }
    for (const Protocol* p : protocols()) {
        text += "\n--protocol " + std::string(p->name) + "\n" + p->help;
    }
    std::fwrite(text.data(), 1, text.size(), stdout);
}

[[noreturn]] void usage_error(const std::string& what) {
    std::fprintf(stderr, "vset-decode: %s\n(try vset-decode --help)\n", what.c_str());
    std::exit(kExitUsage);
}

}  // namespace

int main(int argc, char** argv) {
    Options options;
    std::string input = "-";
    for (int i = 1; i < argc; ++i) {
        std::string arg = argv[i];
        if (arg == "--help" || arg == "-h") {
            print_usage();
            return kExitOk;
        }
        std::string value;
        bool has_value = false;
        if (const auto eq = arg.find('='); arg.starts_with("--") && eq != std::string::npos) {
            value = arg.substr(eq + 1);
            arg.erase(eq);
            has_value = true;
        }
        std::string* target = arg == "--protocol"  ? &options.protocol
                              : arg == "--input"   ? &input
                              : arg == "--format"  ? &options.format
                              : arg == "--profile" ? &options.profile
                              : arg == "--config"  ? &options.config
                                                   : nullptr;
        if (target == nullptr) {
            usage_error(arg.starts_with("-") ? "unknown option " + arg : "unexpected argument \"" + arg + "\"");
        }
        if (!has_value) {
            if (i + 1 >= argc) {
                usage_error(arg + " needs a value");
            }
            value = argv[++i];
        }
        *target = value;
    }
    if (options.protocol.empty()) {
        usage_error("--protocol is required (known: " + known_protocols() + ")");
    }
    const Protocol* protocol = nullptr;
    for (const Protocol* p : protocols()) {
        if (options.protocol == p->name) {
            protocol = p;
        }
    }
    if (protocol == nullptr) {
        usage_error("unknown protocol \"" + options.protocol + "\" (known: " + known_protocols() + ")");
    }
    if (input.empty()) {
        usage_error("--input needs a file name, or - for standard input");
    }

    try {
        Reader in(input);
        if (const int status = protocol->run(options, in); status != kExitOk) {
            std::fflush(stdout);
            return status;
        }
    } catch (const UsageError& e) {
        usage_error(e.what());
    } catch (const InputError& e) {
        std::fflush(stdout);
        std::fprintf(stderr, "vset-decode: %s\n", e.what());
        return kExitInput;
    }
    if (std::fflush(stdout) != 0 || std::ferror(stdout)) {
        std::fprintf(stderr, "vset-decode: cannot write the output\n");
        return kExitInput;
    }
    return kExitOk;
}
