#include "tracking/fusion.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <type_traits>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <glm/gtc/quaternion.hpp>

namespace vset::tracking {

namespace {

constexpr int kMaxDim = 9 + 3 * CameraFusion::kMaxDrifting;  // [x(3), rate(3), accel(3), bias(3) per drifting source]
constexpr int kMaxMeas = 3;

// Fixed capacity, run-time size: Eigen keeps these on the stack, so nothing allocates.
using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxDim, kMaxDim>;
using Vec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxDim, 1>;
using KMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxDim, kMaxMeas>;
using SMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxMeas, kMaxMeas>;
using MVec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxMeas, 1>;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

// The hot kernels are templates on the block's dimension D (and its axis count A, the
// measurement's dimension M), instantiated for the sizes that occur (with_size(), with_layout(),
// with_rows()), so Eigen unrolls and vectorises the small products; Eigen::Dynamic is the
// run-time sized fallback. Temporaries keep a fixed capacity either way (no allocation).
template <int N>
constexpr int kCapacity = N == Eigen::Dynamic ? kMaxDim : N;
template <int R, int C>
using Sized = Eigen::Matrix<double, R, C, Eigen::ColMajor, kCapacity<R>, kCapacity<C>>;
// A covariance held in a Mat (column-major, leading dimension its size), seen at size D.
template <int D>
Eigen::Map<Eigen::Matrix<double, D, D>> square(Mat& P) {
    return {P.data(), P.rows(), P.cols()};
}
template <int D>
Eigen::Map<const Eigen::Matrix<double, D, D>> square(const Mat& P) {
    return {P.data(), P.rows(), P.cols()};
}
template <int N>
using Constant = std::integral_constant<int, N>;

Vec3 to_eigen(const glm::dvec3& v) {
    return {v.x, v.y, v.z};
}
glm::dvec3 to_glm(const Vec3& v) {
    return {v.x(), v.y(), v.z()};
}

// Rotation vector (world axes) -> unit quaternion, exact for small angles too.
glm::dquat exp_rotation(const Vec3& v) {
    const double angle = v.norm();
    if (angle < 1e-9) {
        return glm::normalize(glm::dquat(1.0, 0.5 * v.x(), 0.5 * v.y(), 0.5 * v.z()));
    }
    const Vec3 axis = v / angle;
    return glm::angleAxis(angle, glm::dvec3(axis.x(), axis.y(), axis.z()));
}

// Unit quaternion -> rotation vector of the shortest rotation it represents (q and -q alike).
Vec3 log_rotation(glm::dquat q) {
    if (q.w < 0.0) {
        q = -q;
    }
    const Vec3 v(q.x, q.y, q.z);
    const double s = v.norm();
    if (s < 1e-12) {
        return 2.0 * v / std::max(q.w, 1e-300);
    }
    return v * (2.0 * std::atan2(s, q.w) / s);
}

Mat3 rotation_matrix(const glm::dquat& q) {
    const glm::dmat3 m = glm::mat3_cast(q);
    Mat3 r;
    for (int c = 0; c < 3; ++c) {
        for (int rr = 0; rr < 3; ++rr) {
            r(rr, c) = m[c][rr];
        }
    }
    return r;
}

bool finite(const glm::dvec3& v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}
bool finite(const glm::dquat& q) {
    return std::isfinite(q.w) && std::isfinite(q.x) && std::isfinite(q.y) && std::isfinite(q.z);
}

// The standard normal quantile by bisection on erfc (once per construction, not per sample).
double normal_quantile(double p) {
    double lo = -40.0;
    double hi = 40.0;
    for (int i = 0; i < 200; ++i) {
        const double mid = 0.5 * (lo + hi);
        const double cdf = 0.5 * std::erfc(-mid / std::sqrt(2.0));
        (cdf < p ? lo : hi) = mid;
    }
    return 0.5 * (lo + hi);
}

// Chi-square quantile with k degrees of freedom (Wilson-Hilferty; within 1% for k >= 1 at the
// probabilities a gate uses).
double chi2_quantile(double p, int k) {
    const double z = normal_quantile(p);
    const double a = 2.0 / (9.0 * k);
    const double c = 1.0 - a + z * std::sqrt(a);
    return k * c * c * c;
}

// Which state components a measurement sees. Every H here selects: row r has a 1 at column
// axis[r] and, for a drifting source, another at bias[r] (-1: none). So P H' is a sum of columns
// of P and H P H' of rows of P H', with no product formed.
struct Selection {
    int rows = 0;
    std::array<int, kMaxMeas> axis{};
    std::array<int, kMaxMeas> bias{-1, -1, -1};
};

// The F of one propagation over dt: per axis x' = A x + dt rate (+ dt^2/2 accel), rate' = rate
// (+ dt accel), biases decaying by `decay`; A is the rotation over the interval for a rotational
// block (world-frame errors turn with the camera), else the identity.
struct Transition {
    double dt = 0.0;
    Mat3 rotation = Mat3::Identity();
    std::array<double, CameraFusion::kMaxDrifting> decay{1.0, 1.0};
};

// One kinematic block of the state: `axes` components (3: a rotation or a position; 1: a lens
// axis), their rate, with order 3 their acceleration, and a bias of `axes` components per
// drifting source. The error state is laid out [x, rate, (accel,) bias_0, bias_1, ...].
struct Block {
    bool rotational = false;
    int axes = 3;
    int order = 2;  // 2: constant velocity; 3: constant acceleration
    int biases = 0;
    // Nominal state.
    glm::dquat q{1.0, 0.0, 0.0, 0.0};  // rotational blocks
    Vec3 x = Vec3::Zero();             // other blocks (component 0 only for a lens axis)
    Vec3 rate = Vec3::Zero();
    Vec3 accel = Vec3::Zero();  // order 3
    std::array<Vec3, CameraFusion::kMaxDrifting> bias{Vec3::Zero(), Vec3::Zero()};
    Mat P;
    MonoInstant t;        // the instant the nominal state describes
    MonoInstant updated;  // the instant of the newest accepted measurement
    bool initialised = false;
    // Adaptive process noise: the multiplier of the noise density squared, and the running mean
    // of the normalised innovation (per dimension) that drives it.
    double q_scale = 1.0;
    double nis_mean = 1.0;

    // What the sample of this snapshot did to the block, kept for the smoother: it runs
    // backwards over these steps with the filter's own F, H, K and innovations (the modified
    // Bryson-Frazier form), so most of its steps need no propagation or factorisation.
    enum class Step : std::uint8_t {
        untouched,   // the sample does not observe this block
        propagated,  // brought to the sample's instant (`transition`), the measurement gated out
        updated,     // propagated and updated (`seen`, `gain`, `weighted_innovation`)
        restarted,   // started afresh (or its covariance repaired): nothing before it is linked
    };
    Step step = Step::untouched;
    bool loosened = false;  // propagated by the second look, with the loosest process noise
    Transition transition;
    Selection seen;            // H
    KMat gain;                 // K = P H' S^-1
    MVec weighted_innovation;  // S^-1 r

