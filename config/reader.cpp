#include "config/reader.hpp"

#include "config/diff.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <toml++/toml.h>

namespace vset::config {

namespace {

const toml::table& as_table(const void* p) {
    return *static_cast<const toml::table*>(p);
}
const toml::node* as_node(const void* p) {
    return static_cast<const toml::node*>(p);
}

std::string type_name(const toml::node& n) {
    switch (n.type()) {
        case toml::node_type::table:
            return "a table";
        case toml::node_type::array:
            return "an array";
        case toml::node_type::string:
            return "a string";
        case toml::node_type::integer:
            return "an integer";
        case toml::node_type::floating_point:
            return "a number";
        case toml::node_type::boolean:
            return "a boolean";
        default:
            return "a date/time";
    }
}

std::string describe_choices(std::initializer_list<std::string_view> choices) {
    std::string s;
    for (auto c : choices) {
        s += (s.empty() ? "\"" : ", \"") + std::string(c) + "\"";
    }
    return s;
}

std::string fmt_num(double v) {
    std::ostringstream o;
    o << v;
    return o.str();
}

}  // namespace

ConfigError::ConfigError(const std::string& f, int l, int c, const std::string& k, const std::string& w)
    : std::runtime_error(f + ":" + std::to_string(l) + ":" + std::to_string(c) + ": " +
                         (k.empty() ? std::string() : "'" + k + "': ") + w),
      file(f),
      line(l),
      column(c),
      key(k),
      what_expected(w) {}

Table::Table(std::shared_ptr<const Document> doc, const void* table, std::string path)
    : doc_(std::move(doc)),
      table_(table),
      path_(std::move(path)),
      used_(std::make_shared<std::set<std::string, std::less<>>>()) {}

bool Table::has(std::string_view key) const {
    return as_table(table_).contains(key);
}

const void* Table::get(std::string_view key) {
    used_->insert(std::string(key));
    return as_table(table_).get(key);
}

std::string Table::key_path(std::string_view key) const {
    return path_.empty() ? std::string(key) : path_ + "." + std::string(key);
}

void Table::fail_at(const void* node, std::string_view key, const std::string& what) const {
    const toml::source_region& src = node ? as_node(node)->source() : as_table(table_).source();
    throw ConfigError(doc_->file(), static_cast<int>(src.begin.line), static_cast<int>(src.begin.column),
                      key.empty() ? path_ : key_path(key), what);
}

void Table::fail(std::string_view key, const std::string& what) const {
    fail_at(as_table(table_).get(key), key, what);
}

std::int64_t Table::integer(std::string_view key, std::int64_t fallback, std::int64_t min, std::int64_t max) {
    const auto* n = as_node(get(key));
    if (!n) {
        return fallback;
    }
    const auto v = n->value_exact<std::int64_t>();
    const std::string range = "an integer from " + std::to_string(min) + " to " + std::to_string(max);
    if (!v) {
        fail_at(n, key, "expected " + range + ", got " + type_name(*n));
    }
    if (*v < min || *v > max) {
        fail_at(n, key, "expected " + range + ", got " + std::to_string(*v));
    }
    return *v;
}

std::int64_t Table::require_integer(std::string_view key, std::int64_t min, std::int64_t max) {
    if (!has(key)) {
        fail_at(nullptr, key,
                "missing: expected an integer from " + std::to_string(min) + " to " + std::to_string(max));
    }
    return integer(key, 0, min, max);
}

double Table::number(std::string_view key, double fallback, double min, double max) {
    const auto* n = as_node(get(key));
    if (!n) {
        return fallback;
    }
    const std::string range = "a number from " + fmt_num(min) + " to " + fmt_num(max);
    std::optional<double> v;
    if (n->is_integer()) {
        v = static_cast<double>(*n->value_exact<std::int64_t>());
    } else if (n->is_floating_point()) {
        v = *n->value_exact<double>();
    }
    if (!v) {
        fail_at(n, key, "expected " + range + ", got " + type_name(*n));
    }
    if (!std::isfinite(*v) || *v < min || *v > max) {
        fail_at(n, key, "expected " + range + ", got " + fmt_num(*v));
    }
    return *v;
}

double Table::require_number(std::string_view key, double min, double max) {
    if (!has(key)) {
        fail_at(nullptr, key, "missing: expected a number from " + fmt_num(min) + " to " + fmt_num(max));
    }
    return number(key, 0.0, min, max);
}

bool Table::boolean(std::string_view key, bool fallback) {
    const auto* n = as_node(get(key));
    if (!n) {
        return fallback;
    }
    const auto v = n->value_exact<bool>();
    if (!v) {
        fail_at(n, key, "expected true or false, got " + type_name(*n));
    }
    return *v;
}

std::string Table::string(std::string_view key, const std::string& fallback) {
    const auto* n = as_node(get(key));
    if (!n) {
        return fallback;
    }
    const auto v = n->value_exact<std::string>();
    if (!v) {
        fail_at(n, key, "expected a string, got " + type_name(*n));
    }
    return *v;
}

std::string Table::require_string(std::string_view key) {
    if (!has(key)) {
        fail_at(nullptr, key, "missing: expected a string");
    }
    return string(key, {});
}

std::string Table::choice(std::string_view key, const std::string& fallback,
                          std::initializer_list<std::string_view> choices) {
    const auto* n = as_node(get(key));
    if (!n) {
        return fallback;
    }
    const auto v = n->value_exact<std::string>();
    if (!v || std::find(choices.begin(), choices.end(), *v) == choices.end()) {
        fail_at(n, key,
                "expected one of " + describe_choices(choices) + ", got " + (v ? "\"" + *v + "\"" : type_name(*n)));
    }
    return *v;
}

std::string Table::require_choice(std::string_view key, std::initializer_list<std::string_view> choices) {
    if (!has(key)) {
        fail_at(nullptr, key, "missing: expected one of " + describe_choices(choices));
    }
    return choice(key, {}, choices);
}

std::array<double, 3> Table::triple(std::string_view key, const std::array<double, 3>& fallback, double min,
                                    double max) {
    if (!has(key)) {
        return fallback;
    }
    const std::vector<double> v = numbers(key, 3, 3, min, max);
    return {v[0], v[1], v[2]};
}

Rgb Table::colour(std::string_view key, const Rgb& fallback) {
    const auto c = triple(key, {fallback.r, fallback.g, fallback.b}, 0.0, 1.0);
    return Rgb{static_cast<float>(c[0]), static_cast<float>(c[1]), static_cast<float>(c[2])};
}

std::vector<double> Table::numbers(std::string_view key, std::size_t min_len, std::size_t max_len, double min,
                                   double max) {
    const auto* n = as_node(get(key));
    std::vector<double> out;
    const std::string what = "an array of " + std::to_string(min_len) + " to " + std::to_string(max_len) +
                             " numbers from " + fmt_num(min) + " to " + fmt_num(max);
    if (!n) {
        if (min_len > 0) {
            fail_at(nullptr, key, "missing: expected " + what);
        }
        return out;
    }
    const auto* arr = n->as_array();
    if (!arr) {
        fail_at(n, key, "expected " + what + ", got " + type_name(*n));
    }
    if (arr->size() < min_len || arr->size() > max_len) {
        fail_at(n, key, "expected " + what + ", got " + std::to_string(arr->size()) + " elements");
    }
    for (const auto& e : *arr) {
        std::optional<double> v;
        if (e.is_integer()) {
            v = static_cast<double>(*e.value_exact<std::int64_t>());
        } else if (e.is_floating_point()) {
            v = *e.value_exact<double>();
        }
        if (!v || !std::isfinite(*v) || *v < min || *v > max) {
            fail_at(&e, key, "expected " + what + ", got an element " + (v ? fmt_num(*v) : type_name(e)));
        }
        out.push_back(*v);
    }
    return out;
}

std::vector<std::string> Table::strings(std::string_view key, std::size_t max_len) {
    const auto* n = as_node(get(key));
    std::vector<std::string> out;
    if (!n) {
        return out;
    }
    const std::string what = "an array of at most " + std::to_string(max_len) + " strings";
    const auto* arr = n->as_array();
    if (!arr) {
        fail_at(n, key, "expected " + what + ", got " + type_name(*n));
    }
    if (arr->size() > max_len) {
        fail_at(n, key, "expected " + what + ", got " + std::to_string(arr->size()) + " elements");
    }
    for (const auto& e : *arr) {
        const auto v = e.value_exact<std::string>();
        if (!v) {
            fail_at(&e, key, "expected " + what + ", got an element that is " + type_name(e));
        }
        out.push_back(*v);
    }
    return out;
}

std::optional<Table> Table::table(std::string_view key) {
    const auto* n = as_node(get(key));
    if (!n) {
        return std::nullopt;
    }
    const auto* t = n->as_table();
    if (!t) {
        fail_at(n, key, "expected a table, got " + type_name(*n));
    }
    return Table(doc_, t, key_path(key));
}

std::vector<Table> Table::tables(std::string_view key) {
    const auto* n = as_node(get(key));
    std::vector<Table> out;
    if (!n) {
        return out;
    }
    const auto* arr = n->as_array();
    if (!arr) {
        fail_at(n, key, "expected an array of tables ([[" + std::string(key) + "]]), got " + type_name(*n));
    }
    std::size_t i = 0;
    for (const auto& e : *arr) {
        const auto* t = e.as_table();
        if (!t) {
            fail_at(
                &e, key,
                "expected an array of tables ([[" + std::string(key) + "]]), got an element that is " + type_name(e));
        }
        out.push_back(Table(doc_, t, key_path(key) + "[" + std::to_string(i++) + "]"));
    }
    return out;
}

void Table::finish() const {
    for (const auto& [k, v] : as_table(table_)) {
        if (!used_->contains(k.str())) {
            const auto& src = k.source();
            throw ConfigError(doc_->file(), static_cast<int>(src.begin.line), static_cast<int>(src.begin.column),
                              key_path(k.str()), "unknown key (misspelt, or not valid here)");
        }
    }
}

Document::~Document() = default;

std::shared_ptr<Document> Document::parse_string(std::string_view text, const std::string& name) {
    std::shared_ptr<Document> d(new Document());
    d->file_ = name;
    try {
        d->table_ = std::make_shared<toml::table>(toml::parse(text, name));
    } catch (const toml::parse_error& e) {
        throw ConfigError(name, static_cast<int>(e.source().begin.line), static_cast<int>(e.source().begin.column), "",
                          std::string(e.description()));
    }
    return d;
}

std::shared_ptr<Document> Document::parse_file(const std::string& path) {
    return parse_string(read_config_file(path), path);
}

Table Document::root() const {
    return Table(shared_from_this(), table_.get(), "");
}

}  // namespace vset::config
