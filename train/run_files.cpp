// metrics.csv, loss.svg, summary lines and checkpoint names (see run_files.h).
#include "train/run_files.h"

#include <cstdio>
#include <sstream>

#include "core/error.h"
#include "core/atomic_file.h"
#include "train/plot_svg.h"

namespace liftkit::train {

std::string metrics_csv(const std::vector<EpochMetrics>& history) {
  std::string out = "epoch,train_mpjpe_mm,val_mpjpe_mm,lr,bn_momentum,seconds,samples_per_s\n";
  char row[256];
  for (const auto& m : history) {
    std::snprintf(row, sizeof row, "%lld,%.4f,%.4f,%.6g,%.6g,%.3f,%.1f\n",
                  static_cast<long long>(m.epoch), m.train_mpjpe_mm, m.val_mpjpe_mm, m.lr,
                  m.bn_momentum, m.seconds, m.samples_per_s);
    out += row;
  }
  return out;
}

void write_run_files(const std::string& run_dir, const std::vector<EpochMetrics>& history) {
  core::write_text_atomically(run_dir + "/metrics.csv", metrics_csv(history));
  if (history.empty()) return;
  std::vector<double> train_mm, val_mm;
  for (const auto& m : history) {
    train_mm.push_back(m.train_mpjpe_mm);
    val_mm.push_back(m.val_mpjpe_mm);
  }
  core::write_text_atomically(run_dir + "/loss.svg", loss_curve_svg(train_mm, val_mm));
}

std::string epoch_summary(const EpochMetrics& m, int64_t epochs) {
  const int width = static_cast<int>(std::to_string(epochs).size());
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "epoch %*lld/%lld  train %7.2f mm  val %7.2f mm  lr %.2e  bn %.4f  %6.1f s  %6.0f samples/s",
                width, static_cast<long long>(m.epoch), static_cast<long long>(epochs),
                m.train_mpjpe_mm, m.val_mpjpe_mm, m.lr, m.bn_momentum, m.seconds, m.samples_per_s);
  return buf;
}

std::string epoch_checkpoint_name(int64_t epoch) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "epoch_%03lld.pt", static_cast<long long>(epoch));
  return buf;
}

}  // namespace liftkit::train
