// EvalReport's means, the published-table text and the JSON report.
#include "eval/report.h"

#include <fmt/format.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/h36m.h"
#include "data/text.h"

namespace liftkit::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();


// Whether `field` of a group's means is a computed value (not "not computed" NaN), by
// the same rules as means(): frames, full_metrics, velocity frames.
bool computed(const GroupSums& g, bool full_metrics, double Errors::*field) {
  if (g.frames <= 0) return false;
  if (field == &Errors::mpjpe_mm) return true;
  if (field == &Errors::root_mm || field == &Errors::absolute_mm) return g.root_frames > 0;
  if (!full_metrics) return false;
  return field != &Errors::mpjve_mm || g.velocity_frames > 0;
}

// The average is computed when every group's value is.
bool average_computed(const EvalReport& r, double Errors::*field) {
  if (r.groups.empty()) return false;
  for (const auto& [name, g] : r.groups)
    if (!computed(g, r.full_metrics, field)) return false;
  return true;
}

struct Protocol {
  const char* label;
  double Errors::*field;
};

std::vector<Protocol> protocols(bool full_metrics, bool trajectory) {
  std::vector<Protocol> rows{{"MPJPE", &Errors::mpjpe_mm}};
  if (full_metrics) {
    rows.push_back({"P-MPJPE", &Errors::p_mpjpe_mm});
    rows.push_back({"N-MPJPE", &Errors::n_mpjpe_mm});
    rows.push_back({"MPJVE", &Errors::mpjve_mm});
  }
  if (trajectory) {
    rows.push_back({"Root", &Errors::root_mm});
    rows.push_back({"Abs-MPJPE", &Errors::absolute_mm});
  }
  return rows;
}

// A table cell: one decimal; "nan", "inf", "-inf" for a computed value that is not
// finite (a diverged model), "-" for one not computed.
std::string cell(double v, bool is_computed) {
  if (std::isfinite(v)) return fmt::format("{:.1f}", v);
  if (!is_computed) return "-";
  if (std::isnan(v)) return "nan";
  return v > 0 ? "inf" : "-inf";
}

// Right-aligns `text` in `width` terminal columns (UTF-8 aware, unlike byte counts).
std::string right(const std::string& text, size_t width) {
  const size_t w = data::display_width(text);
  return std::string(width > w ? width - w : 0, ' ') + text;
}

// "8562739" -> "8,562,739"
std::string thousands(int64_t n) {
  std::string digits = std::to_string(n < 0 ? -n : n);
  std::string out;
  for (size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) out += ',';
    out += digits[i];
  }
  return n < 0 ? "-" + out : out;
}

// Keys in the order written, as report.h documents them.
using Json = nlohmann::ordered_json;

// Not computed (NaN) is null: JSON has no NaN.
Json number_or_null(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }

// `out` with the four protocols added.
Json with_errors(Json out, const Errors& e, bool trajectory) {
  out["mpjpe"] = number_or_null(e.mpjpe_mm);
  out["p_mpjpe"] = number_or_null(e.p_mpjpe_mm);
  out["n_mpjpe"] = number_or_null(e.n_mpjpe_mm);
  out["mpjve"] = number_or_null(e.mpjve_mm);
  if (trajectory) {
    out["root"] = number_or_null(e.root_mm);
    out["abs_mpjpe"] = number_or_null(e.absolute_mm);
  }
  return out;
}

// Names come from data files: strings pass through data::valid_utf8 first (bytes that are
// not UTF-8 become U+FFFD), and the handler repeats that for any that did not.
std::string dump(const Json& j, int indent) {
  return j.dump(indent, ' ', /*ensure_ascii=*/false, Json::error_handler_t::replace);
}

}  // namespace

Errors means(const GroupSums& g, bool full_metrics) {
  Errors e;
  const double frames = static_cast<double>(g.frames);
  e.mpjpe_mm = g.frames > 0 ? g.mpjpe_mm / frames : kNaN;
  e.p_mpjpe_mm = full_metrics && g.frames > 0 ? g.p_mpjpe_mm / frames : kNaN;
  e.n_mpjpe_mm = full_metrics && g.frames > 0 ? g.n_mpjpe_mm / frames : kNaN;
  e.mpjve_mm = full_metrics && g.velocity_frames > 0
                   ? g.mpjve_mm / static_cast<double>(g.velocity_frames)
                   : kNaN;
  const double roots = static_cast<double>(g.root_frames);
  e.root_mm = g.root_frames > 0 ? g.root_mm / roots : kNaN;
  e.absolute_mm = g.root_frames > 0 ? g.absolute_mm / roots : kNaN;
  return e;
}

std::vector<std::string> EvalReport::group_order() const {
  std::vector<std::string> order;
  const auto h36m = data::h36m_action_types();
  for (const auto& name : h36m)
    if (groups.count(name)) order.push_back(name);
  for (const auto& [name, sums] : groups)
    if (std::find(h36m.begin(), h36m.end(), name) == h36m.end()) order.push_back(name);
  return order;
}

Errors EvalReport::group_errors(const std::string& group) const {
  const auto it = groups.find(group);
  if (it == groups.end()) throw Error("evaluation report: no action group '" + group + "'");
  return means(it->second, full_metrics);
}

