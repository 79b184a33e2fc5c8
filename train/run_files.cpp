// metrics.csv, loss.svg, summary lines and checkpoint copies (see run_files.h).
#include "train/run_files.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include "core/error.h"
#include "core/atomic_file.h"
#include "core/fault_injection.h"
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

void publish_copy(const std::string& src, const std::string& dst) {
  const std::string temp = core::temp_path_beside(dst);
  ::unlink(temp.c_str());
  core::fault_point(core::FaultOp::Link);
  if (::link(src.c_str(), temp.c_str()) == 0) {
    core::fault_point(core::FaultOp::Rename);
    if (::rename(temp.c_str(), dst.c_str()) == 0) return;
    const std::string why = std::strerror(errno);
    ::unlink(temp.c_str());
    throw Error(dst + ": cannot rename " + temp + " over it: " + why);
  }
  // No hard links here (e.g. some network file systems): copy the bytes.
  std::ifstream in(src, std::ios::binary);
  if (!in) throw Error(src + ": cannot open to copy to " + dst);
  core::AtomicFile file(dst);
  char buffer[1 << 16];
  while (in) {
    in.read(buffer, sizeof buffer);
    if (in.gcount() > 0) file.write(buffer, static_cast<size_t>(in.gcount()));
  }
  if (in.bad()) throw Error(src + ": read error while copying to " + dst);
  file.commit();
}

std::string epoch_checkpoint_name(int64_t epoch) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "epoch_%03lld.pt", static_cast<long long>(epoch));
  return buf;
}

}  // namespace liftkit::train
