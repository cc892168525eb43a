#include "daemon/latency_monitor.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "core/log.hpp"

namespace vset::daemon {

namespace {

std::string ms3(Duration d) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%+.3f", d.ms());
    return buf;
}

}  // namespace

LatencyMonitor::LatencyMonitor(const LatencySettings& settings, std::vector<std::string> names,
                               std::vector<Duration> configured, std::size_t reference,
                               const std::vector<bool>& measured)
    : settings_(settings),
      names_(std::move(names)),
      reference_(reference),
      corrections_(new std::atomic<std::int64_t>[names_.size()]) {
    tracking::LatencyEstimatorSettings es;
    es.window = Duration::from_seconds(settings_.window_s);
    es.max_lag = Duration::from_ms(settings_.max_lag_ms);
    for (std::size_t i = 0; i < names_.size(); ++i) {
        corrections_[i].store(0);
        const bool estimated = i != reference_ && i < measured.size() && measured[i];
        estimators_.push_back(estimated ? std::make_unique<tracking::LatencyEstimator>(es) : nullptr);
        if (estimated) {
            LatencyReport r;
            r.source = names_[i];
            r.configured = i < configured.size() ? configured[i] : Duration{0};
            reports_.push_back(r);
        }
    }
}

LatencyMonitor::~LatencyMonitor() {
    stop();
}

void LatencyMonitor::feed(std::size_t source, const tracking::TrackingSample& s) {
    if (s.lost || source >= estimators_.size()) {
        return;
    }
    if (source == reference_) {
        for (auto& e : estimators_) {
            if (e) {
                e->add_reference(s.t, s.pose.orientation);
            }
        }
    } else if (estimators_[source]) {
        estimators_[source]->add_source(s.t, s.pose.orientation);
    }
}

void LatencyMonitor::estimate_all() {
    std::size_t k = 0;
    for (std::size_t i = 0; i < estimators_.size(); ++i) {
        if (!estimators_[i]) {
            continue;
        }
        const char* why = nullptr;
        const std::optional<tracking::LatencyEstimate> est = estimators_[i]->estimate(&why);
        std::lock_guard lock(mutex_);
        LatencyReport& r = reports_[k++];
        const bool had = r.has_estimate;
        r.has_estimate = est.has_value();
        r.why_not = est ? "" : (why ? why : "no estimate");
        if (!est) {
            continue;
        }
        // Logged when it first appears or moves by more than its uncertainty (not every pass).
        const bool moved = !had || std::abs((est->latency - r.estimate.latency).ns) > std::max(est->sigma.ns, 10'000L);
        r.estimate = *est;
        const Duration total = r.configured + r.applied + est->latency;
        if (moved) {
            log::info("latency: source \"" + r.source + "\" is " + ms3(est->latency) + " ms off its stamps (+- " +
                      ms3(est->sigma).substr(1) + " ms, correlation " + std::to_string(est->correlation).substr(0, 5) +
                      "): its latency is " + ms3(total) + " ms against \"" + names_[reference_] + "\"");
        }
        // Applied when sure (sigma under the bound) and worth it: clearly more than its own
        // uncertainty, and more than 20 us (a tenth of the accuracy goal), so a settled source is
        // not re-stamped every pass.
        if (settings_.apply && est->sigma < Duration::from_ms(settings_.apply_below_ms) &&
            std::abs(est->latency.ns) > std::max<std::int64_t>(2 * est->sigma.ns, 20'000)) {
            r.applied = r.applied + est->latency;
            corrections_[i].store(r.applied.ns, std::memory_order_relaxed);
            estimators_[i]->clear();  // its stamps change meaning from now on
            r.has_estimate = false;
            r.why_not = "estimate applied; measuring again";
            log::notice("latency: source \"" + r.source + "\": applied the estimate, latency now " +
                        ms3(r.configured + r.applied) + " ms");
        }
    }
}

std::vector<LatencyReport> LatencyMonitor::reports() const {
    std::lock_guard lock(mutex_);
    return reports_;
}

void LatencyMonitor::start() {
    if (thread_.joinable() || reports_.empty()) {
        return;
    }
    stop_ = false;
    thread_ = std::thread([this] { run(); });
}

void LatencyMonitor::stop() {
    {
        std::lock_guard lock(wake_mutex_);
        stop_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) {
        thread_.join();
    }
}

void LatencyMonitor::run() {
    const auto every = std::chrono::duration<double>(settings_.interval_s);
    std::unique_lock lock(wake_mutex_);
    while (!wake_.wait_for(lock, every, [this] { return stop_; })) {
        lock.unlock();
        estimate_all();
        lock.lock();
    }
}

}  // namespace vset::daemon
