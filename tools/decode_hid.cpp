// vset-decode, protocol "hid": USB HID input reports decoded through a report layout.
#include <string>

#include "config/reader.hpp"
#include "drivers/hid_report.hpp"
#include "tools/decode_common.hpp"
#include "tools/decoders.hpp"

namespace vset::decode {
namespace {

namespace hid = vset::drivers::hid;

constexpr std::array<const char*, hid::kAxes> kKeys = {"x_m",      "y_m",      "z_m",  "pan_deg",
                                                       "tilt_deg", "roll_deg", "zoom", "focus"};

int run_hid(const Options& options, Reader& in) {
    if (!options.format.empty() && options.format != "datagrams") {
        throw UsageError("unknown format \"" + options.format + "\" for hid (known: datagrams)");
    }
    if (options.config.empty()) {
        throw UsageError("hid needs --config FILE with the report layout (report_id and [fields])");
    }
    hid::Layout layout;
    try {
        auto doc = config::Document::parse_file(options.config);
        auto root = doc->root();
        layout = hid::layout_from(root);
        root.finish();
    } catch (const config::ConfigError& e) {
        throw InputError(e.what());
    }
    std::uint64_t n = 0;
    for_each_datagram(in, [&](std::uint64_t offset, std::span<const std::uint8_t> report) {
        std::string line = "{\"n\":" + std::to_string(n++) + ",\"offset\":" + std::to_string(offset);
        hid::Values v{};
        const hid::Reject r = hid::decode(layout, report, v);
        if (r != hid::Reject::none) {
            emit(line + ",\"reject\":\"" + std::string(hid::reject_reason(r)) +
                 "\",\"length\":" + std::to_string(report.size()) + ",\"bytes\":\"" + hex(report) + "\"}");
            return;
        }
        for (std::size_t a = 0; a < hid::kAxes; ++a) {
            if (v[a]) {
                line += ",\"" + std::string(kKeys[a]) + "\":" + fixed(*v[a]);
            }
        }
        if (const auto counter = hid::timestamp_counter(layout, report)) {
            line += ",\"timestamp\":" + std::to_string(*counter);
        }
        emit(line + "}");
    });
    return 0;
}

}  // namespace

const Protocol kHidProtocol = {
    "hid", "USB HID tracker input reports, through a report layout",
    R"(  --format datagrams   (the only one) a sequence of records, each a 2-byte big-endian length N
                       and N bytes: one input report as hidapi returns it (the report id
                       first, for numbered reports)
  --config FILE        required: a TOML file with report_id and a [fields] table, as in the
                       [[source]] of type "hid" (drivers/hid_report.hpp)

Output, one line each:
  {"n":0,"offset":2,"pan_deg":90.0,"tilt_deg":-30.0,"x_m":1.5,"zoom":4660.0}
      the axes the layout has, after scale and bias: x_m, y_m, z_m (metres), pan_deg,
      tilt_deg, roll_deg (degrees), zoom, focus; at most 6 decimals; and "timestamp", the raw
      device counter (its low bits), when the layout has a timestamp field
  {"n":1,"offset":17,"reject":"wrong report id","length":13,"bytes":"02 a0 ..."}
      "wrong report id", "short report" or "not a finite number"
)",
    run_hid};

}  // namespace vset::decode
