// libFuzzer target: the config reader (config/reader.hpp, toml++ underneath), the live reload's
// key diff (config/diff.hpp: a document has no changed keys against itself) and, unless
// VSET_FUZZ_NO_FREED_UDP is defined, the FreeD source settings parser (drivers/freed_udp.hpp).
//
// The bytes are TOML text. Parsing, every getter, finish() and fail() may throw
// vset::config::ConfigError and nothing else; every value a getter returns honours the range it
// was asked for. Any other exception, a crash or a sanitizer report is a finding. A violated
// invariant is __builtin_trap(); an escaping exception aborts (libFuzzer reports "deadly signal").
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <string>
#include <string_view>
#include <vector>

#include "config/diff.hpp"
#include "config/reader.hpp"
#ifndef VSET_FUZZ_NO_FREED_UDP
#include "drivers/freed_udp.hpp"
#endif

namespace cfg = vset::config;

namespace {

void check(bool ok) {
    if (!ok) {
        __builtin_trap();
    }
}

// Keys from config/vsetd.toml and config/examples, plus a few short ones the fuzzer may invent.
constexpr std::string_view kKeys[] = {
    "video",
    "timing",
    "input",
    "source",
    "render",
    "background",
    "keyer",
    "sink",
    "sim",
    "run",
    "control",
    "listen",
    "token",
    "lens",
    "move",
    "freed",
    "type",
    "name",
    "format",
    "bind",
    "port",
    "camera_id",
    "latency_ms",
    "sample_rate",
    "allowed_senders",
    "zoom",
    "hfov_deg",
    "backing",
    "gain",
    "spill",
    "content",
    "device",
    "interpolation",
    "video_delay_fields",
    "status_interval_s",
    "a",
    "b",
    "",
};

// Calls `f` and swallows a ConfigError; anything else propagates (and aborts the run).
template <class F>
void tolerate(F&& f) {
    try {
        f();
    } catch (const cfg::ConfigError& e) {
        check(e.what() != nullptr);
    }
}

void walk(cfg::Table& t, int depth);

void probe(cfg::Table& t, std::string_view key, int depth) {
    if (!t.has(key)) {
        // Absent: every optional getter returns its fallback, a required one throws. Checked
        // for one key in a few only, as exceptions are slow and most keys are absent.
        check(t.integer(key, 7, 0, 9) == 7 && t.number(key, 0.5, 0.0, 1.0) == 0.5 && !t.boolean(key, false) &&
              t.string(key, "f") == "f" && t.choice(key, "c", {"c"}) == "c" && t.numbers(key, 0, 1, 0, 1).empty() &&
              t.strings(key, 1).empty() && !t.table(key) && t.tables(key).empty());
        if (key.size() <= 1) {
            bool threw = false;
            try {
                (void)t.require_integer(key, 0, 1);
            } catch (const cfg::ConfigError&) {
                threw = true;
            }
            check(threw);
        }
        return;
    }
    tolerate([&] {
        const auto v = t.integer(key, 7, -100, 100000);
        check(v == 7 || (v >= -100 && v <= 100000));
    });
    tolerate([&] {
        const auto v = t.require_integer(key, 0, 65535);
        check(v >= 0 && v <= 65535);
    });
    tolerate([&] {
        const double v = t.number(key, 0.5, -1.0, 1000.0);
        check(std::isfinite(v) && v >= -1.0 && v <= 1000.0);
    });
    tolerate([&] {
        const double v = t.require_number(key, -1e300, 1e300);
        check(std::isfinite(v));
    });
    tolerate([&] { (void)t.boolean(key, false); });
    tolerate([&] { (void)t.string(key, "fallback"); });
    tolerate([&] { (void)t.require_string(key); });
    tolerate([&] {
        const auto v = t.choice(key, "none", {"sim", "none", "freed-udp", "linear"});
        check(v == "sim" || v == "none" || v == "freed-udp" || v == "linear");
    });
    tolerate([&] {
        const auto v = t.require_choice(key, {"x", "y"});
        check(v == "x" || v == "y");
    });
    tolerate([&] {
        const auto v = t.numbers(key, 0, 8, 0.0, 1.0);
        check(v.size() <= 8);
        for (const double e : v) {
            check(std::isfinite(e) && e >= 0.0 && e <= 1.0);
        }
    });
    tolerate([&] {
        const auto v = t.numbers(key, 2, 4096, -16777216.0, 16777216.0);
        check(v.size() >= 2 && v.size() <= 4096);
    });
    tolerate([&] {
        const auto v = t.strings(key, 4);
        check(v.size() <= 4);
    });
    if (depth < 4) {
        tolerate([&] {
            if (auto sub = t.table(key)) {
                walk(*sub, depth + 1);
            }
        });
        tolerate([&] {
            for (auto& sub : t.tables(key)) {
                walk(sub, depth + 1);
            }
        });
    }
}

void walk(cfg::Table& t, int depth) {
    (void)t.path();
    // finish() before any getter: rejects the first key unless the table is empty.
    tolerate([&] { t.finish(); });
    for (const auto key : kKeys) {
        probe(t, key, depth);
    }
    tolerate([&] { t.finish(); });
    // fail() is [[noreturn]] and must throw a ConfigError, present key or not.
    for (const std::string_view key : {std::string_view("type"), std::string_view("nope"), std::string_view()}) {
        bool threw = false;
        try {
            t.fail(key, "fuzz");
        } catch (const cfg::ConfigError&) {
            threw = true;
        }
        check(threw);
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    std::shared_ptr<cfg::Document> doc;
    try {
        doc = cfg::Document::parse_string(text, "fuzz.toml");
    } catch (const cfg::ConfigError& e) {
        check(e.file == "fuzz.toml");
        return 0;
    }
    check(doc != nullptr && doc->file() == "fuzz.toml");
    check(cfg::changed_keys(text, text).empty());
    static_cast<void>(cfg::changed_keys("[video]\nformat = \"720p50\"\n[[source]]\ntype = \"freed-udp\"\n", text));
    {
        cfg::Table root = doc->root();
        walk(root, 0);
    }
#ifndef VSET_FUZZ_NO_FREED_UDP
    // As the registry does: every [[source]] table, on a fresh view so no key is marked used yet.
    tolerate([&] {
        cfg::Table root = doc->root();
        for (auto& source : root.tables("source")) {
            tolerate([&] {
                const auto s = vset::drivers::freed_udp_settings_from(source);
                check(s.port >= 1);
                check(s.latency.ns >= 0 && s.latency.ns <= 1'000'000'000);
                check(s.allowed_senders.size() <= 64);
                check(!s.sample_rate || (s.sample_rate->num > 0 && s.sample_rate->den > 0));
                // A lens table that was accepted must answer without NaN for any zoom count.
                for (const double z : {-1e9, 0.0, 4096.0, 65536.0, 1e9}) {
                    const double h = s.lens.hfov_for_zoom(z);
                    check(std::isfinite(h) && h > 0.0 && h < 3.14159265358979324);
                }
            });
        }
    });
#endif
    return 0;
}
