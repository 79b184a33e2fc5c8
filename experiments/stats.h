// Statistics for ablation tables over seeds (issue 20): mean, sample standard deviation, the
// paired Student t interval over seeds and the paired bootstrap over test sequences.
// Torch-free.
#pragma once

#include <cstdint>
#include <map>
#include <string>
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

// The p-quantile of `sorted` (ascending), interpolated linearly between the two nearest
// ranks at position p (n - 1), as numpy.quantile's default does.
double quantile_sorted(const std::vector<double>& sorted, double p);

// The c-th output (c = 0, 1, ...) of the SplitMix64 generator started at `seed`:
// z = seed + (c + 1) * 0x9E3779B97F4A7C15, then SplitMix64's mix of z. Counter-based, so any
// draw can be recomputed on its own (the Python tests do).
uint64_t splitmix64(uint64_t seed, uint64_t c);

// One test sequence (a camera of a take) through both models: its action group, its frames
// and the difference of the two models' mean errors over it (row minus baseline, mm; with
// several seeds, the mean over seeds of the paired differences).
struct SequenceDiff {
  std::string group;
  int64_t frames = 0;
  double diff = 0;
};

// The paired bootstrap over test sequences. The statistic is the table's: per action group
// the frame-weighted mean of the differences, then the unweighted mean over groups ("Avg").
// Each resample draws, within every group, as many sequences as it has, with replacement
// (stratified, so every resample has every group and its statistic is an Avg); the interval
// is the 2.5% and 97.5% quantiles (quantile_sorted) of `resamples` such statistics, its mean
// the statistic of the sequences themselves.
//
// Draws: groups in ascending byte order of their names, a group's sequences in input order;
// with N sequences in all and k a sequence's position in that order, draw (r, k) of resample
// r takes u = (splitmix64(seed, r N + k) >> 11) 2^-53 and the group's sequence floor(u m) of
// its m.
struct BootstrapResult {
  Interval average;                         // n = sequences
  std::map<std::string, Interval> groups;   // each group's frame-weighted mean; n = its sequences
  double share_better = 0;                  // sequences with diff < 0 (the row better) / N
  std::map<std::string, double> group_share_better;
  int resamples = 0;
};
constexpr int kBootstrapResamples = 10000;
constexpr uint64_t kBootstrapSeed = 20;  // fixed: the same files give the same interval
BootstrapResult paired_bootstrap(const std::vector<SequenceDiff>& sequences, int resamples = kBootstrapResamples,
                                 uint64_t seed = kBootstrapSeed);

}  // namespace liftkit::experiments
