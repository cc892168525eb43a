// A validating view on a TOML document (parsed by toml++).
//
// Every getter checks the type and range of one key and remembers that the key is known;
// finish() then rejects any key nobody asked for. Every error names the file, line, column, key
// and what was expected, and is thrown before any device is opened.
#pragma once

#include <array>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "core/colour.hpp"

namespace vset::config {

struct ConfigError : std::runtime_error {
    ConfigError(const std::string& file, int line, int column, const std::string& key, const std::string& what);
    std::string file;
    int line = 0;
    int column = 0;
    std::string key;
    std::string what_expected;
};

class Document;

class Table {
public:
    // The dotted path of this table ("source[0]", "render.keyer"); empty for the root.
    const std::string& path() const { return path_; }
    bool has(std::string_view key) const;

    std::int64_t integer(std::string_view key, std::int64_t fallback, std::int64_t min, std::int64_t max);
    std::int64_t require_integer(std::string_view key, std::int64_t min, std::int64_t max);
    // Accepts integers too (3 means 3.0).
    double number(std::string_view key, double fallback, double min, double max);
    double require_number(std::string_view key, double min, double max);
    bool boolean(std::string_view key, bool fallback);
    std::string string(std::string_view key, const std::string& fallback);
    std::string require_string(std::string_view key);
    // A string that must be one of `choices`.
    std::string choice(std::string_view key, const std::string& fallback,
                       std::initializer_list<std::string_view> choices);
    std::string require_choice(std::string_view key, std::initializer_list<std::string_view> choices);
    // An array of numbers with a length in [min_len, max_len]; each element in [min, max].
    std::vector<double> numbers(std::string_view key, std::size_t min_len, std::size_t max_len, double min, double max);
    // Three numbers in [min, max] (a position, a direction); `fallback` when absent.
    std::array<double, 3> triple(std::string_view key, const std::array<double, 3>& fallback, double min, double max);
    // A linear RGB colour, three numbers in [0, 1]; `fallback` when absent.
    Rgb colour(std::string_view key, const Rgb& fallback);

    // An array of strings (absent: empty).
    std::vector<std::string> strings(std::string_view key, std::size_t max_len);

    std::optional<Table> table(std::string_view key);
    std::vector<Table> tables(std::string_view key);  // an array of tables ([[key]])

    // Throws for the first key that no getter asked for.
    void finish() const;
    // Throws a ConfigError located at `key` (or at the table itself when the key is absent).
    [[noreturn]] void fail(std::string_view key, const std::string& what) const;

private:
    friend class Document;
    // toml++ types stay out of this header, which every module reads: `table` is a toml::table,
    // the returned and passed nodes are toml::node.
    Table(std::shared_ptr<const Document> doc, const void* table, std::string path);
    const void* get(std::string_view key);
    std::string key_path(std::string_view key) const;
    [[noreturn]] void fail_at(const void* node, std::string_view key, const std::string& what) const;

    std::shared_ptr<const Document> doc_;
    const void* table_ = nullptr;
    std::string path_;
    std::shared_ptr<std::set<std::string, std::less<>>> used_;
};

// Owns a parsed document. Parse errors are thrown as ConfigError with toml++'s location.
class Document : public std::enable_shared_from_this<Document> {
public:
    static std::shared_ptr<Document> parse_file(const std::string& path);
    static std::shared_ptr<Document> parse_string(std::string_view text, const std::string& name);
    ~Document();
    Table root() const;
    const std::string& file() const { return file_; }

private:
    Document() = default;
    std::string file_;
    std::shared_ptr<void> table_;  // toml::table
};

}  // namespace vset::config
