#include "core/genlock.hpp"

#include <fcntl.h>
#include <sys/timex.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <stdexcept>

namespace vset {

namespace {

constexpr double kDamping = 0.70710678118654752;  // critically damped enough, the usual choice
constexpr double kResidualAlpha = 1.0 / 64.0;     // mean stamp residual over about a second
constexpr std::int64_t kRebase = 1'000'000'000;   // keep the double parts of the models small
// The video PLL's acquisition weighs stamps as if jittered by 0.5 ms RMS against a nominal period
// known to 300 ppm; only the speed of acquisition depends on these, not the locked loop.
constexpr double kJitterVariance = 0.5e6 * 0.5e6;
constexpr double kPeriodPriorPpm = 300.0;

// Exact nominal period in ns (double) and its rounded value.
double period_of(Rational rate) {
    return 1e9 * static_cast<double>(rate.den) / static_cast<double>(rate.num);
}

// Proportional and integral gains of a second-order loop updated once per field.
void loop_gains(double bandwidth_hz, Rational field_rate, double& kp, double& ki) {
    const double rate = field_rate.value();
    const double bw = std::clamp(bandwidth_hz, 1e-4, rate / 20.0);  // keep wn * T small: the loop stays stable
    const double wn = 2.0 * bw / (kDamping + 1.0 / (4.0 * kDamping));
    const double x = wn / rate;
    kp = 2.0 * kDamping * x;
    ki = x * x;
}

// a - b, saturated to the int64 range (absurd stamps must not overflow).
std::int64_t saturating_diff(std::int64_t a, std::int64_t b) {
    const int128 d = static_cast<int128>(a) - b;
    return d > INT64_MAX ? INT64_MAX : d < INT64_MIN ? INT64_MIN : static_cast<std::int64_t>(d);
}

clockid_t phc_clock_id(int fd) {
    // FD_TO_CLOCKID from the kernel's testptp.c, in unsigned arithmetic.
    return static_cast<clockid_t>((~static_cast<unsigned>(fd) << 3) | 3u);
}

bool read_clock(clockid_t id, std::int64_t& ns) {
    timespec ts{};
    if (clock_gettime(id, &ts) != 0) {
        return false;
    }
    ns = static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
    return true;
}

}  // namespace

const char* to_string(ReferenceKind k) {
    switch (k) {
        case ReferenceKind::free_run:
            return "free-run";
        case ReferenceKind::video:
            return "video";
        case ReferenceKind::ptp:
            return "ptp";
    }
    return "?";
}

const char* to_string(GenlockState s) {
    switch (s) {
        case GenlockState::free_run:
            return "free run";
        case GenlockState::acquiring:
            return "acquiring";
        case GenlockState::locked:
            return "locked";
        case GenlockState::holdover:
            return "holdover";
    }
    return "?";
}

FieldGrid field_grid(const VideoFormat& format, int video_delay_fields) {
    return FieldGrid{format.field_rate(), format.fields_per_frame(), video_delay_fields};
}

std::string describe(const GenlockStatus& s) {
    char lock[32] = "never";
    if (s.lock_time.ns >= 0) {
        std::snprintf(lock, sizeof lock, "%.2f s", s.lock_time.seconds());
    }
    char buf[512];
    std::snprintf(buf, sizeof buf,
                  "genlock %s: %s, phase %+.3f ms, %+.2f ppm%s, lock time %s, losses %llu, outliers %llu, steps %llu, "
                  "renumbered %llu, re-aligned %llu%s%s",
                  to_string(s.kind), to_string(s.state), s.phase_error.ms(), s.frequency_offset_ppm,
                  s.slewing ? " (slewing)" : "", lock, static_cast<unsigned long long>(s.losses),
                  static_cast<unsigned long long>(s.outliers), static_cast<unsigned long long>(s.phase_steps),
                  static_cast<unsigned long long>(s.reacquisitions), static_cast<unsigned long long>(s.realignments),
                  s.event[0] ? "; last: " : "", s.event.data());
    return buf;
}

// ---------------------------------------------------------------------------------------------
// The schedule

FieldReference::FieldReference(const FieldGrid& grid, const FieldReferenceSettings& settings, ReferenceKind kind)
    : grid_(grid),
      settings_(settings),
      period_ns_(period_of(grid.field_rate)),
      period_round_(TickClock(grid.field_rate).nominal_period().ns),
      // At least the exact period's floor and ceiling, so a free-running schedule is never clamped.
      min_step_(std::min(static_cast<std::int64_t>(std::ceil(period_ns_ * (1.0 - settings.max_slew_ppm * 1e-6))),
                         static_cast<std::int64_t>(std::floor(period_ns_)))),
      max_step_(std::max(static_cast<std::int64_t>(std::floor(period_ns_ * (1.0 + settings.max_slew_ppm * 1e-6))),
                         static_cast<std::int64_t>(std::ceil(period_ns_)))),
      realign_ns_(settings.realign_above_fields * period_ns_) {
    if (grid.field_rate.num <= 0 || grid.field_rate.den <= 0 ||
        (grid.fields_per_frame != 1 && grid.fields_per_frame != 2)) {
        throw std::invalid_argument("field reference: bad field grid");
    }
    status_.kind = kind;
}

FieldReference::~FieldReference() = default;

void FieldReference::observe(std::int64_t, MonoInstant) {}

GenlockStatus FieldReference::status() const {
    return status_;
}

void FieldReference::event(const char* format, ...) {
    va_list args;
    va_start(args, format);
    std::vsnprintf(status_.event.data(), status_.event.size(), format, args);
    va_end(args);
    ++status_.events;
}

void FieldReference::begin_acquisition(MonoInstant at) {
    status_.state = GenlockState::acquiring;
    acquire_start_ = at;
    in_lock_run_ = 0;
    out_of_lock_run_ = 0;
}

void FieldReference::enter_holdover() {
    status_.state = GenlockState::holdover;
    ++status_.losses;
    in_lock_run_ = 0;
    out_of_lock_run_ = 0;
}

std::int64_t FieldReference::first_frame_start_at_or_after(std::int64_t t) const {
    std::int64_t j = reference_index_near(MonoInstant{t}) - 2;
    for (int i = 0; i < 64 && reference_ns(j) >= t; ++i) {
        j -= 4;
    }
    // The estimate is within a few fields; the bound only guards against a broken model.
    for (int i = 0; i < 1024 && (reference_ns(j) < t || !frame_start(j)); ++i) {
        ++j;
    }
    return j;
}

ScheduledField FieldReference::emit(std::int64_t index, std::int64_t instant, bool slewing) {
    last_ = Emitted{index, instant};
    have_last_ = true;
    status_.schedule_error = Duration{saturating_diff(instant, reference_ns(index))};
    status_.phase_error = Duration{status_.schedule_error.ns - std::llround(residual_ns())};
    status_.slewing = slewing;
    status_.frequency_offset_ppm = frequency_offset_ppm();
    update_lock();
    return ScheduledField{index, MonoInstant{instant}};
}

void FieldReference::update_lock() {
    const double error = std::fabs(static_cast<double>(status_.phase_error.ns));
    const double threshold = settings_.lock_threshold_us * 1e3;
    const int fields = std::max(1, settings_.lock_fields);
    if (status_.state == GenlockState::acquiring) {
        in_lock_run_ = error <= threshold ? in_lock_run_ + 1 : 0;
        if (in_lock_run_ >= fields) {
            status_.state = GenlockState::locked;
            status_.lock_time = MonoInstant{last_.instant} - acquire_start_;
            out_of_lock_run_ = 0;
            event("locked after %.2f s, phase %+.3f ms, %+.2f ppm", status_.lock_time.seconds(),
                  status_.phase_error.ms(), status_.frequency_offset_ppm);
        }
    } else if (status_.state == GenlockState::locked) {
        out_of_lock_run_ = error > 2.0 * threshold ? out_of_lock_run_ + 1 : 0;
        if (out_of_lock_run_ >= fields) {
            ++status_.unlocks;
            begin_acquisition(MonoInstant{last_.instant});
            event("lost lock: phase error %+.3f ms for %d fields", status_.phase_error.ms(), fields);
        }
    }
}

ScheduledField FieldReference::first(MonoInstant now) {
    update_reference();
    const std::int64_t j = first_frame_start_at_or_after(now.ns + period_round_);
    return emit(j, reference_ns(j), false);
}

ScheduledField FieldReference::next() {
    if (!have_last_) {
        return first(now_monotonic());
    }
    update_reference();
    const std::int64_t k = last_.index;
    const std::int64_t e = last_.instant;
    const std::int64_t error = saturating_diff(e, reference_ns(k));
    if (std::fabs(static_cast<double>(error)) > realign_ns_ && frame_start(k + 1)) {
        // The first frame start at least half a period on: a stamp's jitter must not cost a frame.
        // Less than a period on, it waits for the slew bound and the rest is slewed out.
        const std::int64_t j = first_frame_start_at_or_after(e + period_round_ / 2);
        ++status_.realignments;
        event("re-aligned at a frame boundary: field %lld -> %lld (the schedule was %+.3f ms off)",
              static_cast<long long>(k), static_cast<long long>(j), static_cast<double>(error) * 1e-6);
        const std::int64_t at = std::max(reference_ns(j), e + min_step_);
        return emit(j, at, at != reference_ns(j));
    }
    const std::int64_t wanted = saturating_diff(reference_ns(k + 1), e);
    const std::int64_t step = std::clamp(wanted, min_step_, max_step_);
    return emit(k + 1, e + step, step != wanted);
}

ScheduledField FieldReference::skip_ahead(MonoInstant now) {
    if (!have_last_) {
        return first(now);
    }
    const std::int64_t k = last_.index;
    const std::int64_t error = saturating_diff(last_.instant, reference_ns(k));
    std::int64_t j = std::max(k + 1, reference_index_near(MonoInstant{saturating_diff(now.ns, error)}) - 2);
    for (int i = 0; i < 1024 && (!frame_start(j) || reference_ns(j) + error < now.ns); ++i) {
        ++j;
    }
    return emit(j, reference_ns(j) + error, status_.slewing);
}

MonoInstant FieldReference::deadline() const {
    const std::int64_t step =
        std::clamp(saturating_diff(reference_ns(last_.index + 1), last_.instant), min_step_, max_step_);
    return MonoInstant{last_.instant + step};
}

// ---------------------------------------------------------------------------------------------
// Free run

FreeRunReference::FreeRunReference(const FieldGrid& grid, const FieldReferenceSettings& settings)
    : FieldReference(grid, settings, ReferenceKind::free_run), clock_(grid.field_rate) {}

// ---------------------------------------------------------------------------------------------
// Video lock

VideoLockedReference::VideoLockedReference(const FieldGrid& grid, const FieldReferenceSettings& settings)
    : FieldReference(grid, settings, ReferenceKind::video), free_run_(grid.field_rate), period_(period_ns_) {
    loop_gains(settings.pll_bandwidth_hz, grid.field_rate, kp_, ki_);
}

double VideoLockedReference::model_error(std::int64_t n, MonoInstant capture) const {
    const double predicted = frac_ + static_cast<double>(static_cast<int128>(n) - anchor_) * period_;
    return static_cast<double>(static_cast<int128>(capture.ns) - base_) - predicted;
}

void VideoLockedReference::restart_model(std::int64_t n, MonoInstant capture) {
    anchor_ = n;
    base_ = capture.ns;
    frac_ = 0.0;
    residual_ema_ = 0.0;
    var_phase_ = kJitterVariance;
    cov_ = 0.0;
    if (!acquired_) {
        var_period_ = std::pow(period_ns_ * kPeriodPriorPpm * 1e-6, 2.0);
    }
    acquired_ = true;
    fields_without_ = 0;
    candidate_run_ = 0;
    last_observed_ = n;
    begin_acquisition(capture);
}

std::int64_t VideoLockedReference::reference_ns(std::int64_t n) const {
    if (!acquired_) {
        return free_run_.instant_ns(n);
    }
    return base_ + std::llround(frac_ + static_cast<double>(static_cast<int128>(n) - anchor_) * period_);
}

std::int64_t VideoLockedReference::reference_index_near(MonoInstant t) const {
    if (!acquired_) {
        return free_run_.last_tick_at_or_before(t.ns);
    }
    const double fields = (static_cast<double>(static_cast<int128>(t.ns) - base_) - frac_) / period_;
    return anchor_ + static_cast<std::int64_t>(std::floor(std::clamp(fields, -4e18, 4e18)));
}

double VideoLockedReference::frequency_offset_ppm() const {
    return (period_ns_ / period_ - 1.0) * 1e6;
}

void VideoLockedReference::update_reference() {
    if (!acquired_ || status_.state == GenlockState::holdover) {
        return;
    }
    if (++fields_without_ >= settings_.holdover_after_fields) {
        enter_holdover();
        event("holdover: no usable video stamp for %d fields; frequency held at %+.2f ppm", fields_without_,
              frequency_offset_ppm());
    }
}

void VideoLockedReference::observe(std::int64_t n, MonoInstant capture) {
    if (!acquired_) {
        restart_model(n, capture);
        ++status_.observations;
        event("acquiring: first video stamp, field %lld", static_cast<long long>(n));
        return;
    }
    if (n == last_observed_ || (n == candidate_index_ && candidate_run_ > 0)) {
        ++status_.duplicates;
        return;
    }
    const double error = model_error(n, capture);
    const double outlier = settings_.outlier_fields * period_ns_;
    if (!(std::fabs(error) <= outlier)) {
        ++status_.outliers;
        // A run of outliers that agree with each other is the reference itself, moved.
        const double from_candidate = static_cast<double>(static_cast<int128>(capture.ns) - candidate_capture_) -
                                      static_cast<double>(static_cast<int128>(n) - candidate_index_) * period_;
        candidate_run_ = (candidate_run_ > 0 && std::fabs(from_candidate) <= outlier) ? candidate_run_ + 1 : 1;
        candidate_index_ = n;
        candidate_capture_ = capture.ns;
        if (candidate_run_ >= std::max(1, settings_.confirm_fields)) {
            const bool renumbered = std::fabs(error) > grid_.fields_per_frame * period_ns_;
            const bool was_holdover = status_.state == GenlockState::holdover;
            renumbered ? ++status_.reacquisitions : ++status_.phase_steps;
            restart_model(n, capture);
            event("%s: stamps moved by %+.3f ms (%s); re-acquired at field %lld",
                  renumbered ? "new field numbering" : "phase step", error * 1e-6,
                  was_holdover ? "after holdover" : "while tracking", static_cast<long long>(n));
        }
        return;
    }
    candidate_run_ = 0;
    const bool regained = status_.state == GenlockState::holdover;
    if (regained) {
        // The held phase is only a guess by now: let the fit weigh the new stamps as it did at the start.
        var_phase_ = std::max(var_phase_, error * error + kJitterVariance);
        cov_ = 0.0;
    }
    // Least squares (a Kalman filter without process noise, from the nominal-period prior) until
    // its gains fall to those of the configured loop; from then on the second-order loop: the
    // phase moves kp of the error, the period ki of it.
    const double g = static_cast<double>(static_cast<int128>(n) - anchor_);
    const double p00 = var_phase_ + 2.0 * g * cov_ + g * g * var_period_;
    const double p01 = cov_ + g * var_period_;
    const double innovation = p00 + kJitterVariance;
    const double k0 = p00 / innovation;
    const double k1 = p01 / innovation;
    var_phase_ = (1.0 - k0) * p00;
    cov_ = (1.0 - k0) * p01;
    var_period_ -= k1 * p01;
    frac_ += g * period_ + std::max(k0, kp_) * error;
    anchor_ = n;
    period_ = std::clamp(period_ + std::max(k1, ki_) * error, period_ns_ * 0.99, period_ns_ * 1.01);
    if (std::fabs(frac_) > static_cast<double>(kRebase)) {
        const double whole = std::trunc(frac_);
        base_ += static_cast<std::int64_t>(whole);
        frac_ -= whole;
    }
    residual_ema_ += kResidualAlpha * (error - residual_ema_);
    last_observed_ = n;
    ++status_.observations;
    if (regained) {
        event("video regained after %d fields, %+.3f ms from the held phase", fields_without_, error * 1e-6);
        begin_acquisition(capture);
    }
    fields_without_ = 0;
}

// ---------------------------------------------------------------------------------------------
// PTP

PtpClock::~PtpClock() = default;

SystemPtpClock::SystemPtpClock(const std::string& spec) : clock_id_(CLOCK_TAI) {
    if (spec == "tai") {
        name_ = "CLOCK_TAI";
        timex tx{};
        if (adjtimex(&tx) >= 0 && tx.tai == 0) {
            warning_ =
                "CLOCK_TAI has no TAI offset set, so it equals UTC (37 s off): run phc2sys (it sets the offset "
                "from ptp4l) or chronyd with leapsectz";
        }
    } else if (spec.rfind("/dev/", 0) == 0) {
        name_ = spec;
        fd_ = ::open(spec.c_str(), O_RDONLY | O_CLOEXEC);
        if (fd_ < 0) {
            throw std::runtime_error(spec + ": cannot open the PTP hardware clock: " + std::strerror(errno));
        }
        clock_id_ = phc_clock_id(fd_);
    } else {
        throw std::runtime_error("PTP clock \"" + spec +
                                 "\": expected \"tai\" or a PTP hardware clock device such as /dev/ptp0");
    }
    std::int64_t ns = 0;
    if (!read_clock(clock_id_, ns)) {
        const std::string why = std::strerror(errno);
        if (fd_ >= 0) {
            ::close(fd_);
            fd_ = -1;
        }
        throw std::runtime_error(name_ + ": not a readable PTP clock (clock_gettime: " + why + ")");
    }
}

SystemPtpClock::~SystemPtpClock() {
    if (fd_ >= 0) {
        ::close(fd_);
    }
}

bool SystemPtpClock::reopen() {
    std::int64_t now = 0;
    if (!read_clock(CLOCK_MONOTONIC, now) || now < next_reopen_ns_) {
        return false;
    }
    next_reopen_ns_ = now + 1'000'000'000;
    fd_ = ::open(name_.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) {
        return false;
    }
    clock_id_ = phc_clock_id(fd_);
    return true;
}

bool SystemPtpClock::read(std::int64_t& mono_before, std::int64_t& tai, std::int64_t& mono_after) {
    const bool phc = name_.rfind("/dev/", 0) == 0;
    if (phc && fd_ < 0 && !reopen()) {
        return false;
    }
    std::int64_t before = 0;
    std::int64_t reference = 0;
    std::int64_t after = 0;
    if (!read_clock(CLOCK_MONOTONIC, before) || !read_clock(clock_id_, reference) ||
        !read_clock(CLOCK_MONOTONIC, after)) {
        if (phc && fd_ >= 0) {
            // The device vanished (driver unloaded, NIC reset): try again in a second.
            ::close(fd_);
            fd_ = -1;
            read_clock(CLOCK_MONOTONIC, next_reopen_ns_);
            next_reopen_ns_ += 1'000'000'000;
        }
        return false;
    }
    mono_before = before;
    tai = reference;
    mono_after = after;
    return true;
}

PtpReference::PtpReference(const FieldGrid& grid, const FieldReferenceSettings& settings,
                           std::unique_ptr<PtpClock> clock)
    : FieldReference(grid, settings, ReferenceKind::ptp),
      clock_(std::move(clock)),
      tai_clock_(grid.field_rate),
      free_run_(grid.field_rate) {
    if (!clock_) {
        throw std::invalid_argument("PTP reference without a clock");
    }
    loop_gains(settings.ptp_bandwidth_hz, grid.field_rate, kp_, ki_);
    if (clock_->warning()[0] != '\0') {
        event("%s: %s", clock_->name(), clock_->warning());
    }
}

std::int64_t PtpReference::reference_ns(std::int64_t n) const {
    if (!have_offset_) {
        return free_run_.instant_ns(n);
    }
    // The offset is taken at the field's own instant, so a TAI/MONO rate difference is followed.
    const std::int64_t tai = tai_clock_.instant_ns(n);
    const std::int64_t mono = tai - offset_base_ - std::llround(offset_frac_);
    const double offset = offset_frac_ + drift_ * static_cast<double>(mono - at_);
    return tai - offset_base_ - std::llround(offset);
}

std::int64_t PtpReference::reference_index_near(MonoInstant t) const {
    if (!have_offset_) {
        return free_run_.last_tick_at_or_before(t.ns);
    }
    return tai_clock_.last_tick_at_or_before(t.ns + offset_ns());
}

double PtpReference::frequency_offset_ppm() const {
    return drift_ * 1e6;
}

void PtpReference::read_failed(bool wide) {
    ++failed_run_;
    if (have_offset_ && status_.state != GenlockState::holdover && failed_run_ >= settings_.holdover_after_fields) {
        enter_holdover();
        event("holdover: %s: %d reads %s; TAI rate held at %+.3f ppm", clock_->name(), failed_run_,
              wide ? "too wide" : "failed", frequency_offset_ppm());
    }
}

void PtpReference::update_reference() {
    std::int64_t before = 0;
    std::int64_t tai = 0;
    std::int64_t after = 0;
    if (!clock_->read(before, tai, after)) {
        ++status_.read_failures;
        if (!have_offset_ && status_.read_failures == 1) {
            event("no PTP time yet from %s: running free", clock_->name());
        }
        read_failed(false);
        return;
    }
    if (after < before || static_cast<double>(after - before) > settings_.ptp_read_window_us * 1e3) {
        ++status_.wide_reads;
        read_failed(true);
        return;
    }
    const std::int64_t mono = before + (after - before) / 2;
    const std::int64_t offset = saturating_diff(tai, mono);
    if (!have_offset_) {
        have_offset_ = true;
        offset_base_ = offset;
        offset_frac_ = 0.0;
        drift_ = 0.0;
        at_ = mono;
        failed_run_ = 0;
        ++status_.observations;
        begin_acquisition(MonoInstant{mono});
        event("acquiring: PTP time from %s, TAI - MONO = %.9f s", clock_->name(), static_cast<double>(offset) * 1e-9);
        return;
    }
    const double predicted = offset_frac_ + drift_ * static_cast<double>(mono - at_);
    const double error = static_cast<double>(saturating_diff(offset, offset_base_)) - predicted;
    const double step = settings_.ptp_step_us * 1e3;
    if (!(std::fabs(error) <= step)) {
        // One odd read is an outlier; confirm_fields reads that agree are a step of the clock.
        ++status_.outliers;
        const bool same =
            step_run_ > 0 && std::fabs(static_cast<double>(saturating_diff(offset, step_offset_))) <= step;
        step_run_ = same ? step_run_ + 1 : 1;
        step_offset_ = offset;
        if (step_run_ >= std::max(1, settings_.confirm_fields)) {
            const bool was_holdover = status_.state == GenlockState::holdover;
            ++status_.phase_steps;
            offset_base_ = offset;
            offset_frac_ = 0.0;
            at_ = mono;
            step_run_ = 0;
            failed_run_ = 0;
            begin_acquisition(MonoInstant{mono});
            event("%s stepped by %+.3f ms%s", clock_->name(), error * 1e-6, was_holdover ? " (after holdover)" : "");
        }
        return;
    }
    step_run_ = 0;
    offset_frac_ = predicted + kp_ * error;
    drift_ += ki_ * error / period_ns_;
    at_ = mono;
    if (std::fabs(offset_frac_) > static_cast<double>(kRebase)) {
        const double whole = std::trunc(offset_frac_);
        offset_base_ += static_cast<std::int64_t>(whole);
        offset_frac_ -= whole;
    }
    ++status_.observations;
    if (status_.state == GenlockState::holdover) {
        event("PTP time regained from %s after %d bad reads, %+.3f us from holdover", clock_->name(), failed_run_,
              error * 1e-3);
        begin_acquisition(MonoInstant{mono});
    }
    failed_run_ = 0;
}

std::unique_ptr<FieldReference> make_field_reference(const FieldGrid& grid, const FieldReferenceSettings& settings) {
    switch (settings.kind) {
        case ReferenceKind::video:
            return std::make_unique<VideoLockedReference>(grid, settings);
        case ReferenceKind::ptp:
            return std::make_unique<PtpReference>(grid, settings, std::make_unique<SystemPtpClock>(settings.ptp_clock));
        case ReferenceKind::free_run:
            break;
    }
    return std::make_unique<FreeRunReference>(grid, settings);
}

}  // namespace vset
