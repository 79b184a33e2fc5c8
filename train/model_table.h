// `liftkit models`: the shipped configs with what they derive to (family, receptive field,
// parameters, FLOPs), and where the configs directory is.
#pragma once

#include <ostream>
#include <string>

namespace liftkit::train {

// The shipped configs/ directory: next to the binary's build tree (../configs, ../../configs
// from the executable), else the source tree the binary was built from. Throws
// liftkit::Error when none exists.
std::string find_configs_dir();

// `name` when it is an existing file; else configs_dir/name(.toml) for a bare name such as
// "videopose3d_27f". Throws liftkit::UsageError listing the shipped names when neither exists.
std::string resolve_config_path(const std::string& name, const std::string& configs_dir);

// One row per *.toml in configs_dir (sorted): name, family, receptive field, causal,
// channels, parameters (counted on a CPU instance for 17 joints), forward GFLOP per frame
// for the Training and Dense variants, description.
void list_models(const std::string& configs_dir, std::ostream& out);

}  // namespace liftkit::train
