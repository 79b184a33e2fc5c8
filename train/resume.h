// What a resumed run must agree on with the run it continues: the model, the data and the
// recipe (refused when they differ, unless allowed), and the run facts (warned about when
// they differ: the results are then not bit-identical to an uninterrupted run).
#pragma once

#include <ostream>
#include <string>

#include "models/options.h"
#include "train/checkpoint.h"
#include "train/config.h"

namespace liftkit::train {

// This process's facts for a run of `config` over `world` ranks: LibTorch's intra-op
// thread count and the data file's fingerprint (size and a hash of its first MiB, cheap
// and copy-proof; "synthetic" without a file).
RunFacts run_facts_now(const RunConfig& config, int world);

// The checkpoint at `last_path` must hold the config's model (`wanted`): same family,
// fields and joint layout (a checkpoint from before joint layouts were recorded matches
// any). Throws liftkit::Error naming both otherwise.
void check_same_model(const std::string& last_path, const models::ModelConfig& saved,
                      const models::ModelConfig& wanted);

// Checks a resume of `saved` (read from `last_path`) with `config`:
// - other data.*, synth.* (without a data file) or train.* values (train.epochs and
//   train.checkpoint_every aside) or another data fingerprint: UsageError naming each key
//   as "key old -> new", or with allow_changes a warning on `out`;
// - another process or thread count: a warning on `out`.
void check_resume(const std::string& last_path, const TrainingState& saved, const RunConfig& config,
                  const RunFacts& now, bool allow_changes, std::ostream& out);

}  // namespace liftkit::train
