// Paired comparisons (see compare.h): runs paired by seed, sequences by subject, action and
// camera, then the t interval over seeds and the bootstrap over sequences.
#include "experiments/compare.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>

#include "core/error.h"
#include "data/dataset.h"
#include "data/h36m.h"
#include "data/predictions.h"
#include "data/sampler.h"
#include "data/text.h"
#include "eval/accumulator.h"

namespace liftkit::experiments {
namespace {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string key_of(const SequenceResult& s) { return s.subject + " / " + s.action + " / " + s.camera; }

std::string signed_mm(double v) { return std::isfinite(v) ? fmt::format("{:+.1f}", v) : "-"; }
std::string plain_mm(double v) { return std::isfinite(v) ? fmt::format("{:.1f}", v) : "-"; }

// "[-3.1, -0.4] *": the interval, marked when it excludes 0; "-" without one.
std::string interval_cell(const Interval& ci) {
  if (!std::isfinite(ci.lo) || !std::isfinite(ci.hi)) return "-";
  return fmt::format("[{:+.1f}, {:+.1f}]{}", ci.lo, ci.hi, ci.excludes_zero() ? " *" : "");
}

std::string share_cell(double share) {
  return std::isfinite(share) ? fmt::format("{:.0f}%", 100.0 * share) : "-";
}

const char* kBootstrapText =
    "Bootstrap: the 95% interval of a paired bootstrap over the test sequences (every sequence through both "
    "models, its differences averaged over the paired seeds; 10,000 resamples, stratified by action group, "
    "fixed seed): how much the difference depends on which sequences were tested, for the models as trained, "
    "not on training randomness (that is t's). Better on: the share of sequences where the error is lower.";

}  // namespace

std::vector<RunPair> pair_runs(const std::vector<const RunResult*>& row, const std::vector<const RunResult*>& base) {
  std::vector<RunPair> pairs;
  for (const RunResult* a : row)
    for (const RunResult* b : base)
      if (a->seeded == b->seeded && a->seed == b->seed) pairs.emplace_back(a, b);
  if (pairs.empty() && row.size() == 1 && base.size() == 1) pairs.emplace_back(row[0], base[0]);
  return pairs;
}

std::vector<SequenceDiff> sequence_diffs(const std::vector<RunPair>& pairs, double eval::Errors::*metric,
                                         std::string& why) {
  why.clear();
  if (pairs.empty()) {
    why = "no paired runs";
    return {};
  }
  const RunResult& first = *pairs.front().second;
  std::vector<std::string> order;
  std::map<std::string, SequenceDiff> diffs;
  for (const auto& s : first.sequences) {
    order.push_back(key_of(s));
    diffs[order.back()] = SequenceDiff{s.group, s.frames, 0.0};
  }
  for (const auto& [row, base] : pairs) {
    for (const RunResult* run : {row, base}) {
      if (run->sequences.empty()) {
        why = "no per-sequence errors in the eval.json of " + run->label;
        return {};
      }
      if (run->sequences.size() != diffs.size()) {
        why = fmt::format("{} has {} test sequences, {} has {}", run->label, run->sequences.size(), first.label,
                          diffs.size());
        return {};
      }
    }
    std::map<std::string, const SequenceResult*> of_base;
    for (const auto& s : base->sequences) of_base[key_of(s)] = &s;
    for (const auto& s : row->sequences) {
      const auto it = of_base.find(key_of(s));
      const auto d = diffs.find(key_of(s));
      if (it == of_base.end() || d == diffs.end()) {
        why = fmt::format("sequence {} of {} is not among {}'s", key_of(s), row->label, base->label);
        return {};
      }
      if (it->second->frames != s.frames || d->second.frames != s.frames) {
        why = fmt::format("sequence {} has {} frames in {} and {} in {}", key_of(s), s.frames, row->label,
                          it->second->frames, base->label);
        return {};
      }
      const double v = s.errors.*metric - it->second->errors.*metric;
      if (!std::isfinite(v)) {
        why = fmt::format("sequence {}: a value not computed or not finite", key_of(s));
        return {};
      }
      d->second.diff += v / static_cast<double>(pairs.size());
    }
  }
  std::vector<SequenceDiff> out;
  for (const auto& k : order) out.push_back(diffs.at(k));
  return out;
}

MetricComparison compare_metric(const std::vector<RunPair>& pairs, double eval::Errors::*metric) {
  MetricComparison c;
  std::vector<double> avg;
  std::map<std::string, std::vector<double>> groups;
  for (const auto& [row, base] : pairs) {
    const double d = row->average.*metric - base->average.*metric;
    if (std::isfinite(d)) avg.push_back(d);
    for (const auto& g : base->groups)
      if (const GroupResult* r = row->find(g.group); r && std::isfinite(r->errors.*metric - g.errors.*metric))
        groups[g.group].push_back(r->errors.*metric - g.errors.*metric);
  }
  c.t = paired_t_interval(avg);
  for (auto& [group, diffs] : groups) c.group_t[group] = paired_t_interval(diffs);
  const std::vector<SequenceDiff> diffs = sequence_diffs(pairs, metric, c.no_bootstrap);
  if (!diffs.empty()) {
    c.bootstrap = paired_bootstrap(diffs);
    c.has_bootstrap = true;
  }
  return c;
}

std::string compare_table(const ExperimentResults& results) {
  const std::vector<RowRuns> rows = rows_of(results);
  const auto base = std::find_if(rows.begin(), rows.end(), [&](const RowRuns& r) { return r.name == results.baseline; });
  LIFTKIT_ASSERT(base != rows.end(), "the baseline is a row of the plan");
  std::string out = fmt::format(
      "{}Differences to the baseline \"{}\" (row minus baseline, mm; negative: the row is better), paired by "
      "seed. t: the 95% interval from Student's t over the seeds' paired differences of Avg (2 or more seeds). "
      "{} * marks an interval that excludes 0.\n\n",
      results.description.empty() ? "" : md_cell(results.description) + ". ", md_cell(base->label),
      kBootstrapText);
  out += "| Method | Δ Avg MPJPE | t 95% CI (seeds) | Bootstrap 95% CI (sequences) | Better on | Δ Avg P-MPJPE | "
         "t 95% CI (seeds) | Bootstrap 95% CI (sequences) | Better on | Seeds | Sequences |\n";
  out += "| :--- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n";
  std::vector<std::string> notes;
  for (const RowRuns& r : rows) {
    if (r.name == base->name) continue;
    const std::vector<RunPair> pairs = pair_runs(r.runs, base->runs);
    std::vector<std::string> cells{md_cell(r.label)};
    int sequences = 0;
    for (double eval::Errors::*m : {&eval::Errors::mpjpe_mm, &eval::Errors::p_mpjpe_mm}) {
      const MetricComparison c = compare_metric(pairs, m);
      const bool marked = c.t.excludes_zero() || (c.has_bootstrap && c.bootstrap.average.excludes_zero());
      cells.push_back(c.t.n == 0 ? "-" : signed_mm(c.t.mean) + (marked ? " *" : ""));
      cells.push_back(interval_cell(c.t));
      cells.push_back(c.has_bootstrap ? interval_cell(c.bootstrap.average) : "-");
      cells.push_back(c.has_bootstrap ? share_cell(c.bootstrap.share_better) : "-");
      if (c.has_bootstrap) sequences = c.bootstrap.average.n;
      if (!c.has_bootstrap && m == &eval::Errors::mpjpe_mm)
        notes.push_back(fmt::format("{}: no bootstrap ({}).", md_cell(r.label), md_cell(c.no_bootstrap)));
    }
    cells.push_back(std::to_string(pairs.size()));
    cells.push_back(sequences > 0 ? std::to_string(sequences) : "-");
    out += "| " + fmt::format("{}", fmt::join(cells, " | ")) + " |\n";
  }
  if (!notes.empty()) out += "\n" + fmt::format("{}", fmt::join(notes, "\n")) + "\n";
  return out;
}

nlohmann::ordered_json compare_json(const ExperimentResults& results) {
  using Json = nlohmann::ordered_json;
  const auto number = [](double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); };
  const std::vector<RowRuns> rows = rows_of(results);
  const auto base = std::find_if(rows.begin(), rows.end(), [&](const RowRuns& r) { return r.name == results.baseline; });
  LIFTKIT_ASSERT(base != rows.end(), "the baseline is a row of the plan");
  Json out = Json::array();
  for (const RowRuns& r : rows) {
    if (r.name == base->name) continue;
    const std::vector<RunPair> pairs = pair_runs(r.runs, base->runs);
    Json entry{{"name", r.name}, {"label", r.label}, {"seeds", pairs.size()}};
    for (const auto& [key, m] : {std::pair{"mpjpe", &eval::Errors::mpjpe_mm}, std::pair{"p_mpjpe", &eval::Errors::p_mpjpe_mm}}) {
      const MetricComparison c = compare_metric(pairs, m);
      Json j{{"mean", number(c.t.mean)}, {"t", Json::array({number(c.t.lo), number(c.t.hi)})}};
      if (c.has_bootstrap) {
        j["bootstrap"] = Json::array({number(c.bootstrap.average.lo), number(c.bootstrap.average.hi)});
        j["share_better"] = c.bootstrap.share_better;
        j["sequences"] = c.bootstrap.average.n;
      } else {
        j["bootstrap"] = nullptr;
        j["share_better"] = nullptr;
        j["sequences"] = nullptr;
      }
      entry[key] = std::move(j);
    }
    out.push_back(std::move(entry));
  }
  return out;
}

