// Run-directory text: metrics.csv rows, the epoch summary line, durations, and how config
// names resolve to the shipped files.
#include <gtest/gtest.h>

#include "core/error.h"
#include "train/model_table.h"
#include "train/progress.h"
#include "train/run_files.h"

namespace liftkit::train {
namespace {

TEST(RunFiles, MetricsCsvHasTheDocumentedColumns) {
  const std::vector<EpochMetrics> rows{{1, 85.25, 91.5, 1e-3, 0.1, 12.3456, 1350.04},
                                       {2, 60.0, 70.125, 9.5e-4, 0.0925, 11.0, 1400.0}};
  EXPECT_EQ(metrics_csv(rows),
            "epoch,train_mpjpe_mm,val_mpjpe_mm,lr,bn_momentum,seconds,samples_per_s\n"
            "1,85.2500,91.5000,0.001,0.1,12.346,1350.0\n"
            "2,60.0000,70.1250,0.00095,0.0925,11.000,1400.0\n");
  EXPECT_EQ(metrics_csv({}), "epoch,train_mpjpe_mm,val_mpjpe_mm,lr,bn_momentum,seconds,samples_per_s\n");
}

TEST(RunFiles, EpochSummaryNamesEveryNumberWithItsUnit) {
  const std::string line = epoch_summary({3, 41.2, 48.91, 9.5e-4, 0.0858, 12.4, 1352.0}, 60);
  EXPECT_EQ(line, "epoch  3/60  train   41.20 mm  val   48.91 mm  lr 9.50e-04  bn 0.0858    12.4 s    1352 samples/s");
}

TEST(RunFiles, DurationsReadLikeClocks) {
  EXPECT_EQ(format_duration(9.4), "0:09");
  EXPECT_EQ(format_duration(247), "4:07");
  EXPECT_EQ(format_duration(3903), "1:05:03");
  EXPECT_EQ(format_duration(-1), "?");
  EXPECT_EQ(format_duration(NAN), "?");
}

TEST(RunFiles, BareConfigNamesResolveToShippedFiles) {
  const std::string dir = std::string(LIFTKIT_SOURCE_DIR) + "/configs";
  EXPECT_EQ(resolve_config_path("smoke", dir), dir + "/smoke.toml");
  EXPECT_EQ(resolve_config_path("smoke.toml", dir), dir + "/smoke.toml");
  EXPECT_EQ(resolve_config_path(dir + "/videopose3d_27f.toml", ""), dir + "/videopose3d_27f.toml");
  try {
    resolve_config_path("videopose3d_28f", dir);
    FAIL() << "expected an error";
  } catch (const UsageError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("videopose3d_28f: no such config file; shipped configs: "), std::string::npos) << msg;
    for (const char* name : {"gcn_attention_27f,", "graph_attention_27f,", "smoke,", "videopose3d_27f,"})
      EXPECT_NE(msg.find(name), std::string::npos) << name << " in " << msg;
  }
}

}  // namespace
}  // namespace liftkit::train
