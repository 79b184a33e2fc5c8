// Small measurement helpers shared by the `liftkit bench ...` commands: the median of
// repeated timings and this process's memory figures from /proc/self/status.
#pragma once

#include <string>
#include <vector>

namespace liftkit::core {

// Median of `values` (mean of the two middle ones for an even count); requires values.
double median(std::vector<double> values);

// A field of /proc/self/status in MiB, e.g. "VmHWM" (peak resident memory) or "VmRSS";
// 0 when unreadable (not Linux).
double proc_status_mib(const std::string& field);

// Resets VmHWM to the current RSS (Linux >= 4.0), so a later peak belongs to what ran in
// between; false when not permitted.
bool reset_peak_rss();

}  // namespace liftkit::core
