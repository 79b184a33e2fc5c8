// Medians and /proc/self/status figures for the benchmarks (see bench_stats.h).
#include "core/bench_stats.h"

#include <algorithm>
#include <fstream>

#include "core/error.h"

namespace liftkit::core {

double median(std::vector<double> values) {
  LIFTKIT_ASSERT(!values.empty(), "median of nothing");
  std::sort(values.begin(), values.end());
  const size_t n = values.size();
  return n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

double proc_status_mib(const std::string& field) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    // "VmHWM:\t  123456 kB"
    if (line.rfind(field + ":", 0) == 0) return std::stod(line.substr(field.size() + 1)) / 1024.0;
  }
  return 0.0;
}

bool reset_peak_rss() {
  std::ofstream out("/proc/self/clear_refs");
  out << "5";
  out.flush();
  return static_cast<bool>(out);
}

}  // namespace liftkit::core
