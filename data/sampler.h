// Training and evaluation batches with VideoPose3D semantics, drawn from sequences that
// are prepared once (inputs normalised, targets in camera frame) and never copied per epoch.
#pragma once

#include <array>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "data/dataset.h"

namespace liftkit::data {

// Which part of a dataset to use.
struct SplitOptions {
  std::vector<std::string> subjects;         // e.g. {"S1","S5","S6","S7","S8"}; must exist
  std::vector<std::string> action_prefixes;  // empty: every action; else names starting with one
  std::vector<std::string> action_names;     // empty: no further filter; else exact names only
  int downsample = 1;                        // keep every k-th frame (k >= 1)
  double subset = 1.0;                       // fraction in (0,1] of each sequence, contiguous
  uint64_t seed = 1234;                      // chooses where a subset starts
  bool require_3d = true;                    // error when an action has no positions_3d
  bool read_3d = true;                       // false: 2D only (targets_3d and root_3d stay empty)
};

// One camera of one action.
struct Sequence {
  std::string subject, action, camera;
  int64_t offset = 0;  // first frame in SequenceSet's packed arrays
  int64_t frames = 0;  // T
  // The camera's intrinsics in normalised screen units (data::normalized_intrinsics):
  // [fx, fy, cx, cy, k1, k2, k3, p1, p2], for projecting predictions back to the 2D input.
  std::array<float, 9> intrinsics{};
};

// Every selected camera of every selected action, packed frame after frame.
struct SequenceSet {
  int num_joints = 0;
  std::vector<int> joints_left, joints_right;  // swapped by horizontal flips
  std::vector<Sequence> sequences;
  std::vector<float> inputs_2d;   // [sum T, J, 2] normalised screen coordinates
  std::vector<float> targets_3d;  // [sum T, J, 3] camera frame, root-relative, root = 0, metres
                                  // (empty when the data has no 3D)
  std::vector<float> root_3d;     // [sum T, 3] camera-frame root position, metres (or empty)
  int64_t total_frames() const;
  bool has_3d() const { return !targets_3d.empty(); }
};

// Throws liftkit::Error (naming `source` and the available subjects) unless every name is a
// subject of `dataset`, each listed once.
void check_split_subjects(const Dataset& dataset, const std::vector<std::string>& subjects,
                          const std::string& source);

// True when `prefixes` is empty or `action` starts with one of them ("Walk" selects
// "Walking 1", "WalkDog 2", "WalkTogether 1").
bool matches_action_prefix(const std::string& action, const std::vector<std::string>& prefixes);

// The largest magnitude a value of the data may have: normalised 2D is about [-1, 1], 3D is
// metres (root-relative, or a root within a few km of the camera). Larger values are a unit
// or export bug.
inline constexpr float kMaxAbsValue = 1e4f;

// Throws liftkit::Error naming `source`, the sequence, frame and joint of the first value of
// `set` that is not finite or exceeds +-kMaxAbsValue; `role` says which split ("training",
// "validation", "test"). Every consumer checks before LibTorch sees the values (which would
// otherwise fail deep inside, e.g. an SVD, or turn the loss inf).
void check_sequence_values(const SequenceSet& set, const std::string& source, const char* role);

// `source` names the file in error messages (unknown subject, missing 3D, ...).
SequenceSet prepare_sequences(const Dataset& dataset, const SplitOptions& split,
                              const std::string& source);

// Mirror poses in place: negate x and swap left/right joints.
// poses: [n_poses, J, dims] with dims 2 (normalised 2D) or 3 (camera frame 3D).
void flip_horizontal(float* poses, int64_t n_poses, int num_joints, int dims,
                     const std::vector<int>& left, const std::vector<int>& right);

struct ChunkOptions {
  int64_t batch_size = 1024;   // chunks per batch
  int64_t chunk_length = 1;    // output frames per chunk
  int64_t pad = 0;             // input frames added each side: (receptive_field - 1) / 2
  int64_t causal_shift = 0;    // = pad for causal models, else 0
  bool augment_flip = true;    // every chunk appears once as is and once mirrored
  bool shuffle = true;
  uint64_t seed = 1234;
};

struct Batch {
  int64_t size = 0;            // chunks in this batch (the last one may be short)
  int64_t global_size = 0;     // chunks of the whole step over every rank (= size unsharded)
  int64_t input_frames = 0;    // chunk_length + 2 * pad
  int64_t output_frames = 0;   // chunk_length
  int num_joints = 0;
  std::vector<float> inputs;   // [size, input_frames, J, 2], edge-replicated at sequence ends
  std::vector<float> targets;  // [size, output_frames, J, 3] (empty without 3D)
  std::vector<float> roots;    // [size, output_frames, 3] camera-frame root, metres (empty without root_3d)
  // [size, 9] each chunk's camera intrinsics (Sequence::intrinsics); a mirrored chunk's
  // camera is mirrored too (cx and p1 negated), so projecting its mirrored 3D gives its
  // mirrored 2D.
  std::vector<float> cameras;
};

// Input window of a chunk covering output frames [s, s + L): frames
// [s - pad - causal_shift, s + L + pad - causal_shift), clamped to the sequence (edge replication).
class ChunkSampler {
 public:
  ChunkSampler(const SequenceSet& set, const ChunkOptions& options);  // keeps a reference to set