namespace {

// Per-sequence errors of a predictions file, targets from the file or from `data_path`.
RunResult run_of_predictions(const std::string& path, const std::string& data_path) {
  const data::Predictions p = data::read_predictions(path);
  std::optional<data::SequenceSet> truth;  // from --data, only when the file has no targets
  std::map<std::string, const data::Sequence*> truth_of;
  const bool need_truth = std::any_of(p.records.begin(), p.records.end(),
                                      [](const data::PredictionRecord& r) { return r.targets_3d.empty(); });
  if (need_truth) {
    if (data_path.empty())
      throw Error(path + ": a predictions file without targets_3d (liftkit infer writes none); pass --data "
                         "with the liftkit-pose file whose 3D it should be compared with");
    const data::Dataset dataset = data::read_dataset(data_path);
    data::SplitOptions split;
    for (const auto& r : p.records) {
      if (std::find(split.subjects.begin(), split.subjects.end(), r.subject) == split.subjects.end())
        split.subjects.push_back(r.subject);
      split.action_names.push_back(r.action);
    }
    truth = data::prepare_sequences(dataset, split, data_path);
    for (const auto& s : truth->sequences) truth_of[s.subject + "/" + s.action + "/" + s.camera] = &s;
  }
  eval::MetricAccumulator accumulator;
  for (const auto& r : p.records) {
    if (r.predictions_3d.rank() != 4)
      throw Error(fmt::format("{}: /subjects/{}/actions/{}/predictions_3d: expected [C, T, J, 3]", path, r.subject,
                              r.action));
    const int64_t C = r.predictions_3d.dim(0), T = r.predictions_3d.dim(1), J = r.predictions_3d.dim(2);
    const auto pred = torch::from_blob(const_cast<float*>(r.predictions_3d.values.data()), {C, T, J, 3});
    for (int64_t c = 0; c < C; ++c) {
      const std::string& camera = r.cameras.at(static_cast<size_t>(c));
      torch::Tensor target;
      if (!r.targets_3d.empty()) {
        target = torch::from_blob(const_cast<float*>(r.targets_3d.values.data()), {C, T, J, 3})[c];
      } else {
        const auto it = truth_of.find(r.subject + "/" + r.action + "/" + camera);
        if (it == truth_of.end())
          throw Error(fmt::format("{}: no 3D for {} / {} camera {} (from {})", data_path, r.subject, r.action,
                                  camera, path));
        const data::Sequence& s = *it->second;
        if (s.frames != T || truth->num_joints != J)
          throw Error(fmt::format("{}: {} / {} camera {} has {} frames of {} joints, {} has {} of {}", data_path,
                                  r.subject, r.action, camera, s.frames, truth->num_joints, path, T, J));
        target = torch::from_blob(truth->targets_3d.data() + s.offset * J * 3, {T, J, 3});
      }
      accumulator.begin_sequence(r.subject, r.action, camera);
      accumulator.add(pred[c], target);
    }
  }
  eval::EvalReport report;
  report.model_name = fs::path(path).filename().string();
  report.tta = false;  // unknown; not shown
  report.groups = accumulator.groups();
  report.sequences = accumulator.sequences();
  RunResult run;
  fill_from_report(report, run);
  return run;
}

}  // namespace

