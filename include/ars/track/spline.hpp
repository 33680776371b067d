#pragma once
/// @file spline.hpp
/// Closed (periodic) C2 cubic spline in the plane, and its re-parametrisation by arc length. The
/// track centreline is one of these: every query (position, tangent, curvature, projection) is an
/// O(1) evaluation of a stored cubic.
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <stdexcept>
#include <utility>
#include <vector>

namespace ars::track {

namespace detail {

/// 5-point Gauss-Legendre rule on [-1, 1]. A segment's speed |p'(t)| is the square root of a
/// smooth, non-vanishing quartic, so five points integrate a 1-5 m segment to ~1e-12 relative.
inline constexpr std::array<double, 5> kGaussX{0.0, -0.5384693101056831, 0.5384693101056831,
                                               -0.9061798459386640, 0.9061798459386640};
inline constexpr std::array<double, 5> kGaussW{0.5688888888888889, 0.4786286704993665,
                                               0.4786286704993665, 0.2369268850561891,
                                               0.2369268850561891};

}  // namespace detail

/// p(t), t in [0, period), through points[i] at t = knots[i], closing from the last point back to
/// the first. Natural for a racetrack: C2 everywhere, including the start/finish line.
class PeriodicSpline2d {
 public:
  /// Position and its first two derivatives with respect to the parameter.
  struct Eval {
    Eigen::Vector2d p;
    Eigen::Vector2d dp;
    Eigen::Vector2d ddp;
  };

  PeriodicSpline2d() = default;

  /// knots: strictly increasing, knots[0] = 0, knots.back() < period; one per point (n >= 3).
  PeriodicSpline2d(const std::vector<Eigen::Vector2d>& points, std::vector<double> knots,
                   double period)
      : t_(std::move(knots)), period_(period) {
    const std::size_t n = points.size();
    if (n < 3 || t_.size() != n || !(period_ > t_.back()))
      throw std::invalid_argument("PeriodicSpline2d: need n >= 3 points and matching knots");
    t_.push_back(period_);
    std::vector<double> h(n);
    for (std::size_t i = 0; i < n; ++i) {
      h[i] = t_[i + 1] - t_[i];
      if (!(h[i] > 0.0)) throw std::invalid_argument("PeriodicSpline2d: knots not increasing");
    }
    points_ = points;
    coeffs_.resize(n);
    std::vector<double> p(n);
    for (const int axis : {0, 1}) {
      for (std::size_t i = 0; i < n; ++i) p[i] = points[i][axis];
      const std::vector<double> m = second_derivatives(p, h);
      for (std::size_t i = 0; i < n; ++i) {
        const std::size_t j = (i + 1) % n;
        const std::array<double, 4> c{p[i], (p[j] - p[i]) / h[i] - h[i] * (2.0 * m[i] + m[j]) / 6.0,
                                      0.5 * m[i], (m[j] - m[i]) / (6.0 * h[i])};
        // Plain if/else: GCC 12 -O1 -fsanitize=undefined miscompiles `(cond ? a : b) = {...}`.
        if (axis == 0) {
          coeffs_[i].x = c;
        } else {
          coeffs_[i].y = c;
        }
      }
    }
    inv_mean_step_ = static_cast<double>(n) / period_;
  }

  [[nodiscard]] double period() const { return period_; }
  [[nodiscard]] std::size_t size() const { return coeffs_.size(); }  ///< number of segments
  [[nodiscard]] double knot(std::size_t i) const { return t_[i]; }   ///< i in [0, size()]
  [[nodiscard]] const Eigen::Vector2d& point(std::size_t i) const { return points_[i]; }

  /// t into [0, period).
  [[nodiscard]] double wrap(double t) const {
    double w = t - period_ * std::floor(t / period_);
    if (w >= period_ || w < 0.0) w = 0.0;  // rounding at the seam
    return w;
  }

  /// Index of the segment holding wrapped t. O(1) for near-uniform knots (a guess from the mean
  /// step, then a short walk); falls back to binary search for very uneven ones.
  [[nodiscard]] std::size_t segment(double t_wrapped) const {
    const std::size_t n = size();
    auto i = static_cast<std::size_t>(
        std::min(static_cast<double>(n - 1), std::max(0.0, t_wrapped * inv_mean_step_)));
    for (int step = 0; step < 4; ++step) {
      if (t_wrapped < t_[i]) {
        --i;
      } else if (t_wrapped >= t_[i + 1]) {
        if (i + 1 >= n) return n - 1;
        ++i;
      } else {
        return i;
      }
    }
    const auto it = std::upper_bound(t_.begin(), t_.end() - 1, t_wrapped);
    return static_cast<std::size_t>(std::max<std::ptrdiff_t>(0, (it - t_.begin()) - 1));
  }