    int dim() const { return axes * (order + biases); }
    int bias_at(int k) const { return axes * (order + k); }
};

// Calls f(Constant<D>) with a block's dimension as a compile-time constant where it is one that
// occurs (a lens axis: 2; a rotation or position with constant velocity or acceleration and up
// to two bias sets: 6, 9, 12 or 15), else with the run-time sized fallback.
template <typename F>
void with_size(int dim, F&& f) {
    static_assert(kMaxDim == 15, "the sizes below cover every block up to kMaxDim");
    switch (dim) {
        case 2:
            f(Constant<2>{});
            return;
        case 6:
            f(Constant<6>{});
            return;
        case 9:
            f(Constant<9>{});
            return;
        case 12:
            f(Constant<12>{});
            return;
        case 15:
            f(Constant<15>{});
            return;
        default:
            f(Constant<Eigen::Dynamic>{});
            return;
    }
}

// The same with the axis count A too (1 for the size-2 lens axes, else 3).
template <typename F>
void with_layout(const Block& b, F&& f) {
    with_size(b.dim(), [&](auto d) {
        constexpr int D = decltype(d)::value;
        constexpr int A = D == 2 ? 1 : (D == Eigen::Dynamic ? Eigen::Dynamic : 3);
        if (A == Eigen::Dynamic || A == b.axes) {
            f(d, Constant<A>{});
        } else {
            f(Constant<Eigen::Dynamic>{}, Constant<Eigen::Dynamic>{});
        }
    });
}

// Likewise for a measurement's dimension (a pose axis 3; a height or a lens axis 1).
template <typename F>
void with_rows(int rows, F&& f) {
    if (rows == 3) {
        f(Constant<3>{});
    } else if (rows == 1) {
        f(Constant<1>{});
    } else {
        f(Constant<Eigen::Dynamic>{});
    }
}

// Everything the filter knows after one sample.
struct State {
    Block rot;
    Block pos;
    Block hfov;
    Block focus;
};

struct BlockNoise {
    // The square root of the white-noise density driving the highest derivative: acceleration
    // (order 2: velocity change per sqrt(s)) or jerk (order 3: acceleration change per sqrt(s)).
    double density = 0.0;
    // Per bias slot: stationary sigma of each component, and the time constant.
    std::array<double, CameraFusion::kMaxDrifting> bias_ss{};
    std::array<double, CameraFusion::kMaxDrifting> bias_tau_s{60.0, 60.0};
};

// P <- (P + P') / 2, the same to the last bit for (r, c) and (c, r).
template <typename Matrix>
void symmetrise(Matrix&& P) {
    using Plain = typename std::remove_reference_t<Matrix>::PlainObject;
    const Sized<Plain::RowsAtCompileTime, Plain::ColsAtCompileTime> transposed = P.transpose();
    P = 0.5 * (P + transposed);
}

// The rotation over dt at the mean angular velocity of the interval.
Vec3 rotation_step(const Block& b, double dt) {
    return (b.order == 3 ? b.rate + 0.5 * dt * b.accel : b.rate) * dt;
}

// The F that propagate() applies over dt from block b (the turn of a rotational block given).
Transition transition_of(const Block& b, double dt, const BlockNoise& noise, const glm::dquat& turn) {
    Transition tr;
    tr.dt = dt;
    if (b.rotational) {
        tr.rotation = rotation_matrix(turn);
    }
    for (int k = 0; k < b.biases; ++k) {
        const auto kk = static_cast<std::size_t>(k);
        tr.decay[kk] = std::exp(-dt / noise.bias_tau_s[kk]);
    }
    return tr;
}

// F P F' + Q, with F's structure used: only the x and rate rows and columns change, and only the
// rotation (3 x 3) needs a product.
template <int D, int A>
void propagate_covariance(Block& b, const Transition& tr, const BlockNoise& noise, bool symmetric) {
    auto P = square<D>(b.P);
    const int a = b.axes;
    const bool ca = b.order == 3;
    const double dt = tr.dt;
    const double h = 0.5 * dt * dt;
    // Rows, then columns: x' = A x + dt rate (+ dt^2/2 accel); rate' = rate (+ dt accel). The
    // row blocks do not overlap, so each step reads rows the earlier steps left alone.
    if (b.rotational) {
        const Sized<3, D> rows = tr.rotation.lazyProduct(P.template topRows<3>());
        P.template topRows<3>() = rows;
    }
    P.template topRows<A>(a) += dt * P.template middleRows<A>(a, a);
    if (ca) {
        P.template topRows<A>(a) += h * P.template middleRows<A>(2 * a, a);
        P.template middleRows<A>(a, a) += dt * P.template middleRows<A>(2 * a, a);
    }
    if (b.rotational) {
        const Sized<D, 3> cols = P.template leftCols<3>().lazyProduct(tr.rotation.transpose());
        P.template leftCols<3>() = cols;
    }
    P.template leftCols<A>(a) += dt * P.template middleCols<A>(a, a);
    if (ca) {
        P.template leftCols<A>(a) += h * P.template middleCols<A>(2 * a, a);
        P.template middleCols<A>(a, a) += dt * P.template middleCols<A>(2 * a, a);
    }
    // The discretised white noise, per axis: order 2 q [dt^3/3 dt^2/2; dt^2/2 dt]; order 3 the
    // white-jerk matrix.
    const double q = noise.density * noise.density * b.q_scale;
    const double d2 = dt * dt;
    const double d3 = d2 * dt;
    for (int i = 0; i < a; ++i) {
        if (!ca) {
            P(i, i) += q * d3 / 3.0;
            P(i, a + i) += q * d2 / 2.0;
            P(a + i, i) += q * d2 / 2.0;
            P(a + i, a + i) += q * dt;
            continue;
        }
        const int v = a + i;
        const int c = 2 * a + i;
        P(i, i) += q * d3 * d2 / 20.0;
        P(i, v) += q * d2 * d2 / 8.0;
        P(v, i) += q * d2 * d2 / 8.0;
        P(i, c) += q * d3 / 6.0;
        P(c, i) += q * d3 / 6.0;
        P(v, v) += q * d3 / 3.0;
        P(v, c) += q * d2 / 2.0;
        P(c, v) += q * d2 / 2.0;
        P(c, c) += q * dt;
    }
    // Gauss-Markov biases: decay towards zero, bounded variance.
    for (int k = 0; k < b.biases; ++k) {
        const auto kk = static_cast<std::size_t>(k);
        const double phi = tr.decay[kk];
        const double qb = noise.bias_ss[kk] * noise.bias_ss[kk] * (1.0 - phi * phi);
        const int first = b.bias_at(k);
        P.template middleRows<A>(first, a) *= phi;
        P.template middleCols<A>(first, a) *= phi;
        for (int i = first; i < first + a; ++i) {
            P(i, i) += qb;
        }
    }
    if (symmetric) {
        symmetrise(P);
    }
}

// Propagates a block's nominal state and covariance by dt >= 0, and records the F it used.
// The covariance comes out symmetric to the last bit only when `symmetric` (an update that
// follows symmetrises anyway).
void propagate(Block& b, Duration dt_d, const BlockNoise& noise, bool symmetric = true) {
    const double dt = dt_d.seconds();
    b.t = b.t + dt_d;
    if (!(dt > 0.0)) {
        return;
    }
    const int a = b.axes;
    const bool ca = b.order == 3;
    const double h = 0.5 * dt * dt;
    glm::dquat turn(1.0, 0.0, 0.0, 0.0);
    if (b.rotational) {
        turn = exp_rotation(rotation_step(b, dt));
        b.q = glm::normalize(turn * b.q);
    } else {
        b.x.head(a) += b.rate.head(a) * dt;
        if (ca) {
            b.x.head(a) += b.accel.head(a) * h;
        }
    }
    if (ca) {
        b.rate.head(a) += b.accel.head(a) * dt;
    }
    b.transition = transition_of(b, dt, noise, turn);
    for (int k = 0; k < b.biases; ++k) {
        b.bias[static_cast<std::size_t>(k)] *= b.transition.decay[static_cast<std::size_t>(k)];
    }
    with_layout(b, [&](auto d, auto axes) {
        propagate_covariance<decltype(d)::value, decltype(axes)::value>(b, b.transition, noise, symmetric);
    });
}

template <int D, int A>
void transition_transposed_times_sized(const Block& b, const Transition& tr, const Vec& yv, Vec& outv) {
    const int a = b.axes;
    const double dt = tr.dt;
    const Eigen::Map<const Eigen::Matrix<double, D, 1>> y(yv.data(), yv.size());
    Eigen::Map<Eigen::Matrix<double, D, 1>> out(outv.data(), outv.size());
    out = y;
    if (b.rotational) {
        out.template head<3>() = tr.rotation.transpose() * y.template head<3>();
    }
    out.template segment<A>(a, a) += dt * y.template head<A>(a);
    if (b.order == 3) {
        out.template segment<A>(2 * a, a) += 0.5 * dt * dt * y.template head<A>(a) + dt * y.template segment<A>(a, a);
    }
    for (int k = 0; k < b.biases; ++k) {
        out.template segment<A>(b.bias_at(k), a) *= tr.decay[static_cast<std::size_t>(k)];
    }
}

// F' y for a transition of a block with b's layout (the smoother's step back in time).
Vec transition_transposed_times(const Block& b, const Transition& tr, const Vec& y) {
    Vec out(y.size());
    with_layout(b, [&](auto d, auto axes) {
        transition_transposed_times_sized<decltype(d)::value, decltype(axes)::value>(b, tr, y, out);
    });
    return out;
}

// The error vector that takes nominal state `from` to `to` (same block layout).
Vec difference(const Block& to, const Block& from) {
    const int a = to.axes;
    Vec d(to.dim());
    if (to.rotational) {
        d.head(3) = log_rotation(to.q * glm::inverse(from.q));
    } else {
        d.head(a) = to.x.head(a) - from.x.head(a);
    }
    d.segment(a, a) = to.rate.head(a) - from.rate.head(a);
    if (to.order == 3) {
        d.segment(2 * a, a) = to.accel.head(a) - from.accel.head(a);
    }
    for (int k = 0; k < to.biases; ++k) {
        const auto kk = static_cast<std::size_t>(k);
        d.segment(to.bias_at(k), a) = to.bias[kk].head(a) - from.bias[kk].head(a);
    }
    return d;
}

// P v for a block's covariance, at the block's compile-time size.
Vec multiply(const Mat& P, const Vec& v) {
    Vec out(P.rows());
    with_size(static_cast<int>(P.rows()), [&](auto d) {
        constexpr int D = decltype(d)::value;
        Eigen::Map<Eigen::Matrix<double, D, 1>>(out.data(), out.size()).noalias() =
            square<D>(P).lazyProduct(Eigen::Map<const Eigen::Matrix<double, D, 1>>(v.data(), v.size()));
    });
    return out;
}

// y = P^-1 v by Cholesky; false when P is not positive definite.
bool solve_covariance(const Mat& P, const Vec& v, Vec& y) {
    bool ok = false;
    with_size(static_cast<int>(P.rows()), [&](auto d) {
        constexpr int D = decltype(d)::value;
        const Eigen::LLT<Sized<D, D>> llt(square<D>(P));
        ok = llt.info() == Eigen::Success;
        if (ok) {
            y = llt.solve(v);
        }
    });
    return ok;
}

// The smoother's adjoint before an update from the one after it: (I - K H)' lambda + H' S^-1 r,
// with the H, K and S^-1 r the update kept.
Vec adjoint_before_update(const Block& updated, const Vec& lambda) {
    Vec before = lambda;
    with_size(updated.dim(), [&](auto d) {
        with_rows(updated.seen.rows, [&](auto rows) {
            constexpr int D = decltype(d)::value;
            constexpr int M = decltype(rows)::value;
            const Eigen::Map<const Eigen::Matrix<double, D, M>> K(updated.gain.data(), updated.gain.rows(),
                                                                  updated.gain.cols());
            const Eigen::Map<const Eigen::Matrix<double, M, 1>> w(updated.weighted_innovation.data(),
                                                                  updated.weighted_innovation.size());
            const Sized<M, 1> u =
                w - K.transpose() * Eigen::Map<const Eigen::Matrix<double, D, 1>>(lambda.data(), lambda.size());
            for (int r = 0; r < updated.seen.rows; ++r) {
                const auto ri = static_cast<std::size_t>(r);
                before(updated.seen.axis[ri]) += u(r);
                if (updated.seen.bias[ri] >= 0) {
                    before(updated.seen.bias[ri]) += u(r);
                }
            }
        });
    });
    return before;
}

// Moves the nominal state by an error vector (multiplicative for the rotation).
void inject(Block& b, const Vec& dx) {
    const int a = b.axes;
    if (b.rotational) {
        b.q = glm::normalize(exp_rotation(dx.head(3)) * b.q);
    } else {
        b.x.head(a) += dx.head(a);
    }
    b.rate.head(a) += dx.segment(a, a);
    if (b.order == 3) {
        b.accel.head(a) += dx.segment(2 * a, a);
    }
    for (int k = 0; k < b.biases; ++k) {
        b.bias[static_cast<std::size_t>(k)].head(a) += dx.segment(b.bias_at(k), a);
    }
}

// One measurement of a block: residual r (measured minus predicted, in the error space of the
// measurement), the components it sees (H) and its noise R; mahalanobis2() adds P H', S, S^-1
// and S^-1 r for the update.
struct Measurement {
    Selection h;
    MVec r;
    SMat R;
    // Filled by mahalanobis2():
    KMat PHt;
    SMat S;
    SMat S_inv;
    MVec S_inv_r;
};

// A sample stamped dt off reads the motion over dt: with dt ~ N(0, jitter_s^2) its noise gains
// jitter_s^2 w w', w the predicted rate of the axes it measures (rank one: along the motion).
template <typename Rate>
void add_stamp_jitter(SMat& R, const Rate& w, double jitter_s) {
    if (jitter_s > 0.0) {
        R.noalias() += (jitter_s * jitter_s) * (w * w.transpose());
    }
}

// x * 0 is 0 for every finite x and NaN for an infinite or NaN one: one vectorised sum instead
// of a test per element.
template <int D>
bool all_finite(const Eigen::Map<const Eigen::Matrix<double, D, D>>& P) {
    return (P.array() * 0.0).sum() == 0.0;
}

// Positive, finite variances and finite covariances.
bool covariance_sane(const Mat& Pm) {
    bool sane = true;
    with_size(static_cast<int>(Pm.rows()), [&](auto d) {
        const auto P = square<decltype(d)::value>(Pm);
        for (Eigen::Index i = 0; i < P.rows(); ++i) {
            sane = sane && P(i, i) > 0.0 && std::isfinite(P(i, i));
        }
        sane = sane && all_finite(P);
    });
    return sane;
}

// mahalanobis2() at compile-time sizes.
template <int D, int M>
double mahalanobis2_sized(const Mat& Pm, Measurement& m) {
    const auto P = square<D>(Pm);
    const Eigen::Index d = Pm.rows();
    const int rows = m.h.rows;
    m.PHt.resize(d, rows);
    Eigen::Map<Eigen::Matrix<double, D, M>> PHt(m.PHt.data(), d, rows);
    for (int r = 0; r < rows; ++r) {
        const auto i = static_cast<std::size_t>(r);
        PHt.col(r) = P.col(m.h.axis[i]);
        if (m.h.bias[i] >= 0) {
            PHt.col(r) += P.col(m.h.bias[i]);
        }
    }
    Sized<M, M> S = m.R;
    for (int r = 0; r < rows; ++r) {
        const auto i = static_cast<std::size_t>(r);
        S.row(r) += PHt.row(m.h.axis[i]);
        if (m.h.bias[i] >= 0) {
            S.row(r) += PHt.row(m.h.bias[i]);
        }
    }
    m.S.resize(rows, rows);
    Eigen::Map<Eigen::Matrix<double, M, M>>(m.S.data(), rows, rows) = S;
    const Eigen::LDLT<Sized<M, M>> factor(S);
    if (factor.info() != Eigen::Success) {
        return std::numeric_limits<double>::infinity();
    }
    // S^-1 column by column, for S^-1 r here and the gain P H' S^-1 of the update: Eigen solves a
    // matrix right-hand side with its blocked, packing solver, far slower at these sizes.
    Sized<M, M> S_inv(rows, rows);
    for (int c = 0; c < rows; ++c) {
        S_inv.col(c) = factor.solve(Sized<M, 1>::Unit(rows, c));
    }
    m.S_inv.resize(rows, rows);
    Eigen::Map<Eigen::Matrix<double, M, M>>(m.S_inv.data(), rows, rows) = S_inv;
    const Sized<M, 1> residual = m.r;
    const Sized<M, 1> y = S_inv.lazyProduct(residual);
    m.S_inv_r.resize(rows);
    Eigen::Map<Eigen::Matrix<double, M, 1>>(m.S_inv_r.data(), rows) = y;
    const double d2 = residual.dot(y);
    return std::isfinite(d2) && d2 >= 0.0 ? d2 : std::numeric_limits<double>::infinity();
}

// Mahalanobis distance squared of a measurement against a block (infinite when S is not
// factorisable); fills the rest of m for the update.
double mahalanobis2(const Block& b, Measurement& m) {
    double d2 = 0.0;
    with_size(b.dim(), [&](auto d) {
        with_rows(m.h.rows,
                  [&](auto rows) { d2 = mahalanobis2_sized<decltype(d)::value, decltype(rows)::value>(b.P, m); });
    });
    return d2;
}

// The gain K = P H' S^-1 (into `gain`), the correction K r (into `dx`) and the covariance update
// in Joseph form,
// P - K H P - P H' K' + K S K', symmetrised, as sym(P + (K S - 2 P H') K'): one product, the
// symmetrising (needed anyway) supplying the transposed half.
template <int D, int M>
void gain_and_joseph_update(Mat& Pm, KMat& gain, const Measurement& m, Vec& dx) {
    auto P = square<D>(Pm);
    const Eigen::Index d = Pm.rows();
    const Eigen::Index rows = m.h.rows;
    const Eigen::Map<const Eigen::Matrix<double, D, M>> PHt(m.PHt.data(), d, rows);
    const Eigen::Map<const Eigen::Matrix<double, M, M>> S(m.S.data(), rows, rows);
    const Eigen::Map<const Eigen::Matrix<double, M, M>> S_inv(m.S_inv.data(), rows, rows);
    gain.resize(d, rows);
    Eigen::Map<Eigen::Matrix<double, D, M>> K(gain.data(), d, rows);
    K.noalias() = PHt.lazyProduct(S_inv);
    dx.resize(d);
    Eigen::Map<Eigen::Matrix<double, D, 1>>(dx.data(), d).noalias() =
        K * Eigen::Map<const Eigen::Matrix<double, M, 1>>(m.r.data(), rows);
    const Sized<D, M> G = K.lazyProduct(S) - 2.0 * PHt;
    P.noalias() += G.lazyProduct(K.transpose());
    symmetrise(P);
}

// Kalman update, the covariance in Joseph form (exact for any K). Returns false when the
// covariance had to be repaired. Needs mahalanobis2() on the same block and measurement first.
// Keeps H, K and S^-1 r in the block for the smoother.
bool kalman_update(Block& b, const Measurement& m) {
    b.seen = m.h;
    b.weighted_innovation = m.S_inv_r;
    b.step = Block::Step::updated;
    Vec dx;
    with_size(b.dim(), [&](auto d) {
        with_rows(m.h.rows, [&](auto rows) {
            gain_and_joseph_update<decltype(d)::value, decltype(rows)::value>(b.P, b.gain, m, dx);
        });
    });
    if (!dx.allFinite()) {
        return false;
    }
    inject(b, dx);
    return covariance_sane(b.P);
}

// Adaptive process noise (Sage-Husa in spirit): innovations larger than the filter expects raise
// the process noise, smaller ones let it fall back, between 1 and `max_scale` times the
// configured density squared. A camera at rest keeps the low noise of a steady shot; a pan that
// starts makes the innovations grow and the model loosens within a few samples.
void adapt(Block& b, double d2, int dims, double max_scale) {
    if (max_scale <= 1.0 || dims <= 0) {
        return;
    }
    constexpr double kAlpha = 0.5;  // weight of the newest innovation
    b.nis_mean = (1.0 - kAlpha) * b.nis_mean + kAlpha * (d2 / dims);
    b.q_scale = std::clamp(b.q_scale * std::clamp(b.nis_mean, 0.7, 10.0), 1.0, max_scale);
}

}  // namespace

const char* axis_name(Axis a) {
    switch (a) {
        case axis_orientation:
            return "orientation";
        case axis_position:
            return "position";
        case axis_height:
            return "height";
        case axis_hfov:
            return "hfov";
        case axis_focus:
            return "focus";
    }
    return nullptr;
}

std::string axes_text(AxisMask m) {
    std::string out;
    for (Axis a : {axis_orientation, axis_position, axis_height, axis_hfov, axis_focus}) {
        if (m & a) {
            out += out.empty() ? "" : ", ";
            out += axis_name(a);
        }
    }
    return out.empty() ? "none" : out;
}

struct CameraFusion::Impl {
    struct Entry {
        TrackingSample s;
        std::uint16_t source = 0;
        bool counted = false;   // its verdict is in the source's counters
        bool accepted = false;  // the verdict counted
    };

