// Paired comparisons of two models evaluated on the same test sequences (issue 20): the
// Student t interval over seeds and the paired bootstrap over test sequences
// (experiments/stats.h), as a plan's compare.md (every row against its baseline) and as
// `liftkit experiment compare RUN_A RUN_B`.
#pragma once

#include <nlohmann/json.hpp>

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "experiments/results.h"
#include "experiments/stats.h"

namespace liftkit::experiments {

using RunPair = std::pair<const RunResult*, const RunResult*>;  // (row, baseline)

// The runs of two sides paired by seed: equal seeds, a run without a seed only with one
// without; when that pairs nothing and each side holds one run, those two.
std::vector<RunPair> pair_runs(const std::vector<const RunResult*>& row, const std::vector<const RunResult*>& base);

// One metric's comparison of a row with its baseline (row minus baseline, mm) over paired runs.
struct MetricComparison {
  Interval t;                               // Avg over the pairs: Student t (lo, hi NaN below 2)
  std::map<std::string, Interval> group_t;  // each group's, over the pairs
  bool has_bootstrap = false;
  BootstrapResult bootstrap;                // over the test sequences
  std::string no_bootstrap;                 // why there is none (has_bootstrap false)
};

// The per-sequence differences of the pairs (row minus baseline in `metric`), each sequence
// matched by subject, action and camera and averaged over the pairs, in the first baseline's
// order. Empty, with `why` set, when a run has no per-sequence errors, the pairs' sequences
// differ (a sequence one run lacks, or other frame counts) or a value was not computed.
std::vector<SequenceDiff> sequence_diffs(const std::vector<RunPair>& pairs, double eval::Errors::*metric,
                                         std::string& why);

MetricComparison compare_metric(const std::vector<RunPair>& pairs, double eval::Errors::*metric);

// compare.md: for every row but the baseline, Δ Avg MPJPE and Δ Avg P-MPJPE with the t
// interval over seeds, the bootstrap interval over test sequences and the share of
// sequences where the row is better; the test behind each interval is named in its column
// header, and an interval that excludes 0 is marked "*". Needs results.baseline to name a row.
std::string compare_table(const ExperimentResults& results);

// compare_table's numbers for results.json's "compare": [{"name", "label", "seeds",
// "mpjpe": {"mean", "t": [lo, hi], "bootstrap": [lo, hi], "share_better", "sequences"},
// "p_mpjpe": {...}}] (null where not computed), full precision. Needs a baseline row.
nlohmann::ordered_json compare_json(const ExperimentResults& results);

// One side of `experiment compare`: a run directory (its eval.json), an experiment row's
// directory (seed_<s>/eval.json for each seed), an eval.json file, or a predictions file
// (eval --save-predictions; one without targets, as infer writes, takes them from
// `data_path`, a liftkit-pose file).
struct CompareSide {
  std::string path;
  std::vector<RunResult> runs;  // one per seed
};
// Throws liftkit::Error naming the path and what was expected.
CompareSide load_compare_side(const std::string& path, const std::string& data_path);

// The comparison of B with A (B minus A, mm) per action group and overall, one markdown
// table per protocol (MPJPE, P-MPJPE). Throws liftkit::Error when the sides were not
// evaluated on the same sequences.
std::string compare_sides(const CompareSide& a, const CompareSide& b);

}  // namespace liftkit::experiments
