// report.html (see report.h): the template with the experiment's data in its JSON block.
#include "experiments/report.h"

#include <nlohmann/json.hpp>

#include <algorithm>

#include "core/error.h"
#include "data/h36m.h"
#include "experiments/report_template.h"  // generated from experiments/report/report.html: kReportTemplate

namespace liftkit::experiments {

std::string report_html(const ExperimentResults& results, const std::string& results_json_text) {
  using Json = nlohmann::ordered_json;
  // The groups any run has: Human3.6M's 15 in the published order, then any others by name.
  const auto types = data::h36m_action_types();
  const auto shorts = data::h36m_action_short_names();
  std::vector<std::string> present, others;
  for (const auto& run : results.runs)
    for (const auto& g : run.groups)
      if (std::find(present.begin(), present.end(), g.group) == present.end()) present.push_back(g.group);
  Json groups = Json::array();
  for (size_t i = 0; i < types.size(); ++i)
    if (std::find(present.begin(), present.end(), types[i]) != present.end()) groups.push_back(Json::array({types[i], shorts[i]}));
  for (const auto& g : present)
    if (std::find(types.begin(), types.end(), g) == types.end()) others.push_back(g);
  std::sort(others.begin(), others.end());
  for (const auto& g : others) groups.push_back(Json::array({g, g}));

  const Json page{{"results", Json::parse(results_json_text)}, {"groups", std::move(groups)}};
  const std::string text = page.dump(-1, ' ', /*ensure_ascii=*/false, Json::error_handler_t::replace);
  std::string escaped;  // '<' only ever occurs inside JSON strings, where \u003c means the same
  escaped.reserve(text.size());
  for (char c : text) escaped += c == '<' ? std::string("\\u003c") : std::string(1, c);

  const std::string tmpl = kReportTemplate;
  const std::string placeholder = "__LIFTKIT_REPORT_DATA__";
  const size_t at = tmpl.find(placeholder);
  LIFTKIT_ASSERT(at != std::string::npos && tmpl.find(placeholder, at + 1) == std::string::npos,
                 "the report template has one data placeholder");
  return tmpl.substr(0, at) + escaped + tmpl.substr(at + placeholder.size());
}

}  // namespace liftkit::experiments