  int64_t num_chunks() const;   // flipped copies included
  int64_t num_batches() const;
  void start_epoch();           // reshuffles (when shuffle) and rewinds
  bool next(Batch& batch);      // false at the end of the epoch; reuses batch's buffers
  bool skip();                  // as next() without filling a batch (replaying to a step)

  // Data-parallel training: every rank draws the same shuffled batches (same seed), and
  // next() fills only this rank's contiguous share of each, chunks
  // [B rank / world, B (rank + 1) / world) of a batch of B. Default: rank 0 of 1.
  void set_shard(int rank, int world);

  // The RNG state as text, to save in checkpoints and restore on resume.
  std::string rng_state() const;
  void set_rng_state(const std::string& state);

 private:
  struct Chunk {
    int32_t sequence;
    int32_t start;  // first output frame
    bool flip;
  };
  const SequenceSet& set_;
  ChunkOptions options_;
  std::vector<Chunk> chunks_;
  std::vector<int64_t> order_;
  int64_t cursor_ = 0;
  int rank_ = 0, world_ = 1;
  std::mt19937_64 rng_;
};

// An endless stream of batches (semi-supervision's unlabelled half, as VideoPose3D's
// endless generator): a new shuffled pass starts whenever one ends. Its state is the
// sampler's RNG before the current pass was shuffled and the batches drawn from it, so a
// checkpoint restores the stream exactly.
class EndlessChunkStream {
 public:
  EndlessChunkStream(const SequenceSet& set, const ChunkOptions& options);
  void set_shard(int rank, int world) { sampler_.set_shard(rank, world); }
  int64_t num_chunks() const { return sampler_.num_chunks(); }
  void next(Batch& batch);  // never ends (the set must have chunks)
  void skip();              // as next() without filling a batch
  std::string state() const;
  // Throws liftkit::Error for text that state() did not write.
  void set_state(const std::string& state);

 private:
  void start_pass();
  ChunkSampler sampler_;
  std::string pass_rng_;   // the RNG state the current pass was shuffled from
  int64_t drawn_ = 0;      // batches drawn from the current pass
  bool started_ = false;
};

// Whole sequences for evaluation, one camera of one action at a time.
struct EvalSequence {
  const Sequence* sequence = nullptr;
  int64_t frames = 0;           // T (output frames)
  std::vector<float> inputs;    // [T + 2 * pad, J, 2], edge padded, shifted by causal_shift
  const float* targets = nullptr;  // [T, J, 3] into the SequenceSet (nullptr without 3D)
};

class SequenceIterator {
 public:
  SequenceIterator(const SequenceSet& set, int64_t pad, int64_t causal_shift);
  bool next(EvalSequence& out);  // false after the last sequence
  void reset() { index_ = 0; }

 private:
  const SequenceSet& set_;
  int64_t pad_, causal_shift_;
  size_t index_ = 0;
};

}  // namespace liftkit::data
