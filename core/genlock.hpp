// Genlock: where each field of the loop is due on CLOCK_MONOTONIC, and which field it is.
//
// A FieldReference hands the field loop one ScheduledField per field: the absolute field index
// (its parity follows from the index, VideoFormat::parity_of_field) and the instant it is due.
// Three references:
//   FreeRunReference     field n at n / rate seconds after CLOCK_MONOTONIC's epoch (exact rational);
//   VideoLockedReference a software phase-locked loop on the live input's capture timestamps,
//                        in the input's own field numbering;
//   PtpReference         SMPTE ST 2059-1: field n at TAI n / rate seconds after the PTP epoch,
//                        mapped to CLOCK_MONOTONIC by a filtered TAI - MONO offset.
// Each reference says where field n "really" is (reference_ns); the schedule follows it, but
// successive due instants are never closer or further apart than the nominal period times
// (1 -+ max_slew): a change of phase is slewed out, never taken as a skipped or doubled field.
// Only an error above realign_above_fields re-aligns, and then only at a frame boundary (the
// next field is the first of a frame in the new numbering, at least a slewed period later), so
// sinks never see half a frame. Everything is sequential, allocation-free and reads no clock
// other than the PTP reference's own reads.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>

#include "core/time.hpp"
#include "core/video_format.hpp"

namespace vset {

enum class ReferenceKind : std::uint8_t { free_run, video, ptp };
enum class GenlockState : std::uint8_t { free_run, acquiring, locked, holdover };
const char* to_string(ReferenceKind k);  // "free-run", "video", "ptp"
const char* to_string(GenlockState s);   // "free run", "acquiring", "locked", "holdover"

// How the loop's field indices make frames: with interlaced video the field shown at tick k is
// k - video_delay_fields, and a frame starts where that index is even.
struct FieldGrid {
    Rational field_rate{60000, 1001};
    int fields_per_frame = 1;
    std::int64_t frame_phase = 0;  // frames start at indices k with (k - frame_phase) even
    bool frame_start(std::int64_t k) const { return fields_per_frame == 1 || ((k - frame_phase) & 1) == 0; }
};
FieldGrid field_grid(const VideoFormat& format, int video_delay_fields);

struct FieldReferenceSettings {
    ReferenceKind kind = ReferenceKind::free_run;
    std::string ptp_clock = "tai";      // "tai" (CLOCK_TAI kept by phc2sys) or a PHC "/dev/ptpN"
    double pll_bandwidth_hz = 0.1;      // video PLL noise bandwidth once locked (damping 0.707)
    double ptp_bandwidth_hz = 1.0;      // TAI - MONO offset filter bandwidth
    double max_slew_ppm = 1000.0;       // largest deviation of one field's spacing from nominal
    double realign_above_fields = 2.0;  // a schedule error above this re-aligns at a frame boundary
    double lock_threshold_us = 200.0;   // |phase error| below this for lock_fields fields: locked
    int lock_fields = 60;               // (unlocked again after lock_fields fields above twice that)
    int holdover_after_fields = 10;     // no usable observation / read for this many fields: holdover
    double outlier_fields = 0.25;       // video: a stamp further than this from the PLL is an outlier
    int confirm_fields = 5;             // consecutive consistent outliers that make a new phase or numbering
    double ptp_step_us = 100.0;         // an offset change above this is a step of the reference clock
    double ptp_read_window_us = 50.0;   // a MONO/TAI/MONO sandwich wider than this is rejected
};

struct ScheduledField {
    std::int64_t index = 0;  // absolute reference field index
    MonoInstant instant;     // when it is due on CLOCK_MONOTONIC
    constexpr bool operator==(const ScheduledField&) const = default;
};

struct GenlockStatus {
    ReferenceKind kind = ReferenceKind::free_run;
    GenlockState state = GenlockState::free_run;
    Duration phase_error;               // our fields minus the reference's (positive: we are late)
    Duration schedule_error;            // due instant minus the reference model (what is left to slew)
    double frequency_offset_ppm = 0.0;  // reference field rate vs nominal on CLOCK_MONOTONIC (+: faster)
    bool slewing = false;               // the last spacing was clamped to the slew bound
    Duration lock_time{-1};             // acquisition start to lock, the last time; -1: never locked
    std::uint64_t observations = 0;     // video stamps / PTP reads used
    std::uint64_t outliers = 0;         // video stamps or PTP offsets rejected as outliers
    std::uint64_t duplicates = 0;       // a video field observed twice
    std::uint64_t losses = 0;           // entries into holdover
    std::uint64_t unlocks = 0;          // locked -> acquiring (the phase wandered off)
    std::uint64_t phase_steps = 0;      // confirmed phase steps (video: new phase; PTP: clock stepped)
    std::uint64_t reacquisitions = 0;   // video: new field numbering (source restarted)
    std::uint64_t realignments = 0;     // schedule re-aligned at a frame boundary (index jump)
    std::uint64_t read_failures = 0;    // PTP: the clock read failed
    std::uint64_t wide_reads = 0;       // PTP: sandwich too wide (preempted between the reads)
    std::uint64_t events = 0;           // bumps whenever `event` changes
    std::array<char, 160> event{};      // the last change, in words
};
// One line for STATUS= and the journal.
std::string describe(const GenlockStatus& s);

class FieldReference {
public:
    FieldReference(const FieldGrid& grid, const FieldReferenceSettings& settings, ReferenceKind kind);
    virtual ~FieldReference();
    FieldReference(const FieldReference&) = delete;
    FieldReference& operator=(const FieldReference&) = delete;

