// Mean, standard deviation and Student t intervals (see stats.h).
#include "experiments/stats.h"

#include <cmath>
#include <limits>

#include "core/error.h"
#include "core/numbers.h"

namespace liftkit::experiments {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Student t density with `df` degrees of freedom.
double t_density(double x, double df) {
  const double log_c = std::lgamma((df + 1) / 2) - std::lgamma(df / 2) - 0.5 * std::log(df * kPi);
  return std::exp(log_c - (df + 1) / 2 * std::log1p(x * x / df));
}

// P(T <= x) for x >= 0: 1/2 plus the density's integral over [0, x] (Simpson, 4000 panels).
double t_cdf(double x, double df) {
  LIFTKIT_ASSERT(x >= 0, "t_cdf takes x >= 0");
  const int n = 4000;
  const double h = x / n;
  double s = t_density(0, df) + t_density(x, df);
  for (int i = 1; i < n; ++i) s += (i % 2 ? 4.0 : 2.0) * t_density(i * h, df);
  return 0.5 + s * h / 3.0;
}

}  // namespace

double mean(const std::vector<double>& values) {
  if (values.empty()) return kNaN;
  double s = 0;
  for (double v : values) s += v;
  return s / static_cast<double>(values.size());
}

double sample_std(const std::vector<double>& values) {
  if (values.size() < 2) return kNaN;
  const double m = mean(values);
  double s = 0;
  for (double v : values) s += (v - m) * (v - m);
  return std::sqrt(s / static_cast<double>(values.size() - 1));
}

double student_t_quantile(double p, int df) {
  LIFTKIT_ASSERT(p > 0 && p < 1 && df >= 1, "student_t_quantile: 0 < p < 1 and df >= 1");
  if (p < 0.5) return -student_t_quantile(1 - p, df);
  if (p == 0.5) return 0;
  // The upper bound doubles until the CDF passes p (df = 1's 0.999 quantile is ~318).
  double lo = 0, hi = 1;
  while (t_cdf(hi, df) < p) hi *= 2;
  for (int i = 0; i < 60; ++i) {
    const double mid = 0.5 * (lo + hi);
    (t_cdf(mid, df) < p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

Interval paired_t_interval(const std::vector<double>& diffs) {
  Interval r;
  r.n = static_cast<int>(diffs.size());
  r.mean = mean(diffs);
  if (r.n < 2) {
    r.lo = r.hi = kNaN;
    return r;
  }
  const double half = student_t_quantile(0.975, r.n - 1) * sample_std(diffs) / std::sqrt(static_cast<double>(r.n));
  r.lo = r.mean - half;
  r.hi = r.mean + half;
  return r;
}

}  // namespace liftkit::experiments
