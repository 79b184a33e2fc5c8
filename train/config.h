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
  // Semi-supervised training (VideoPose3D's back-projection): these subjects' 2D is used
  // without their 3D; non-empty turns on the trajectory model (train.trajectory).
  std::vector<std::string> subjects_unlabeled;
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
  // A trajectory model ([trajectory]) beside the pose model: it regresses the root's
  // camera-frame position, trained with VideoPose3D's 1/depth-weighted MPJPE. Always on
  // with data.subjects_unlabeled (the projection needs the root).
  bool trajectory = false;
  // Semi-supervision: epochs of supervised losses only before the unlabelled terms join.
  int64_t warmup = 1;
  bool projection_loss = true;    // the unlabelled half's 2D reprojection error
  bool bone_length_loss = true;   // mean bone lengths, unlabelled against labelled predictions
  bool linear_projection = false; // project without the cameras' distortion
};

// The trajectory model: VideoPose3D's temporal network with one output joint (the root's
// camera-frame position, metres). Causal when the pose model is.
struct TrajectoryConfig {
  std::vector<int64_t> filter_widths;  // [] = the pose model's receptive field
  int64_t channels = 0;                // 0 = a quarter of the pose model's (at least 16)
  double dropout = 0.25;
};

struct RunConfig {
  std::string description;            // free text, shown by `liftkit models`
  models::ModelConfig model;          // num_joints_* are set from the data, not configured
  DataConfig data;
  TrainConfig train;
  TrajectoryConfig trajectory;
  // Whether the run trains a trajectory model: train.trajectory or unlabelled subjects.
  bool has_trajectory() const { return train.trajectory || !data.subjects_unlabeled.empty(); }
  bool semi_supervised() const { return !data.subjects_unlabeled.empty(); }
};

// ---- One field list per table --------------------------------------------------------
// Each table's fields are listed once, below: f(key, value&, comment, check) in the order
// config.toml shows them, as models/options.h lists each family's [model] fields. The
// reader, the writer, the resume comparison and the tests derive from these lists. check:
// "" when the value is valid on its own, else what is wrong ("must be >= 1, got 0"); checks
// across fields (subjects_test against subjects_train) run after the table is read.
// Field types: std::string, bool, int, int64_t, uint64_t, double, std::vector<std::string>.
namespace checks {
// No check of its own (the TOML type is checked by the reader).
template <class T>
std::string anything(const T&) {
  return "";
}
std::string subject_list(const std::vector<std::string>& v);           // >= 1, none empty, no repeats
std::string optional_subject_list(const std::vector<std::string>& v);  // the same, or empty
std::string synth_subjects(const std::vector<std::string>& v);         // optional, each a Human3.6M subject
std::string at_least_one(const int& v);  // the int64 fields: models::checks::positive
std::string unit_fraction(const double& v);           // in (0, 1]
std::string positive_float(const double& v);          // > 0
std::string non_negative_float(const double& v);      // >= 0
std::string non_negative_i64(const int64_t& v);       // >= 0 (0 = never)
std::string precision_name(const std::string& v);     // "fp32" or "bf16"
std::string at_least_zero(const int64_t& v);            // >= 0
std::string optional_odd_widths(const std::vector<int64_t>& v);  // [] or models::checks::odd_widths
}  // namespace checks

template <class Self, class F>
void visit_data_fields(Self& d, F&& f) {  // [data]
  f("path", d.path, "\"\" = synthesize from [synth]", &checks::anything<std::string>);
  f("subjects_train", d.subjects_train, "", &checks::subject_list);
  f("subjects_test", d.subjects_test, "", &checks::subject_list);
  f("actions", d.actions, "prefixes; [] = all", &checks::anything<std::vector<std::string>>);
  f("downsample", d.downsample, "", &checks::at_least_one);
  f("subset", d.subset, "", &checks::unit_fraction);
  f("subjects_unlabeled", d.subjects_unlabeled, "2D only: semi-supervised training; [] = none",
    &checks::optional_subject_list);
}

template <class Self, class F>
void visit_synth_fields(Self& s, F&& f) {  // [synth]: data::SynthOptions
  f("subjects", s.subjects, "[] = all 7", &checks::synth_subjects);
  f("frames", s.frames, "per action", &models::checks::positive);
  f("seed", s.seed, "", &checks::anything<uint64_t>);
  f("noise_px", s.noise_px, "", &checks::non_negative_float);
  f("fps", s.fps, "", &checks::positive_float);
}

template <class Self, class F>
void visit_train_fields(Self& t, F&& f) {  // [train]
  f("epochs", t.epochs, "", &models::checks::positive);
  f("batch_size", t.batch_size, "output frames per step", &models::checks::positive);
  f("lr", t.lr, "", &checks::positive_float);
  f("lr_decay", t.lr_decay, "per epoch", &checks::unit_fraction);
  f("amsgrad", t.amsgrad, "", &checks::anything<bool>);
  f("bn_momentum_start", t.bn_momentum_start, "", &checks::unit_fraction);
  f("bn_momentum_end", t.bn_momentum_end, "", &checks::unit_fraction);
  f("augment_flip", t.augment_flip, "", &checks::anything<bool>);
  f("seed", t.seed, "", &checks::anything<uint64_t>);
  f("checkpoint_every", t.checkpoint_every, "0 = never", &checks::non_negative_i64);
  f("sync_bn", t.sync_bn, "data-parallel runs: BatchNorm statistics over the global batch", &checks::anything<bool>);
  f("precision", t.precision, "fp32 or bf16 (matmuls and convolutions)", &checks::precision_name);
  f("trajectory", t.trajectory, "also train a trajectory model (root position, [trajectory])",
    &checks::anything<bool>);
  f("warmup", t.warmup, "semi-supervised: supervised-only epochs first", &checks::at_least_zero);
  f("projection_loss", t.projection_loss, "semi-supervised: 2D reprojection of the unlabelled half",
    &checks::anything<bool>);
  f("bone_length_loss", t.bone_length_loss, "semi-supervised: bone lengths, unlabelled against labelled",
    &checks::anything<bool>);
  f("linear_projection", t.linear_projection, "semi-supervised: project without lens distortion",
    &checks::anything<bool>);
}

template <class Self, class F>
void visit_trajectory_fields(Self& t, F&& f) {  // [trajectory]
  f("filter_widths", t.filter_widths, "[] = the pose model's receptive field", &checks::optional_odd_widths);
  f("channels", t.channels, "0 = a quarter of the pose model's channels (at least 16)", &checks::at_least_zero);
  f("dropout", t.dropout, "", &models::checks::probability);
}

// One key whose value differs between two configs: "data.downsample", "1", "2" (values as
// TOML writes them).
struct ConfigDifference {
  std::string key, before, after;
};

// Every key whose typed value differs between a and b, in config.toml's order:
// "description", then "model.family" (when the families differ, no other model key) or
// the differing "model.<field>", then "data.*", "synth.*", "train.*", "trajectory.*". The joint layout,
// which comes from the data, is not compared.
std::vector<ConfigDifference> config_differences(const RunConfig& a, const RunConfig& b);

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