  [[nodiscard]] Eval eval(double t) const {
    const double tw = wrap(t);
    const std::size_t i = segment(tw);
    return eval_local(i, tw - t_[i]);
  }
  [[nodiscard]] Eigen::Vector2d position(double t) const { return eval(t).p; }

  /// Evaluation inside segment i at local parameter u = t - knot(i).
  [[nodiscard]] Eval eval_local(std::size_t i, double u) const {
    const Cubic& c = coeffs_[i];
    return {{c.value(c.x, u), c.value(c.y, u)},
            {c.slope(c.x, u), c.slope(c.y, u)},
            {c.second(c.x, u), c.second(c.y, u)}};
  }
  /// |dp/dt| inside segment i.
  [[nodiscard]] double speed_local(std::size_t i, double u) const {
    const Cubic& c = coeffs_[i];
    const double dx = c.slope(c.x, u);
    const double dy = c.slope(c.y, u);
    return std::sqrt(dx * dx + dy * dy);
  }

  /// Arc length of segment i from its start to local parameter u (Gauss-Legendre).
  [[nodiscard]] double arc_length_local(std::size_t i, double u) const {
    double sum = 0.0;
    for (std::size_t k = 0; k < detail::kGaussX.size(); ++k)
      sum += detail::kGaussW[k] * speed_local(i, 0.5 * u * (1.0 + detail::kGaussX[k]));
    return 0.5 * u * sum;
  }
  [[nodiscard]] double segment_arc_length(std::size_t i) const {
    return arc_length_local(i, t_[i + 1] - t_[i]);
  }

 private:
  /// Second derivatives at the knots of one coordinate: the cyclic tridiagonal C2 system,
  /// solved by the Thomas algorithm with a Sherman-Morrison correction for the two corner
  /// entries (Numerical Recipes' "cyclic"). Strictly diagonally dominant: no pivoting needed.
  static std::vector<double> second_derivatives(const std::vector<double>& p,
                                                const std::vector<double>& h) {
    const std::size_t n = p.size();
    std::vector<double> sub(n), diag(n), sup(n), rhs(n);
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t prev = (i + n - 1) % n;
      const std::size_t next = (i + 1) % n;
      sub[i] = h[prev];
      diag[i] = 2.0 * (h[prev] + h[i]);
      sup[i] = h[i];
      rhs[i] = 6.0 * ((p[next] - p[i]) / h[i] - (p[i] - p[prev]) / h[prev]);
    }
    const double alpha = sup[n - 1];  // A(n-1, 0)
    const double beta = sub[0];       // A(0, n-1)
    const double gamma = -diag[0];
    diag[0] -= gamma;
    diag[n - 1] -= alpha * beta / gamma;
    std::vector<double> x = thomas(sub, diag, sup, std::move(rhs));
    std::vector<double> u(n, 0.0);
    u[0] = gamma;
    u[n - 1] = alpha;
    const std::vector<double> z = thomas(sub, diag, sup, std::move(u));
    const double fact = (x[0] + beta * x[n - 1] / gamma) / (1.0 + z[0] + beta * z[n - 1] / gamma);
    for (std::size_t i = 0; i < n; ++i) x[i] -= fact * z[i];
    return x;
  }

  /// Plain tridiagonal solve (sub[0] and sup[n-1] unused).
  static std::vector<double> thomas(const std::vector<double>& sub, const std::vector<double>& diag,
                                    const std::vector<double>& sup, std::vector<double> r) {
    const std::size_t n = diag.size();
    std::vector<double> c(n);
    double b = diag[0];
    r[0] /= b;
    for (std::size_t i = 1; i < n; ++i) {
      c[i] = sup[i - 1] / b;
      b = diag[i] - sub[i] * c[i];
      r[i] = (r[i] - sub[i] * r[i - 1]) / b;
    }
    for (std::size_t i = n - 1; i-- > 0;) r[i] -= c[i + 1] * r[i + 1];
    return r;
  }

  /// One segment, p(u) = c0 + c1 u + c2 u^2 + c3 u^3 per coordinate. Plain doubles: this is
  /// the innermost loop of every query, and stays cheap in unoptimised builds too.
  struct Cubic {
    std::array<double, 4> x, y;
    static double value(const std::array<double, 4>& c, double u) {
      return c[0] + u * (c[1] + u * (c[2] + u * c[3]));
    }
    static double slope(const std::array<double, 4>& c, double u) {
      return c[1] + u * (2.0 * c[2] + 3.0 * u * c[3]);
    }
    static double second(const std::array<double, 4>& c, double u) {
      return 2.0 * c[2] + 6.0 * u * c[3];
    }
  };

  std::vector<double> t_;                ///< size()+1 knots, t_.back() == period_
  std::vector<Eigen::Vector2d> points_;  ///< p(t_[i])
  std::vector<Cubic> coeffs_;
  double period_ = 0.0;
  double inv_mean_step_ = 0.0;
};