CompareSide load_compare_side(const std::string& path, const std::string& data_path) {
  CompareSide side{path, {}};
  std::error_code ec;
  const std::string label = fs::path(path).lexically_normal().string();
  if (fs::is_directory(path, ec)) {
    if (fs::exists(fs::path(path) / "eval.json")) {
      RunResult run;
      read_eval_json((fs::path(path) / "eval.json").string(), run);
      side.runs.push_back(std::move(run));
    } else {
      // An experiment row: seed_<s>/eval.json, in seed order.
      std::vector<std::pair<uint64_t, std::string>> seeds;
      for (const auto& entry : fs::directory_iterator(path, ec)) {
        const std::string name = entry.path().filename().string();
        if (name.rfind("seed_", 0) != 0 || name.size() == 5 ||
            name.find_first_not_of("0123456789", 5) != std::string::npos || name.size() > 24)
          continue;
        if (fs::exists(entry.path() / "eval.json")) seeds.emplace_back(std::stoull(name.substr(5)), entry.path().string());
      }
      std::sort(seeds.begin(), seeds.end());
      for (const auto& [seed, dir] : seeds) {
        RunResult run;
        read_eval_json(dir + "/eval.json", run);
        run.seeded = true;
        run.seed = seed;
        side.runs.push_back(std::move(run));
      }
      if (side.runs.empty())
        throw Error(path + ": a directory without eval.json or seed_<s>/eval.json; expected a run directory of "
                           "liftkit experiment run (or one with `liftkit eval --json DIR/eval.json`)");
    }
  } else if (fs::is_regular_file(path, ec)) {
    std::string format;
    try {
      format = data::hdf5_format(path);
    } catch (const Error&) {
      // Not HDF5: read as eval.json below.
    }
    RunResult run;
    if (format == "liftkit-pose-predictions") {
      run = run_of_predictions(path, data_path);
    } else if (!format.empty()) {
      throw Error(fmt::format("{}: an HDF5 file of format '{}'; expected a predictions file (liftkit eval "
                              "--save-predictions), an eval.json or a run directory",
                              path, format));
    } else {
      read_eval_json(path, run);
    }
    side.runs.push_back(std::move(run));
  } else {
    throw Error(path + ": no such file or directory; expected a run directory, an eval.json or a predictions file");
  }
  for (auto& run : side.runs) run.label = run.seeded ? fmt::format("{} seed {}", label, run.seed) : label;
  return side;
}

