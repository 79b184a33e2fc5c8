// Typed run configuration: what a TOML file in configs/ means, validated once. Defaults
// are VideoPose3D's published recipe (Pavllo et al., CVPR 2019).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "data/synth.h"
#include "models/options.h"
#include "train/toml.h"

namespace liftkit::train {

struct DataConfig {
  std::string path;                 // liftkit-pose HDF5 file; "" = synthesize from `synth`
  data::SynthOptions synth;         // used only when there is no data file
  std::vector<std::string> subjects_train{"S1", "S5", "S6", "S7", "S8"};
  std::vector<std::string> subjects_test{"S9", "S11"};
  std::vector<std::string> actions;  // action-name prefixes; empty = every action
  int downsample = 1;                // keep every k-th frame
  double subset = 1.0;               // fraction of each training sequence, in (0, 1]
};

struct TrainConfig {
  int64_t epochs = 60;
  int64_t batch_size = 1024;          // output frames (1-frame chunks) per step
  double lr = 1e-3;                   // Adam learning rate of the first epoch
  double lr_decay = 0.95;             // lr multiplier after every epoch
  bool amsgrad = true;
  double bn_momentum_start = 0.1;     // BatchNorm momentum of the first epoch
  double bn_momentum_end = 0.001;     // reached at epoch == epochs (exponential decay)
  bool augment_flip = true;           // every chunk also appears mirrored
  uint64_t seed = 1234;               // weights init, shuffling, dropout
  int64_t checkpoint_every = 0;       // keep epoch_NNN.pt every N epochs; 0 = never
  // Data-parallel runs (--nproc N): false keeps BatchNorm statistics per rank (each over
  // its batch_size / N chunks); true all-reduces them so every rank normalises with the
  // statistics of the whole global batch, as one process would.
  bool sync_bn = false;
  // "fp32", or "bf16": matmuls and convolutions in bfloat16 (oneDNN), with fp32 master
  // weights, fp32 BatchNorm statistics and an fp32 loss.
  std::string precision = "fp32";
};

struct RunConfig {
  std::string description;            // free text, shown by `liftkit models`
  models::ModelConfig model;          // num_joints_* are set from the data, not configured
  DataConfig data;
  TrainConfig train;
};

// Maps a parsed document onto RunConfig, starting from the defaults above. Unknown tables
// or keys, wrong types and out-of-range values throw liftkit::Error naming the file and
// line (or the --set option) and, for unknown keys, listing the valid ones.
RunConfig config_from_toml(const TomlDocument& document);

// Reads `path`, applies `overrides` ("table.key=value"), converts and validates.
RunConfig load_config(const std::string& path, const std::vector<std::string>& overrides);

// The complete resolved config as TOML (every key, defaults included), readable by
// config_from_toml to an identical RunConfig.
std::string config_to_toml(const RunConfig& config);

}  // namespace liftkit::train