Errors EvalReport::average() const {
  if (groups.empty()) return means(GroupSums{}, full_metrics);
  Errors sum;
  for (const auto& [name, sums] : groups) {
    const Errors e = means(sums, full_metrics);
    sum.mpjpe_mm += e.mpjpe_mm;
    sum.p_mpjpe_mm += e.p_mpjpe_mm;
    sum.n_mpjpe_mm += e.n_mpjpe_mm;
    sum.mpjve_mm += e.mpjve_mm;  // NaN if any group has no velocities: no silent bias
    sum.root_mm += e.root_mm;
    sum.absolute_mm += e.absolute_mm;
  }
  const double n = static_cast<double>(groups.size());
  return {sum.mpjpe_mm / n, sum.p_mpjpe_mm / n, sum.n_mpjpe_mm / n, sum.mpjve_mm / n, sum.root_mm / n,
          sum.absolute_mm / n};
}

Errors EvalReport::frame_weighted() const {
  GroupSums all;
  for (const auto& [name, g] : groups) all += g;
  return means(all, full_metrics);
}

int64_t EvalReport::total_frames() const {
  int64_t n = 0;
  for (const auto& [name, g] : groups) n += g.frames;
  return n;
}

std::string model_name(const std::string& family, int64_t receptive_field) {
  return fmt::format("{}-{}f", family, receptive_field);
}

std::string format_table(const EvalReport& report) {
  const auto types = data::h36m_action_types();
  const auto shorts = data::h36m_action_short_names();
  LIFTKIT_ASSERT(types.size() == shorts.size(), "h36m action names and short names differ");

  const auto order = report.group_order();
  std::vector<std::string> headers;
  std::vector<Errors> columns;
  for (const auto& group : order) {
    const auto it = std::find(types.begin(), types.end(), group);
    headers.push_back(it == types.end() ? group : shorts[static_cast<size_t>(it - types.begin())]);
    columns.push_back(report.group_errors(group));
  }
  headers.push_back("Avg");
  columns.push_back(report.average());

  std::string out = fmt::format(
      "{}: {} parameters, receptive field {} frames, test-time flip {}, {} frames in {} "
      "action groups; errors in mm\n",
      report.model_name, thousands(report.parameters), report.receptive_field,
      report.tta ? "on" : "off", thousands(report.total_frames()), order.size());

  const int kLabelWidth = report.trajectory ? 10 : 8;  // "Abs-MPJPE" or "P-MPJPE", + 1
  std::vector<size_t> widths;
  out += fmt::format("{:<{}}", "", kLabelWidth);
  for (const auto& h : headers) {
    widths.push_back(std::max<size_t>(6, data::display_width(h)));
    out += " " + right(h, widths.back());
  }
  out += "\n";

  for (const auto& row : protocols(report.full_metrics, report.trajectory)) {
    out += fmt::format("{:<{}}", row.label, kLabelWidth);
    for (size_t i = 0; i < columns.size(); ++i) {
      const bool is_avg = i + 1 == columns.size();
      const bool known = is_avg ? average_computed(report, row.field)
                                : computed(report.groups.at(order[i]), report.full_metrics,
                                           row.field);
      out += " " + right(cell(columns[i].*row.field, known), widths[i]);
    }
    out += "\n";
  }
  return out;
}

std::vector<std::string> non_finite_metrics(const EvalReport& report) {
  std::vector<std::string> out;
  for (const auto& row : protocols(report.full_metrics, report.trajectory)) {
    for (const auto& group : report.group_order()) {
      const double v = report.group_errors(group).*row.field;
      if (!std::isfinite(v) && computed(report.groups.at(group), report.full_metrics, row.field))
        out.push_back(fmt::format("{} of action group '{}' is {}", row.label,
                                  data::escaped(group), cell(v, true)));
    }
  }
  return out;
}

std::string json_string(const std::string& text) {
  return dump(Json(data::valid_utf8(text)), -1);
}

std::string to_json(const EvalReport& report) {
  Json actions = Json::object();
  for (const auto& group : report.group_order()) {
    actions[data::valid_utf8(group)] = with_errors(Json{{"frames", report.groups.at(group).frames}},
                                 report.group_errors(group), report.trajectory);
  }
  Json j;
  j["model"] = data::valid_utf8(report.model_name);
  j["parameters"] = report.parameters;
  j["receptive_field"] = report.receptive_field;
  j["tta"] = report.tta;
  j["actions"] = std::move(actions);
  j["average"] = with_errors(Json::object(), report.average(), report.trajectory);
  Json sequences = Json::array();
  for (const auto& s : report.sequences) {
    Json entry{{"subject", data::valid_utf8(s.subject)},
               {"action", data::valid_utf8(s.action)},
               {"camera", data::valid_utf8(s.camera)},
               {"frames", s.sums.frames}};
    sequences.push_back(with_errors(std::move(entry), means(s.sums, report.full_metrics), report.trajectory));
  }
  j["sequences"] = std::move(sequences);
  return dump(j, 2) + "\n";
}

void write_json(const EvalReport& report, const std::string& path) {
  core::write_text_atomically(path, to_json(report));
}

}  // namespace liftkit::eval
