#include "daemon/live_control.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <system_error>
#include <utility>

#include <toml++/toml.h>

#include "config/reader.hpp"
#include "core/log.hpp"
#include "daemon/studio.hpp"
#include "drivers/source_settings.hpp"
#include "render/lens_settings.hpp"
#include "render/reflection_settings.hpp"
#include "render/scene.hpp"
#include "render/shadow_settings.hpp"

namespace vset::daemon {

// ---------------------------------------------------------------------------------------------
// The mailbox

void LiveMailbox::post(const LiveSettings& s) {
    const std::lock_guard lock(mutex_);
    const bool keyer = box_.keyer_changed && pending_.load(std::memory_order_relaxed);
    const bool quality = box_.quality_changed && pending_.load(std::memory_order_relaxed);
    box_ = s;
    box_.keyer_changed = box_.keyer_changed || keyer;
    box_.quality_changed = box_.quality_changed || quality;
    pending_.store(true, std::memory_order_release);
}

bool LiveMailbox::take(LiveSettings& into) {
    if (!pending_.load(std::memory_order_acquire)) {
        return false;
    }
    std::unique_lock lock(mutex_, std::try_to_lock);
    if (!lock.owns_lock()) {
        return false;  // the control thread is posting: next field
    }
    // A swap moves the buffers both ways: the loop allocates nothing, the control side's next
    // post() overwrites what the loop gave back.
    std::swap(into, box_);
    pending_.store(false, std::memory_order_relaxed);
    return true;
}

// ---------------------------------------------------------------------------------------------
// The keys

namespace {

enum class Group { keyer, latency, quality };

// Six significant digits: a float setting shown as typed (0.01, not 0.009999999776).
double shown(double v) {
    if (v == 0.0 || !std::isfinite(v)) {
        return v;
    }
    char b[32];
    std::snprintf(b, sizeof b, "%.6g", v);
    return std::strtod(b, nullptr);
}

}  // namespace

struct LiveControl::Key {
    std::string key;                 // as listed and addressed: "render.keyer.gain"
    bool scene = false;              // a key of the scene file, else of the config
    std::vector<std::string> table;  // the table's path in its document
    int array_index = -1;            // >= 0: table names an array of tables, this element
    std::string name;                // the key in its table
    Group group = Group::keyer;
    std::size_t source = 0;  // Group::latency: which
};

struct LiveControl::Docs {
    toml::table config;
    std::optional<toml::table> scene;
};

namespace {

using Key = LiveControl::Key;

// The key's table in `root` (created when asked, as save() needs); null when absent.
toml::table* find_table(toml::table& root, const Key& k, bool create) {
    toml::table* at = &root;
    for (std::size_t i = 0; i < k.table.size(); ++i) {
        const bool last = i + 1 == k.table.size();
        if (last && k.array_index >= 0) {
            toml::array* a = (*at)[k.table[i]].as_array();
            if (!a || static_cast<std::size_t>(k.array_index) >= a->size()) {
                return nullptr;
            }
            return (*a)[static_cast<std::size_t>(k.array_index)].as_table();
        }
        toml::table* next = (*at)[k.table[i]].as_table();
        if (!next) {
            if (!create || at->contains(k.table[i])) {
                return nullptr;
            }
            next = at->insert_or_assign(k.table[i], toml::table{}).first->second.as_table();
        }
        at = next;
    }
    return at;
}

// A JSON value as the TOML value a config file would hold; false (and `why`) for what TOML
// cannot hold in one key of these tables (null, objects, nested arrays).
bool assign(toml::table& t, const std::string& name, const nlohmann::json& v, std::string& why) {
    const auto scalar = [&](const nlohmann::json& e, auto&& put) {
        if (e.is_number_integer() || e.is_number_unsigned()) {
            put(e.get<std::int64_t>());
        } else if (e.is_number_float()) {
            put(e.get<double>());
        } else if (e.is_boolean()) {
            put(e.get<bool>());
        } else if (e.is_string()) {
            put(e.get<std::string>());
        } else {
            return false;
        }
        return true;
    };
    if (v.is_array()) {
        toml::array a;
        for (const auto& e : v) {
            if (!scalar(e, [&](auto x) { a.push_back(x); })) {
                why = "expected a number or an array of numbers";
                return false;
            }
        }
        t.insert_or_assign(name, std::move(a));
        return true;
    }
    if (!scalar(v, [&](auto x) { t.insert_or_assign(name, x); })) {
        why = "expected a number or an array of numbers";
        return false;
    }
    return true;
}

// A table as TOML text, for the reader to parse (the candidate of set()).
std::string to_toml(const toml::table& t) {
    std::ostringstream os;
    os << toml::toml_formatter(t);
    return os.str();
}

// A value as a config file spells it: floats with a point (or exponent), shortest round trip.
std::string toml_text(const nlohmann::json& v) {
    if (v.is_array()) {
        std::string s = "[";
        for (std::size_t i = 0; i < v.size(); ++i) {
            s += (i ? ", " : "") + toml_text(v[i]);
        }
        return s + "]";
    }
    if (v.is_number_float()) {
        const double d = v.get<double>();
        for (int precision = 1; precision <= 17; ++precision) {
            char b[40];
            std::snprintf(b, sizeof b, "%.*g", precision, d);
            if (std::strtod(b, nullptr) == d) {
                std::string s = b;
                return s.find_first_of(".en") == std::string::npos ? s + ".0" : s;
            }
        }
    }
    return v.dump();  // integers, booleans, strings (JSON's quoting is TOML's basic string)
}

// A TOML value as JSON (what the file reads back as).
nlohmann::json json_of(const toml::node& n) {
    if (const auto* a = n.as_array()) {
        nlohmann::json j = nlohmann::json::array();
        for (const toml::node& e : *a) {
            j.push_back(json_of(e));
        }
        return j;
    }
    if (n.is_integer()) {
        return *n.value_exact<std::int64_t>();
    }
    if (n.is_floating_point()) {
        return *n.value_exact<double>();
    }
    if (n.is_boolean()) {
        return *n.value_exact<bool>();
    }
    if (n.is_string()) {
        return *n.value_exact<std::string>();
    }
    return nullptr;
}

// Byte offset of a toml++ source position (1-based line and column) in `text`.
std::size_t offset_of(const std::string& text, const toml::source_position& p) {
    std::size_t at = 0;
    for (std::uint32_t line = 1; line < p.line && at != std::string::npos; ++line) {
        at = text.find('\n', at);
        at = at == std::string::npos ? at : at + 1;
    }
    return at == std::string::npos ? text.size() : std::min(text.size(), at + p.column - 1);
}

// The start of the line after the one `p` is on.
std::size_t after_line(const std::string& text, const toml::source_position& p) {
    const std::size_t eol = text.find('\n', offset_of(text, p));
    return eol == std::string::npos ? text.size() : eol + 1;
}

// Writes `text` to `path` through a temporary file beside it (same mode), so a reader never sees
// half a file.
void write_file(const std::string& path, const std::string& text) {
    const std::string tmp = path + ".vsetd-save";
    {
        std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
        if (!out) {
            // A read-only /etc (systemd's ProtectSystem=strict) ends here: say why.
            throw std::runtime_error("cannot write " + tmp + ": " + std::strerror(errno));
        }
        out << text;
        if (!out.flush()) {
            throw std::runtime_error("cannot write " + tmp);
        }
    }
    std::error_code ec;
    std::filesystem::permissions(tmp, std::filesystem::status(path, ec).permissions(), ec);
    std::filesystem::rename(tmp, path, ec);
    if (ec) {
        std::filesystem::remove(tmp, ec);
        throw std::runtime_error("cannot replace " + path + ": " + ec.message());
    }
}

nlohmann::ordered_json error(const std::string& what) {
    return {{"error", what}};
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// LiveControl

LiveControl::LiveControl(const Studio& studio, std::string config_text, std::string config_file, LiveMailbox& mailbox)
    : studio_(studio),
      config_file_(std::move(config_file)),
      mailbox_(mailbox),
      docs_(std::make_unique<Docs>()),
      render_(studio.render) {
    docs_->config = toml::parse(config_text, config_file_.empty() ? "<built-in>" : config_file_);
    const render::Scene& scene = render_.scene;
    if (!scene.file.empty()) {
        docs_->scene = toml::parse_file(scene.file);
    }
    build_keys();
    live_.keyer = render_.keyer;
    live_.latency = studio.configured_latency;
    live_.latency.resize(studio.sources.size());
    live_.ladder = render::quality_ladder(render_);
    initial_ = live_;
}

LiveControl::~LiveControl() = default;

void LiveControl::build_keys() {
    const render::Scene& scene = render_.scene;
    keys_.clear();
    const auto add = [&](Key k) { keys_.push_back(std::move(k)); };
    for (const char* name :
         {"backing", "gain", "black_clip", "white_clip", "spill", "desaturation", "threshold", "shadow_floor"}) {
        add({std::string("render.keyer.") + name, false, {"render", "keyer"}, -1, name, Group::keyer, 0});
    }
    for (std::size_t i = 0; i < studio_.sources.size(); ++i) {
        add({"source." + studio_.sources[i]->name() + ".latency_ms",
             false,
             {"source"},
             static_cast<int>(i),
             "latency_ms",
             Group::latency,
             i});
    }
    // The scene's quality knobs, as the field budget's ladder has them, for the effects it uses.
    const bool has_scene_file = docs_->scene.has_value();
    if (!scene.background.ray_traced()) {
        if (has_scene_file) {
            add({"scene.background.map_step", true, {"background"}, -1, "map_step", Group::quality, 0});
        } else {
            add({"render.background.map_step", false, {"render", "background"}, -1, "map_step", Group::quality, 0});
        }
    }
    if (has_scene_file && scene.wants(render::Effect::shadow) && scene.shadow) {
        add({"scene.shadow.levels", true, {"shadow"}, -1, "levels", Group::quality, 0});
        add({"scene.shadow.resolution", true, {"shadow"}, -1, "resolution", Group::quality, 0});
    }
    if (has_scene_file && scene.wants(render::Effect::reflection)) {
        add({"scene.reflection.resolution", true, {"reflection"}, -1, "resolution", Group::quality, 0});
    }
    if (has_scene_file && scene.wants(render::Effect::depth_of_field)) {
        add({"scene.depth_of_field.levels", true, {"depth_of_field"}, -1, "levels", Group::quality, 0});
        add({"scene.depth_of_field.resolution", true, {"depth_of_field"}, -1, "resolution", Group::quality, 0});
    }
}

void LiveControl::rebase(const render::RenderSettings& render, const std::string& config_text,
                         const std::optional<std::string>& scene_text, const std::vector<Duration>& latency) {
    auto docs = std::make_unique<Docs>();
    try {  // the loader has just read both texts
        docs->config = toml::parse(config_text, config_file_.empty() ? "<built-in>" : config_file_);
        if (scene_text) {
            docs->scene = toml::parse(*scene_text, render.scene.file);
        }
    } catch (const toml::parse_error& e) {
        log::error("control: after the reload: " + std::string(e.description()) + "; the live keys keep their values");
        return;
    }
    const std::lock_guard lock(mutex_);
    std::string dropped;
    bool keyer = false;
    bool quality = false;
    for (const Key& k : keys_) {
        if (unsaved_.contains(k.key)) {
            dropped += (dropped.empty() ? "" : ", ") + k.key;
            keyer = keyer || k.group == Group::keyer;
            quality = quality || k.group == Group::quality;
        }
    }
    docs_ = std::move(docs);
    render_ = render;
    build_keys();  // the scene's effects may have changed
    live_.keyer = render_.keyer;
    live_.latency = latency;
    live_.latency.resize(studio_.sources.size());
    live_.ladder = render::quality_ladder(render_);
    unsaved_.clear();
    // Always posted: it replaces a change the loop has not taken yet, which predates the reload.
    // The keyer and the ladder only where a live change may have left the loop's differing from
    // the file (a new ladder restarts the governor).
    LiveSettings next = live_;
    next.sequence = accepted_;
    next.keyer_changed = keyer;
    next.quality_changed = quality;
    mailbox_.post(next);
    if (!dropped.empty()) {
        log::notice("control: the reload replaced the unsaved changes of " + dropped + " with the file's values");
    }
}

nlohmann::json LiveControl::value_of(const Key& k) const {
    const render::KeyerSettings& s = live_.keyer;
    switch (k.group) {
        case Group::keyer:
            if (k.name == "backing") {
                return {shown(s.backing.r), shown(s.backing.g), shown(s.backing.b)};
            }
            for (const auto& [name, v] : {std::pair{"gain", s.gain},
                                          {"black_clip", s.black_clip},
                                          {"white_clip", s.white_clip},
                                          {"spill", s.spill},
                                          {"desaturation", s.desaturation},
                                          {"threshold", s.threshold},
                                          {"shadow_floor", s.shadow_floor}}) {
                if (k.name == name) {
                    return shown(v);
                }
            }
            break;
        case Group::latency:
            return shown(live_.latency[k.source].ms());
        case Group::quality: {
            const render::Scene& sc = render_.scene;
            if (k.name == "map_step") {
                return sc.background.map_step;
            }
            if (k.table[0] == "shadow") {
                return k.name == "levels" ? sc.shadow->levels : sc.shadow->resolution;
            }
            if (k.table[0] == "reflection") {
                return sc.reflection.resolution;
            }
            return k.name == "levels" ? sc.depth_of_field.levels : sc.depth_of_field.resolution;
        }
    }
    return nullptr;
}

LiveResult LiveControl::list() const {
    const std::lock_guard lock(mutex_);
    nlohmann::ordered_json keys = nlohmann::ordered_json::array();
    for (const Key& k : keys_) {
        keys.push_back({{"key", k.key},
                        {"value", value_of(k)},
                        {"file", k.scene ? render_.scene.file : config_file_},
                        {"saved", !unsaved_.contains(k.key)}});
    }
    return {200,
            {{"keys", keys},
             {"sequence", accepted_},
             {"applied", mailbox_.applied()},
             {"can_save", !config_file_.empty()}}};
}

LiveResult LiveControl::get(const std::string& key) const {
    const std::lock_guard lock(mutex_);
    for (const Key& k : keys_) {
        if (k.key == key) {
            return {200, {{"key", k.key}, {"value", value_of(k)}, {"saved", !unsaved_.contains(k.key)}}};
        }
    }
    return {404, error("\"" + key + "\" is not adjustable live (GET /control lists the keys)")};
}

LiveResult LiveControl::set(const std::string& key, const nlohmann::json& value) {
    const std::lock_guard lock(mutex_);
    const Key* found = nullptr;
    for (const Key& k : keys_) {
        found = k.key == key ? &k : found;
    }
    if (!found) {
        return {404, error("\"" + key + "\" is not adjustable live (GET /control lists the keys)")};
    }
    const Key& k = *found;
    toml::table& root = k.scene ? *docs_->scene : docs_->config;
    // The key's table as it stands (with the changes made so far), the new value in it.
    const toml::table* current = find_table(root, k, false);
    toml::table candidate = current ? *current : toml::table{};
    std::string why;
    if (!assign(candidate, k.name, value, why)) {
        ++rejected_;
        return {400, error(key + ": " + why)};
    }
    // Run the reader that reads this table at start on it: its checks, its messages.
    LiveSettings next = live_;
    render::RenderSettings render = render_;
    try {
        const auto doc = config::Document::parse_string(to_toml(candidate), key);
        config::Table t = doc->root();
        switch (k.group) {
            case Group::keyer: {
                render::KeyerSettings ks = render::keyer_settings_from(t);
                ks.clean_plate = next.keyer.clean_plate;  // resolved against the config's folder at start
                next.keyer = ks;
                render.keyer = ks;
                next.keyer_changed = true;
                break;
            }
            case Group::latency:
                next.latency[k.source] = drivers::source_timing_from(t).latency;
                break;
            case Group::quality: {
                render::Scene& sc = render.scene;
                if (k.name == "map_step") {
                    sc.background.map_step = render::background_settings_from(t).map_step;
                } else if (k.table[0] == "shadow") {
                    const render::ShadowSettings sh = render::shadow_settings_from(t);
                    // The captured modes share [shadow]'s other keys.
                    sc.shadow->levels = sh.levels;
                    sc.shadow->resolution = sh.resolution;
                    for (render::ShadowSettings& m : sc.shadow_modes) {
                        m.levels = sh.levels;
                        m.resolution = sh.resolution;
                    }
                } else if (k.table[0] == "reflection") {
                    sc.reflection.resolution = render::reflection_settings_from(t).resolution;
                } else {
                    const render::DepthOfFieldSettings d = render::depth_of_field_settings_from(t);
                    sc.depth_of_field.levels = d.levels;
                    sc.depth_of_field.resolution = d.resolution;
                }
                next.ladder = render::quality_ladder(render);
                next.quality_changed = true;
                break;
            }
        }
    } catch (const config::ConfigError& e) {
        ++rejected_;
        const std::string what = e.key.empty() ? std::string(e.what()) : e.what_expected;
        // The reader names the key it refused; a rule between keys may name the other one.
        const std::string named = e.key.empty() || e.key == k.name ? key : key + " (" + e.key + ")";
        return {400, error(named + ": " + what)};
    }
    // Accepted: the documents, the settings and the loop's mailbox.
    toml::table* table = find_table(root, k, true);
    if (table) {
        *table = std::move(candidate);
    }
    render_ = std::move(render);
    next.sequence = ++accepted_;
    live_ = next;
    live_.keyer_changed = live_.quality_changed = false;
    unsaved_.insert(k.key);
    mailbox_.post(next);
    log::notice("control: " + k.key + " = " + value.dump() + " (change " + std::to_string(next.sequence) + ")");
    return {200, {{"key", k.key}, {"value", value_of(k)}, {"sequence", next.sequence}}};
}

LiveResult LiveControl::save() {
    const std::lock_guard lock(mutex_);
    if (config_file_.empty()) {
        return {409, error("vsetd runs on its built-in config: there is no file to save to (start it with "
                           "--config FILE)")};
    }
    // Each file as it is on disk now, edited in place where toml++ says each value is: every
    // other byte (keys, order, comments) stays. A key the file does not have goes under its
    // table's header, or in a new table at the end. The result is parsed again and must read
    // back every value, or nothing is written.
    const auto save_into = [&](const std::string& path, bool scene) {
        std::ifstream in(path, std::ios::binary);
        if (!in) {
            throw std::runtime_error("cannot read " + path);
        }
        std::ostringstream ss;
        ss << in.rdbuf();
        std::string text = ss.str();
        toml::table t = toml::parse(text, path);
        struct Edit {
            std::size_t from, to;
            std::string with;
        };
        std::vector<Edit> edits;
        std::string appended;
        for (const Key& k : keys_) {
            if (k.scene != scene || !unsaved_.contains(k.key)) {
                continue;
            }
            const std::string value = toml_text(value_of(k));
            toml::table* table = find_table(t, k, false);
            if (table && table->contains(k.name)) {
                const toml::source_region r = table->get(k.name)->source();
                edits.push_back({offset_of(text, r.begin), offset_of(text, r.end), value});
            } else if (table) {
                const std::size_t at = after_line(text, table->source().begin);
                edits.push_back({at, at, k.name + " = " + value + "\n"});
            } else {
                std::string header;
                for (const std::string& part : k.table) {
                    header += (header.empty() ? "" : ".") + part;
                }
                appended += "\n[" + header + "]\n" + k.name + " = " + value + "\n";
            }
        }
        std::sort(edits.begin(), edits.end(), [](const Edit& a, const Edit& b) { return a.from > b.from; });
        for (const Edit& e : edits) {
            text.replace(e.from, e.to - e.from, e.with);
        }
        if (!appended.empty()) {
            text += (text.empty() || text.back() == '\n' ? "" : "\n") + appended;
        }
        toml::table check = toml::parse(text, path);
        for (const Key& k : keys_) {
            if (k.scene != scene || !unsaved_.contains(k.key)) {
                continue;
            }
            toml::table* table = find_table(check, k, false);
            if (!table || !table->contains(k.name) || json_of(*table->get(k.name)) != value_of(k)) {
                throw std::runtime_error(path + ": " + k.key +
                                         " could not be written in place (a dotted key or "
                                         "an inline table?): edit the file by hand");
            }
        }
        write_file(path, text);
    };
    bool config = false;
    bool scene = false;
    for (const Key& k : keys_) {
        config = config || (!k.scene && unsaved_.contains(k.key));
        scene = scene || (k.scene && unsaved_.contains(k.key));
    }
    nlohmann::ordered_json written = nlohmann::ordered_json::array();
    try {
        if (config) {
            save_into(config_file_, false);
            written.push_back(config_file_);
        }
        if (scene) {
            save_into(render_.scene.file, true);
            written.push_back(render_.scene.file);
        }
    } catch (const toml::parse_error& e) {
        return {500, error("cannot save: " + std::string(e.source().path ? *e.source().path : "") + ": " +
                           std::string(e.description()))};
    } catch (const std::exception& e) {
        return {500, error(std::string("cannot save: ") + e.what())};
    }
    nlohmann::ordered_json saved = nlohmann::ordered_json::array();
    for (const std::string& k : unsaved_) {
        saved.push_back(k);
    }
    unsaved_.clear();
    ++saves_;
    log::notice("control: saved " + saved.dump() + " to " + written.dump());
    return {200, {{"saved", saved}, {"files", written}}};
}

LiveControl::View LiveControl::view() const {
    const std::lock_guard lock(mutex_);
    View v;
    for (const Key& k : keys_) {
        v.values.emplace_back(k.key, value_of(k));
        if (unsaved_.contains(k.key)) {
            v.unsaved.push_back(k.key);
        }
    }
    v.sequence = accepted_;
    v.applied = mailbox_.applied();
    v.accepted = accepted_;
    v.rejected = rejected_;
    v.saves = saves_;
    v.can_save = !config_file_.empty();
    return v;
}

}  // namespace vset::daemon
