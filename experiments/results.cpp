// The experiment's tables and files (see results.h), built only from what the runs wrote:
// eval.json and the training history, so a table can always be traced back to its run.
#include "experiments/results.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <functional>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/text.h"
#include "data/h36m.h"
#include "experiments/compare.h"
#include "experiments/report.h"
#include "experiments/stats.h"
#include "train/plot_svg.h"

namespace liftkit::experiments {
namespace {

using Json = nlohmann::ordered_json;  // keys stay in the order written
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double number_or_nan(const Json& v) { return v.is_null() ? kNaN : v.get<double>(); }
Json number_or_null(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }

eval::Errors errors_of(const Json& j) {
  return {number_or_nan(j.at("mpjpe")), number_or_nan(j.at("p_mpjpe")), number_or_nan(j.at("n_mpjpe")),
          number_or_nan(j.at("mpjve"))};
}

Json json_of(const eval::Errors& e) {
  return Json{{"mpjpe", number_or_null(e.mpjpe_mm)},
              {"p_mpjpe", number_or_null(e.p_mpjpe_mm)},
              {"n_mpjpe", number_or_null(e.n_mpjpe_mm)},
              {"mpjve", number_or_null(e.mpjve_mm)}};
}

// Exact and short: the shortest text that reads back to the same double; "" for NaN.
std::string exact(double v) { return std::isfinite(v) ? fmt::format("{}", v) : std::string(); }

// RFC 4180: quote a field that holds a comma, quote or line break.
std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string mm(double v) { return std::isfinite(v) ? fmt::format("{:.1f}", v) : "-"; }

// Millions to two decimals as papers print them ("8.56M"); counts too small for that (tiny
// test models) exactly.
std::string parameter_count(int64_t n) {
  return n >= 10000 ? fmt::format("{:.2f}M", static_cast<double>(n) * 1e-6) : std::to_string(n);
}

const char* plural(int64_t n) { return n == 1 ? "" : "s"; }

}  // namespace

// A markdown table cell shows `s` as it is: '|' would end the cell, markdown's inline
// syntax (\ ` * _ [ ] < >) would format it, and HTML (<script>, &amp;) would be markup in
// renderers that pass HTML through. Backslash escapes for the first, character references
// for & < >.
std::string md_cell(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '|': case '\\': case '`': case '*': case '_': case '[': case ']':
        out += '\\';
        out += c;
        break;
      default: out += c;
    }
  }
  return out;
}

std::vector<RowRuns> rows_of(const ExperimentResults& results) {
  std::vector<RowRuns> rows;
  for (const auto& run : results.runs) {
    if (rows.empty() || rows.back().name != run.name) rows.push_back({run.name, run.label, {}});
    rows.back().runs.push_back(&run);
  }
  return rows;
}

namespace {

// `metric` of every run of a row (NaN where one lacks it).
std::vector<double> values_of(const RowRuns& row, const std::function<double(const RunResult&)>& metric) {
  std::vector<double> out;
  for (const RunResult* r : row.runs) out.push_back(metric(*r));
  return out;
}

// "46.2 ± 0.8" over two or more seeds, "46.2" for one, "-" when a seed lacks the value.
std::string mean_cell(const std::vector<double>& values) {
  for (double v : values)
    if (!std::isfinite(v)) return "-";
  const double m = mean(values);
  return values.size() >= 2 ? fmt::format("{:.1f} ± {:.1f}", m, sample_std(values)) : mm(m);
}

}  // namespace

const GroupResult* RunResult::find(const std::string& group) const {
  for (const auto& g : groups)
    if (g.group == group) return &g;
  return nullptr;
}

