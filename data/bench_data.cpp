// Times ChunkSampler::next() the way training calls it: 1-frame chunks, flips, shuffling.
#include "data/bench_data.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>

#include "core/bench_stats.h"
#include "core/error.h"
#include "data/sampler.h"

namespace liftkit::data {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Heap bytes held by the prepared set (packed arrays, sequence records and their names).
size_t memory_bytes(const SequenceSet& set) {
  size_t bytes = sizeof(float) * (set.inputs_2d.capacity() + set.targets_3d.capacity() +
                                  set.root_3d.capacity());
  bytes += sizeof(Sequence) * set.sequences.capacity();
  for (const auto& s : set.sequences)
    bytes += s.subject.capacity() + s.action.capacity() + s.camera.capacity();
  return bytes;
}

struct Run {
  double seconds = 0;  // inside next() only: start_epoch() is reported on its own
  int64_t samples = 0;
  int64_t bytes = 0;
};

// `batches` calls of next(), starting a new epoch whenever one ends.
Run run_batches(ChunkSampler& sampler, Batch& batch, int64_t batches) {
  Run run;
  for (int64_t i = 0; i < batches; ++i) {
    auto start = Clock::now();
    bool ok = sampler.next(batch);
    if (!ok) {
      sampler.start_epoch();
      start = Clock::now();
      ok = sampler.next(batch);
    }
    run.seconds += seconds_since(start);
    LIFTKIT_ASSERT(ok, "empty epoch");
    run.samples += batch.size;
    run.bytes += static_cast<int64_t>(sizeof(float) * (batch.inputs.size() + batch.targets.size()));
  }
  return run;
}

}  // namespace

void bench_data(const Dataset& dataset, const BenchDataOptions& options, std::ostream& out) {
  if (options.batch_size < 1 || options.batches < 1 || options.repeats < 1)
    throw UsageError(fmt::format("bench data: batch size, batches and repeats must be >= 1; got {}, {}, {}",
                                 options.batch_size, options.batches, options.repeats));
  if (options.receptive_fields.empty()) throw UsageError("bench data: no receptive fields given");
  for (int64_t r : options.receptive_fields)
    if (r < 1 || r % 2 == 0)
      throw UsageError(fmt::format("bench data: receptive field must be odd and >= 1, got {}", r));

  int64_t actions = 0, frames_2d = 0;
  SplitOptions split;
  split.require_3d = true;
  for (const auto& [name, subject] : dataset.subjects) {
    split.subjects.push_back(name);
    for (const auto& entry : subject.actions) {
      ++actions;
      frames_2d += entry.second.num_frames() * static_cast<int64_t>(entry.second.cameras.size());
    }
  }
  out << fmt::format("dataset: {} subjects, {} actions, {} frames over all cameras, {} joints\n",
                     dataset.subjects.size(), actions, frames_2d, dataset.skeleton.num_joints());

  const auto prepare_start = Clock::now();
  const SequenceSet set = prepare_sequences(dataset, split, "bench data");
  const double prepare_s = seconds_since(prepare_start);
  out << fmt::format("prepared: {} sequences, {} frames, {:.1f} MB in memory, {:.2f} s to prepare\n",
                     set.sequences.size(), set.total_frames(), memory_bytes(set) / 1e6, prepare_s);

  for (int64_t receptive_field : options.receptive_fields) {
    ChunkOptions chunk;
    chunk.batch_size = options.batch_size;
    chunk.chunk_length = 1;
    chunk.pad = (receptive_field - 1) / 2;
    chunk.augment_flip = true;
    chunk.shuffle = true;
    chunk.seed = options.seed;
    ChunkSampler sampler(set, chunk);
    Batch batch;

    const auto epoch_start = Clock::now();
    sampler.start_epoch();
    const double epoch_ms = 1e3 * seconds_since(epoch_start);

    run_batches(sampler, batch, options.batches);  // warm-up: caches, page faults, buffers
    std::vector<double> samples_per_s, mb_per_s;
    for (int i = 0; i < options.repeats; ++i) {
      const Run run = run_batches(sampler, batch, options.batches);
      samples_per_s.push_back(run.samples / run.seconds);
      mb_per_s.push_back(run.bytes / run.seconds / 1e6);
    }
    out << fmt::format(
        "R={:<4d} batch {}: {:.0f} samples/s (median of {}; min {:.0f}, max {:.0f}), {:.0f} MB/s; "
        "{} chunks per epoch, start_epoch {:.1f} ms\n",
        receptive_field, options.batch_size, core::median(samples_per_s), options.repeats,
        *std::min_element(samples_per_s.begin(), samples_per_s.end()),
        *std::max_element(samples_per_s.begin(), samples_per_s.end()), core::median(mb_per_s),
        sampler.num_chunks(), epoch_ms);
  }
}

}  // namespace liftkit::data
