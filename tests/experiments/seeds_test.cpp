// Seeds, spread and paired comparisons (issue 20, first part): Student t quantiles against
// published tables, mean / sample std / t intervals against hand computations, plans with
// seeds and a baseline, and the seeded tables.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <sstream>

#include "core/error.h"
#include "data/h36m.h"
#include "data/text.h"
#include "experiments/compare.h"
#include "experiments/plan.h"
#include "experiments/results.h"
#include "experiments/stats.h"

namespace liftkit::experiments {
namespace {

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

TEST(Stats, StudentTQuantilesMatchTheTables) {
  // t_{0.975} for 1, 2, 3, 10 and 30 degrees of freedom (any statistics table), and t_{0.95}, 5 df.
  EXPECT_NEAR(student_t_quantile(0.975, 1), 12.7062, 1e-3);
  EXPECT_NEAR(student_t_quantile(0.975, 2), 4.3027, 1e-4);
  EXPECT_NEAR(student_t_quantile(0.975, 3), 3.1824, 1e-4);
  EXPECT_NEAR(student_t_quantile(0.975, 10), 2.2281, 1e-4);
  EXPECT_NEAR(student_t_quantile(0.975, 30), 2.0423, 1e-4);
  EXPECT_NEAR(student_t_quantile(0.95, 5), 2.0150, 1e-4);
  EXPECT_NEAR(student_t_quantile(0.025, 3), -3.1824, 1e-4);
  EXPECT_EQ(student_t_quantile(0.5, 4), 0.0);
}

TEST(Stats, MeanStdAndPairedIntervalsByHand) {
  EXPECT_DOUBLE_EQ(mean({1, 2, 6}), 3.0);
  EXPECT_DOUBLE_EQ(sample_std({1, 2, 6}), std::sqrt(7.0));  // (4 + 1 + 9) / 2
  EXPECT_TRUE(std::isnan(sample_std({5})));
  // Differences -3, -2, -4: mean -3, s = 1, half-width t_{0.975,2} / sqrt(3) = 2.48414.
  const Interval ci = paired_t_interval({-3, -2, -4});
  EXPECT_EQ(ci.n, 3);
  EXPECT_DOUBLE_EQ(ci.mean, -3.0);
  EXPECT_NEAR(ci.lo, -5.48414, 1e-4);
  EXPECT_NEAR(ci.hi, -0.51586, 1e-4);
  EXPECT_TRUE(ci.excludes_zero());
  // Identical models: differences 0, an interval [0, 0] that contains 0.
  const Interval same = paired_t_interval({0, 0, 0});
  EXPECT_EQ(same.mean, 0.0);
  EXPECT_EQ(same.lo, 0.0);
  EXPECT_EQ(same.hi, 0.0);
  EXPECT_FALSE(same.excludes_zero());
  // A row shifted by 10 mm in every seed: exactly 10 with a zero-width interval.
  const Interval shifted = paired_t_interval({10, 10, 10});
  EXPECT_EQ(shifted.mean, 10.0);
  EXPECT_EQ(shifted.lo, 10.0);
  EXPECT_TRUE(shifted.excludes_zero());
  const Interval one = paired_t_interval({2.5});
  EXPECT_EQ(one.mean, 2.5);
  EXPECT_TRUE(std::isnan(one.lo));
  EXPECT_FALSE(one.excludes_zero());
}

// Rows "base" and "better" over seeds 1, 2, 3: Avg MPJPE 50, 52, 54 and 47, 50, 50.
ExperimentResults seeded() {
  ExperimentResults r;
  r.description = "Seeds";
  r.subjects_test = {"S9"};
  r.epochs = 1;
  r.seeds = {1, 2, 3};
  r.baseline = "base";
  const double base[3] = {50, 52, 54}, better[3] = {47, 50, 50};
  for (int row = 0; row < 2; ++row)
    for (int s = 0; s < 3; ++s) {
      RunResult run;
      run.name = row == 0 ? "base" : "better";
      run.label = row == 0 ? "Baseline" : "Better";
      run.seeded = true;
      run.seed = static_cast<uint64_t>(s + 1);
      run.parameters = 1000;
      const double v = row == 0 ? base[s] : better[s];
      run.groups = {{"Walking", 100, {v, v - 10, v - 5, 1.0}}};
      run.average = {v, v - 10, v - 5, 1.0};
      run.train_mm = {100.0 + s};
      run.val_mm = {90.0 + s};
      r.runs.push_back(run);
    }
  return r;
}

TEST(Seeds, TablesShowMeanAndSpreadAndTheSeedCount) {
  const auto md = lines_of(markdown_table(seeded(), &eval::Errors::mpjpe_mm, "MPJPE"));
  ASSERT_EQ(md.size(), 6u);
  EXPECT_NE(md[0].find("the mean over seeds 1, 2, 3"), std::string::npos) << md[0];
  EXPECT_NE(md[2].find("| Seeds |"), std::string::npos) << md[2];
  EXPECT_NE(md[4].find("| 52.0 ± 2.0 |"), std::string::npos) << md[4];  // Walking and Avg
  EXPECT_NE(md[5].find("| 49.0 ± 1.7 |"), std::string::npos) << md[5];  // s = sqrt(3)
  auto cells = [](const std::string& line) {
    std::vector<std::string> out;
    std::istringstream in(line);
    for (std::string c; std::getline(in, c, '|');) {
      const size_t b = c.find_first_not_of(' '), e = c.find_last_not_of(' ');
      if (b != std::string::npos) out.push_back(c.substr(b, e - b + 1));
    }
    return out;
  };
  const auto header = cells(md[2]), row = cells(md[5]);
  ASSERT_EQ(header.size(), row.size());
  EXPECT_EQ(header[17], "Seeds");
  EXPECT_EQ(row[17], "3");
  EXPECT_EQ(row[18], "1000");  // the parameter count, exact below 10,000
  // Aligned by display width ("±" is one column): every line as wide as the header.
  for (size_t i = 3; i < md.size(); ++i) EXPECT_EQ(data::display_width(md[i]), data::display_width(md[2])) << md[i];

  const auto csv = lines_of(results_csv(seeded()));
  EXPECT_EQ(csv[0].rfind("run,label,seed,group,", 0), 0u);
  EXPECT_EQ(csv.size(), 1u + 6 * 2 + 4);  // per seed: Walking + Avg; per row: mean, std
  EXPECT_EQ(csv[1].rfind("base,Baseline,1,Walking,100,50,", 0), 0u) << csv[1];
  EXPECT_EQ(csv[13].rfind("base,Baseline,mean,Avg,,52,42,", 0), 0u) << csv[13];
  EXPECT_EQ(csv[14].rfind("base,Baseline,std,Avg,,2,2,", 0), 0u) << csv[14];

  const auto j = nlohmann::json::parse(results_json(seeded()));
  EXPECT_EQ(j["seeds"], nlohmann::json({1, 2, 3}));
  EXPECT_EQ(j["runs"].size(), 6u);
  EXPECT_EQ(j["runs"][4]["seed"], 2);
  EXPECT_DOUBLE_EQ(j["summary"][1]["average"]["mpjpe"]["mean"].get<double>(), 49.0);
  EXPECT_NEAR(j["summary"][1]["average"]["mpjpe"]["std"].get<double>(), std::sqrt(3.0), 1e-12);
}

TEST(Seeds, CompareGivesPairedDifferencesWithTIntervals) {
  const auto md = lines_of(compare_table(seeded()));
  ASSERT_EQ(md.size(), 7u);  // caption, blank, header, rule, one row, blank, why no bootstrap
  EXPECT_NE(md[0].find("Student's t"), std::string::npos);
  EXPECT_NE(md[2].find("| t 95% CI (seeds) | Bootstrap 95% CI (sequences) |"), std::string::npos) << md[2];
  // Better - base: -3, -2, -4 per seed (MPJPE and P-MPJPE alike); no per-sequence errors.
  EXPECT_EQ(md[4], "| Better | -3.0 * | [-5.5, -0.5] * | - | - | -3.0 * | [-5.5, -0.5] * | - | - | 3 | - |");
  EXPECT_NE(md[6].find("no per-sequence errors"), std::string::npos) << md[6];
  // The baseline against itself would be exactly 0: a row with the baseline's own results.
  ExperimentResults same = seeded();
  for (size_t i = 3; i < 6; ++i) same.runs[i].average = same.runs[i - 3].average;
  EXPECT_EQ(lines_of(compare_table(same))[4], "| Better | +0.0 | [+0.0, +0.0] | - | - | +0.0 | [+0.0, +0.0] | - | - | 3 | - |");
}

TEST(Stats, SplitMix64AndQuantilesByHand) {
  // SplitMix64 from state 0: the reference generator's first two outputs.
  EXPECT_EQ(splitmix64(0, 0), 0xE220A8397B1DCDAFULL);
  EXPECT_EQ(splitmix64(0, 1), 0x6E789E6AA1B965F4ULL);
  EXPECT_EQ(quantile_sorted({1, 2, 3, 4}, 0.25), 1.75);  // numpy.quantile([1, 2, 3, 4], 0.25)
  EXPECT_EQ(quantile_sorted({1, 2, 3, 4}, 1.0), 4.0);
  EXPECT_EQ(quantile_sorted({5}, 0.975), 5.0);
}

TEST(Stats, BootstrapByHand) {
  // One group of two one-frame sequences, differences 1 and 3: a resample's mean is 1, 2 or 3
  // (1/4, 1/2, 1/4), so with 10,000 resamples the 2.5% and 97.5% quantiles are 1 and 3.
  const BootstrapResult r = paired_bootstrap({{"Walking", 1, 1.0}, {"Walking", 1, 3.0}});
  EXPECT_EQ(r.average.mean, 2.0);
  EXPECT_EQ(r.average.lo, 1.0);
  EXPECT_EQ(r.average.hi, 3.0);
  EXPECT_EQ(r.share_better, 0.0);
  EXPECT_EQ(r.resamples, kBootstrapResamples);
  // Frames weight within a group; groups weigh equally in the Avg: (3 * 1 + 1 * 5) / 4 = 2
  // for Walking, -1 for Eating, Avg 0.5. Eating's lone sequence is in every resample.
  const BootstrapResult w =
      paired_bootstrap({{"Walking", 3, 1.0}, {"Eating", 2, -1.0}, {"Walking", 1, 5.0}}, 2000, 7);
  EXPECT_DOUBLE_EQ(w.groups.at("Walking").mean, 2.0);
  EXPECT_EQ(w.groups.at("Eating").lo, -1.0);
  EXPECT_EQ(w.groups.at("Eating").hi, -1.0);
  EXPECT_DOUBLE_EQ(w.average.mean, 0.5);
  EXPECT_DOUBLE_EQ(w.share_better, 1.0 / 3);
  EXPECT_EQ(w.group_share_better.at("Eating"), 1.0);
  EXPECT_LE(w.average.lo, 0.0);  // (1 - 1) / 2: both Walking draws the 3-frame sequence
  EXPECT_GE(w.average.hi, 1.9);  // (5 - 1) / 2 at most
  // The same draws every time.
  const BootstrapResult again =
      paired_bootstrap({{"Walking", 3, 1.0}, {"Eating", 2, -1.0}, {"Walking", 1, 5.0}}, 2000, 7);
  EXPECT_EQ(again.average.lo, w.average.lo);
  EXPECT_EQ(again.average.hi, w.average.hi);
}

// seeded() with four test sequences per run (two groups of two): the row's errors are the
// baseline's plus `shift` mm in every sequence.
ExperimentResults with_sequences(double shift) {
  ExperimentResults r = seeded();
  for (size_t i = 0; i < r.runs.size(); ++i) {
    RunResult& run = r.runs[i];
    const RunResult& base = r.runs[i % 3];
    run.sequences.clear();
    int k = 0;
    for (const char* action : {"Walking 1", "Walking 2", "Eating 1", "Eating 2"}) {
      const double v = 40.0 + 3.0 * k + static_cast<double>(base.seed) + (i >= 3 ? shift : 0.0);
      run.sequences.push_back({"S9", action, "54138969", data::action_group(action), 50 + 10 * k, {v, v - 10, v - 5, 1.0}});
      ++k;
    }
  }
  return r;
}

TEST(Seeds, BootstrapOfIdenticalAndShiftedModels) {
  // Identical per-sequence errors: exactly 0, an interval [0, 0] that contains 0, better nowhere.
  MetricComparison same = compare_metric(pair_runs(rows_of(with_sequences(0.0))[1].runs, rows_of(with_sequences(0.0))[0].runs),
                                         &eval::Errors::mpjpe_mm);
  ASSERT_TRUE(same.has_bootstrap) << same.no_bootstrap;
  EXPECT_EQ(same.bootstrap.average.mean, 0.0);
  EXPECT_EQ(same.bootstrap.average.lo, 0.0);
  EXPECT_EQ(same.bootstrap.average.hi, 0.0);
  EXPECT_FALSE(same.bootstrap.average.excludes_zero());
  EXPECT_EQ(same.bootstrap.share_better, 0.0);
  EXPECT_EQ(same.bootstrap.average.n, 4);
  // Shifted by 10 mm: 10 with an interval of width ~0 that excludes 0.
  const ExperimentResults shifted = with_sequences(10.0);
  const auto rows = rows_of(shifted);
  const MetricComparison c = compare_metric(pair_runs(rows[1].runs, rows[0].runs), &eval::Errors::mpjpe_mm);
  ASSERT_TRUE(c.has_bootstrap);
  EXPECT_NEAR(c.bootstrap.average.mean, 10.0, 1e-12);
  EXPECT_NEAR(c.bootstrap.average.lo, 10.0, 1e-12);
  EXPECT_NEAR(c.bootstrap.average.hi, 10.0, 1e-12);
  EXPECT_TRUE(c.bootstrap.average.excludes_zero());
  const auto md = lines_of(compare_table(shifted));
  EXPECT_EQ(md[4], "| Better | -3.0 * | [-5.5, -0.5] * | [+10.0, +10.0] * | 0% | -3.0 * | [-5.5, -0.5] * | [+10.0, +10.0] * | 0% | 3 | 4 |");
  // A sequence the row lacks: no bootstrap, and the table says why.
  ExperimentResults missing = shifted;
  missing.runs[4].sequences.pop_back();
  std::string why;
  EXPECT_TRUE(sequence_diffs(pair_runs(rows_of(missing)[1].runs, rows_of(missing)[0].runs), &eval::Errors::mpjpe_mm, why).empty());
  EXPECT_NE(why.find("3 test sequences"), std::string::npos) << why;
}

}  // namespace
}  // namespace liftkit::experiments
