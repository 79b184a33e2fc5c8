// Mean, standard deviation and Student t intervals (see stats.h).
#include "experiments/stats.h"

#include <algorithm>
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

double quantile_sorted(const std::vector<double>& sorted, double p) {
  LIFTKIT_ASSERT(!sorted.empty() && p >= 0 && p <= 1, "quantile_sorted: values and 0 <= p <= 1");
  const double position = p * static_cast<double>(sorted.size() - 1);
  const size_t below = static_cast<size_t>(std::floor(position));
  if (below + 1 >= sorted.size()) return sorted.back();
  const double frac = position - static_cast<double>(below);
  return sorted[below] + frac * (sorted[below + 1] - sorted[below]);
}

uint64_t splitmix64(uint64_t seed, uint64_t c) {
  uint64_t z = seed + (c + 1) * 0x9E3779B97F4A7C15ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

BootstrapResult paired_bootstrap(const std::vector<SequenceDiff>& sequences, int resamples, uint64_t seed) {
  LIFTKIT_ASSERT(resamples >= 2, "paired_bootstrap: at least two resamples");
  BootstrapResult out;
  out.resamples = resamples;
  std::map<std::string, std::vector<const SequenceDiff*>> groups;  // ascending names
  for (const auto& s : sequences) groups[s.group].push_back(&s);
  if (groups.empty()) {
    out.average = Interval{0, kNaN, kNaN, kNaN};
    out.share_better = kNaN;
    return out;
  }
  const double n_groups = static_cast<double>(groups.size());
  const uint64_t N = sequences.size();

  // The statistic of the sequences themselves, and each group's share of better sequences.
  double average = 0;
  size_t better = 0;
  for (const auto& [name, seqs] : groups) {
    double sum = 0, frames = 0;
    size_t group_better = 0;
    for (const SequenceDiff* s : seqs) {
      sum += static_cast<double>(s->frames) * s->diff;
      frames += static_cast<double>(s->frames);
      group_better += s->diff < 0;
    }
    out.groups[name] = Interval{static_cast<int>(seqs.size()), sum / frames, 0, 0};
    out.group_share_better[name] = static_cast<double>(group_better) / static_cast<double>(seqs.size());
    average += sum / frames;
    better += group_better;
  }
  out.average = Interval{static_cast<int>(N), average / n_groups, 0, 0};
  out.share_better = static_cast<double>(better) / static_cast<double>(N);

  std::vector<double> averages(static_cast<size_t>(resamples));
  std::map<std::string, std::vector<double>> per_group;
  for (const auto& [name, seqs] : groups) per_group[name].resize(static_cast<size_t>(resamples));
  for (int r = 0; r < resamples; ++r) {
    uint64_t k = static_cast<uint64_t>(r) * N;
    double total = 0;
    for (const auto& [name, seqs] : groups) {
      const double m = static_cast<double>(seqs.size());
      double sum = 0, frames = 0;
      for (size_t j = 0; j < seqs.size(); ++j, ++k) {
        const double u = static_cast<double>(splitmix64(seed, k) >> 11) * 0x1.0p-53;
        const SequenceDiff* s = seqs[std::min(seqs.size() - 1, static_cast<size_t>(u * m))];
        sum += static_cast<double>(s->frames) * s->diff;
        frames += static_cast<double>(s->frames);
      }
      per_group[name][static_cast<size_t>(r)] = sum / frames;
      total += sum / frames;
    }
    averages[static_cast<size_t>(r)] = total / n_groups;
  }
  auto bounds = [](std::vector<double>& v, Interval& into) {
    std::sort(v.begin(), v.end());
    into.lo = quantile_sorted(v, 0.025);
    into.hi = quantile_sorted(v, 0.975);
  };
  bounds(averages, out.average);
  for (auto& [name, values] : per_group) bounds(values, out.groups[name]);
  return out;
}

}  // namespace liftkit::experiments
