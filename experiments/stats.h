// Statistics for ablation tables over seeds (issue 20): mean, sample standard deviation and
// the paired Student t interval. Torch-free.
#pragma once

#include <vector>

namespace liftkit::experiments {

double mean(const std::vector<double>& values);               // NaN when empty
double sample_std(const std::vector<double>& values);         // n - 1 in the denominator; NaN below 2 values

// The p-quantile (0 < p < 1) of Student's t distribution with `df` >= 1 degrees of freedom:
// the CDF (the density integrated by Simpson's rule) inverted by bisection, to ~1e-9.
double student_t_quantile(double p, int df);

// The mean of paired differences `diffs` (row minus baseline, one per seed) and its
// two-sided 95% confidence interval mean +- t_{0.975, n-1} s / sqrt(n); lo = hi = NaN below
// 2 differences.
struct Interval {
  int n = 0;
  double mean = 0, lo = 0, hi = 0;
  bool excludes_zero() const { return lo > 0 || hi < 0; }  // false when NaN
};
Interval paired_t_interval(const std::vector<double>& diffs);

}  // namespace liftkit::experiments
