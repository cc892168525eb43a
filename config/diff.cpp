#include "config/diff.hpp"

#include <algorithm>
#include <cmath>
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

// Deep equality, except that NaN equals NaN: a file compared with itself has no changes.
bool same(const toml::node& a, const toml::node& b) {
    if (a.type() != b.type()) {
        return false;
    }
    if (const auto* ta = a.as_table()) {
        const toml::table& tb = *b.as_table();
        if (ta->size() != tb.size()) {
            return false;
        }
        for (const auto& [k, v] : *ta) {
            const toml::node* w = tb.get(k.str());
            if (!w || !same(v, *w)) {
                return false;
            }
        }
        return true;
    }
    if (const auto* xa = a.as_array()) {
        const toml::array& xb = *b.as_array();
        if (xa->size() != xb.size()) {
            return false;
        }
        for (std::size_t i = 0; i < xa->size(); ++i) {
            if (!same((*xa)[i], xb[i])) {
                return false;
            }
        }
        return true;
    }
    if (const auto* fa = a.as_floating_point()) {
        const double x = fa->get();
        const double y = b.as_floating_point()->get();
        return x == y || (std::isnan(x) && std::isnan(y));
    }
    return toml::impl::node_deep_equality(&a, &b);  // what toml::array's == uses for values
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
        } else if (!same(*va, vb)) {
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
