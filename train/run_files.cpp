// metrics.csv, loss.svg, summary lines and checkpoint names (see run_files.h).
#include "train/run_files.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/error.h"
#include "core/atomic_file.h"
#include "train/plot_svg.h"

namespace liftkit::train {

namespace {

bool any_trajectory(const std::vector<EpochMetrics>& history) {
  return std::any_of(history.begin(), history.end(), [](const EpochMetrics& m) { return m.has_trajectory(); });
}

// A CSV field: "" for NaN (a term the epoch did not have).
std::string field(const char* format, double v) {
  if (std::isnan(v)) return "";
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

}  // namespace

std::string metrics_csv(const std::vector<EpochMetrics>& history) {
  const bool trajectory = any_trajectory(history);
  std::string out = "epoch,train_mpjpe_mm,val_mpjpe_mm,lr,bn_momentum,seconds,samples_per_s";
  out += trajectory ? ",train_trajectory,val_trajectory_mm,train_projection_2d,train_bone_m\n" : "\n";
  char row[256];
  for (const auto& m : history) {
    std::snprintf(row, sizeof row, "%lld,%.4f,%.4f,%.6g,%.6g,%.3f,%.1f",
                  static_cast<long long>(m.epoch), m.train_mpjpe_mm, m.val_mpjpe_mm, m.lr,
                  m.bn_momentum, m.seconds, m.samples_per_s);
    out += row;
    if (trajectory)
      out += "," + field("%.6f", m.train_trajectory) + "," + field("%.4f", m.val_trajectory_mm) + "," +
             field("%.6f", m.train_projection) + "," + field("%.6f", m.train_bone_m);
    out += "\n";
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
  std::vector<PlotSeries> extra;
  if (any_trajectory(history)) {
    PlotSeries root{"validation root error (mm)", {}, "", false, {}, {}};
    PlotSeries projection{"train 2D reprojection (x1000)", {}, "", true, {}, {}};
    for (const auto& m : history) {
      root.y.push_back(m.val_trajectory_mm);
      projection.y.push_back(1000.0 * m.train_projection);
    }
    extra.push_back(root);
    extra.push_back(projection);
  }
  core::write_text_atomically(run_dir + "/loss.svg", loss_curve_svg(train_mm, val_mm, extra));
}

std::string epoch_summary(const EpochMetrics& m, int64_t epochs) {
  const int width = static_cast<int>(std::to_string(epochs).size());
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "epoch %*lld/%lld  train %7.2f mm  val %7.2f mm  lr %.2e  bn %.4f  %6.1f s  %6.0f samples/s",
                width, static_cast<long long>(m.epoch), static_cast<long long>(epochs),
                m.train_mpjpe_mm, m.val_mpjpe_mm, m.lr, m.bn_momentum, m.seconds, m.samples_per_s);
  std::string line = buf;
  if (!std::isnan(m.val_trajectory_mm)) line += "  root " + field("%.2f", m.val_trajectory_mm) + " mm";
  if (!std::isnan(m.train_projection)) line += "  2d " + field("%.5f", m.train_projection);
  if (!std::isnan(m.train_bone_m)) line += "  bones " + field("%.2f", 1000.0 * m.train_bone_m) + " mm";
  return line;
}

std::string epoch_checkpoint_name(int64_t epoch) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "epoch_%03lld.pt", static_cast<long long>(epoch));
  return buf;
}

}  // namespace liftkit::train