    explicit Impl(const CameraFusion& f) : owner(f) {}

    const CameraFusion& owner;
    std::vector<Entry> entries;  // ring, time order from head
    std::vector<State> snaps;    // snaps[i]: the state after entry i (same ring indices)
    std::size_t head = 0;
    std::size_t size = 0;
    std::size_t applied = 0;     // entries [0, applied) have valid snapshots
    State base;                  // the state before entry 0
    State initial;               // the empty state (blocks laid out, nothing initialised)
    std::vector<int> bias_slot;  // per source: its bias index, -1 when not drifting
    BlockNoise rot_noise, pos_noise, hfov_noise, focus_noise;
    MonoInstant base_until{std::numeric_limits<std::int64_t>::min()};  // newest sample folded into base
    std::array<double, kMaxMeas * 2 + 1> gate{};                       // chi-square bound by dimension

    std::size_t ring(std::size_t i) const { return (head + i) % entries.size(); }
    Entry& entry(std::size_t i) { return entries[ring(i)]; }
    const Entry& entry(std::size_t i) const { return entries[ring(i)]; }
    State& snap(std::size_t i) { return snaps[ring(i)]; }
    const State& snap(std::size_t i) const { return snaps[ring(i)]; }
    const State& before(std::size_t i) const { return i == 0 ? base : snap(i - 1); }

