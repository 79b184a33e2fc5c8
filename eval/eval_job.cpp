// `liftkit eval`'s work (see eval_job.h).
#include "eval/eval_job.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <functional>
#include <string>
#include <vector>

#include "core/error.h"
#include "data/dataset.h"
#include "data/predictions.h"
#include "eval/report.h"
#include "models/model.h"
#include "models/precision.h"

namespace liftkit::eval {

void run_eval_job(const EvalJob& job, std::ostream& out, std::ostream& err) {
  const auto dataset = data::read_dataset(job.data);
  const EvalOptions& options = job.options;
  if (const std::string w = models::bf16_warning(options.precision, models::parse_device(options.device)); !w.empty())
    err << w << "\n";
  const bool save = !options.save_predictions.empty();
  std::vector<data::PredictionRecord> records;
  const auto report = evaluate_checkpoint(job.checkpoint, dataset, options, job.data, save ? &records : nullptr);
  out << format_table(report) << std::flush;
  const auto non_finite = non_finite_metrics(report);
  if (!non_finite.empty()) {
    for (const auto& line : non_finite) err << "warning: " << line << "\n";
    throw Error(job.checkpoint + ": evaluation gave " + std::to_string(non_finite.size()) +
                " non-finite metric(s): the model's predictions hold NaN or infinity" +
                (save || !job.json.empty() ? "; nothing written" : ""));
  }
  std::vector<std::string> failed;
  auto write = [&](const std::string& path, const std::function<void()>& writer) {
    try {
      writer();
      err << "wrote " << path << "\n";
    } catch (const Error& e) {
      err << "error: " << e.what() << "\n";
      failed.push_back(path);
    }
  };
  if (save)
    write(options.save_predictions,
          [&] { data::write_predictions(options.save_predictions, dataset.skeleton, dataset.fps, records); });
  if (!job.json.empty()) write(job.json, [&] { write_json(report, job.json); });
  if (!failed.empty())
    throw Error(fmt::format("could not write {} (the errors above); the other results were written",
                            fmt::join(failed, " or ")));
}

}  // namespace liftkit::eval
