#include "sim/camera_script.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <string>

#include "config/reader.hpp"

namespace vset::sim {

namespace {

// The interpolated channels, so the spline code runs over them uniformly.
constexpr std::array<double Keyframe::*, 8> kChannels = {&Keyframe::pan_deg,  &Keyframe::tilt_deg, &Keyframe::roll_deg,
                                                         &Keyframe::x_m,      &Keyframe::y_m,      &Keyframe::z_m,
                                                         &Keyframe::hfov_deg, &Keyframe::focus_m};

bool same_values(const Keyframe& a, const Keyframe& b) {
    return std::all_of(kChannels.begin(), kChannels.end(), [&](auto c) { return a.*c == b.*c; });
}

// Fritsch-Carlson (as in PCHIP) tangent from the slopes of the intervals on either side:
// zero at a local extreme or plateau, otherwise a weighted harmonic mean, which keeps every
// segment monotone and so never overshoots the keys.
double monotone_tangent(double d_prev, double h_prev, double d_next, double h_next) {
    if (d_prev * d_next <= 0.0) {
        return 0.0;
    }
    const double w1 = 2.0 * h_next + h_prev;
    const double w2 = h_next + 2.0 * h_prev;
    return (w1 + w2) / (w1 / d_prev + w2 / d_next);
}

// Hermite basis weights of (start value, start tangent * h, end value, end tangent * h) at s in
// [0, 1], or their derivatives in s. Cubic (C1), or quintic with zero second derivatives at both
// ends (C2).
struct HermiteWeights {
    double p0, v0, p1, v1;
};

HermiteWeights hermite(double s, CameraScript::Continuity continuity, bool derivative) {
    const double s2 = s * s;
    const double s3 = s2 * s;
    if (continuity == CameraScript::Continuity::c1) {
        if (derivative) {
            return {6.0 * s2 - 6.0 * s, 3.0 * s2 - 4.0 * s + 1.0, -6.0 * s2 + 6.0 * s, 3.0 * s2 - 2.0 * s};
        }
        return {2.0 * s3 - 3.0 * s2 + 1.0, s3 - 2.0 * s2 + s, -2.0 * s3 + 3.0 * s2, s3 - s2};
    }
    const double s4 = s3 * s;
    const double s5 = s4 * s;
    if (derivative) {
        const double d = -30.0 * s2 + 60.0 * s3 - 30.0 * s4;
        return {d, 1.0 - 18.0 * s2 + 32.0 * s3 - 15.0 * s4, -d, -12.0 * s2 + 28.0 * s3 - 15.0 * s4};
    }
    const double rise = 10.0 * s3 - 15.0 * s4 + 6.0 * s5;
    return {1.0 - rise, s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5, rise, -4.0 * s3 + 7.0 * s4 - 3.0 * s5};
}

}  // namespace

CameraScript::CameraScript(std::vector<Keyframe> keys, double period_s, std::int64_t epoch_ns, Continuity continuity)
    : epoch_ns_(epoch_ns), continuity_(continuity) {
    if (keys.empty()) {
        throw std::invalid_argument("a camera move needs at least one key");
    }
    if (!(std::isfinite(period_s) && period_s > 0.0)) {
        throw std::invalid_argument("a camera move needs a positive period");
    }
    if (keys.front().t_s != 0.0) {
        throw std::invalid_argument("the first key of a camera move must be at t = 0");
    }
    for (std::size_t i = 1; i < keys.size(); ++i) {
        if (!(keys[i].t_s > keys[i - 1].t_s)) {
            throw std::invalid_argument("key times must increase strictly (key " + std::to_string(i) + ")");
        }
    }
    for (const auto& k : keys) {
        for (auto c : kChannels) {
            if (!std::isfinite(k.*c)) {
                throw std::invalid_argument("key values must be finite");
            }
        }
        if (!(k.hfov_deg > 0.0 && k.hfov_deg < 180.0)) {
            throw std::invalid_argument("key hfov must be between 0 and 180 degrees");
        }
    }
    const double last_t = keys.back().t_s;
    if (last_t > period_s) {
        throw std::invalid_argument("the last key lies after the end of the period");
    }
    if (last_t == period_s) {
        if (keys.size() < 2 || !same_values(keys.back(), keys.front())) {
            throw std::invalid_argument("a key at the end of the period must repeat the first key, so the loop closes");
        }
    } else {
        // Close the loop: the first key recurs at the end of the period.
        Keyframe closing = keys.front();
        closing.t_s = period_s;
        keys.push_back(closing);
    }
    keys_ = std::move(keys);
    period_ns_ = std::llround(period_s * 1e9);

    // Tangents of the periodic spline: the interval before key 0 is the last one of the loop.
    const std::size_t n = keys_.size() - 1;  // distinct keys; keys_[n] is keys_[0] one period later
    tangents_.assign(keys_.size(), Keyframe{});
    for (std::size_t i = 0; i < n; ++i) {
        const std::size_t prev = i == 0 ? n - 1 : i - 1;
        const double h_prev = i == 0 ? period_s - keys_[n - 1].t_s : keys_[i].t_s - keys_[prev].t_s;
        const double h_next = keys_[i + 1].t_s - keys_[i].t_s;
        for (auto c : kChannels) {
            if (n == 1) {
                tangents_[i].*c = 0.0;  // a single key: a still camera
                continue;
            }
            const double v_prev = i == 0 ? keys_[n - 1].*c : keys_[prev].*c;
            const double d_prev = (keys_[i].*c - v_prev) / h_prev;
            const double d_next = (keys_[i + 1].*c - keys_[i].*c) / h_next;
            tangents_[i].*c = monotone_tangent(d_prev, h_prev, d_next, h_next);
        }
    }
    tangents_[n] = tangents_[0];
}

CameraScript CameraScript::default_move(std::int64_t epoch_ns) {
    // t, pan, tilt, roll, x, y, z, hfov, focus. The talent stands 3.5 m ahead of the start
    // position. Peak pan speed is about 14 deg/s (the 46 deg sweep from 3.5 s to 8.5 s).
    std::vector<Keyframe> keys = {
        {0.0, 0.0, -5.0, 0.0, 0.00, 0.00, 1.50, 40.0, 3.5},
        {3.5, 24.0, -3.0, 0.0, 0.10, 0.00, 1.50, 38.0, 3.5},
        {8.5, -22.0, -7.0, 0.8, 0.20, 0.20, 1.45, 32.0, 3.3},
        {12.5, -2.0, 1.0, 0.0, 0.10, 0.50, 1.45, 20.0, 3.0},  // head and shoulders
        {15.0, 2.0, -1.0, 0.0, 0.05, 0.30, 1.50, 24.0, 3.2},
    };
    return CameraScript(std::move(keys), 18.0, epoch_ns);
}

double CameraScript::script_time(MonoInstant t) const {
    std::int64_t phase = (t.ns - epoch_ns_) % period_ns_;
    if (phase < 0) {
        phase += period_ns_;
    }
    // Division by 1e9 (exact in double) rounds correctly, so a key at 3.5 s is hit exactly.
    return static_cast<double>(phase) / 1e9;
}

std::size_t CameraScript::segment(double script_t) const {
    // The segment [keys_[i], keys_[i + 1]) holding script_t; the end of the period maps to the last.
    const auto it =
        std::upper_bound(keys_.begin(), keys_.end(), script_t, [](double t, const Keyframe& k) { return t < k.t_s; });
    const std::size_t i = it == keys_.begin() ? 0 : static_cast<std::size_t>(it - keys_.begin()) - 1;
    return std::min(i, keys_.size() - 2);  // keys_ always holds the closing key, so size >= 2
}

Keyframe CameraScript::sample(double script_t) const {
    script_t = std::clamp(script_t, 0.0, keys_.back().t_s);
    const std::size_t i = segment(script_t);
    const Keyframe& a = keys_[i];
    const Keyframe& b = keys_[i + 1];
    const double h = b.t_s - a.t_s;
    const HermiteWeights w = hermite((script_t - a.t_s) / h, continuity_, false);
    Keyframe out;
    out.t_s = script_t;
    for (auto c : kChannels) {
        out.*c = w.p0 * (a.*c) + w.v0 * h * tangents_[i].*c + w.p1 * (b.*c) + w.v1 * h * tangents_[i + 1].*c;
    }
    return out;
}

KeyframeRate CameraScript::rate(double script_t) const {
    script_t = std::clamp(script_t, 0.0, keys_.back().t_s);
    const std::size_t i = segment(script_t);
    const Keyframe& a = keys_[i];
    const Keyframe& b = keys_[i + 1];
    const double h = b.t_s - a.t_s;
    const HermiteWeights w = hermite((script_t - a.t_s) / h, continuity_, true);
    KeyframeRate out;
    out.t_s = 0.0;
    for (auto c : kChannels) {
        out.*c = (w.p0 * (a.*c) + w.p1 * (b.*c)) / h + w.v0 * tangents_[i].*c + w.v1 * tangents_[i + 1].*c;
    }
    return out;
}

tracking::CameraState CameraScript::state_of(const Keyframe& k) {
    tracking::CameraState s;
    s.pose.position = glm::dvec3(k.x_m, k.y_m, k.z_m);
    s.pose.orientation = tracking::orientation_from_ptr(
        {tracking::deg_to_rad(k.pan_deg), tracking::deg_to_rad(k.tilt_deg), tracking::deg_to_rad(k.roll_deg)});
    s.hfov = tracking::deg_to_rad(k.hfov_deg);
    s.focus_m = k.focus_m;
    return s;
}

tracking::CameraState CameraScript::at(MonoInstant t) const {
    return state_of(sample_at(t));
}

double CameraScript::angular_speed(MonoInstant t) const {
    constexpr std::int64_t half_ns = 500'000;
    const glm::dquat a = at(MonoInstant{t.ns - half_ns}).pose.orientation;
    const glm::dquat b = at(MonoInstant{t.ns + half_ns}).pose.orientation;
    const double w = std::min(1.0, std::abs(glm::dot(a, b)));
    return 2.0 * std::acos(w) / (2.0 * static_cast<double>(half_ns) * 1e-9);
}

CameraScript camera_script_from(config::Table& move) {
    const bool has_period = move.has("period_s");
    const double period = move.number("period_s", 0.0, 0.1, 86400.0);
    const std::int64_t epoch = move.integer("epoch_ns", 0, INT64_MIN, INT64_MAX);
    std::vector<config::Table> tables = move.tables("key");
    if (tables.empty()) {
        move.finish();
        CameraScript builtin = CameraScript::default_move(epoch);
        if (!has_period) {
            return builtin;
        }
        // A period without keys slows down or speeds up the built-in move.
        std::vector<Keyframe> keys = builtin.keys();
        const double scale = period / builtin.period_s();
        for (auto& k : keys) {
            k.t_s *= scale;
        }
        keys.back().t_s = period;  // exact, so the closing key is recognised as such
        return CameraScript(std::move(keys), period, epoch);
    }

    std::vector<Keyframe> keys;
    for (std::size_t i = 0; i < tables.size(); ++i) {
        config::Table& t = tables[i];
        Keyframe k;
        k.t_s = t.require_number("t_s", 0.0, 86400.0);
        k.pan_deg = t.require_number("pan_deg", -180.0, 180.0);
        k.tilt_deg = t.require_number("tilt_deg", -90.0, 90.0);
        k.roll_deg = t.number("roll_deg", 0.0, -180.0, 180.0);
        k.x_m = t.require_number("x_m", -100.0, 100.0);
        k.y_m = t.require_number("y_m", -100.0, 100.0);
        k.z_m = t.require_number("z_m", -100.0, 100.0);
        k.hfov_deg = t.require_number("hfov_deg", 0.1, 170.0);
        k.focus_m = t.number("focus_m", 3.5, 0.0, 10000.0);
        t.finish();
        if (i == 0 && k.t_s != 0.0) {
            t.fail("t_s", "the first key must be at t_s = 0");
        }
        if (i > 0 && !(k.t_s > keys.back().t_s)) {
            t.fail("t_s", "key times must increase strictly; this key is not after the one before it");
        }
        keys.push_back(k);
    }
    const double last_t = keys.back().t_s;
    const double p = has_period ? period : last_t;
    if (!has_period && last_t <= 0.0) {
        move.fail("key", "a move with a single key needs period_s");
    }
    if (has_period && period < last_t) {
        move.fail("period_s", "the period must not end before the last key (t_s = " + std::to_string(last_t) + ")");
    }
    if (last_t == p && !(keys.size() >= 2 && same_values(keys.back(), keys.front()))) {
        tables.back().fail("", "a key at the end of the period must repeat the first key's values, so the loop closes");
    }
    move.finish();
    return CameraScript(std::move(keys), p, epoch);
}

}  // namespace vset::sim