    // First index whose sample instant is later than t (entries at equal instants keep their
    // arrival order).
    std::size_t upper_bound(MonoInstant t) const {
        std::size_t lo = 0;
        std::size_t hi = size;
        while (lo < hi) {
            const std::size_t mid = lo + (hi - lo) / 2;
            if (entry(mid).s.t <= t) {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        return lo;
    }

    static void propagate_to(Block& b, MonoInstant t, const BlockNoise& noise, bool symmetric = true) {
        if (b.initialised && t > b.t) {
            propagate(b, t - b.t, noise, symmetric);
        }
    }
    // propagate_to() for a sample: the step the smoother will run back over (F = I when the
    // block is already at t).
    static void advance(Block& b, MonoInstant t, const BlockNoise& noise) {
        b.step = Block::Step::propagated;
        b.loosened = false;
        b.transition = Transition{};
        propagate_to(b, t, noise, false);  // apply() symmetrises it if no update follows
    }

    // Folds entries [0, n) (applied) into the base state: one copy, the state after the last.
    void fold_oldest(std::size_t n = 1) {
        base = snap(n - 1);
        base_until = entry(n - 1).s.t;
        head = ring(n);
        size -= n;
        applied -= n;
    }

    void smooth(State& st, std::size_t k, MonoInstant t) const;

    void apply_pending(CameraFusion& f) {
        for (std::size_t i = applied; i < size; ++i) {
            State& st = snap(i);
            const State& prior = before(i);
            st = prior;
            Entry& e = entry(i);
            const bool accepted = apply(f, st, prior, e);
            FusionSourceStatus& ss = f.status_[e.source];
            if (!e.counted) {
                e.counted = true;
                e.accepted = accepted;
                if (accepted) {
                    ++ss.accepted;
                    ss.rejects_in_row = 0;
                    ss.last_accepted = std::max(ss.last_accepted, e.s.t);
                } else {
                    ++ss.gated;
                    ++ss.rejects_in_row;
                }
            } else {
                ++f.counters_.reapplied;
                if (accepted != e.accepted) {
                    // A re-run changed the verdict: keep the counters true to the final one.
                    e.accepted = accepted;
                    if (accepted) {
                        ++ss.accepted;
                        --ss.gated;
                        ss.last_accepted = std::max(ss.last_accepted, e.s.t);
                    } else {
                        --ss.accepted;
                        ++ss.gated;
                    }
                }
            }
        }
        applied = size;
    }

    // Is another source, not `self`, currently carrying `axis` (accepted recently, not failing)?
    bool others_carry(const CameraFusion& f, std::size_t self, AxisMask axis, MonoInstant t) const {
        for (std::size_t i = 0; i < f.sources_.size(); ++i) {
            if (i == self || !(f.sources_[i].observes & axis)) {
                continue;
            }
            const FusionSourceStatus& s = f.status_[i];
            if (s.last_accepted.ns != 0 && t - s.last_accepted <= f.sources_[i].stale_after &&
                s.rejects_in_row < f.sources_[i].reject_limit) {
                return true;
            }
        }
        return false;
    }

    // Applies entry e to state st (already a copy of `prior`, the state before it). True when
    // accepted (a restart from the sample counts as accepted).
    bool apply(CameraFusion& f, State& st, const State& prior, const Entry& e) {
        const std::array<Block*, 4> blocks = {&st.rot, &st.pos, &st.hfov, &st.focus};
        for (Block* b : blocks) {
            b->step = Block::Step::untouched;
        }
        const bool accepted = measure(f, st, prior, e);
        for (Block* b : blocks) {
            if (b->step == Block::Step::propagated) {  // the gate refused it: no update symmetrised it
                with_size(b->dim(), [&](auto d) { symmetrise(square<decltype(d)::value>(b->P)); });
            }
        }
        return accepted;
    }

    // apply() without the bookkeeping of the steps.
    bool measure(CameraFusion& f, State& st, const State& prior, const Entry& e) {
        const TrackingSample& s = e.s;
        const FusionSourceSettings& src = f.sources_[e.source];
        const int slot = bias_slot[e.source];
        const AxisMask obs = src.observes;
        const Duration restart_after = owner.settings_.restart_after;

        // Which parts of the sample this source observes.
        const bool has_rot = (obs & axis_orientation) != 0;
        const bool has_pos = (obs & axis_position) != 0;
        const bool has_height = !has_pos && (obs & axis_height) != 0;
        const bool has_trans = has_pos || has_height;
        const bool has_hfov = (obs & axis_hfov) && s.hfov > 0.0;
        const bool has_focus = (obs & axis_focus) && s.focus_m > 0.0;

        const bool own_cov = src.use_sample_covariance && s.covariance.has_value();
        const auto cov = [&](int r, int c) { return (*s.covariance)[static_cast<std::size_t>(r * 6 + c)]; };
        const double rot_var = std::pow(deg_to_rad(src.orientation_sigma_deg), 2);
        const double pos_var = src.position_sigma_m * src.position_sigma_m;
        const double jitter_s = src.stamp_jitter.seconds();

        // The sample's verdict is its pose's where it has one (a lens reading that agrees must not
        // hide a pose that does not), else its lens axes'.
        bool pose_accepted = false;
        bool pose_rejected = false;
        bool lens_accepted = false;
        bool lens_rejected = false;
        const bool count_restart = !e.counted;

        // Pose: rotation and position, gated together (one sample, one verdict).
        const glm::dquat q_meas = glm::normalize(s.pose.orientation);
        const Vec3 p_meas = to_eigen(s.pose.position);
        const bool rot_fresh = has_rot && (!st.rot.initialised || s.t - st.rot.updated > restart_after);
        const bool pos_fresh = has_trans && (!st.pos.initialised || s.t - st.pos.updated > restart_after);
        Measurement mr;
        Measurement mp;
        double d2 = 0.0;
        double d2_rot = 0.0;
        double d2_pos = 0.0;
        // Which components a pose measurement sees: `rows` axes from `first`, and the source's bias.
        const auto select = [&](const Block& b, int rows, int first) {
            Selection h;
            h.rows = rows;
            for (int r = 0; r < rows; ++r) {
                const auto i = static_cast<std::size_t>(r);
                h.axis[i] = first + r;
                h.bias[i] = slot >= 0 ? b.bias_at(slot) + first + r : -1;
            }
            return h;
        };
        int m_dim = 0;
        if (has_rot && !rot_fresh) {
            Block& b = st.rot;
            advance(b, s.t, rot_noise);
            mr.h = select(b, 3, 0);
            const Vec3 bias = slot >= 0 ? b.bias[static_cast<std::size_t>(slot)] : Vec3::Zero();
            // Measured = exp(bias) * q: the residual is measured minus predicted, in world axes.
            mr.r = log_rotation(q_meas * glm::inverse(exp_rotation(bias) * b.q));
            mr.R = SMat::Identity(3, 3) * rot_var;
            if (own_cov) {
                for (int r = 0; r < 3; ++r) {
                    for (int c = 0; c < 3; ++c) {
                        mr.R(r, c) = cov(r, c);
                    }
                }
            }
            add_stamp_jitter(mr.R, b.rate.head(3), jitter_s);
            d2_rot = mahalanobis2(b, mr);
            d2 += d2_rot;
            m_dim += 3;
        }
        if (has_trans && !pos_fresh) {
            Block& b = st.pos;
            advance(b, s.t, pos_noise);
            const Vec3 bias = slot >= 0 ? b.bias[static_cast<std::size_t>(slot)] : Vec3::Zero();
            const Vec3 pred = b.x + bias;
            if (has_pos) {
                mp.h = select(b, 3, 0);
                mp.r = p_meas - pred;
                mp.R = SMat::Identity(3, 3) * pos_var;
                if (own_cov) {
                    for (int r = 0; r < 3; ++r) {
                        for (int c = 0; c < 3; ++c) {
                            mp.R(r, c) = cov(r + 3, c + 3);
                        }
                    }
                }
                add_stamp_jitter(mp.R, b.rate.head(3), jitter_s);
            } else {
                mp.h = select(b, 1, 2);  // z
                mp.r = MVec::Constant(1, p_meas.z() - pred.z());
                mp.R = SMat::Constant(1, 1, own_cov ? cov(5, 5) : pos_var);
                add_stamp_jitter(mp.R, b.rate.segment(2, 1), jitter_s);
            }
            d2_pos = mahalanobis2(b, mp);
            d2 += d2_pos;
            m_dim += static_cast<int>(mp.r.size());
        }
        bool force = false;
        const double max_scale = owner.settings_.adaptive_noise_max;
        if (m_dim > 0 && max_scale > 1.0 && d2 > gate[static_cast<std::size_t>(m_dim)]) {
            // A manoeuvre the low noise did not allow for: the same sample against the loosest
            // model before it is called an outlier.
            const auto loosen = [&](Block& b, const Block& before_b, const BlockNoise& noise, Measurement& m,
                                    bool use) -> double {
                if (!use) {
                    return 0.0;
                }
                b = before_b;
                b.q_scale = max_scale;
                advance(b, s.t, noise);
                b.loosened = true;
                if (&b == &st.rot) {
                    const Vec3 bias = slot >= 0 ? b.bias[static_cast<std::size_t>(slot)] : Vec3::Zero();
                    m.r = log_rotation(q_meas * glm::inverse(exp_rotation(bias) * b.q));
                } else {
                    const Vec3 bias = slot >= 0 ? b.bias[static_cast<std::size_t>(slot)] : Vec3::Zero();
                    const Vec3 pred = b.x + bias;
                    if (m.r.size() == 3) {
                        m.r = p_meas - pred;
                    } else {
                        m.r = MVec::Constant(1, p_meas.z() - pred.z());
                    }
                }
                return mahalanobis2(b, m);
            };
            d2_rot = loosen(st.rot, prior.rot, rot_noise, mr, has_rot && !rot_fresh);
            d2_pos = loosen(st.pos, prior.pos, pos_noise, mp, has_trans && !pos_fresh);
            d2 = d2_rot + d2_pos;
        }
        if (m_dim > 0) {
            if (d2 <= gate[static_cast<std::size_t>(m_dim)]) {
                if (has_rot && !rot_fresh) {
                    adapt(st.rot, d2_rot, 3, max_scale);
                }
                if (has_trans && !pos_fresh) {
                    adapt(st.pos, d2_pos, static_cast<int>(mp.r.size()), max_scale);
                }
                if (has_rot && !rot_fresh) {
                    if (!kalman_update(st.rot, mr)) {
                        repair(f, st.rot);
                    }
                    st.rot.updated = s.t;
                }
                if (has_trans && !pos_fresh) {
                    if (!kalman_update(st.pos, mp)) {
                        repair(f, st.pos);
                    }
                    st.pos.updated = s.t;
                }
                pose_accepted = true;
            } else if (f.status_[e.source].rejects_in_row + 1 >= src.reject_limit &&
                       !others_carry(f, e.source, obs & (axis_orientation | axis_position | axis_height), s.t)) {
                // This source keeps disagreeing and no other carries these axes: the filter, not
                // the source, is what is wrong (a recalibrated tracker, a move the model
                // missed). Restart from the source.
                force = true;
            } else {
                pose_rejected = true;
            }
        }
        if (has_rot && (rot_fresh || force)) {
            Vec x0 = Vec::Zero(st.rot.dim());
            x0.head(3) = log_rotation(q_meas);
            Vec p0 = Vec::Constant(st.rot.dim(), std::pow(deg_to_rad(1.0), 2));
            p0.head(3).setConstant(own_cov ? std::max(cov(0, 0), std::max(cov(1, 1), cov(2, 2))) : rot_var);
            p0.segment(3, 3).setConstant(std::pow(deg_to_rad(60.0), 2));
            if (st.rot.order == 3) {
                p0.segment(6, 3).setConstant(std::pow(deg_to_rad(300.0), 2));
            }
            restart(f, st.rot, s.t, x0, p0, force, count_restart);
            pose_accepted = true;
        }
        if (has_trans && (pos_fresh || force)) {
            Vec x0 = Vec::Zero(st.pos.dim());
            x0.head(3) = p_meas;
            Vec p0 = Vec::Constant(st.pos.dim(), 0.01);
            p0.head(3).setConstant(has_pos ? pos_var : 1.0);  // height only: x, y unknown
            p0(2) = pos_var;
            p0.segment(3, 3).setConstant(1.0);
            if (st.pos.order == 3) {
                p0.segment(6, 3).setConstant(4.0);
            }
            restart(f, st.pos, s.t, x0, p0, force, count_restart);
            pose_accepted = true;
        }

        // Lens axes, each on its own.
        const auto lens = [&](Block& b, double value, double var, const BlockNoise& noise) {
            if (!b.initialised || s.t - b.updated > restart_after) {
                Vec x0 = Vec::Zero(2);
                x0(0) = value;
                Vec p0(2);
                p0 << var, var * 100.0 + 1e-6;
                restart(f, b, s.t, x0, p0, false, count_restart);
                lens_accepted = true;
                return;
            }
            advance(b, s.t, noise);
            Measurement m;
            m.h.rows = 1;
            m.h.axis[0] = 0;
            m.r = MVec::Constant(1, value - b.x(0));
            m.R = SMat::Constant(1, 1, var);
            add_stamp_jitter(m.R, b.rate.head(1), jitter_s);
            if (mahalanobis2(b, m) <= gate[1]) {
                if (!kalman_update(b, m)) {
                    repair(f, b);
                }
                b.updated = s.t;
                lens_accepted = true;
            } else {
                lens_rejected = true;
            }
        };
        if (has_hfov) {
            const double sigma =
                src.use_sample_covariance && s.hfov_sigma > 0.0 ? s.hfov_sigma : deg_to_rad(src.hfov_sigma_deg);
            lens(st.hfov, s.hfov, sigma * sigma, hfov_noise);
        }
        if (has_focus) {
            lens(st.focus, s.focus_m, src.focus_sigma_m * src.focus_sigma_m, focus_noise);
        }
        if (pose_accepted || pose_rejected) {
            return pose_accepted;
        }
        return lens_accepted || !lens_rejected;
    }

    // (Re)starts a block at a measurement; a forced restart keeps the other sources' biases.
    static void restart(CameraFusion& f, Block& b, MonoInstant t, const Vec& x0, const Vec& P0diag, bool keep_biases,
                        bool count) {
        const auto biases = b.bias;
        b.t = t;
        b.updated = t;
        b.rate.setZero();
        b.accel.setZero();
        for (auto& v : b.bias) {
            v.setZero();
        }
        if (b.rotational) {
            b.q = exp_rotation(x0.head(3));
        } else {
            b.x.head(b.axes) = x0.head(b.axes);
        }
        if (keep_biases) {
            b.bias = biases;
        }
        b.P = P0diag.asDiagonal();
        b.initialised = true;
        b.q_scale = 1.0;
        b.nis_mean = 1.0;
        b.step = Block::Step::restarted;
        f.counters_.restarts += count ? 1 : 0;
    }

    void repair(CameraFusion& f, Block& b) const {
        // Keep the variances that are still sane, forget the correlations.
        Mat P = Mat::Zero(b.dim(), b.dim());
        for (int i = 0; i < b.dim(); ++i) {
            const double v = b.P(i, i);
            P(i, i) = std::isfinite(v) && v > 0.0 ? v : 1.0;
        }
        b.P = P;
        b.step = Block::Step::restarted;  // the smoother does not reach back past a repair
        ++f.counters_.covariance_repairs;
    }
};

CameraFusion::CameraFusion(FusionSettings settings, std::vector<FusionSourceSettings> sources)
    : settings_(settings), sources_(std::move(sources)), status_(sources_.size()), impl_(new Impl(*this)) {
    if (sources_.size() > static_cast<std::size_t>(kMaxSources)) {
        throw std::invalid_argument("fusion: at most " + std::to_string(kMaxSources) + " sources");
    }
    if (!(settings_.gate_probability > 0.5 && settings_.gate_probability < 1.0)) {
        throw std::invalid_argument("fusion: gate_probability must lie in (0.5, 1)");
    }
    if (settings_.max_samples < 2) {
        throw std::invalid_argument("fusion: max_samples must be at least 2");
    }
    if (settings_.history.ns <= 0 || settings_.max_prediction.ns < 0 || settings_.restart_after.ns <= 0 ||
        settings_.smoothing_window.ns <= 0) {
        throw std::invalid_argument("fusion: history and restart_after must be positive, max_prediction >= 0");
    }
    for (double v : {settings_.angular_accel_deg, settings_.linear_accel_m, settings_.hfov_accel_deg,
                     settings_.focus_accel_m, settings_.angular_jerk_deg, settings_.linear_jerk_m}) {
        if (!(v > 0.0) || !std::isfinite(v)) {
            throw std::invalid_argument("fusion: process noise must be positive and finite");
        }
    }
    Impl& m = *impl_;
    const bool ca = settings_.motion == MotionModel::constant_acceleration;
    m.rot_noise.density = deg_to_rad(ca ? settings_.angular_jerk_deg : settings_.angular_accel_deg);
    m.pos_noise.density = ca ? settings_.linear_jerk_m : settings_.linear_accel_m;
    m.hfov_noise.density = deg_to_rad(settings_.hfov_accel_deg);
    m.focus_noise.density = settings_.focus_accel_m;
    int drifting = 0;
    m.bias_slot.assign(sources_.size(), -1);
    for (std::size_t i = 0; i < sources_.size(); ++i) {
        const FusionSourceSettings& s = sources_[i];
        for (double v : {s.orientation_sigma_deg, s.position_sigma_m, s.hfov_sigma_deg, s.focus_sigma_m}) {
            if (!(v > 0.0) || !std::isfinite(v)) {
                throw std::invalid_argument("fusion: source " + s.name + ": noise sigmas must be positive");
            }
        }
        if (s.reject_limit < 1 || s.stale_after.ns <= 0) {
            throw std::invalid_argument("fusion: source " + s.name + ": reject_limit >= 1, stale_after > 0");
        }
        if (!s.drifting) {
            continue;
        }
        if (drifting == kMaxDrifting) {
            throw std::invalid_argument("fusion: at most " + std::to_string(kMaxDrifting) + " drifting sources");
        }
        if (!(s.bias_walk_deg > 0.0) || !(s.bias_walk_m > 0.0) || s.bias_time_constant.ns <= 0) {
            throw std::invalid_argument("fusion: source " + s.name + ": bias walk and time constant must be positive");
        }
        const auto slot = static_cast<std::size_t>(drifting);
        m.bias_slot[i] = drifting++;
        const double tau = s.bias_time_constant.seconds();
        // A random walk of w per sqrt(s) reaches w sqrt(tau / 2) as a Gauss-Markov process.
        m.rot_noise.bias_ss[slot] = deg_to_rad(s.bias_walk_deg) * std::sqrt(tau / 2.0);
        m.rot_noise.bias_tau_s[slot] = tau;
        m.pos_noise.bias_ss[slot] = s.bias_walk_m * std::sqrt(tau / 2.0);
        m.pos_noise.bias_tau_s[slot] = tau;
    }
    for (int k = 1; k <= kMaxMeas * 2; ++k) {
        m.gate[static_cast<std::size_t>(k)] = chi2_quantile(settings_.gate_probability, k);
    }
    auto layout = [](Block& b, bool rotational, int axes, int order, int biases) {
        b.rotational = rotational;
        b.axes = axes;
        b.order = order;
        b.biases = biases;
        b.P = Mat::Identity(b.dim(), b.dim());
    };
    layout(m.initial.rot, true, 3, ca ? 3 : 2, drifting);
    layout(m.initial.pos, false, 3, ca ? 3 : 2, drifting);
    layout(m.initial.hfov, false, 1, 2, 0);
    layout(m.initial.focus, false, 1, 2, 0);
    m.base = m.initial;
    m.entries.resize(settings_.max_samples);
    m.snaps.assign(settings_.max_samples, m.initial);
}

CameraFusion::~CameraFusion() = default;

void CameraFusion::clear() {
    Impl& m = *impl_;
    m.head = 0;
    m.size = 0;
    m.applied = 0;
    m.base = m.initial;
    m.base_until = MonoInstant{std::numeric_limits<std::int64_t>::min()};
}

AddResult CameraFusion::add(std::size_t source, const TrackingSample& s) {
    if (source >= sources_.size()) {
        return AddResult::unknown_source;
    }
    FusionSourceStatus& st = status_[source];
    if (s.lost) {
        ++st.lost;
        return AddResult::lost;
    }
    const bool finite_cov = !s.covariance || std::all_of(s.covariance->begin(), s.covariance->end(),
                                                         [](double v) { return std::isfinite(v); });
    if (!finite(s.pose.position) || !finite(s.pose.orientation) || !std::isfinite(s.hfov) ||
        !std::isfinite(s.focus_m) || !(glm::length(s.pose.orientation) > 1e-6) || !finite_cov) {
        ++st.not_finite;
        return AddResult::not_finite;
    }
    Impl& m = *impl_;
    // Too old: behind the history, or behind what is already folded into the base state.
    if ((m.size > 0 && s.t < m.entry(m.size - 1).s.t - settings_.history) || s.t < m.base_until) {
        ++st.too_old;
        return AddResult::too_old;
    }
    if (m.size == m.entries.size()) {
        // Full (more samples inside the history than max_samples): fold the oldest into the base.
        m.apply_pending(*this);
        m.fold_oldest();
        ++counters_.evicted;
        if (s.t < m.base_until) {
            ++st.too_old;
            return AddResult::too_old;
        }
    }
    const std::size_t pos = m.upper_bound(s.t);
    for (std::size_t i = m.size; i > pos; --i) {
        m.entry(i) = m.entry(i - 1);
    }
    Impl::Entry& e = m.entry(pos);
    e.s = s;
    e.source = static_cast<std::uint16_t>(source);
    e.counted = false;
    e.accepted = false;
    ++m.size;
    ++st.filed;
    if (pos < m.applied) {
        m.applied = pos;
        ++counters_.reruns;
        ++st.late;
        return AddResult::filed_late;
    }
    return AddResult::filed;
}

FusedCamera CameraFusion::evaluate(MonoInstant t) {
    Impl& m = *impl_;
    m.apply_pending(*this);
    // Fold what is older than the history into the base, so a re-run never reaches further back.
    if (m.size > 0) {
        const MonoInstant horizon = m.entry(m.size - 1).s.t - settings_.history;
        std::size_t old = 0;
        while (old + 1 < m.size && m.entry(old).s.t < horizon) {
            ++old;
        }
        if (old > 0) {
            m.fold_oldest(old);
        }
    }

    FusedCamera out;
    const std::size_t k = m.upper_bound(t);  // entries [0, k) are at or before t
    State st = k == 0 ? m.base : m.snap(k - 1);
    const State& latest = m.size ? m.snap(m.size - 1) : m.base;
    const MonoInstant newest = m.size ? m.entry(m.size - 1).s.t : m.base_until;
    out.ahead = m.size ? t - newest : Duration{0};

    // Each block to t; past its newest measurement a prediction, at most max_prediction ahead.
    const auto settle = [&](Block& b, const Block& newest_block, const BlockNoise& noise) {
        if (!b.initialised) {
            return;
        }
        if (t < b.t) {
            out.before_history = true;  // older than the history: the oldest state, held
            return;
        }
        MonoInstant target = t;
        const MonoInstant last = newest_block.updated;
        if (t > last) {
            out.predicted = true;
            if (t - last > settings_.max_prediction) {
                target = std::max(b.t, last + settings_.max_prediction);
                out.prediction_bounded = true;
            }
        }
        Impl::propagate_to(b, target, noise);
    };
    settle(st.rot, latest.rot, m.rot_noise);
    settle(st.pos, latest.pos, m.pos_noise);
    settle(st.hfov, latest.hfov, m.hfov_noise);
    settle(st.focus, latest.focus, m.focus_noise);
    if (settings_.smoothing && k < m.size) {
        m.smooth(st, k, t);
    }

    out.has_orientation = st.rot.initialised;
    out.has_position = st.pos.initialised;
    out.has_hfov = st.hfov.initialised;
    out.has_focus = st.focus.initialised;
    if (st.rot.initialised) {
        out.camera.pose.orientation = st.rot.q;
        out.angular_velocity = to_glm(st.rot.rate);
        out.orientation_sigma_rad = std::sqrt(std::max(0.0, st.rot.P.topLeftCorner(3, 3).trace() / 3.0));
    }
    if (st.pos.initialised) {
        out.camera.pose.position = to_glm(st.pos.x);
        out.velocity = to_glm(st.pos.rate);
        out.position_sigma_m = std::sqrt(std::max(0.0, st.pos.P.topLeftCorner(3, 3).trace() / 3.0));
    }
    if (st.hfov.initialised) {
        out.camera.hfov = st.hfov.x(0);
        out.hfov_sigma_rad = std::sqrt(std::max(0.0, st.hfov.P(0, 0)));
    }
    if (st.focus.initialised) {
        out.camera.focus_m = st.focus.x(0);
    }

    // Source health as of this instant, and which sources carry which axis.
    for (std::size_t i = 0; i < sources_.size(); ++i) {
        FusionSourceStatus& s = status_[i];
        const FusionSourceSettings& cfg = sources_[i];
        if (s.last_accepted.ns == 0) {
            s.degraded = true;
            s.degraded_reason = "no samples yet";
        } else if (s.rejects_in_row >= cfg.reject_limit) {
            s.degraded = true;
            s.degraded_reason = "failing the gate";
        } else if (t - s.last_accepted > cfg.stale_after) {
            s.degraded = true;
            s.degraded_reason = "stale";
        } else {
            s.degraded = false;
            s.degraded_reason = "";
        }
        if (const int slot = m.bias_slot[i]; slot >= 0) {
            const auto sl = static_cast<std::size_t>(slot);
            s.bias_rotation_deg = to_glm(latest.rot.bias[sl] * rad_to_deg(1.0));
            s.bias_position_m = to_glm(latest.pos.bias[sl]);
        }
        if (s.degraded) {
            continue;
        }
        const std::uint64_t bit = std::uint64_t{1} << i;
        out.orientation_sources |= (cfg.observes & axis_orientation) ? bit : 0;
        out.position_sources |= (cfg.observes & (axis_position | axis_height)) ? bit : 0;
        out.hfov_sources |= (cfg.observes & axis_hfov) ? bit : 0;
        out.focus_sources |= (cfg.observes & axis_focus) ? bit : 0;
    }
    return out;
}

void CameraFusion::Impl::smooth(State& st, std::size_t k, MonoInstant t) const {
    // Rauch-Tung-Striebel over each block's own updates after t. The nodes are the causal
    // estimate at t (already in st) and the posterior after each later sample that updated the
    // block; backwards, each node is pulled towards its smoothed successor:
    //   x_s = x_post + P_post F' y,  y = P_prior^-1 (x_s' - x_prior)
    // with x_prior, P_prior the successor's prior re-propagated from this node. Only the mean is
    // carried; the covariance reported stays the causal one, an upper bound of the smoothed one.
    //
    // Where that prior is the one the filter itself updated (a node and its successor with
    // nothing between), y needs no factorisation: it is the modified Bryson-Frazier adjoint
    //   y = (I - K H)' lambda + H' S^-1 r,  lambda = F' y of the successor,
    // from the H, K, S^-1 r and F the filter kept (the same y, exactly for the linear blocks and
    // to second order in the corrections on the rotation). The other steps re-propagate and
    // factorise the prior as the formula says: the first node's, whose prior comes from t rather
    // than from the filter's sample before t, and the rare one after a restart or repair, a prior
    // from the second look's loosest model, or a sample between that the gate refused or that
    // shares an instant.
    const auto run = [&](Block State::*member, const BlockNoise& noise) {
        Block& at_t = st.*member;
        if (!at_t.initialised || at_t.t != t) {
            return;  // not at t (held before the history or bounded): nothing to smooth
        }
        constexpr std::size_t kMaxNodes = 64;
        std::array<const Block*, kMaxNodes> nodes{};
        std::array<bool, kMaxNodes> filtered_prior{};  // node j's prior is the filter's own
        std::size_t count = 0;
        MonoInstant last = t;
        // The first node's prior is re-propagated from t. For a linear block that is the filter's
        // own (F and Q compose exactly over the split interval); the rotation's F turns with the
        // rate at its start, so there the two agree only to first order and the first step takes
        // the covariance form.
        bool touched_between = at_t.rotational;
        const MonoInstant until = t + owner.settings_.smoothing_window;
        for (std::size_t i = k; i < size && count < kMaxNodes && entry(i).s.t <= until; ++i) {
            const Block& b = snap(i).*member;
            if (b.initialised && b.updated > last && b.t == b.updated) {
                filtered_prior[count] = b.step == Block::Step::updated && !b.loosened && !touched_between;
                nodes[count++] = &b;
                last = b.updated;
                touched_between = false;
            } else if (b.step != Block::Step::untouched) {
                touched_between = true;
            }
        }
        if (count == 0) {
            return;
        }
        // lambda at node j: its smoothed mean is node_j + P_j lambda (zero at the newest node).
        Vec lambda = Vec::Zero(at_t.dim());
        for (std::size_t j = count; j-- > 0;) {
            const Block& node = *nodes[j];
            const Block& previous = j == 0 ? at_t : *nodes[j - 1];
            if (filtered_prior[j]) {
                const Vec before_update = adjoint_before_update(node, lambda);
                // The filter propagated the first node from its sample before t; from t it is the
                // same motion over the rest of the interval (a linear block: no turn).
                const glm::dquat no_turn(1.0, 0.0, 0.0, 0.0);
                lambda = transition_transposed_times(
                    previous, j == 0 ? transition_of(at_t, (node.t - t).seconds(), noise, no_turn) : node.transition,
                    before_update);
                continue;
            }
            Vec y;
            Block smoothed = node;
            inject(smoothed, multiply(node.P, lambda));
            Block prior = previous;
            propagate(prior, node.t - previous.t, noise);
            if (!solve_covariance(prior.P, difference(smoothed, prior), y)) {
                return;  // keep the causal estimate
            }
            lambda = transition_transposed_times(previous, prior.transition, y);
        }
        const Vec dx = multiply(at_t.P, lambda);
        if (dx.allFinite()) {
            inject(at_t, dx);
        }
    };
    run(&State::rot, rot_noise);
    run(&State::pos, pos_noise);
    run(&State::hfov, hfov_noise);
    run(&State::focus, focus_noise);
}

bool CameraFusion::covariance_healthy() const {
    const Impl& m = *impl_;
    const State& st = m.applied ? m.snap(m.applied - 1) : m.base;
    for (const Block* b : {&st.rot, &st.pos, &st.hfov, &st.focus}) {
        if (!b->initialised) {
            continue;
        }
        if (!b->P.allFinite() || !(b->P - b->P.transpose()).isZero(0.0)) {
            return false;
        }
        Eigen::LLT<Mat> llt(b->P);
        if (llt.info() != Eigen::Success) {
            return false;
        }
    }
    return true;
}

}  // namespace vset::tracking