    // The first field of a frame due at least one nominal period after `now`; starts the schedule.
    ScheduledField first(MonoInstant now);
    // The field after the last one returned: index + 1 and a spacing within the slew bound, or
    // (error above realign_above_fields) the first field of a frame in the reference's numbering.
    ScheduledField next();
    // The loop fell behind: the first field of a frame after the last one returned that is due at
    // or after `now`, keeping any slew in progress.
    ScheduledField skip_ahead(MonoInstant now);
    // Where the reference puts field `index` under the current model: the capture instant of a
    // (delayed) field shown now.
    MonoInstant instant_of(std::int64_t index) const { return MonoInstant{reference_ns(index)}; }
    // When the field after the last one returned is expected to be due (the deadline of this one).
    MonoInstant deadline() const;
    bool frame_start(std::int64_t index) const { return grid_.frame_start(index); }
    Duration nominal_period() const { return Duration{period_round_}; }

    // A live video field and its capture stamp (CLOCK_MONOTONIC); only the video reference uses it.
    virtual void observe(std::int64_t index, MonoInstant capture);
    GenlockStatus status() const;

protected:
    // Called once per field before it is scheduled (PTP reads its clocks here).
    virtual void update_reference() {}
    // Where the reference puts field n now, on CLOCK_MONOTONIC.
    virtual std::int64_t reference_ns(std::int64_t n) const = 0;
    // A field index whose reference instant is within a few fields of t.
    virtual std::int64_t reference_index_near(MonoInstant t) const = 0;
    // Measured mean of (reference stamps - model); subtracted from the phase error.
    virtual double residual_ns() const { return 0.0; }
    virtual double frequency_offset_ppm() const { return 0.0; }

    void begin_acquisition(MonoInstant at);
    void enter_holdover();
    void event(const char* format, ...) __attribute__((format(printf, 2, 3)));
    MonoInstant last_due() const { return MonoInstant{last_.instant}; }
    bool scheduled() const { return have_last_; }

    const FieldGrid grid_;
    const FieldReferenceSettings settings_;
    const double period_ns_;  // exact nominal period (double)
    GenlockStatus status_;

private:
    struct Emitted {
        std::int64_t index = 0;
        std::int64_t instant = 0;
    };
    ScheduledField emit(std::int64_t index, std::int64_t instant, bool slewing);
    // The first frame-start index whose reference instant is at or after t.
    std::int64_t first_frame_start_at_or_after(std::int64_t t) const;
    void update_lock();

    const std::int64_t period_round_;
    const std::int64_t min_step_;  // spacing bounds: nominal * (1 -+ max_slew)
    const std::int64_t max_step_;
    const double realign_ns_;
    bool have_last_ = false;
    Emitted last_;
    MonoInstant acquire_start_;
    int in_lock_run_ = 0;
    int out_of_lock_run_ = 0;
};

// Today's behaviour: TickClock on CLOCK_MONOTONIC's epoch, exact, no drift.
class FreeRunReference final : public FieldReference {
public:
    FreeRunReference(const FieldGrid& grid, const FieldReferenceSettings& settings = {});

protected:
    std::int64_t reference_ns(std::int64_t n) const override { return clock_.instant_ns(n); }
    std::int64_t reference_index_near(MonoInstant t) const override { return clock_.last_tick_at_or_before(t.ns); }

private:
    TickClock clock_;
};

// Locked to the live input: a second-order (phase + frequency) PLL on the capture stamps, in the
// input's own field numbering. Before the first stamp it runs free like FreeRunReference.
class VideoLockedReference final : public FieldReference {
public:
    VideoLockedReference(const FieldGrid& grid, const FieldReferenceSettings& settings);
    void observe(std::int64_t index, MonoInstant capture) override;
    // The PLL's period estimate (ns) and gains, for tests and the status.
    double period_estimate_ns() const { return period_; }

protected:
    void update_reference() override;
    std::int64_t reference_ns(std::int64_t n) const override;
    std::int64_t reference_index_near(MonoInstant t) const override;
    double residual_ns() const override { return residual_ema_; }
    double frequency_offset_ppm() const override;

private:
    // Stamp minus the model for field n (ns; int128 so no absurd stamp can overflow).
    double model_error(std::int64_t n, MonoInstant capture) const;
    void restart_model(std::int64_t n, MonoInstant capture);

