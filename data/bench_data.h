// Throughput of training-batch assembly (ChunkSampler::next), so that data loading can be
// shown never to be the training bottleneck. Backs `liftkit bench data`.
#pragma once

#include <cstdint>
#include <ostream>
#include <vector>

#include "data/dataset.h"

namespace liftkit::data {

struct BenchDataOptions {
  int64_t batch_size = 1024;                     // chunks per batch, as in training
  int64_t batches = 50;                          // timed batches per repeat
  int repeats = 5;                               // the median repeat is reported
  std::vector<int64_t> receptive_fields{27, 243};  // odd, >= 1; pad = (R - 1) / 2
  uint64_t seed = 1;                             // sampler shuffle seed
};

// Prepares every subject of `dataset` (3D required), then for each receptive field R
// samples 1-frame chunks with flips and shuffling, as training does, and writes to `out`:
// the dataset's frame count, the prepared SequenceSet's memory, and per R the median
// samples/s and MB/s of batch data (inputs + targets) over `repeats` timed runs of
// `batches` batches each, after one untimed warm-up run. Throws liftkit::Error for bad
// options or a dataset without 3D.
void bench_data(const Dataset& dataset, const BenchDataOptions& options, std::ostream& out);

}  // namespace liftkit::data
