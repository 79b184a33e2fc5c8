// An experiment's report.html: one self-contained page (experiments/report/report.html, the
// experiment's results.json inside it, nothing fetched) with the sortable MPJPE and P-MPJPE
// tables, the comparison with the baseline (intervals as error bars), per-action bars for
// every row and the loss curves. Torch-free.
#pragma once

#include <string>

#include "experiments/results.h"

namespace liftkit::experiments {

// The page: the template with its data block holding {"results": `results_json_text` (what
// results_json(results) returned: not computed twice, its comparison is a bootstrap),
// "groups": [[group, short name], ...]} (the groups any run has, in the tables' order), every
// "<" written as \u003c so that nothing in a label can end the block.
std::string report_html(const ExperimentResults& results, const std::string& results_json_text);

}  // namespace liftkit::experiments