void read_eval_json(const std::string& path, RunResult& run) {
  std::ifstream in(path);
  if (!in) throw Error(path + ": cannot read the run's evaluation");
  try {
    const Json j = Json::parse(in);
    run.model = j.at("model").get<std::string>();
    run.parameters = j.at("parameters").get<int64_t>();
    run.receptive_field = j.at("receptive_field").get<int64_t>();
    run.tta = j.at("tta").get<bool>();
    run.groups.clear();
    for (const auto& [group, values] : j.at("actions").items())
      run.groups.push_back(GroupResult{group, values.at("frames").get<int64_t>(), errors_of(values)});
    run.average = errors_of(j.at("average"));
    run.sequences.clear();
    if (j.contains("sequences"))
      for (const auto& q : j.at("sequences")) {
        SequenceResult r{q.at("subject").get<std::string>(), q.at("action").get<std::string>(),
                         q.at("camera").get<std::string>(), "", q.at("frames").get<int64_t>(), errors_of(q)};
        r.group = data::action_group(r.action);
        run.sequences.push_back(std::move(r));
      }
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": not an evaluation written by liftkit eval (" + data::json_error_text(e.what()) + ")");
  }
}

void fill_from_report(const eval::EvalReport& report, RunResult& run) {
  run.model = report.model_name;
  run.parameters = report.parameters;
  run.receptive_field = report.receptive_field;
  run.tta = report.tta;
  run.groups.clear();
  for (const auto& group : report.group_order())
    run.groups.push_back(GroupResult{group, report.groups.at(group).frames, report.group_errors(group)});
  run.average = report.average();
  run.sequences.clear();
  for (const auto& q : report.sequences)
    run.sequences.push_back(SequenceResult{q.subject, q.action, q.camera, data::action_group(q.action),
                                           q.sums.frames, eval::means(q.sums, report.full_metrics)});
}

double median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const size_t n = values.size();
  return n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

std::string markdown_table(const ExperimentResults& results, double eval::Errors::*metric,
                           const std::string& metric_name) {
  const auto groups = data::h36m_action_types();
  const auto shorts = data::h36m_action_short_names();
  LIFTKIT_ASSERT(groups.size() == shorts.size(), "h36m action names and short names differ");

  std::vector<std::vector<std::string>> rows;  // header first
  rows.push_back({"Method"});
  for (const auto& s : shorts) rows[0].push_back(s);
  const bool seeded = !results.seeds.empty();
  rows[0].push_back("Avg");
  if (seeded) rows[0].push_back("Seeds");
  rows[0].push_back("Parameters");
  bool tta = true;
  for (const RowRuns& r : rows_of(results)) {
    std::vector<std::string> row{md_cell(r.label)};
    for (const auto& group : groups) {
      row.push_back(mean_cell(values_of(r, [&](const RunResult& run) {
        const GroupResult* g = run.find(group);
        return g ? g->errors.*metric : kNaN;
      })));
    }
    row.push_back(mean_cell(values_of(r, [&](const RunResult& run) { return run.average.*metric; })));
    if (seeded) row.push_back(std::to_string(r.runs.size()));
    row.push_back(parameter_count(r.runs.front()->parameters));
    rows.push_back(std::move(row));
    for (const RunResult* run : r.runs) tta = tta && run->tta;
  }
  std::vector<size_t> widths(rows[0].size(), 3);  // "---"
  for (const auto& row : rows)
    for (size_t i = 0; i < row.size(); ++i) widths[i] = std::max(widths[i], data::display_width(row[i]));

  std::string out = fmt::format(
      "{}{} in mm on {} after {} epoch{}, {} test-time flip augmentation; parameters in millions.\n\n",
      results.description.empty() ? "" : md_cell(results.description) + ". ", metric_name,
      fmt::join(results.subjects_test, ", "), results.epochs, plural(results.epochs),
      tta ? "with" : "without");
  if (seeded)
    out.insert(out.size() - 2, fmt::format(" Each cell: the mean over seeds {} (± the sample standard deviation "
                                           "with two or more).",
                                           fmt::join(results.seeds, ", ")));
  auto line = [&](const std::vector<std::string>& cells) {
    for (size_t i = 0; i < cells.size(); ++i) {
      const std::string pad(widths[i] - data::display_width(cells[i]), ' ');  // "±" is two bytes
      out += i == 0 ? "| " + cells[i] + pad + " " : "| " + pad + cells[i] + " ";
    }
    out += "|\n";
  };
  line(rows[0]);
  std::vector<std::string> rule;
  for (size_t i = 0; i < widths.size(); ++i)
    rule.push_back(i == 0 ? ":" + std::string(widths[i] - 1, '-') : std::string(widths[i] - 1, '-') + ":");
  line(rule);
  for (size_t r = 1; r < rows.size(); ++r) line(rows[r]);
  return out;
}

