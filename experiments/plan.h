// Experiment plans: a TOML file naming the runs of one ablation table (a shipped config,
// a row label and --set overrides each), resolved into one RunConfig per run.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "train/config.h"

namespace liftkit::experiments {

// A plan file, in the one-level TOML of train/toml.h (see experiments/table_3_3.toml):
//
//   description = "Table 3.3: VideoPose3D vs GCNAttention"   # optional
//   runs = ["vp3d", "gcn"]          # the table's rows, in order; each names a table below
//   seeds = [1, 2, 3]               # optional: every row once per seed (train.seed), in
//                                   # DIR/<run>/seed_<s>/; without it one run per row in DIR/<run>/
//   baseline = "vp3d"               # optional: the row compare.md compares every other row with
//
//   [shared]                        # optional: overrides for every run, applied first
//   set = ["train.epochs=60"]
//
//   [vp3d]                          # one table per run; its name is its directory
//   config = "videopose3d_27f"      # a shipped name, or a path (relative to the plan first)
//   label = "VideoPose3D"           # the row's text (default: the run's name)
//   set = ["model.channels=1024"]   # optional: this run's overrides, applied second
//   sweep = { "model.channels" = [256, 512], "train.lr" = [1e-3, 5e-4] }
//                                   # optional: one row per combination (the first key varies
//                                   # slowest, values in the order given), each applied after
//                                   # `set`; row "vp3d@model.channels=256,train.lr=0.001",
//                                   # labelled "VideoPose3D (model.channels=256, train.lr=0.001)"
//
// A key a row's family does not have (in `set` or `sweep`) is refused at the plan's line.
struct PlanRun {
  std::string name;         // row name and directory: the [table]'s name (letters, digits, '_'
                            // and '-'), with "@key=value,..." for a row of a sweep
  std::string label;        // row text in the tables
  std::string config_path;  // the resolved config file
  std::string origin;       // "plan.toml:12" of its [table]
  train::RunConfig config;  // config file + shared, run, sweep and command-line overrides
  std::vector<std::pair<std::string, std::string>> sweep;  // this row's "table.key" -> TOML value
};

struct Plan {
  std::string path;          // the plan file
  std::string description;
  std::vector<PlanRun> runs;  // the rows, in the order of `runs` (a sweep's rows in its order)
  std::vector<uint64_t> seeds;  // empty: one run per row with its config's train.seed
  std::string baseline;         // a row name, or "" for none
};

// What the command line adds to every run: --set overrides, applied after the plan's, and
// --data, which replaces data.path.
struct PlanOverrides {
  std::vector<std::string> sets;  // "table.key=value"
  std::string data_path;          // "" keeps each config's data.path
  std::string configs_dir;        // where bare config names live; "" = train::find_configs_dir()
  std::vector<uint64_t> seeds;    // --seeds: replaces the plan's seeds (empty: keep them)
};

// One training run of a plan: a row at one seed (or the row itself without seeds).
struct PlanJob {
  const PlanRun* row = nullptr;
  bool seeded = false;
  uint64_t seed = 0;             // its train.seed
  std::string dir;               // relative to DIR: "<run>" or "<run>/seed_<s>"
  train::RunConfig config;       // the row's config with train.seed = seed
};

// The plan's runs, row by row, each row's seeds in the plan's order.
std::vector<PlanJob> plan_jobs(const Plan& plan);

// Reads, resolves and checks a plan. Throws liftkit::Error naming "plan:line" and what was
// expected for a bad plan (unknown keys list the valid ones; unknown tables, missing or
// repeated runs, a config that does not exist, a bad override) and naming both runs for
// runs that disagree on data.*, train.seed, train.epochs or, without a data file, synth.*. A
// malformed command-line override is a liftkit::UsageError, as in `liftkit train`.
Plan load_plan(const std::string& path, const PlanOverrides& overrides);

// Every key of a resolved config as "table.key" -> TOML value text ("description" for the
// root), from train::config_to_toml, so that two configs can be compared key by key.
std::vector<std::pair<std::string, std::string>> flatten_config(const train::RunConfig& config);

}  // namespace liftkit::experiments