std::string compare_sides(const CompareSide& a, const CompareSide& b) {
  std::vector<const RunResult*> ra, rb;
  for (const auto& r : a.runs) ra.push_back(&r);
  for (const auto& r : b.runs) rb.push_back(&r);
  const std::vector<RunPair> pairs = pair_runs(rb, ra);  // B is the row, A the baseline
  if (pairs.empty())
    throw Error(fmt::format("{} and {} share no seed: runs are paired by seed (seed_<s> directories), or one "
                            "run with one run",
                            a.path, b.path));
  std::string why;
  if (sequence_diffs(pairs, &eval::Errors::mpjpe_mm, why).empty())
    throw Error(fmt::format("{} and {} cannot be paired over test sequences: {}", a.path, b.path, why));

  std::vector<std::string> groups;  // the baseline's, in its order
  for (const auto& g : ra.front()->groups) groups.push_back(g.group);
  const auto shorts = data::h36m_action_short_names();
  const auto types = data::h36m_action_types();

  std::string out = fmt::format(
      "A: {}\nB: {}\n{} paired run{} ({}); B minus A in mm, negative: B is better. t: the 95% interval from "
      "Student's t over the paired runs (2 or more). {} * marks an interval that excludes 0.\n",
      a.path, b.path, pairs.size(), pairs.size() == 1 ? "" : "s",
      pairs.front().first->seeded ? "by seed" : "one run each", kBootstrapText);
  for (const auto& [name, m] : {std::pair{"MPJPE", &eval::Errors::mpjpe_mm}, std::pair{"P-MPJPE", &eval::Errors::p_mpjpe_mm}}) {
    const MetricComparison c = compare_metric(pairs, m);
    out += fmt::format("\n{}\n\n| Action | Sequences | A | B | Δ (B - A) | t 95% CI (seeds) | Bootstrap 95% CI (sequences) "
                       "| B better on |\n| :--- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
                       name);
    if (!c.has_bootstrap) {
      out += fmt::format("| {} not computed: {} | | | | | | | |\n", name, md_cell(c.no_bootstrap));
      continue;
    }
    auto mean_over = [&](bool row, const std::string& group) {
      std::vector<double> v;
      for (const auto& [r, bs] : pairs) {
        const RunResult* run = row ? r : bs;
        if (group.empty()) {
          v.push_back(run->average.*m);
        } else if (const GroupResult* g = run->find(group)) {
          v.push_back(g->errors.*m);
        }
      }
      return mean(v);
    };
    for (const auto& group : groups) {
      const auto it = std::find(types.begin(), types.end(), group);
      const std::string shown = it == types.end() ? group : shorts[static_cast<size_t>(it - types.begin())];
      const Interval boot = c.bootstrap.groups.count(group) ? c.bootstrap.groups.at(group) : Interval{0, kNaN, kNaN, kNaN};
      const Interval t = c.group_t.count(group) ? c.group_t.at(group) : Interval{0, kNaN, kNaN, kNaN};
      out += fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} |\n", md_cell(shown), boot.n,
                         plain_mm(mean_over(false, group)), plain_mm(mean_over(true, group)), signed_mm(boot.mean),
                         interval_cell(t), interval_cell(boot),
                         c.bootstrap.group_share_better.count(group) ? share_cell(c.bootstrap.group_share_better.at(group))
                                                                     : "-");
    }
    out += fmt::format("| **Avg** | {} | {} | {} | {} | {} | {} | {} |\n", c.bootstrap.average.n,
                       plain_mm(mean_over(false, "")), plain_mm(mean_over(true, "")), signed_mm(c.bootstrap.average.mean),
                       interval_cell(c.t), interval_cell(c.bootstrap.average), share_cell(c.bootstrap.share_better));
  }
  return out;
}

}  // namespace liftkit::experiments
