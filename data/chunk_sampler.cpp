// Training chunks and evaluation sequences with VideoPose3D's semantics (common/generators.py):
// batches are filled by copying contiguous frames from the prepared SequenceSet, with
// per-frame work only at sequence edges and for flips (see sampler.h).
#include "data/sampler.h"

#include <fmt/format.h>

#include <algorithm>
#include <cstring>
#include <limits>
#include <sstream>

#include "core/error.h"

namespace liftkit::data {
namespace {

// Uniform in [0, n) by rejection, so the shuffle is the same with every standard library
// (std::uniform_int_distribution and std::shuffle are implementation-defined).
uint64_t uniform_below(std::mt19937_64& rng, uint64_t n) {
  const uint64_t limit = std::numeric_limits<uint64_t>::max() - std::numeric_limits<uint64_t>::max() % n;
  uint64_t r;
  do r = rng(); while (r >= limit);
  return r % n;
}

// mirror[j]: the joint that j becomes under a horizontal flip (itself for centre joints).
std::vector<int> mirror_permutation(int num_joints, const std::vector<int>& left,
                                    const std::vector<int>& right) {
  LIFTKIT_ASSERT(left.size() == right.size(), "joints_left and joints_right differ in length");
  std::vector<int> mirror(static_cast<size_t>(num_joints));
  for (int j = 0; j < num_joints; ++j) mirror[j] = j;
  for (size_t i = 0; i < left.size(); ++i) {
    LIFTKIT_ASSERT(left[i] >= 0 && left[i] < num_joints && right[i] >= 0 && right[i] < num_joints,
                   fmt::format("left/right joint pair {} ({}, {}) outside [0, {})", i, left[i],
                               right[i], num_joints));
    mirror[left[i]] = right[i];
    mirror[right[i]] = left[i];
  }
  for (int j = 0; j < num_joints; ++j)
    LIFTKIT_ASSERT(mirror[mirror[j]] == j, fmt::format("joint {} is in more than one left/right pair", j));
  return mirror;
}

// Mirrors `n` frames: x negated, joints permuted. Dims is a template argument so that the
// inner loop is unrolled (this loop is half of all batch assembly when flipping).
template <int Dims>
void copy_mirrored(float* dst, const float* src, int64_t n, int num_joints, const int* mirror) {
  const int64_t frame = int64_t{num_joints} * Dims;
  for (int64_t t = 0; t < n; ++t, dst += frame, src += frame) {
    for (int j = 0; j < num_joints; ++j) {
      const float* from = src + int64_t{mirror[j]} * Dims;
      float* to = dst + int64_t{j} * Dims;
      to[0] = -from[0];
      for (int d = 1; d < Dims; ++d) to[d] = from[d];
    }
  }
}

// Copies `n` frames of J joints x dims; mirrored when `mirror` is given, in one pass.
void copy_frames(float* dst, const float* src, int64_t n, int num_joints, int dims,
                 const int* mirror) {
  if (mirror == nullptr)
    std::memcpy(dst, src, static_cast<size_t>(n * num_joints * dims) * sizeof(float));
  else if (dims == 2)
    copy_mirrored<2>(dst, src, n, num_joints, mirror);
  else
    copy_mirrored<3>(dst, src, n, num_joints, mirror);
}

// Writes frames [first, first + count) of a T-frame sequence `src` to `dst`, replicating
// frame 0 before the start and frame T-1 after the end (numpy's 'edge' padding).
void fill_window(float* dst, const float* src, int64_t frames, int64_t first, int64_t count,
                 int num_joints, int dims, const int* mirror) {
  LIFTKIT_ASSERT(frames > 0, "empty sequence");
  const int64_t frame = int64_t{num_joints} * dims;
  const int64_t before = std::clamp<int64_t>(-first, 0, count);
  const int64_t after = std::clamp<int64_t>(first + count - frames, 0, count - before);
  const int64_t inside = count - before - after;
  const auto replicate = [&](float* out, const float* edge, int64_t n) {
    if (n == 0) return;
    copy_frames(out, edge, 1, num_joints, dims, mirror);
    for (int64_t t = 1; t < n; ++t)
      std::memcpy(out + t * frame, out, static_cast<size_t>(frame) * sizeof(float));
  };
  replicate(dst, src, before);
  if (inside > 0)
    copy_frames(dst + before * frame, src + (first + before) * frame, inside, num_joints, dims, mirror);
  replicate(dst + (before + inside) * frame, src + (frames - 1) * frame, after);
}

}  // namespace

void flip_horizontal(float* poses, int64_t n_poses, int num_joints, int dims,
                     const std::vector<int>& left, const std::vector<int>& right) {
  LIFTKIT_ASSERT(n_poses >= 0 && num_joints > 0 && (dims == 2 || dims == 3),
                 fmt::format("flip_horizontal: bad shape [{}, {}, {}]", n_poses, num_joints, dims));
  const std::vector<int> mirror = mirror_permutation(num_joints, left, right);
  for (int64_t i = 0; i < n_poses; ++i) {
    float* pose = poses + i * num_joints * dims;
    for (int j = 0; j < num_joints; ++j) {
      if (mirror[j] > j)
        std::swap_ranges(pose + j * dims, pose + (j + 1) * dims, pose + mirror[j] * dims);
      pose[j * dims] = -pose[j * dims];
    }
  }
}

// Chunks tile each sequence as in ChunkedGenerator: n = ceil(T / L) chunks of L output
// frames, shifted left by offset = (n L - T) / 2 so that any overhang is split between the
// two ends; overhanging output frames get edge-replicated targets, as in VideoPose3D. With
// the usual chunk_length 1 there is no overhang. Each chunk's unflipped copy comes before
// the flipped copies of its sequence, as in VideoPose3D's pair list.
ChunkSampler::ChunkSampler(const SequenceSet& set, const ChunkOptions& options)
    : set_(set), options_(options), rng_(options.seed) {
  if (options.batch_size < 1 || options.chunk_length < 1 || options.pad < 0 ||
      std::abs(options.causal_shift) > options.pad)
    throw Error(fmt::format("sampler: need batch_size >= 1, chunk_length >= 1, pad >= 0 and "
                            "|causal_shift| <= pad; got {}, {}, {}, {}", options.batch_size,
                            options.chunk_length, options.pad, options.causal_shift));
  const int64_t L = options.chunk_length;
  LIFTKIT_ASSERT(set.sequences.size() < size_t{std::numeric_limits<int32_t>::max()}, "too many sequences");
  for (size_t s = 0; s < set.sequences.size(); ++s) {
    const int64_t T = set.sequences[s].frames;
    const int64_t n = (T + L - 1) / L;
    const int64_t offset = (n * L - T) / 2;
    for (int copy = 0; copy < (options.augment_flip ? 2 : 1); ++copy)
      for (int64_t i = 0; i < n; ++i)
        chunks_.push_back({static_cast<int32_t>(s), static_cast<int32_t>(i * L - offset), copy == 1});
  }
}

int64_t ChunkSampler::num_chunks() const { return static_cast<int64_t>(chunks_.size()); }

int64_t ChunkSampler::num_batches() const {
  return (num_chunks() + options_.batch_size - 1) / options_.batch_size;
}

void ChunkSampler::start_epoch() {
  order_.resize(chunks_.size());
  for (size_t i = 0; i < order_.size(); ++i) order_[i] = static_cast<int64_t>(i);
  if (options_.shuffle)  // Fisher-Yates
    for (size_t i = order_.size(); i > 1; --i) std::swap(order_[i - 1], order_[uniform_below(rng_, i)]);
  cursor_ = 0;
}

bool ChunkSampler::next(Batch& batch) {
  LIFTKIT_ASSERT(order_.size() == chunks_.size(), "ChunkSampler::next() before start_epoch()");
  const int64_t remaining = num_chunks() - cursor_;
  if (remaining <= 0) return false;
  const int J = set_.num_joints;
  const int64_t L = options_.chunk_length, W = L + 2 * options_.pad;
  const int64_t global = std::min(options_.batch_size, remaining);
  const int64_t first = global * rank_ / world_, B = global * (rank_ + 1) / world_ - first;
  const bool with_3d = set_.has_3d();
  batch.size = B;
  batch.global_size = global;
  batch.input_frames = W;
  batch.output_frames = L;
  batch.num_joints = J;
  batch.inputs.resize(static_cast<size_t>(B * W * J * 2));  // shrinking keeps the capacity
  batch.targets.resize(with_3d ? static_cast<size_t>(B * L * J * 3) : 0);
  const bool with_roots = with_3d && !set_.root_3d.empty();
  batch.roots.resize(with_roots ? static_cast<size_t>(B * L * 3) : 0);
  batch.cameras.resize(static_cast<size_t>(B * 9));

  const std::vector<int> mirror = mirror_permutation(J, set_.joints_left, set_.joints_right);
  for (int64_t b = 0; b < B; ++b) {
    const Chunk& chunk = chunks_[static_cast<size_t>(order_[static_cast<size_t>(cursor_ + first + b)])];
    const Sequence& seq = set_.sequences[static_cast<size_t>(chunk.sequence)];
    const int* flip = chunk.flip ? mirror.data() : nullptr;
    // Input window of output frames [s, s + L): [s - pad - shift, s + L + pad - shift).
    fill_window(batch.inputs.data() + b * W * J * 2, set_.inputs_2d.data() + seq.offset * J * 2,
                seq.frames, chunk.start - options_.pad - options_.causal_shift, W, J, 2, flip);
    if (with_3d) {
      fill_window(batch.targets.data() + b * L * J * 3, set_.targets_3d.data() + seq.offset * J * 3,
                  seq.frames, chunk.start, L, J, 3, flip);
    }
    if (with_roots) {
      float* root = batch.roots.data() + b * L * 3;
      fill_window(root, set_.root_3d.data() + seq.offset * 3, seq.frames, chunk.start, L, 1, 3, nullptr);
      if (flip != nullptr)
        for (int64_t t = 0; t < L; ++t) root[t * 3] = -root[t * 3];
    }
    float* camera = batch.cameras.data() + b * 9;
    std::copy(seq.intrinsics.begin(), seq.intrinsics.end(), camera);
    if (flip != nullptr) {  // x -> -x: the principal point's x and p1 change sign
      camera[2] = -camera[2];
      camera[7] = -camera[7];
    }
  }
  cursor_ += global;
  return true;
}

bool ChunkSampler::skip() {
  LIFTKIT_ASSERT(order_.size() == chunks_.size(), "ChunkSampler::skip() before start_epoch()");
  const int64_t remaining = num_chunks() - cursor_;
  if (remaining <= 0) return false;
  cursor_ += std::min(options_.batch_size, remaining);
  return true;
}

EndlessChunkStream::EndlessChunkStream(const SequenceSet& set, const ChunkOptions& options)
    : sampler_(set, options) {}

void EndlessChunkStream::start_pass() {
  pass_rng_ = sampler_.rng_state();
  sampler_.start_epoch();
  drawn_ = 0;
  started_ = true;
}

void EndlessChunkStream::next(Batch& batch) {
  LIFTKIT_ASSERT(sampler_.num_chunks() > 0, "an endless stream over no chunks");
  if (!started_) start_pass();
  if (!sampler_.next(batch)) {
    start_pass();
    sampler_.next(batch);
  }
  ++drawn_;
}

void EndlessChunkStream::skip() {
  LIFTKIT_ASSERT(sampler_.num_chunks() > 0, "an endless stream over no chunks");
  if (!started_) start_pass();
  if (!sampler_.skip()) {
    start_pass();
    sampler_.skip();
  }
  ++drawn_;
}

std::string EndlessChunkStream::state() const {
  if (!started_) return "fresh\n" + sampler_.rng_state();
  return "pass " + std::to_string(drawn_) + "\n" + pass_rng_;
}

void EndlessChunkStream::set_state(const std::string& state) {
  const size_t newline = state.find('\n');
  const std::string head = state.substr(0, newline);
  const auto bad = [&] {
    return Error("unlabelled sampler: invalid state (expected \"fresh\" or \"pass N\" and an RNG state, as "
                 "written by state())");
  };
  if (newline == std::string::npos) throw bad();
  sampler_.set_rng_state(state.substr(newline + 1));
  if (head == "fresh") {
    started_ = false;
    drawn_ = 0;
    return;
  }
  if (head.rfind("pass ", 0) != 0 || head.size() > 24 ||
      head.find_first_not_of("0123456789", 5) != std::string::npos || head.size() == 5)
    throw bad();
  const int64_t drawn = std::stoll(head.substr(5));
  start_pass();
  for (int64_t i = 0; i < drawn; ++i)
    if (!sampler_.skip()) throw bad();
  drawn_ = drawn;
}

void ChunkSampler::set_shard(int rank, int world) {
  LIFTKIT_ASSERT(world >= 1 && rank >= 0 && rank < world, fmt::format("shard {} of {}", rank, world));
  rank_ = rank;
  world_ = world;
}

std::string ChunkSampler::rng_state() const {
  std::ostringstream os;
  os << rng_;
  return os.str();
}

void ChunkSampler::set_rng_state(const std::string& state) {
  std::istringstream is(state);
  std::mt19937_64 rng;
  is >> rng;
  if (is.fail())
    throw Error("sampler: invalid RNG state (expected the text form of a std::mt19937_64, "
                "as written by rng_state())");
  rng_ = rng;
}

SequenceIterator::SequenceIterator(const SequenceSet& set, int64_t pad, int64_t causal_shift)
    : set_(set), pad_(pad), causal_shift_(causal_shift) {
  if (pad < 0 || std::abs(causal_shift) > pad)
    throw Error(fmt::format("sequence iterator: need pad >= 0 and |causal_shift| <= pad; got {}, {}",
                            pad, causal_shift));
}

bool SequenceIterator::next(EvalSequence& out) {
  if (index_ >= set_.sequences.size()) return false;
  const Sequence& seq = set_.sequences[index_++];
  const int J = set_.num_joints;
  out.sequence = &seq;
  out.frames = seq.frames;
  // As UnchunkedGenerator: pad + shift frames of edge padding on the left, pad - shift on the right.
  out.inputs.resize(static_cast<size_t>((seq.frames + 2 * pad_) * J * 2));
  fill_window(out.inputs.data(), set_.inputs_2d.data() + seq.offset * J * 2, seq.frames,
              -pad_ - causal_shift_, seq.frames + 2 * pad_, J, 2, nullptr);
  out.targets = set_.has_3d() ? set_.targets_3d.data() + seq.offset * J * 3 : nullptr;
  return true;
}

}  // namespace liftkit::data
