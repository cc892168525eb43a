#include "config/diff.hpp"

#include <algorithm>
#include <fstream>
#include <sstream>

#include <toml++/toml.h>

#include "config/reader.hpp"

namespace vset::config {

namespace {

bool array_of_tables(const toml::node& n) {
    const auto* a = n.as_array();
    return a && !a->empty() && a->is_array_of_tables();
}

void diff_tables(const toml::table& a, const toml::table& b, const std::string& prefix, std::vector<std::string>& out) {
    const auto path = [&](std::string_view k) {
        return prefix.empty() ? std::string(k) : prefix + "." + std::string(k);
    };
    for (const auto& [k, vb] : b) {
        const toml::node* va = a.get(k.str());
        const std::string p = path(k.str());
        if (!va) {
            out.push_back(p);
        } else if (va->is_table() && vb.is_table()) {
            diff_tables(*va->as_table(), *vb.as_table(), p, out);
        } else if (array_of_tables(*va) && array_of_tables(vb)) {
            const toml::array& xa = *va->as_array();
            const toml::array& xb = *vb.as_array();
            for (std::size_t i = 0; i < std::max(xa.size(), xb.size()); ++i) {
                const std::string pi = p + "[" + std::to_string(i) + "]";
                if (i >= xa.size() || i >= xb.size()) {
                    out.push_back(pi);
                } else {
                    diff_tables(*xa[i].as_table(), *xb[i].as_table(), pi, out);
                }
            }
        } else if (!toml::impl::node_deep_equality(va, &vb)) {  // what toml::array == uses
            out.push_back(p);
        }
    }
    for (const auto& [k, va] : a) {
        static_cast<void>(va);
        if (!b.contains(k.str())) {
            out.push_back(path(k.str()));
        }
    }
}

}  // namespace

std::string read_config_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
        throw ConfigError(path, 0, 0, "", "cannot open the config file");
    }
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

std::vector<std::string> changed_keys(std::string_view before, std::string_view after) {
    std::vector<std::string> out;
    try {
        diff_tables(toml::parse(before), toml::parse(after), "", out);
    } catch (const toml::parse_error&) {
        out.push_back("");  // not TOML: the caller parsed it with Document first and knows why
    }
    return out;
}

}  // namespace vset::config