/// A centreline spline parametrised by arc length, and where the input points fell on it.
struct ArcLengthSpline {
  PeriodicSpline2d spline;      ///< parameter = arc length [m]; period() = loop length [m]
  std::vector<double> point_s;  ///< [m] arc length of each input point, point_s[0] = 0
};

namespace detail {

/// m points of `first` at equal arc-length steps (cum: its arc length at each knot), found by
/// Newton on s(t) inside each segment (ds/dt = |p'|).
inline std::vector<Eigen::Vector2d> resample(const PeriodicSpline2d& first,
                                             const std::vector<double>& cum, std::size_t m) {
  const double length = cum.back();
  const double step = length / static_cast<double>(m);
  std::vector<Eigen::Vector2d> samples(m);
  std::size_t seg = 0;
  for (std::size_t j = 0; j < m; ++j) {
    const double s = step * static_cast<double>(j);
    while (seg + 1 < first.size() && cum[seg + 1] <= s) ++seg;
    const double h = first.knot(seg + 1) - first.knot(seg);
    double u = h * (s - cum[seg]) / (cum[seg + 1] - cum[seg]);
    for (int it = 0; it < 8; ++it) {
      const double err = cum[seg] + first.arc_length_local(seg, u) - s;
      u = std::clamp(u - err / first.speed_local(seg, u), 0.0, h);
      if (std::abs(err) < 1e-12 * length) break;
    }
    samples[j] = first.eval_local(seg, u).p;
  }
  return samples;
}

/// Spline through samples whose knots are its own segment arc lengths: starting from equal
/// steps over `length`, refit with the measured lengths until they stop changing (the change
/// shrinks ~300-fold per pass, so two or three passes).
inline PeriodicSpline2d refit_to_arc_length(const std::vector<Eigen::Vector2d>& samples,
                                            double length) {
  const std::size_t m = samples.size();
  std::vector<double> knots(m);
  for (std::size_t j = 0; j < m; ++j)
    knots[j] = length * static_cast<double>(j) / static_cast<double>(m);
  PeriodicSpline2d spline(samples, knots, length);
  for (int it = 0; it < 10; ++it) {
    double s = 0.0;
    double change = 0.0;
    for (std::size_t j = 0; j < m; ++j) {
      knots[j] = s;
      change = std::max(change, std::abs(s - spline.knot(j)));
      s += spline.segment_arc_length(j);
    }
    change = std::max(change, std::abs(s - spline.period()));
    spline = PeriodicSpline2d(samples, knots, s);
    if (change < 1e-10 * s) break;
  }
  return spline;
}

/// Largest | |p'| - 1 | at the knots and quarter points of every segment.
inline double max_speed_error(const PeriodicSpline2d& spline) {
  double e = 0.0;
  for (std::size_t i = 0; i < spline.size(); ++i) {
    const double h = spline.knot(i + 1) - spline.knot(i);
    for (double f : {0.0, 0.25, 0.5, 0.75})
      e = std::max(e, std::abs(spline.speed_local(i, f * h) - 1.0));
  }
  return e;
}

}  // namespace detail

/// Fits a closed spline through `points` (chord-length knots), resamples it at equal steps of
/// integrated arc length no longer than max_step, and refits with the knots set to the refit's
/// own segment arc lengths until they agree. The knots are then exact arc lengths; between them
/// |dp/ds| differs from 1 by the cubic's interpolation error, O(h^3) in the step h. Where that
/// exceeds speed_tolerance (sharp, noisy survey points) the step is halved, down to max_step/8.
inline ArcLengthSpline fit_arc_length(const std::vector<Eigen::Vector2d>& points, double max_step,
                                      double speed_tolerance = 1e-4) {
  const std::size_t n = points.size();
  std::vector<double> chord(n);
  for (std::size_t i = 1; i < n; ++i) chord[i] = chord[i - 1] + (points[i] - points[i - 1]).norm();
  const PeriodicSpline2d first(points, chord,
                               chord.back() + (points.front() - points.back()).norm());

  std::vector<double> cum(n + 1, 0.0);  // arc length of `first` at its knots
  for (std::size_t i = 0; i < n; ++i) cum[i + 1] = cum[i] + first.segment_arc_length(i);
  const double length0 = cum[n];

  PeriodicSpline2d spline;
  for (double step = max_step;; step *= 0.5) {
    const auto m = std::max(n, static_cast<std::size_t>(std::ceil(length0 / step)));
    spline = detail::refit_to_arc_length(detail::resample(first, cum, m), length0);
    if (step < 0.2 * max_step || detail::max_speed_error(spline) <= speed_tolerance) break;
  }

  ArcLengthSpline out{std::move(spline), std::vector<double>(n)};
  const double scale = out.spline.period() / length0;
  for (std::size_t i = 0; i < n; ++i) out.point_s[i] = cum[i] * scale;
  return out;
}

}  // namespace ars::track