    TickClock free_run_;
    double kp_ = 0.0;
    double ki_ = 0.0;
    bool acquired_ = false;
    // Model: field n at base_ + frac_ + (n - anchor_) * period_.
    std::int64_t anchor_ = 0;
    std::int64_t base_ = 0;
    double frac_ = 0.0;
    double period_;
    // Covariance of (phase, period) while it is still a least-squares fit.
    double var_phase_ = 0.0;
    double cov_ = 0.0;
    double var_period_ = 0.0;
    double residual_ema_ = 0.0;
    std::int64_t last_observed_ = INT64_MIN;
    int fields_without_ = 0;
    // A run of consistent outliers: a new phase or numbering once confirm_fields long.
    int candidate_run_ = 0;
    std::int64_t candidate_index_ = 0;
    std::int64_t candidate_capture_ = 0;
};

// Where a PtpReference reads its time. One sandwich: CLOCK_MONOTONIC, the reference (TAI), CLOCK_MONOTONIC.
class PtpClock {
public:
    virtual ~PtpClock();
    // False when the read failed (the device vanished): nothing is written then.
    virtual bool read(std::int64_t& mono_before, std::int64_t& tai, std::int64_t& mono_after) = 0;
    virtual const char* name() const = 0;
    // Something to tell the operator about this clock once (empty: nothing).
    virtual const char* warning() const { return ""; }
};

// CLOCK_TAI, or a PTP hardware clock /dev/ptpN read through FD_TO_CLOCKID (its time is TAI when
// ptp4l runs). A PHC that vanishes is re-opened at most once a second from read().
class SystemPtpClock final : public PtpClock {
public:
    // "tai" or a device path; throws std::runtime_error naming the device and why it cannot be used.
    explicit SystemPtpClock(const std::string& spec);
    ~SystemPtpClock() override;
    bool read(std::int64_t& mono_before, std::int64_t& tai, std::int64_t& mono_after) override;
    const char* name() const override { return name_.c_str(); }
    // Non-empty when CLOCK_TAI has no TAI offset set (it then equals UTC: 37 s off).
    const char* warning() const override { return warning_.c_str(); }

private:
    bool reopen();
    std::string name_;
    std::string warning_;
    int fd_ = -1;
    int clock_id_;  // clockid_t
    std::int64_t next_reopen_ns_ = 0;
};

// SMPTE ST 2059-1: field n is at TAI n / rate after the PTP epoch (the SMPTE epoch), so field
// n is the n-th field since the epoch and parity follows n: an even n starts a frame (in 1080i
// the top field, in 486i the bottom one; VideoFormat::parity_of_field(n)).
class PtpReference final : public FieldReference {
public:
    PtpReference(const FieldGrid& grid, const FieldReferenceSettings& settings, std::unique_ptr<PtpClock> clock);
    // The filtered TAI - MONO offset (ns) applied to the schedule.
    std::int64_t offset_ns() const { return offset_base_ + std::llround(offset_frac_); }

protected:
    void update_reference() override;
    std::int64_t reference_ns(std::int64_t n) const override;
    std::int64_t reference_index_near(MonoInstant t) const override;
    double frequency_offset_ppm() const override;

private:
    void read_failed(bool wide);

    std::unique_ptr<PtpClock> clock_;
    TickClock tai_clock_;
    TickClock free_run_;
    double kp_ = 0.0;
    double ki_ = 0.0;
    bool have_offset_ = false;
    // Offset TAI - MONO at mono instant at_: offset_base_ + offset_frac_, drifting drift_ per ns.
    std::int64_t offset_base_ = 0;
    double offset_frac_ = 0.0;
    double drift_ = 0.0;  // d(offset)/d(mono)
    std::int64_t at_ = 0;
    int failed_run_ = 0;
    int step_run_ = 0;
    std::int64_t step_offset_ = 0;
};

// The reference the settings ask for; a PTP clock that cannot be opened throws std::runtime_error.
std::unique_ptr<FieldReference> make_field_reference(const FieldGrid& grid, const FieldReferenceSettings& settings);

}  // namespace vset