std::string results_csv(const ExperimentResults& results) {
  const bool seeded = !results.seeds.empty();
  std::string out = seeded ? "run,label,seed,group,frames,mpjpe_mm,p_mpjpe_mm,n_mpjpe_mm,mpjve_mm,parameters,epochs,"
                             "train_seconds,samples_per_s\n"
                           : "run,label,group,frames,mpjpe_mm,p_mpjpe_mm,n_mpjpe_mm,mpjve_mm,parameters,epochs,"
                             "train_seconds,samples_per_s\n";
  for (const auto& run : results.runs) {
    auto row = [&](const std::string& group, int64_t frames, const eval::Errors& e) {
      out += fmt::format("{},{},{}{},{},{},{},{},{},{},{},{},{}\n", csv_field(run.name), csv_field(run.label),
                         seeded ? std::to_string(run.seed) + "," : std::string(), csv_field(group), frames,
                         exact(e.mpjpe_mm), exact(e.p_mpjpe_mm), exact(e.n_mpjpe_mm), exact(e.mpjve_mm),
                         run.parameters, run.train_mm.size(), exact(run.train_seconds), exact(run.samples_per_s));
    };
    int64_t frames = 0;
    for (const auto& g : run.groups) {
      row(g.group, g.frames, g.errors);
      frames += g.frames;
    }
    row("Avg", frames, run.average);
  }
  // With seeds: each row's Avg over its seeds, as "mean" and "std" rows.
  if (seeded)
    for (const RowRuns& r : rows_of(results))
      for (const char* stat : {"mean", "std"}) {
        auto of = [&](double eval::Errors::*m) {
          const auto v = values_of(r, [&](const RunResult& run) { return run.average.*m; });
          return exact(std::string(stat) == "mean" ? mean(v) : sample_std(v));
        };
        out += fmt::format("{},{},{},Avg,,{},{},{},{},{},{},,\n", csv_field(r.name), csv_field(r.label), stat,
                           of(&eval::Errors::mpjpe_mm), of(&eval::Errors::p_mpjpe_mm), of(&eval::Errors::n_mpjpe_mm),
                           of(&eval::Errors::mpjve_mm), r.runs.front()->parameters, results.epochs);
      }
  return out;
}

