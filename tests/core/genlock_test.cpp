#include "core/genlock.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

namespace vset {
namespace {

constexpr std::int64_t kSecond = 1'000'000'000;
constexpr std::int64_t kYear = 365LL * 86400 * kSecond;

// Field n at n * den / num seconds, floored to the ns: computed here independently of TickClock.
std::int64_t exact_ns(std::int64_t n, Rational rate) {
    const int128 v = static_cast<int128>(n) * rate.den * kSecond;
    int128 q = v / rate.num;
    if (v % rate.num != 0 && v < 0) {
        --q;
    }
    return static_cast<std::int64_t>(q);
}

double period_ns(Rational rate) {
    return 1e9 * static_cast<double>(rate.den) / static_cast<double>(rate.num);
}

FieldGrid grid_of(const char* format, int delay = 2) {
    return field_grid(*find_format(format), delay);
}

// Every successive pair: strictly later; either the next index within nominal * (1 -+ slew), or
// a re-alignment onto the first field of a frame right after the last field of one. Returns the
// number of re-alignments seen.
int check_schedule(const std::vector<ScheduledField>& fields, const FieldGrid& grid, double max_slew_ppm) {
    const double p = period_ns(grid.field_rate);
    int realigned = 0;
    for (std::size_t i = 1; i < fields.size(); ++i) {
        const ScheduledField& a = fields[i - 1];
        const ScheduledField& b = fields[i];
        const double spacing = static_cast<double>(b.instant.ns - a.instant.ns);
        bool ok = spacing >= p * (1.0 - max_slew_ppm * 1e-6);
        if (b.index == a.index + 1) {
            ok = ok && spacing <= p * (1.0 + max_slew_ppm * 1e-6);
        } else {
            ++realigned;
            ok = ok && grid.frame_start(b.index) && grid.frame_start(a.index + 1);
        }
        if (!ok) {
            ADD_FAILURE() << "fields " << a.index << " at " << a.instant.ns << " -> " << b.index << " at "
                          << b.instant.ns << ": spacing " << spacing << " ns, nominal " << p;
            return -1;
        }
    }
    return realigned;
}

// ---------------------------------------------------------------------------------------------
// Free run

TEST(FreeRunReference, AYearOfFieldsHasZeroDriftAgainstTheExactRational) {
    for (const char* name : {"1080p59.94", "1080i50", "1080p23.98"}) {
        SCOPED_TRACE(name);
        const FieldGrid grid = grid_of(name, 0);
        FreeRunReference ref(grid);
        const Rational rate = grid.field_rate;
        // From the epoch: field 1 is the first one a period after 0.
        ScheduledField f = ref.first(MonoInstant{0});
        EXPECT_EQ(f.index, grid.fields_per_frame == 2 ? 2 : 1);
        EXPECT_EQ(f.instant.ns, exact_ns(f.index, rate));
        // A whole year of fields in one skip (the loop asleep for a year): still exact.
        f = ref.skip_ahead(MonoInstant{kYear});
        EXPECT_EQ(f.instant.ns, exact_ns(f.index, rate));
        EXPECT_GE(f.instant.ns, kYear);
        EXPECT_LT(exact_ns(f.index - grid.fields_per_frame, rate), kYear);
        EXPECT_TRUE(grid.frame_start(f.index));
        // Hand-checked for 60000/1001: 365 days are 1 890 269 730.27 fields.
        if (rate == Rational{60000, 1001}) {
            EXPECT_EQ(f.index, 1'890'269'731);
        }
        // Then an hour of fields one by one from a year on: each exactly the rational, never the
        // sum of rounded periods (which would be 72 ms off after an hour at 59.94).
        const std::int64_t fields_per_hour = 3600 * rate.num / rate.den;
        for (std::int64_t i = 0; i < fields_per_hour; ++i) {
            const ScheduledField g = ref.next();
            ASSERT_EQ(g.index, f.index + 1);
            ASSERT_EQ(g.instant.ns, exact_ns(g.index, rate)) << g.index;
            f = g;
        }
        EXPECT_EQ(ref.instant_of(f.index - 2).ns, exact_ns(f.index - 2, rate));
        EXPECT_EQ(ref.deadline().ns, exact_ns(f.index + 1, rate));
        const GenlockStatus s = ref.status();
        EXPECT_EQ(s.state, GenlockState::free_run);
        EXPECT_EQ(s.phase_error.ns, 0);
        EXPECT_FALSE(s.slewing);
        EXPECT_EQ(s.realignments, 0u);
    }
}

TEST(FreeRunReference, FirstFieldStartsAFrameOfTheShownFields) {
    // With an odd video delay the shown field k - 1 must be even at a frame start.
    const FieldGrid grid = grid_of("1080i59.94", 1);
    FreeRunReference ref(grid);
    for (std::int64_t now : {0LL, 1LL, 16'683'333LL, 16'683'334LL, 123'456'789'012LL}) {
        const ScheduledField f = ref.first(MonoInstant{now});
        EXPECT_EQ((f.index - 1) % 2, 0) << now;
        EXPECT_GE(f.instant.ns, now + ref.nominal_period().ns);
        EXPECT_LT(exact_ns(f.index - 2, grid.field_rate), now + ref.nominal_period().ns);
        EXPECT_EQ(f.instant.ns, exact_ns(f.index, grid.field_rate));
    }
}

TEST(FieldGrid, FrameStartsFollowTheShownField) {
    const FieldGrid i = grid_of("1080i59.94", 2);
    EXPECT_TRUE(i.frame_start(0));
    EXPECT_FALSE(i.frame_start(1));
    EXPECT_TRUE(i.frame_start(-2));
    EXPECT_FALSE(i.frame_start(-1));
    const FieldGrid odd = grid_of("1080i59.94", 3);
    EXPECT_TRUE(odd.frame_start(3));
    EXPECT_FALSE(odd.frame_start(4));
    const FieldGrid p = grid_of("720p50", 3);
    EXPECT_TRUE(p.frame_start(5));
    EXPECT_EQ(i.field_rate, (Rational{60000, 1001}));
}

// ---------------------------------------------------------------------------------------------
// Video lock: a simulated camera and the field loop's part (observe what take_field got; when the
// field is not in the input's ring, observe the newest one, as the loop does).

struct Camera {
    std::int64_t first_index = 0;  // its numbering
    std::int64_t t0 = 0;           // capture of first_index
    double period = 0.0;           // ns, its own rate
    bool connected = true;
    std::int64_t capture(std::int64_t m) const {
        return t0 + std::llround(static_cast<double>(m - first_index) * period);
    }
    std::int64_t newest_at(std::int64_t t) const {
        std::int64_t m = first_index + static_cast<std::int64_t>(std::floor(static_cast<double>(t - t0) / period));
        while (capture(m + 1) <= t) {
            ++m;
        }
        while (capture(m) > t) {
            --m;
        }
        return m;
    }
    // The same instants, new numbers (the source restarted its counter).
    void renumber(std::int64_t d) { first_index += d; }
};

struct VideoStudio {
    VideoStudio(const char* format, double ppm, std::int64_t phase_ns, double jitter_ns, std::uint64_t seed,
                FieldReferenceSettings settings = {})
        : grid(grid_of(format, 2)), ref(grid, settings), rng(seed), jitter(0.0, jitter_ns), settings_(settings) {
        camera.first_index = 987'654'321;
        camera.t0 = 10'000 * kSecond + phase_ns;
        camera.period = period_ns(grid.field_rate) / (1.0 + ppm * 1e-6);
        fields.reserve(1 << 16);
        current = ref.first(MonoInstant{10'000 * kSecond});
    }

    // One field of the loop: take (and observe) the shown field, then schedule the next.
    void step() {
        fields.push_back(current);
        if (camera.connected) {
            const std::int64_t newest = camera.newest_at(current.instant.ns);
            const std::int64_t wanted = current.index - 2;
            const std::int64_t m = (wanted <= newest && wanted > newest - 6) ? wanted : newest;
            hits += m == wanted ? 1 : 0;
            const std::int64_t stamp = camera.capture(m) + std::llround(jitter(rng)) + outlier_ns;
            outlier_ns = 0;
            ref.observe(m, MonoInstant{stamp});
        }
        current = ref.next();
    }
    void run(int n) {
        for (int i = 0; i < n; ++i) {
            step();
        }
    }
    // Runs until locked (or the limit); returns the fields it took.
    int run_until_locked(int limit) {
        for (int i = 0; i < limit; ++i) {
            if (ref.status().state == GenlockState::locked) {
                return i;
            }
            step();
        }
        return limit;
    }
    // Our due instants minus the camera's true (jitter-free) capture of the same index, RMS over
    // the next n fields.
    double rms_phase_error_ns(int n) {
        double sum = 0.0;
        for (int i = 0; i < n; ++i) {
            const double e = static_cast<double>(current.instant.ns - camera.capture(current.index));
            sum += e * e;
            step();
        }
        return std::sqrt(sum / n);
    }
    double true_ppm() const { return (period_ns(grid.field_rate) / camera.period - 1.0) * 1e6; }

    FieldGrid grid;
    VideoLockedReference ref;
    Camera camera;
    std::mt19937_64 rng;
    std::normal_distribution<double> jitter;
    FieldReferenceSettings settings_;
    ScheduledField current;
    std::vector<ScheduledField> fields;
    std::int64_t outlier_ns = 0;
    int hits = 0;
};

TEST(VideoLockedReference, RunsFreeUntilTheFirstStamp) {
    const FieldGrid grid = grid_of("1080i59.94");
    VideoLockedReference ref(grid, {});
    ScheduledField f = ref.first(MonoInstant{5 * kSecond});
    for (int i = 0; i < 100; ++i) {
        EXPECT_EQ(f.instant.ns, exact_ns(f.index, grid.field_rate));
        f = ref.next();
    }
    EXPECT_EQ(ref.status().state, GenlockState::free_run);
    EXPECT_EQ(ref.status().kind, ReferenceKind::video);
    EXPECT_EQ(ref.status().losses, 0u);  // nothing to lose yet
}

TEST(VideoLockedReference, LocksToAnOffFrequencySourceWithJitter) {
    // +-100 ppm and in between, arbitrary phase, 0.5 ms RMS stamp jitter, default 0.5 Hz loop.
    struct Case {
        double ppm;
        std::int64_t phase_ns;
        std::uint64_t seed;
    };
    for (const Case c :
         {Case{100.0, 7'777'777, 1}, Case{-100.0, 1'234'567, 2}, Case{37.5, 16'000'000, 3}, Case{0.0, 8'341'666, 4}}) {
        SCOPED_TRACE(c.ppm);
        VideoStudio st("1080i59.94", c.ppm, c.phase_ns, 0.5e6, c.seed);
        const int lock_fields = st.run_until_locked(3000);
        // Lock within 10 s (measured 61-347 fields, 1.0-5.8 s, for these cases).
        EXPECT_LT(lock_fields, 600);
        const GenlockStatus locked = st.ref.status();
        ASSERT_EQ(locked.state, GenlockState::locked);
        EXPECT_GE(locked.lock_time.ns, 0);
        EXPECT_LT(locked.lock_time.seconds(), 10.0);
        // Then 30 s of tracking: phase error against the jitter-free truth (0.5 ms stamp jitter
        // becomes about 0.03 ms at 0.1 Hz: sqrt(2 Bn T) of it; measured 24-36 us RMS), frequency
        // within a few ppm (measured 0.4-3.8 ppm off).
        st.run(600);
        const double rms = st.rms_phase_error_ns(1800);
        EXPECT_LT(rms, 60'000.0);
        const GenlockStatus s = st.ref.status();
        EXPECT_EQ(s.state, GenlockState::locked);
        EXPECT_NEAR(s.frequency_offset_ppm, st.true_ppm(), 6.0);
        EXPECT_NEAR(st.ref.period_estimate_ns(), st.camera.period, st.camera.period * 6e-6);
        EXPECT_EQ(s.outliers, 0u);
        EXPECT_EQ(s.losses, 0u);
        EXPECT_LT(std::fabs(static_cast<double>(s.phase_error.ns)), 200'000.0);
        // The one re-alignment is the switch from the free-running numbering to the camera's.
        EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 1);
        EXPECT_EQ(s.realignments, 1u);
        // After that switch, every field the loop asks for is the camera's field of that index.
        EXPECT_GT(st.hits, static_cast<int>(st.fields.size()) - 10);
    }
}

TEST(VideoLockedReference, RejectsAndCountsOutliers) {
    VideoStudio st("1080i59.94", 60.0, 3'000'000, 0.3e6, 11);
    st.run_until_locked(3000);
    ASSERT_EQ(st.ref.status().state, GenlockState::locked);
    st.run(300);
    const double period_before = st.ref.period_estimate_ns();
    // Three isolated bad stamps (a late interrupt, a bogus driver stamp), 10 ms and -30 s off.
    for (std::int64_t bad : {std::int64_t{10'000'000}, -30 * kSecond, std::int64_t{10'000'000}}) {
        st.outlier_ns = bad;
        st.run(50);
    }
    const GenlockStatus s = st.ref.status();
    EXPECT_EQ(s.outliers, 3u);
    EXPECT_EQ(s.phase_steps, 0u);
    EXPECT_EQ(s.reacquisitions, 0u);
    EXPECT_EQ(s.state, GenlockState::locked);
    EXPECT_NEAR(st.ref.period_estimate_ns(), period_before, period_before * 5e-6);
    EXPECT_LT(st.rms_phase_error_ns(300), 120'000.0);
    EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 1);
}

TEST(VideoLockedReference, DuplicateStampsAreIgnored) {
    const FieldGrid grid = grid_of("1080p50");
    VideoLockedReference ref(grid, {});
    ref.first(MonoInstant{kSecond});
    ref.observe(100, MonoInstant{2 * kSecond});
    ref.observe(100, MonoInstant{2 * kSecond});
    ref.observe(100, MonoInstant{2 * kSecond + 5});
    EXPECT_EQ(ref.status().duplicates, 2u);
    EXPECT_EQ(ref.status().observations, 1u);
    EXPECT_EQ(ref.instant_of(100).ns, 2 * kSecond);
    EXPECT_EQ(ref.instant_of(150).ns, 3 * kSecond);  // nominal period until it learns better
}

TEST(VideoLockedReference, HoldsTheFrequencyWhenTheVideoGoesAndSlewsWhenItComesBack) {
    const double max_slew = 1000.0;
    for (const std::int64_t phase_change : {6'000'000LL, -2'000'000LL, 15'000'000LL}) {
        SCOPED_TRACE(phase_change);
        VideoStudio st("1080i59.94", -80.0, 4'000'000, 0.5e6, 21);
        st.run_until_locked(3000);
        st.run(1200);
        ASSERT_EQ(st.ref.status().state, GenlockState::locked);
        const double held_period = st.ref.period_estimate_ns();
        const double held_ppm = st.ref.status().frequency_offset_ppm;

        // Unplugged for 20 s: holdover after holdover_after_fields, frequency held.
        st.camera.connected = false;
        st.run(1200);
        GenlockStatus s = st.ref.status();
        EXPECT_EQ(s.state, GenlockState::holdover);
        EXPECT_EQ(s.losses, 1u);
        EXPECT_EQ(st.ref.period_estimate_ns(), held_period);
        EXPECT_EQ(s.frequency_offset_ppm, held_ppm);
        // The held schedule keeps the held period (to the ns of rounding).
        const auto n = st.fields.size();
        const double spacing = static_cast<double>(st.fields[n - 1].instant.ns - st.fields[n - 101].instant.ns) / 100.0;
        EXPECT_NEAR(spacing, held_period, 0.02);
        EXPECT_NE(std::string(s.event.data()).find("holdover"), std::string::npos) << s.event.data();

        // Back, with its phase moved (a re-genlocked camera): slewed, never a skipped or doubled field.
        st.camera.t0 += phase_change;
        st.camera.connected = true;
        const std::size_t regain = st.fields.size();
        st.run(8);  // at most confirm_fields stamps to believe a moved phase
        EXPECT_NE(st.ref.status().state, GenlockState::holdover);
        // 15 ms at 1000 ppm of a 16.7 ms field slews in 15 ms / 16.7 us = 900 fields.
        const int relock = st.run_until_locked(4000);
        EXPECT_LT(relock, 2000);
        s = st.ref.status();
        EXPECT_EQ(s.state, GenlockState::locked);
        EXPECT_LT(st.rms_phase_error_ns(600), 120'000.0);
        EXPECT_EQ(check_schedule(st.fields, st.grid, max_slew), 1);  // the first acquisition only
        // Consecutive indices throughout the regain: parity never jumps.
        for (std::size_t i = regain; i < st.fields.size(); ++i) {
            ASSERT_EQ(st.fields[i].index, st.fields[i - 1].index + 1);
        }
        if (std::llabs(phase_change) > 0.25 * period_ns(st.grid.field_rate)) {
            EXPECT_EQ(st.ref.status().phase_steps, 1u);
        }
        EXPECT_EQ(st.ref.status().losses, 1u);
    }
}

TEST(VideoLockedReference, ReacquiresANewNumberingAtAFrameBoundary) {
    for (const std::int64_t jump : {1000LL, 1001LL, -987'000'000LL}) {
        SCOPED_TRACE(jump);
        VideoStudio st("1080i59.94", 25.0, 5'000'000, 0.5e6, 31);
        st.run_until_locked(3000);
        st.run(300);
        ASSERT_EQ(st.ref.status().state, GenlockState::locked);
        const std::size_t before = st.fields.size();
        const int hits_before = st.hits;
        st.camera.renumber(jump);
        int taken = 0;
        while (st.ref.status().reacquisitions == 0 && taken < 30) {
            st.step();
            ++taken;
        }
        // Confirmed after confirm_fields (5) consistent stamps, described.
        EXPECT_EQ(taken, 5);
        EXPECT_NE(std::string(st.ref.status().event.data()).find("new field numbering"), std::string::npos)
            << st.ref.status().event.data();
        st.run(600 - taken);
        const GenlockStatus s = st.ref.status();
        EXPECT_EQ(s.reacquisitions, 1u);
        EXPECT_EQ(s.realignments, 2u);  // the first acquisition and this one
        EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 2);
        // Where it re-aligned: the old numbering ends a frame, the new one starts one, in step with
        // the camera's new numbering and as soon as possible (an even jump keeps the cadence, an odd
        // one loses the field that would have started a frame on the wrong parity).
        std::size_t at = before;
        while (at + 1 < st.fields.size() && st.fields[at].index == st.fields[at - 1].index + 1) {
            ++at;
        }
        const double gap = static_cast<double>(st.fields[at].instant.ns - st.fields[at - 1].instant.ns);
        const double p = period_ns(st.grid.field_rate);
        EXPECT_NEAR(gap, jump % 2 == 0 ? p : 2 * p, 0.6e6);
        EXPECT_LT(at - before, 12u);
        EXPECT_NEAR(static_cast<double>(st.fields[at].instant.ns - st.camera.capture(st.fields[at].index)), 0.0, 0.6e6);
        // The loop gets the camera's fields again: nearly every field after the switch.
        EXPECT_GT(st.hits - hits_before, 600 - 20);
    }
}

TEST(VideoLockedReference, GarbageStampsNeverConfirmANewPhase) {
    VideoStudio st("720p59.94", 0.0, 0, 0.2e6, 41);
    st.run_until_locked(3000);
    ASSERT_EQ(st.ref.status().state, GenlockState::locked);
    // Stamps scattered by seconds: each an outlier, none consistent with the last.
    std::mt19937_64 rng(5);
    std::uniform_int_distribution<std::int64_t> wild(-100 * kSecond, 100 * kSecond);
    for (int i = 0; i < 30; ++i) {
        st.ref.observe(st.current.index + 1'000'000 + i, MonoInstant{wild(rng)});
    }
    st.ref.observe(st.current.index, MonoInstant{INT64_MIN});
    st.ref.observe(INT64_MAX, MonoInstant{INT64_MAX});
    const GenlockStatus s = st.ref.status();
    EXPECT_EQ(s.outliers, 32u);
    EXPECT_EQ(s.phase_steps + s.reacquisitions, 0u);
    st.run(100);
    EXPECT_EQ(st.ref.status().state, GenlockState::locked);
    EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 1);  // only the switch to the camera's numbering
}

// ---------------------------------------------------------------------------------------------
// PTP (ST 2059-1): a simulated PTP clock read in MONO/TAI/MONO sandwiches.

struct FakePtp final : PtpClock {
    std::int64_t* mono = nullptr;      // the test's CLOCK_MONOTONIC
    std::int64_t offset = 0;           // TAI - MONO at mono 0
    double drift_ppm = 0.0;            // TAI runs this much faster than MONO
    std::int64_t read_cost = 2'000;    // the sandwich is this wide
    std::int64_t next_read_error = 0;  // added to one read's TAI
    bool fail = false;
    int reads = 0;
    bool read(std::int64_t& before, std::int64_t& tai, std::int64_t& after) override {
        ++reads;
        if (fail) {
            return false;
        }
        before = *mono;
        const std::int64_t at = *mono + read_cost / 2;
        tai = at + offset + std::llround(static_cast<double>(at) * drift_ppm * 1e-6) + next_read_error;
        next_read_error = 0;
        after = *mono + read_cost;
        return true;
    }
    const char* name() const override { return "fake PHC"; }
    std::int64_t tai_at(std::int64_t m) const {
        return m + offset + std::llround(static_cast<double>(m) * drift_ppm * 1e-6);
    }
};

struct PtpStudio {
    explicit PtpStudio(const char* format, std::int64_t start_mono, std::int64_t offset,
                       FieldReferenceSettings settings = {})
        : grid(grid_of(format, 2)), mono(start_mono) {
        auto clock = std::make_unique<FakePtp>();
        fake = clock.get();
        fake->mono = &mono;
        fake->offset = offset;
        ref = std::make_unique<PtpReference>(grid, settings, std::move(clock));
        fields.reserve(1 << 16);
        current = ref->first(MonoInstant{mono});
    }
    // The loop wakes at the due instant, works 3 ms, and asks for the next field.
    void step() {
        fields.push_back(current);
        mono = current.instant.ns + 3'000'000;
        current = ref->next();
    }
    void run(int n) {
        for (int i = 0; i < n; ++i) {
            step();
        }
    }
    // TAI of our due instant minus the ST 2059-1 instant of the field's index.
    std::int64_t tai_error(const ScheduledField& f) const {
        return fake->tai_at(f.instant.ns) - exact_ns(f.index, grid.field_rate);
    }

    FieldGrid grid;
    std::int64_t mono;
    FakePtp* fake = nullptr;
    std::unique_ptr<PtpReference> ref;
    ScheduledField current;
    std::vector<ScheduledField> fields;
};

// CLOCK_TAI around 2025 (TAI - MONO on a machine up for a day).
constexpr std::int64_t kTaiOffset = 1'750'000'037LL * kSecond + 123'456'789;

TEST(PtpReference, FieldNIsAtTaiNTimesThePeriodExactly) {
    for (const char* name : {"1080i59.94", "1080i50", "1080p23.98"}) {
        SCOPED_TRACE(name);
        PtpStudio st(name, 86'400 * kSecond, kTaiOffset);
        st.run(2000);
        for (const ScheduledField& f : st.fields) {
            // Field n is the n-th field since the PTP epoch: its TAI instant is n * T to the ns.
            ASSERT_EQ(f.instant.ns + kTaiOffset, exact_ns(f.index, st.grid.field_rate)) << f.index;
        }
        EXPECT_EQ(st.ref->offset_ns(), kTaiOffset);
        EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 0);
        const GenlockStatus s = st.ref->status();
        EXPECT_EQ(s.kind, ReferenceKind::ptp);
        EXPECT_EQ(s.state, GenlockState::locked);
        EXPECT_EQ(s.phase_error.ns, 0);
        // Locked after lock_fields (60) aligned fields from the first read.
        EXPECT_NEAR(static_cast<double>(s.lock_time.ns), 60.0 * period_ns(st.grid.field_rate),
                    2.0 * period_ns(st.grid.field_rate));
    }
}

TEST(PtpReference, AYearOnStillExactAndParityFollowsTheTaiIndex) {
    // A year of uptime and a TAI a year later: the same rule, no accumulated error.
    PtpStudio st("1080i59.94", kYear + 17, kTaiOffset + 5);
    const std::int64_t first = st.current.index;
    EXPECT_EQ(st.current.instant.ns + kTaiOffset + 5, exact_ns(first, st.grid.field_rate));
    // The first field starts a frame: the shown field (index - 2) is even, the top field of 1080i.
    const VideoFormat f = *find_format("1080i59.94");
    EXPECT_EQ((first - 2) % 2, 0);
    EXPECT_EQ(f.parity_of_field(first - 2), 0);
    st.run(10);
    for (const ScheduledField& g : st.fields) {
        EXPECT_EQ(g.instant.ns + kTaiOffset + 5, exact_ns(g.index, st.grid.field_rate));
        // n counts fields since 1970-01-01 TAI: field n at TAI n * 1001/60000 s, so parity of the
        // field captured at an alignment point (n even) is top.
        EXPECT_EQ(f.parity_of_field(g.index), static_cast<int>(g.index % 2));
    }
    // Hand-checked: TAI 1 750 000 037 s plus a year of MONO is field ceil(t * 60000 / 1001) (instants floor to the ns).
    const std::int64_t tai = st.current.instant.ns + kTaiOffset + 5;
    EXPECT_EQ(st.current.index, static_cast<std::int64_t>((static_cast<int128>(tai) * 60000 + 1001LL * kSecond - 1) /
                                                          (1001LL * kSecond)));
    // 486i is bottom field first: the same even n is a bottom field.
    EXPECT_EQ(find_format("486i59.94")->parity_of_field(first), 1);
}

TEST(PtpReference, AStepOfTheClockIsSlewedWithoutASkippedOrDoubledField) {
    for (const std::int64_t jump : {10'000'000LL, -10'000'000LL}) {
        SCOPED_TRACE(jump);
        PtpStudio st("1080i59.94", 3600 * kSecond, kTaiOffset);
        st.run(200);
        ASSERT_EQ(st.ref->status().state, GenlockState::locked);
        // phc2sys steps the clock by 10 ms.
        st.fake->offset += jump;
        const std::size_t at = st.fields.size();
        st.run(2);
        EXPECT_EQ(st.ref->status().outliers, 2u);  // not believed before confirm_fields reads
        EXPECT_EQ(st.ref->status().phase_steps, 0u);
        st.run(3);
        EXPECT_EQ(st.ref->status().phase_steps, 1u);
        EXPECT_NE(std::string(st.ref->status().event.data()).find("fake PHC stepped by"), std::string::npos)
            << st.ref->status().event.data();
        // 10 ms at 1000 ppm is 10 ms / 16.68 us = 600 fields; then aligned exactly again.
        st.run(700);
        const GenlockStatus s = st.ref->status();
        EXPECT_EQ(s.phase_steps, 1u);
        EXPECT_EQ(s.realignments, 0u);
        EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 0);
        int clamped = 0;
        for (std::size_t i = at; i < st.fields.size(); ++i) {
            ASSERT_EQ(st.fields[i].index, st.fields[i - 1].index + 1);
            const std::int64_t d = st.fields[i].instant.ns - st.fields[i - 1].instant.ns;
            clamped += (d < 16'683'000 || d > 16'684'000) ? 1 : 0;
        }
        EXPECT_NEAR(clamped, 600, 3);
        for (int i = 0; i < 100; ++i) {
            st.step();
            ASSERT_EQ(st.tai_error(st.current), 0);
        }
        EXPECT_EQ(st.ref->status().state, GenlockState::locked);
        EXPECT_EQ(st.ref->offset_ns(), kTaiOffset + jump);
    }
}

TEST(PtpReference, AStepOfMoreThanAFrameReAlignsAtAFrameBoundary) {
    PtpStudio st("1080i59.94", 3600 * kSecond, kTaiOffset);
    st.run(100);
    st.fake->offset -= 37 * kSecond;  // someone set CLOCK_TAI to UTC
    // Believed after confirm_fields (5) reads, re-aligned at the next frame boundary.
    st.run(5);
    EXPECT_EQ(st.ref->status().phase_steps, 1u);
    st.run(2);
    const GenlockStatus s = st.ref->status();
    EXPECT_EQ(s.phase_steps, 1u);
    EXPECT_EQ(s.realignments, 1u);
    EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 1);
    // Re-aligned onto the new numbering at a frame boundary, on the first frame start at least half
    // a field on (37 s is 2217.78 fields: the new phase is a fraction of a field away), and what is
    // left, under a frame, is slewed out: aligned again within a frame / 16.7 us = 2000 fields.
    std::size_t at = 1;
    while (at + 1 < st.fields.size() && st.fields[at].index == st.fields[at - 1].index + 1) {
        ++at;
    }
    EXPECT_TRUE(st.grid.frame_start(st.fields[at].index));
    const std::int64_t left = st.tai_error(st.fields[at]);
    EXPECT_LT(std::llabs(left), 2 * st.ref->nominal_period().ns);
    EXPECT_NE(left, 0);
    int fields = 0;
    while (st.tai_error(st.current) != 0 && fields < 3000) {
        st.step();
        ++fields;
    }
    EXPECT_NEAR(fields, static_cast<double>(std::llabs(left)) / 16'683.3, 10.0);
    st.run(100);
    EXPECT_EQ(st.tai_error(st.current), 0);
    EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 1);
    EXPECT_EQ(st.ref->status().state, GenlockState::locked);
}

TEST(PtpReference, FollowsARateDifferenceBetweenTaiAndMonotonic) {
    // A PHC disciplined by ptp4l while the system clock is not: TAI - MONO drifts 50 ppm.
    PtpStudio st("1080p50", 1000 * kSecond, kTaiOffset);
    st.fake->drift_ppm = 50.0;
    st.fake->offset = kTaiOffset - std::llround(1000.0 * kSecond * 50e-6);  // same TAI at the start
    st.run(3000);
    std::int64_t worst = 0;
    for (int i = 0; i < 500; ++i) {
        st.step();
        worst = std::max<std::int64_t>(worst, std::llabs(st.tai_error(st.current)));
    }
    EXPECT_LT(worst, 1'000);  // within a microsecond of ST 2059-1 alignment
    const GenlockStatus s = st.ref->status();
    EXPECT_NEAR(s.frequency_offset_ppm, 50.0, 0.05);
    EXPECT_EQ(s.state, GenlockState::locked);
    EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 0);
}

TEST(PtpReference, ReadFailuresHoldOverAndRecover) {
    FieldReferenceSettings settings;
    settings.holdover_after_fields = 5;
    PtpStudio st("1080i59.94", 3600 * kSecond, kTaiOffset, settings);
    st.fake->drift_ppm = -20.0;
    st.fake->offset = kTaiOffset + std::llround(3600.0 * kSecond * 20e-6);
    st.run(3000);
    ASSERT_EQ(st.ref->status().state, GenlockState::locked);
    const double ppm = st.ref->status().frequency_offset_ppm;
    st.fake->fail = true;  // the PHC vanished
    st.run(4);
    EXPECT_EQ(st.ref->status().state, GenlockState::locked);
    st.run(600);
    GenlockStatus s = st.ref->status();
    EXPECT_EQ(s.state, GenlockState::holdover);
    EXPECT_EQ(s.losses, 1u);
    EXPECT_EQ(s.read_failures, 604u);
    EXPECT_EQ(s.frequency_offset_ppm, ppm);
    // Holdover at the held rate: after 10 s still within a few microseconds of alignment.
    EXPECT_LT(std::llabs(st.tai_error(st.current)), 5'000);
    st.fake->fail = false;
    st.run(200);
    s = st.ref->status();
    EXPECT_EQ(s.state, GenlockState::locked);
    EXPECT_EQ(s.losses, 1u);
    EXPECT_LT(std::llabs(st.tai_error(st.current)), 1'000);
    EXPECT_EQ(check_schedule(st.fields, st.grid, 1000.0), 0);
}

TEST(PtpReference, WideSandwichesAndOddReadsAreRejected) {
    PtpStudio st("1080i50", 3600 * kSecond, kTaiOffset);
    st.run(100);
    st.fake->read_cost = 400'000;  // preempted between the reads
    st.run(3);
    st.fake->read_cost = 2'000;
    st.fake->next_read_error = 5'000'000;  // one odd read
    st.run(100);
    const GenlockStatus s = st.ref->status();
    EXPECT_EQ(s.wide_reads, 3u);
    EXPECT_EQ(s.outliers, 1u);
    EXPECT_EQ(s.phase_steps, 0u);
    EXPECT_EQ(s.state, GenlockState::locked);
    for (const ScheduledField& f : st.fields) {
        ASSERT_EQ(st.tai_error(f), 0);
    }
}

TEST(PtpReference, NoTimeAtStartRunsFreeThenAligns) {
    const FieldGrid grid = grid_of("1080i59.94");
    std::int64_t mono = 50 * kSecond;
    auto clock = std::make_unique<FakePtp>();
    FakePtp* fake = clock.get();
    fake->mono = &mono;
    fake->offset = kTaiOffset;
    fake->fail = true;
    PtpReference ref(grid, {}, std::move(clock));
    std::vector<ScheduledField> fields;
    ScheduledField f = ref.first(MonoInstant{mono});
    EXPECT_EQ(f.instant.ns, exact_ns(f.index, grid.field_rate));  // free run meanwhile
    EXPECT_EQ(ref.status().state, GenlockState::free_run);
    EXPECT_NE(std::string(ref.status().event.data()).find("no PTP time"), std::string::npos);
    for (int i = 0; i < 2500; ++i) {  // re-aligned, then up to a frame slewed out
        fields.push_back(f);
        mono = f.instant.ns + 1'000'000;
        fake->fail = i < 50;
        f = ref.next();
    }
    EXPECT_EQ(f.instant.ns + kTaiOffset, exact_ns(f.index, grid.field_rate));
    EXPECT_EQ(ref.status().realignments, 1u);
    EXPECT_EQ(ref.status().state, GenlockState::locked);
    EXPECT_EQ(check_schedule(fields, grid, 1000.0), 1);
}

TEST(SystemPtpClock, ReadsClockTaiAndNamesWhatItCannotOpen) {
    SystemPtpClock tai("tai");
    std::int64_t before = 0;
    std::int64_t t = 0;
    std::int64_t after = 0;
    ASSERT_TRUE(tai.read(before, t, after));
    EXPECT_LE(before, after);
    EXPECT_GT(t, before);  // TAI counts from 1970, MONO from boot
    EXPECT_STREQ(tai.name(), "CLOCK_TAI");
    try {
        SystemPtpClock missing("/dev/ptp9");
        FAIL() << "opened /dev/ptp9";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("/dev/ptp9: cannot open the PTP hardware clock"), std::string::npos)
            << e.what();
    }
    try {
        SystemPtpClock not_a_clock("/dev/null");
        FAIL() << "read /dev/null as a clock";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("/dev/null: not a readable PTP clock"), std::string::npos) << e.what();
    }
    EXPECT_THROW(SystemPtpClock("ptp0"), std::runtime_error);
    FieldReferenceSettings s;
    s.kind = ReferenceKind::ptp;
    s.ptp_clock = "/dev/ptp9";
    EXPECT_THROW(make_field_reference(grid_of("1080i50"), s), std::runtime_error);
    s.ptp_clock = "tai";
    EXPECT_EQ(make_field_reference(grid_of("1080i50"), s)->status().kind, ReferenceKind::ptp);
}

TEST(Genlock, StatusNamesAndDescription) {
    EXPECT_STREQ(to_string(ReferenceKind::free_run), "free-run");
    EXPECT_STREQ(to_string(GenlockState::holdover), "holdover");
    FieldReferenceSettings s;
    s.kind = ReferenceKind::video;
    auto ref = make_field_reference(grid_of("1080i59.94"), s);
    ref->first(MonoInstant{kSecond});
    ref->observe(7, MonoInstant{2 * kSecond});
    const std::string line = describe(ref->status());
    EXPECT_NE(line.find("genlock video: acquiring"), std::string::npos) << line;
    EXPECT_NE(line.find("lock time never"), std::string::npos) << line;
    EXPECT_NE(line.find("first video stamp, field 7"), std::string::npos) << line;
}

}  // namespace
}  // namespace vset
