// vsetd: the virtual-set daemon. See README.md and config/vsetd.toml.
#include <malloc.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "config/reader.hpp"
#include "core/log.hpp"
#include "daemon/daemon.hpp"
#include "drivers/source.hpp"
#include "sim/sim_device.hpp"

namespace {

using vset::daemon::kExitConfig;
using vset::daemon::kExitDevice;
using vset::daemon::kExitUsage;

void usage(std::FILE* to) {
    std::fputs(
        "usage: vsetd [options]\n"
        "  --config FILE          run with this config (default: the built-in simulated studio)\n"
        "  --check-config FILE    validate FILE and exit: 0 if valid, 78 with the error otherwise\n"
        "  --duration SECONDS     stop after this long (overrides run.duration_s)\n"
        "  --output FILE.y4m      also write the program to a Y4M file ('-' for stdout)\n"
        "  --field-log FILE       write one JSON line per field (overrides run.field_log)\n"
        "  --capture-clean-plate FILE.png\n"
        "                         average fields of the configured input (clear the set first) into\n"
        "                         the clean plate [render.keyer] clean_plate names, and exit\n"
        "  --plate-fields N       how many fields to average (default 32; noise falls as 1/sqrt(N))\n"
        "  --print-default-config print the built-in config and exit\n"
        "  --list-drivers         print the tracking drivers ([[source]] type) and simulated devices\n"
        "                         ([[sim.<kind>]]) of this build and exit\n"
        "  --help                 this text\n"
        "Signals: SIGTERM/SIGINT stop at the next frame boundary; SIGHUP re-reads the config and\n"
        "applies what can change live (the rest is named as needing a restart; a broken file is\n"
        "refused and the running config kept).\n",
        to);
}

}  // namespace

int main(int argc, char** argv) {
    vset::log::set_program_name("vsetd");
    // OpenCV allocates and frees its per-call buffers (the grid tracker's marker detection makes
    // several MB of them per field); with glibc's defaults those are fresh mmaps that page-fault
    // on every field. Keeping them on the heap, untrimmed, makes the steady state fault-free.
    mallopt(M_MMAP_THRESHOLD, 64 << 20);
    mallopt(M_TRIM_THRESHOLD, 256 << 20);
    vset::daemon::Options opt;
    std::string check_file;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        auto value = [&](const char* what) -> std::string {
            if (i + 1 >= argc) {
                std::fprintf(stderr, "vsetd: %s needs %s\n", a.c_str(), what);
                std::exit(kExitUsage);
            }
            return argv[++i];
        };
        if (a == "--config") {
            opt.config_file = value("a file");
        } else if (a == "--check-config") {
            check_file = value("a file");
        } else if (a == "--duration") {
            const std::string v = value("seconds");
            char* end = nullptr;
            opt.duration_s = std::strtod(v.c_str(), &end);
            if (end == v.c_str() || *end != '\0' || !(opt.duration_s > 0)) {
                std::fprintf(stderr, "vsetd: --duration needs a positive number of seconds, got '%s'\n", v.c_str());
                return kExitUsage;
            }
        } else if (a == "--output") {
            opt.extra_y4m_output = value("a file");
        } else if (a == "--field-log") {
            opt.field_log = value("a file");
        } else if (a == "--capture-clean-plate") {
            opt.capture_clean_plate = value("a file");
        } else if (a == "--plate-fields") {
            const std::string v = value("a number of fields");
            char* end = nullptr;
            const long n = std::strtol(v.c_str(), &end, 10);
            if (end == v.c_str() || *end != '\0' || n < 1 || n > 10000) {
                std::fprintf(stderr, "vsetd: --plate-fields needs 1..10000 fields, got '%s'\n", v.c_str());
                return kExitUsage;
            }
            opt.plate_fields = static_cast<int>(n);
        } else if (a == "--print-default-config") {
            std::fwrite(vset::daemon::embedded_default_config().data(), 1,
                        vset::daemon::embedded_default_config().size(), stdout);
            return 0;
        } else if (a == "--list-drivers") {
            std::printf("tracking sources ([[source]] type):\n");
            for (const auto& d : vset::drivers::drivers()) {
                std::printf("  %-18s %s\n", d.type.c_str(), d.description.c_str());
            }
            std::printf("simulated devices ([[sim.<kind>]]):\n");
            for (const auto& d : vset::sim::sim_devices()) {
                std::printf("  %-18s %s\n", d.kind.c_str(), d.description.c_str());
            }
            return 0;
        } else if (a == "--help" || a == "-h") {
            usage(stdout);
            return 0;
        } else {
            std::fprintf(stderr, "vsetd: unknown option '%s'\n", a.c_str());
            usage(stderr);
            return kExitUsage;
        }
    }

    if (!check_file.empty()) {
        try {
            const auto studio = vset::daemon::load_config(check_file);
            std::printf("%s: valid (%s)\n", check_file.c_str(), vset::daemon::describe(studio).c_str());
            return 0;
        } catch (const vset::config::ConfigError& e) {
            std::fprintf(stderr, "vsetd: error: %s\n", e.what());
            return kExitConfig;
        } catch (const std::exception& e) {  // a simulated device that cannot be made
            std::fprintf(stderr, "vsetd: error: %s\n", e.what());
            return kExitDevice;
        }
    }
    if (!opt.capture_clean_plate.empty()) {
        return vset::daemon::capture_clean_plate(opt);
    }
    return vset::daemon::run_daemon(opt);
}