std::string results_json(const ExperimentResults& results) {
  Json runs = Json::array();
  for (const auto& run : results.runs) {
    Json actions = Json::object();
    for (const auto& g : run.groups) {
      Json a{{"frames", g.frames}};
      a.update(json_of(g.errors));
      actions[g.group] = std::move(a);
    }
    Json entry{{"name", run.name}, {"label", run.label}};
    if (run.seeded) entry["seed"] = run.seed;
    if (!run.sweep.empty()) {
      Json sweep = Json::object();
      for (const auto& [key, value] : run.sweep) sweep[key] = value;
      entry["sweep"] = std::move(sweep);
    }
    entry.update(Json{{"config", run.config_path},
                        {"epochs", run.train_mm.size()},
                        {"train_seconds", run.train_seconds},
                        {"samples_per_s", run.samples_per_s},
                        {"model", run.model},
                        {"parameters", run.parameters},
                        {"receptive_field", run.receptive_field},
                        {"tta", run.tta},
                        {"actions", std::move(actions)},
                        {"average", json_of(run.average)},
                        {"train_mm", run.train_mm},
                        {"val_mm", run.val_mm}});
    runs.push_back(std::move(entry));
  }
  Json j{{"description", results.description},
         {"plan", results.plan_path},
         {"subjects_test", results.subjects_test},
         {"epochs", results.epochs},
         {"runs", std::move(runs)}};
  if (!results.seeds.empty()) {
    // Each row's Avg over its seeds: mean and sample standard deviation per protocol.
    j["seeds"] = results.seeds;
    Json summary = Json::array();
    for (const RowRuns& r : rows_of(results)) {
      Json average = Json::object();
      for (const auto& [key, m] : {std::pair{"mpjpe", &eval::Errors::mpjpe_mm}, std::pair{"p_mpjpe", &eval::Errors::p_mpjpe_mm},
                                   std::pair{"n_mpjpe", &eval::Errors::n_mpjpe_mm}, std::pair{"mpjve", &eval::Errors::mpjve_mm}}) {
        const auto v = values_of(r, [&](const RunResult& run) { return run.average.*m; });
        average[key] = Json{{"mean", number_or_null(mean(v))}, {"std", number_or_null(sample_std(v))}};
      }
      summary.push_back(Json{{"name", r.name}, {"label", r.label}, {"seeds", r.runs.size()}, {"average", average}});
    }
    j["summary"] = std::move(summary);
  }
  if (!results.baseline.empty()) {
    j["baseline"] = results.baseline;
    j["compare"] = compare_json(results);
  }
  return j.dump(2, ' ', /*ensure_ascii=*/false, Json::error_handler_t::replace) + "\n";
}

void write_results(const ExperimentResults& results, const std::string& dir) {
  core::write_text_atomically(dir + "/mpjpe.md", markdown_table(results, &eval::Errors::mpjpe_mm,
                                                                "MPJPE (Protocol #1)"));
  core::write_text_atomically(dir + "/p_mpjpe.md", markdown_table(results, &eval::Errors::p_mpjpe_mm,
                                                                  "P-MPJPE (Protocol #2)"));
  core::write_text_atomically(dir + "/results.csv", results_csv(results));
  const std::string json = results_json(results);
  core::write_text_atomically(dir + "/results.json", json);
  const bool seeded = !results.seeds.empty();
  std::vector<train::LossCurve> curves;
  for (const RowRuns& r : rows_of(results)) {
    // With seeds, the mean curve over the row's seeds (epochs every seed has) in a min..max band.
    train::LossCurve c{r.label, {}, {}, {}, {}, {}, {}};
    size_t epochs = r.runs.front()->train_mm.size();
    for (const RunResult* run : r.runs) epochs = std::min(epochs, run->train_mm.size());
    for (size_t e = 0; e < epochs; ++e) {
      std::vector<double> t, v;
      for (const RunResult* run : r.runs) {
        t.push_back(run->train_mm[e]);
        v.push_back(run->val_mm[e]);
      }
      c.train_mm.push_back(mean(t));
      c.val_mm.push_back(mean(v));
      if (r.runs.size() >= 2) {
        c.train_lo.push_back(*std::min_element(t.begin(), t.end()));
        c.train_hi.push_back(*std::max_element(t.begin(), t.end()));
        c.val_lo.push_back(*std::min_element(v.begin(), v.end()));
        c.val_hi.push_back(*std::max_element(v.begin(), v.end()));
      }
    }
    curves.push_back(std::move(c));
  }
  core::write_text_atomically(dir + "/loss.svg",
                              train::loss_curves_svg(curves, seeded ? "Loss curves: mean over seeds, band min to max"
                                                                    : "Loss curves"));
  if (!results.baseline.empty()) core::write_text_atomically(dir + "/compare.md", compare_table(results));
  core::write_text_atomically(dir + "/report.html", report_html(results, json));
}

}  // namespace liftkit::experiments
