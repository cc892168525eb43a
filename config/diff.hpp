// Reading a config file's text, and which keys differ between two versions of it (for a live
// reload, daemon/reload.hpp, which decides per key what it can apply). Apart from
// config/reader.hpp, which every module reads.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace vset::config {

// The whole file; throws ConfigError ("cannot open the config file") naming it.
std::string read_config_file(const std::string& path);

// The dotted paths of the keys whose values differ between two TOML texts, per table in key
// order with the removed keys after the others: "timing.tracking_offset_ms",
// "source[1].latency_ms"; an element added to or removed from an array of tables is reported
// whole ("source[2]"). No semantics: a key written with its default value counts as changed, and
// 3 and 3.0 differ. Either text not TOML: one key, "" (parse it with Document for the message).
std::vector<std::string> changed_keys(std::string_view before, std::string_view after);

}  // namespace vset::config
