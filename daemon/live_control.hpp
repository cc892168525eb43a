// Live adjustments of the running daemon through the control interface (daemon/control_server.hpp):
// the keyer's parameters, each source's latency and the scene's effect quality, changed while the
// field loop runs and written back to the config (and scene) file only on request.
//
// The keys are the config's own, with their table's path: "render.keyer.gain",
// "source.<name>.latency_ms", "scene.shadow.levels" (a key of the scene file). A change is
// validated by the reader that validates the key at start (keyer_settings_from,
// drivers::source_timing_from, shadow_settings_from, ...), run on a copy of the key's table with
// the new value in it, so the same rules (ranges, types, rules between keys such as white_clip -
// black_clip >= 0.05) hold and the message is the config's. Nothing here names a path or a device:
// only values of the keys listed are accepted, and "save" writes the files the daemon was started
// from, never another.
//
// Hand-over to the field loop: LiveControl (HTTP threads) builds the complete LiveSettings the
// loop needs (the keyer, every source's latency, the quality ladder rebuilt for the new scene
// knobs) and posts it to a LiveMailbox; the loop polls the mailbox once per field with one atomic
// load and takes a waiting change with try_lock, swapping it in (no allocation, never a wait).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/time.hpp"
#include "render/governor.hpp"
#include "render/keyer.hpp"
#include "render/settings.hpp"

namespace vset::daemon {

struct Studio;

// What the field loop applies.
struct LiveSettings {
    render::KeyerSettings keyer;
    std::vector<Duration> latency;             // per source, in config order: its latency_ms now
    std::vector<render::QualityLevel> ladder;  // the field budget's ladder for the scene's knobs now
    std::uint64_t sequence = 0;                // LiveControl's count of accepted changes
    bool keyer_changed = false;
    bool quality_changed = false;
};

class LiveMailbox {
public:
    // Control side (may wait for the lock): the newest settings; a change the loop has not taken
    // yet is replaced, its flags kept.
    void post(const LiveSettings& s);
    // Field loop, once per field: when a change waits and the lock is free, swaps it into `into`
    // and returns true (then `into`'s flags say what changed). No allocation, no wait.
    bool take(LiveSettings& into);
    // Field loop: the sequence it has applied; any thread reads it.
    void applied(std::uint64_t sequence) { applied_.store(sequence, std::memory_order_release); }
    std::uint64_t applied() const { return applied_.load(std::memory_order_acquire); }

private:
    std::atomic<bool> pending_{false};
    std::atomic<std::uint64_t> applied_{0};
    std::mutex mutex_;
    LiveSettings box_;
};

// The answer to one request: an HTTP status and a JSON body ({"error": ...} when not 2xx).
struct LiveResult {
    int status = 200;
    nlohmann::ordered_json body;
};

class LiveControl {
public:
    // `config_text`: the config as the daemon read it; `config_file`: its file ("": built in, which
    // refuses save). The scene file, if any, is re-read from studio.render.scene.file. `studio`
    // gives the running settings (copied) and must outlive this; `mailbox` too.
    LiveControl(const Studio& studio, std::string config_text, std::string config_file, LiveMailbox& mailbox);
    ~LiveControl();
    LiveControl(const LiveControl&) = delete;
    LiveControl& operator=(const LiveControl&) = delete;

    // Every key with its value now, whether it differs from the files, and what the loop applied.
    LiveResult list() const;
    // 200 {"key", "value"}; 404 for a key that is not adjustable live.
    LiveResult get(const std::string& key) const;
    // Validates and posts; 200 {"key", "value", "sequence"}; 400 {"error": "<key>: expected ..."}
    // leaving everything unchanged; 404 for an unknown key.
    LiveResult set(const std::string& key, const nlohmann::json& value);
    // Writes the changed keys into the config (and scene) file: each value replaced where toml++
    // located it, a key the file lacks added under its table's header (or in a new table at the
    // end); every other byte, comments included, stays; the result is parsed again and must read
    // back every value before it replaces the file (atomically, same mode). 200 {"saved": [keys],
    // "files": [...]}; 409 when the daemon runs on its built-in config; 500 naming the file when
    // it cannot be read, edited or written (nothing is written then).
    LiveResult save();

    // For the status: every key and its value now, in listing order; the changes not saved.
    struct View {
        std::vector<std::pair<std::string, nlohmann::json>> values;
        std::vector<std::string> unsaved;
        std::uint64_t sequence = 0, applied = 0, accepted = 0, rejected = 0, saves = 0;
        bool can_save = false;
    };
    View view() const;
    // After a live reload (daemon/reload.hpp): the reloaded file's values become the ones in force
    // and the documents set() and save() start from; `latency`: per source, the latency_ms in
    // force. Unsaved changes are dropped (the journal names them) and the loop is sent the
    // file's keyer, latencies and ladder, so what runs, what get() shows and what save() writes
    // agree. Any thread (the reloader's).
    void rebase(const render::RenderSettings& render, const std::string& config_text,
                const std::optional<std::string>& scene_text, const std::vector<Duration>& latency);
    // The settings the loop starts with (the config's), sequence 0.
    const LiveSettings& initial() const { return initial_; }

    struct Key;  // one adjustable key (live_control.cpp)

private:
    struct Docs;  // the toml++ documents, kept out of this header
    nlohmann::json value_of(const Key& k) const;
    // keys_ for the sources, render_ and docs_.
    void build_keys();

    const Studio& studio_;
    std::string config_file_;
    LiveMailbox& mailbox_;
    std::unique_ptr<Docs> docs_;
    std::vector<Key> keys_;
    mutable std::mutex mutex_;  // everything below, and docs_
    render::RenderSettings render_;
    LiveSettings live_;
    LiveSettings initial_;
    std::set<std::string> unsaved_;
    std::uint64_t accepted_ = 0, rejected_ = 0, saves_ = 0;
};

}  // namespace vset::daemon
