// Sampler tests: sequence preparation (normalisation, camera frame, filters), chunk tiling,
// edge padding, causal shift, flips, epochs and RNG state, and the evaluation iterator.
// Fixtures encode the frame index in the values so each check says which frame is where.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <tuple>

#include "core/error.h"
#include "data/sampler.h"

namespace liftkit::data {
namespace {

constexpr int kJ = 3;  // root, a left joint, its right counterpart

// A hand-built set: 2D (x, y) = (100 (j+1) + t, 1000 s + t), 3D (x, y, z) = (the same, j),
// for sequence s, frame t, joint j. y decodes (s, t); x identifies the joint.
SequenceSet encoded_set(const std::vector<int64_t>& frames, bool with_3d = true) {
  SequenceSet set;
  set.num_joints = kJ;
  set.joints_left = {1};
  set.joints_right = {2};
  int64_t offset = 0;
  for (size_t s = 0; s < frames.size(); ++s) {
    set.sequences.push_back({"S1", "A" + std::to_string(s), "c0", offset, frames[s]});
    for (int64_t t = 0; t < frames[s]; ++t)
      for (int j = 0; j < kJ; ++j) {
        const float x = 100.0f * (j + 1) + t, y = 1000.0f * s + t;
        set.inputs_2d.insert(set.inputs_2d.end(), {x, y});
        if (with_3d) set.targets_3d.insert(set.targets_3d.end(), {x, y, float(j)});
      }
    offset += frames[s];
  }
  return set;
}

// (sequence, frame) encoded in a 2D or 3D pose's joint-0 y.
std::pair<int, int> decode(const float* pose) {
  const int code = static_cast<int>(std::lround(pose[1]));
  return {code / 1000, code % 1000};
}

std::vector<Batch> whole_epoch(ChunkSampler& sampler) {
  std::vector<Batch> batches;
  sampler.start_epoch();
  Batch batch;
  while (sampler.next(batch)) batches.push_back(batch);
  return batches;
}

ChunkOptions options(int64_t batch, int64_t length, int64_t pad, bool flip, bool shuffle,
                     int64_t causal_shift = 0, uint64_t seed = 1234) {
  ChunkOptions o;
  o.batch_size = batch;
  o.chunk_length = length;
  o.pad = pad;
  o.causal_shift = causal_shift;
  o.augment_flip = flip;
  o.shuffle = shuffle;
  o.seed = seed;
  return o;
}

// Frame of sequence `s` in input row `r` of every chunk of a 1-sequence set, batch = all.
std::vector<std::vector<int>> input_frames(const Batch& batch) {
  std::vector<std::vector<int>> rows(static_cast<size_t>(batch.size));
  for (int64_t b = 0; b < batch.size; ++b)
    for (int64_t r = 0; r < batch.input_frames; ++r)
      rows[b].push_back(decode(&batch.inputs[((b * batch.input_frames) + r) * kJ * 2]).second);
  return rows;
}
std::vector<std::vector<int>> target_frames(const Batch& batch) {
  std::vector<std::vector<int>> rows(static_cast<size_t>(batch.size));
  for (int64_t b = 0; b < batch.size; ++b)
    for (int64_t r = 0; r < batch.output_frames; ++r)
      rows[b].push_back(decode(&batch.targets[((b * batch.output_frames) + r) * kJ * 3]).second);
  return rows;
}

TEST(ChunkSampler, CountsChunksAndBatches) {
  const SequenceSet set = encoded_set({10, 7});
  EXPECT_EQ(ChunkSampler(set, options(4, 1, 0, false, false)).num_chunks(), 17);
  EXPECT_EQ(ChunkSampler(set, options(4, 1, 0, true, false)).num_chunks(), 34);
  EXPECT_EQ(ChunkSampler(set, options(4, 1, 0, true, false)).num_batches(), 9);
  EXPECT_EQ(ChunkSampler(set, options(4, 4, 0, false, false)).num_chunks(), 3 + 2);
  EXPECT_EQ(ChunkSampler(set, options(4, 4, 0, true, false)).num_chunks(), 10);
  EXPECT_EQ(ChunkSampler(set, options(4, 10, 0, false, false)).num_chunks(), 2);
  EXPECT_EQ(ChunkSampler(set, options(4, 20, 0, true, false)).num_chunks(), 4);
  EXPECT_EQ(ChunkSampler(set, options(34, 1, 0, true, false)).num_batches(), 1);
}

TEST(ChunkSampler, PadsByReplicatingTheEdgeFrames) {
  const SequenceSet set = encoded_set({5});
  ChunkSampler sampler(set, options(5, 1, 3, false, false));
  const std::vector<Batch> epoch = whole_epoch(sampler);
  ASSERT_EQ(epoch.size(), 1u);
  EXPECT_EQ(epoch[0].input_frames, 7);
  EXPECT_EQ(epoch[0].output_frames, 1);
  const std::vector<std::vector<int>> expected = {
      {0, 0, 0, 0, 1, 2, 3}, {0, 0, 0, 1, 2, 3, 4}, {0, 0, 1, 2, 3, 4, 4},
      {0, 1, 2, 3, 4, 4, 4}, {1, 2, 3, 4, 4, 4, 4}};
  EXPECT_EQ(input_frames(epoch[0]), expected);
  EXPECT_EQ(target_frames(epoch[0]), (std::vector<std::vector<int>>{{0}, {1}, {2}, {3}, {4}}));
  // Whole joints are copied, not only the decoded one.
  EXPECT_EQ(epoch[0].inputs[(0 * 7 + 6) * kJ * 2 + 2 * 2], 300.0f + 3);  // chunk 0, row 6, joint 2 x
}

TEST(ChunkSampler, CausalShiftMovesTheWindowIntoThePast) {
  const SequenceSet set = encoded_set({4});
  ChunkSampler sampler(set, options(4, 1, 2, false, false, /*causal_shift=*/2));
  const Batch batch = whole_epoch(sampler).at(0);
  // Output frame t sees input frames [t - 4, t]: nothing from the future.
  EXPECT_EQ(input_frames(batch), (std::vector<std::vector<int>>{
                                     {0, 0, 0, 0, 0}, {0, 0, 0, 0, 1}, {0, 0, 0, 1, 2}, {0, 0, 1, 2, 3}}));
  EXPECT_EQ(target_frames(batch), (std::vector<std::vector<int>>{{0}, {1}, {2}, {3}}));
}

TEST(ChunkSampler, LongChunksTileTheSequenceLikeVideoPose3D) {
  // T = 5, L = 4: n = 2 chunks, offset (8 - 5) / 2 = 1: outputs [-1, 3) and [3, 7).
  const SequenceSet set = encoded_set({5});
  ChunkSampler sampler(set, options(8, 4, 2, false, false));
  const Batch batch = whole_epoch(sampler).at(0);
  ASSERT_EQ(batch.size, 2);
  EXPECT_EQ(batch.input_frames, 8);
  EXPECT_EQ(target_frames(batch), (std::vector<std::vector<int>>{{0, 0, 1, 2}, {3, 4, 4, 4}}));
  EXPECT_EQ(input_frames(batch),
            (std::vector<std::vector<int>>{{0, 0, 0, 0, 1, 2, 3, 4}, {1, 2, 3, 4, 4, 4, 4, 4}}));
}

TEST(FlipHorizontal, NegatesXAndSwapsLeftAndRight) {
  std::vector<float> pose = {1, 2, 3, 4, 5, 6, 7, 8, 9};  // 3 joints x 3
  flip_horizontal(pose.data(), 1, 3, 3, {1}, {2});
  EXPECT_EQ(pose, (std::vector<float>{-1, 2, 3, -7, 8, 9, -4, 5, 6}));
  std::vector<float> pose_2d = {1, 2, 3, 4, 5, 6, 10, 20, 30, 40, 50, 60};  // 2 poses, 3 joints x 2
  flip_horizontal(pose_2d.data(), 2, 3, 2, {1}, {2});
  EXPECT_EQ(pose_2d, (std::vector<float>{-1, 2, -5, 6, -3, 4, -10, 20, -50, 60, -30, 40}));
}

TEST(ChunkSampler, FlippedChunkIsTheMirroredUnflippedChunk) {
  const SequenceSet set = encoded_set({6});
  ChunkSampler sampler(set, options(100, 2, 2, true, false));
  const Batch batch = whole_epoch(sampler).at(0);
  ASSERT_EQ(batch.size, 6);  // 3 chunks, then their 3 mirrored copies
  const int64_t in = batch.input_frames * kJ * 2, out = batch.output_frames * kJ * 3;
  for (int64_t c = 0; c < 3; ++c) {
    std::vector<float> inputs(batch.inputs.begin() + c * in, batch.inputs.begin() + (c + 1) * in);
    std::vector<float> targets(batch.targets.begin() + c * out, batch.targets.begin() + (c + 1) * out);
    flip_horizontal(inputs.data(), batch.input_frames, kJ, 2, set.joints_left, set.joints_right);
    flip_horizontal(targets.data(), batch.output_frames, kJ, 3, set.joints_left, set.joints_right);
    EXPECT_EQ(inputs, std::vector<float>(batch.inputs.begin() + (c + 3) * in,
                                         batch.inputs.begin() + (c + 4) * in));
    EXPECT_EQ(targets, std::vector<float>(batch.targets.begin() + (c + 3) * out,
                                          batch.targets.begin() + (c + 4) * out));
  }
  // Spelled out for the first padded row of chunk 0 (frame 0): left joint 1 now holds the
  // mirrored right joint 2, in both inputs and targets.
  const float* flipped_in = &batch.inputs[3 * in];
  EXPECT_EQ(flipped_in[0], -100.0f);
  EXPECT_EQ(flipped_in[1 * 2 + 0], -300.0f);
  EXPECT_EQ(flipped_in[2 * 2 + 0], -200.0f);
  const float* flipped_out = &batch.targets[3 * out];
  EXPECT_EQ(flipped_out[1 * 3 + 0], -300.0f);
  EXPECT_EQ(flipped_out[1 * 3 + 2], 2.0f);  // z of the joint that was right (j = 2)
}

TEST(ChunkSampler, EveryChunkOnceAsIsAndOnceFlippedPerEpoch) {
  const SequenceSet set = encoded_set({9, 4, 7});
  ChunkSampler sampler(set, options(5, 1, 1, true, true));
  for (int epoch = 0; epoch < 2; ++epoch) {
    const std::vector<Batch> batches = whole_epoch(sampler);
    ASSERT_EQ(batches.size(), 8u);  // 40 chunks in batches of 5
    std::multiset<std::tuple<int, int, bool>> seen;
    for (const Batch& batch : batches)
      for (int64_t b = 0; b < batch.size; ++b) {
        const float* target = &batch.targets[b * kJ * 3];
        const auto [s, t] = decode(target);
        seen.insert({s, t, target[0] < 0});
        // The centre input frame is the target's frame, flipped alike.
        const float* centre = &batch.inputs[(b * 3 + 1) * kJ * 2];
        EXPECT_EQ(decode(centre), decode(target));
        EXPECT_EQ(centre[0] < 0, target[0] < 0);
      }
    std::multiset<std::tuple<int, int, bool>> expected;
    const int frames[] = {9, 4, 7};
    for (int s = 0; s < 3; ++s)
      for (int t = 0; t < frames[s]; ++t)
        for (bool flip : {false, true}) expected.insert({s, t, flip});
    EXPECT_EQ(seen, expected);
  }
}

TEST(ChunkSampler, ShortLastBatchAndReusedBuffers) {
  const SequenceSet set = encoded_set({7});
  ChunkSampler sampler(set, options(3, 1, 4, true, true));
  sampler.start_epoch();
  Batch batch;
  std::vector<int64_t> sizes;
  const float* inputs = nullptr;
  const float* targets = nullptr;
  while (sampler.next(batch)) {
    if (!inputs) inputs = batch.inputs.data(), targets = batch.targets.data();
    EXPECT_EQ(batch.inputs.data(), inputs);   // no reallocation, also when shrinking
    EXPECT_EQ(batch.targets.data(), targets);
    EXPECT_EQ(batch.inputs.size(), size_t(batch.size * 9 * kJ * 2));
    EXPECT_EQ(batch.targets.size(), size_t(batch.size * 1 * kJ * 3));
    EXPECT_EQ(batch.num_joints, kJ);
    sizes.push_back(batch.size);
  }
  EXPECT_EQ(sizes, (std::vector<int64_t>{3, 3, 3, 3, 2}));
  EXPECT_FALSE(sampler.next(batch));
}

// The (sequence, frame, flipped) order of one epoch.
std::vector<std::tuple<int, int, bool>> epoch_order(ChunkSampler& sampler) {
  std::vector<std::tuple<int, int, bool>> order;
  for (const Batch& batch : whole_epoch(sampler))
    for (int64_t b = 0; b < batch.size; ++b) {
      const auto [s, t] = decode(&batch.targets[b * kJ * 3]);
      order.emplace_back(s, t, batch.targets[b * kJ * 3] < 0);
    }
  return order;
}

TEST(ChunkSampler, RngStateRestoresTheShuffle) {
  const SequenceSet set = encoded_set({20, 13});
  ChunkSampler sampler(set, options(8, 1, 0, true, true, 0, /*seed=*/7));
  const std::string state = sampler.rng_state();
  const auto first = epoch_order(sampler);
  const auto second = epoch_order(sampler);
  EXPECT_NE(first, second);  // reshuffled every epoch
  sampler.set_rng_state(state);
  EXPECT_EQ(epoch_order(sampler), first);

  ChunkSampler same_seed(set, options(8, 1, 0, true, true, 0, 7));
  EXPECT_EQ(epoch_order(same_seed), first);
  ChunkSampler other_seed(set, options(8, 1, 0, true, true, 0, 8));
  EXPECT_NE(epoch_order(other_seed), first);

  ChunkSampler resumed(set, options(8, 1, 0, true, true, 0, 99));
  resumed.set_rng_state(sampler.rng_state());
  EXPECT_EQ(epoch_order(resumed), epoch_order(sampler));
  EXPECT_THROW(resumed.set_rng_state("not a state"), Error);
}

TEST(ChunkSampler, UnshuffledOrderFollowsTheSequences) {
  const SequenceSet set = encoded_set({2, 1});
  ChunkSampler sampler(set, options(2, 1, 0, true, false));
  const std::vector<std::tuple<int, int, bool>> expected = {
      {0, 0, false}, {0, 1, false}, {0, 0, true}, {0, 1, true}, {1, 0, false}, {1, 0, true}};
  EXPECT_EQ(epoch_order(sampler), expected);
}

TEST(ChunkSampler, WithoutTargetsFillsInputsOnly) {
  const SequenceSet set = encoded_set({3}, /*with_3d=*/false);
  ChunkSampler sampler(set, options(8, 1, 1, true, false));
  const Batch batch = whole_epoch(sampler).at(0);
  EXPECT_EQ(batch.size, 6);
  EXPECT_TRUE(batch.targets.empty());
  EXPECT_EQ(input_frames(batch)[0], (std::vector<int>{0, 0, 1}));
}

TEST(ChunkSampler, RejectsBadOptions) {
  const SequenceSet set = encoded_set({3});
  EXPECT_THROW(ChunkSampler(set, options(0, 1, 0, false, false)), Error);
  EXPECT_THROW(ChunkSampler(set, options(1, 0, 0, false, false)), Error);
  EXPECT_THROW(ChunkSampler(set, options(1, 1, 1, false, false, 2)), Error);
}

TEST(SequenceIterator, PadsEachSequenceAndPointsAtItsTargets) {
  const SequenceSet set = encoded_set({3, 2});
  for (int64_t shift : {0, 2}) {
    SequenceIterator it(set, 2, shift);
    EvalSequence seq;
    std::vector<std::vector<int>> frames;
    while (it.next(seq)) {
      ASSERT_EQ(seq.inputs.size(), size_t((seq.frames + 4) * kJ * 2));
      EXPECT_EQ(seq.targets, set.targets_3d.data() + seq.sequence->offset * kJ * 3);
      frames.emplace_back();
      for (int64_t r = 0; r < seq.frames + 4; ++r) frames.back().push_back(decode(&seq.inputs[r * kJ * 2]).second);
      EXPECT_EQ(decode(&seq.inputs[0]).first, int(frames.size()) - 1);
    }
    if (shift == 0)
      EXPECT_EQ(frames, (std::vector<std::vector<int>>{{0, 0, 0, 1, 2, 2, 2}, {0, 0, 0, 1, 1, 1}}));
    else  // pad + shift = 4 frames on the left, pad - shift = 0 on the right
      EXPECT_EQ(frames, (std::vector<std::vector<int>>{{0, 0, 0, 0, 0, 1, 2}, {0, 0, 0, 0, 0, 1}}));
    it.reset();
    EXPECT_TRUE(it.next(seq));
    EXPECT_EQ(seq.sequence, &set.sequences[0]);
  }
  const SequenceSet no_3d = encoded_set({3}, false);
  SequenceIterator it(no_3d, 0, 0);
  EvalSequence seq;
  ASSERT_TRUE(it.next(seq));
  EXPECT_EQ(seq.targets, nullptr);
  EXPECT_FALSE(it.next(seq));
}

// ---- prepare_sequences ----

Camera camera(const std::string& id, float tx, float ty, float tz, int w, int h) {
  Camera c;
  c.id = id;
  c.res_w = w;
  c.res_h = h;
  c.focal_length = {1000, 1000};
  c.center = {w / 2.0f, h / 2.0f};
  c.orientation = {1, 0, 0, 0};  // identity: camera frame = world - translation
  c.translation = {tx, ty, tz};
  return c;
}

// 2D pixels (10 t + j + 100 c, 2 t + j); 3D world (0.01 t + j, 0.02 t, 4 + 0.1 j).
Action action(int64_t frames, bool with_3d = true) {
  Action a;
  a.cameras = {"c0", "c1"};
  a.keypoints_2d = FloatArray({2, frames, kJ, 2});
  for (int64_t c = 0; c < 2; ++c)
    for (int64_t t = 0; t < frames; ++t)
      for (int j = 0; j < kJ; ++j) {
        float* p = &a.keypoints_2d.values[((c * frames + t) * kJ + j) * 2];
        p[0] = 10.0f * t + j + 100.0f * c;
        p[1] = 2.0f * t + j;
      }
  if (with_3d) {
    a.positions_3d = FloatArray({frames, kJ, 3});
    for (int64_t t = 0; t < frames; ++t)
      for (int j = 0; j < kJ; ++j) {
        float* p = &a.positions_3d->values[(t * kJ + j) * 3];
        p[0] = 0.01f * t + j;
        p[1] = 0.02f * t;
        p[2] = 4.0f + 0.1f * j;
      }
  }
  return a;
}

Dataset dataset() {
  Dataset d;
  d.skeleton.joint_names = {"Hip", "LHip", "RHip"};
  d.skeleton.parents = {-1, 0, 0};
  d.skeleton.joints_left = {1};
  d.skeleton.joints_right = {2};
  for (const char* name : {"S1", "S2"}) {
    Subject& s = d.subjects[name];
    s.cameras["c0"] = camera("c0", 1, 2, 3, 1000, 1002);
    s.cameras["c1"] = camera("c1", 0, 0, -5, 800, 600);
    s.actions["Walking 1"] = action(10);
    s.actions["Walking 2"] = action(100);
    s.actions["WalkDog 1"] = action(4);
    s.actions["Eating 1"] = action(3);
  }
  return d;
}

SplitOptions split(std::vector<std::string> subjects, std::vector<std::string> prefixes = {}) {
  SplitOptions o;
  o.subjects = std::move(subjects);
  o.action_prefixes = std::move(prefixes);
  return o;
}

const Sequence& find(const SequenceSet& set, const std::string& subject, const std::string& action,
                     const std::string& camera) {
  for (const auto& s : set.sequences)
    if (s.subject == subject && s.action == action && s.camera == camera) return s;
  throw std::runtime_error("sequence not found: " + subject + " " + action + " " + camera);
}

TEST(PrepareSequences, NormalisesInputsPerCamera) {
  const SequenceSet set = prepare_sequences(dataset(), split({"S1"}, {"Eating"}), "t.h5");
  ASSERT_EQ(set.sequences.size(), 2u);
  EXPECT_EQ(set.num_joints, kJ);
  EXPECT_EQ(set.total_frames(), 6);
  const Sequence& c0 = find(set, "S1", "Eating 1", "c0");
  const Sequence& c1 = find(set, "S1", "Eating 1", "c1");
  // Frame 2, joint 1: c0 pixels (21, 5) at 1000 x 1002; c1 pixels (121, 5) at 800 x 600.
  const float* p0 = &set.inputs_2d[((c0.offset + 2) * kJ + 1) * 2];
  EXPECT_NEAR(p0[0], 21.0f / 1000 * 2 - 1, 1e-6);
  EXPECT_NEAR(p0[1], 5.0f / 1000 * 2 - 1.002f, 1e-6);
  const float* p1 = &set.inputs_2d[((c1.offset + 2) * kJ + 1) * 2];
  EXPECT_NEAR(p1[0], 121.0f / 800 * 2 - 1, 1e-6);
  EXPECT_NEAR(p1[1], 5.0f / 800 * 2 - 600.0f / 800, 1e-6);
}

TEST(PrepareSequences, TargetsAreCameraFrameAndRootRelative) {
  const SequenceSet set = prepare_sequences(dataset(), split({"S2"}, {"Eating"}), "t.h5");
  ASSERT_TRUE(set.has_3d());
  ASSERT_EQ(set.root_3d.size(), size_t(set.total_frames() * 3));
  const Sequence& c0 = find(set, "S2", "Eating 1", "c0");
  const Sequence& c1 = find(set, "S2", "Eating 1", "c1");
  for (int64_t t = 0; t < 3; ++t) {
    const float* root0 = &set.root_3d[(c0.offset + t) * 3];  // world root - (1, 2, 3)
    EXPECT_NEAR(root0[0], 0.01f * t - 1, 1e-6);
    EXPECT_NEAR(root0[1], 0.02f * t - 2, 1e-6);
    EXPECT_NEAR(root0[2], 4.0f - 3, 1e-6);
    EXPECT_NEAR(set.root_3d[(c1.offset + t) * 3 + 2], 4.0f + 5, 1e-6);
    for (const Sequence* seq : {&c0, &c1}) {
      const float* pose = &set.targets_3d[(seq->offset + t) * kJ * 3];
      EXPECT_EQ(pose[0], 0.0f);
      EXPECT_EQ(pose[1], 0.0f);
      EXPECT_EQ(pose[2], 0.0f);
      for (int j = 1; j < kJ; ++j) {  // joint j - root = (j, 0, 0.1 j)
        EXPECT_NEAR(pose[j * 3 + 0], float(j), 1e-5);
        EXPECT_NEAR(pose[j * 3 + 1], 0.0f, 1e-5);
        EXPECT_NEAR(pose[j * 3 + 2], 0.1f * j, 1e-5);
      }
    }
  }
}

TEST(PrepareSequences, FiltersActionsByPrefix) {
  const Dataset d = dataset();
  const auto actions = [&](std::vector<std::string> prefixes) {
    std::set<std::string> names;
    for (const auto& s : prepare_sequences(d, split({"S1", "S2"}, prefixes), "t.h5").sequences)
      names.insert(s.action);
    return names;
  };
  EXPECT_EQ(actions({}), (std::set<std::string>{"Eating 1", "WalkDog 1", "Walking 1", "Walking 2"}));
  EXPECT_EQ(actions({"Walking"}), (std::set<std::string>{"Walking 1", "Walking 2"}));
  EXPECT_EQ(actions({"Walk"}), (std::set<std::string>{"WalkDog 1", "Walking 1", "Walking 2"}));
  EXPECT_EQ(actions({"Eat", "Walking 2"}), (std::set<std::string>{"Eating 1", "Walking 2"}));
  EXPECT_EQ(prepare_sequences(d, split({"S1", "S2"}), "t.h5").sequences.size(), 2u * 4 * 2);
}

// The source frame behind each prepared frame, decoded from the x pixel (10 t + 100 c for
// joint 0 of camera c) of an image `width` pixels wide.
std::vector<int> source_frames(const SequenceSet& set, const Sequence& seq, int width = 1000,
                               int camera_index = 0) {
  std::vector<int> frames;
  for (int64_t t = 0; t < seq.frames; ++t) {
    const float x_norm = set.inputs_2d[(seq.offset + t) * kJ * 2];
    const double pixels = (x_norm + 1.0) / 2 * width;
    frames.push_back(static_cast<int>(std::lround((pixels - 100.0 * camera_index) / 10)));
  }
  return frames;
}

TEST(PrepareSequences, DownsampleKeepsEveryKthFrame) {
  SplitOptions o = split({"S1"}, {"Walking 1"});
  o.downsample = 3;
  const SequenceSet set = prepare_sequences(dataset(), o, "t.h5");
  const Sequence& seq = find(set, "S1", "Walking 1", "c0");
  EXPECT_EQ(source_frames(set, seq), (std::vector<int>{0, 3, 6, 9}));
  // The 3D targets follow the same frames: root x = 0.01 t - 1 in c0.
  EXPECT_NEAR(set.root_3d[(seq.offset + 2) * 3], 0.06f - 1, 1e-6);
}

TEST(PrepareSequences, SubsetKeepsADeterministicContiguousWindow) {
  const Dataset d = dataset();
  SplitOptions o = split({"S1", "S2"}, {"Walking 2"});
  o.subset = 0.3;
  const SequenceSet set = prepare_sequences(d, o, "t.h5");
  const std::vector<int> frames = source_frames(set, find(set, "S2", "Walking 2", "c0"));
  ASSERT_EQ(frames.size(), 30u);
  for (size_t i = 1; i < frames.size(); ++i) EXPECT_EQ(frames[i], frames[0] + int(i));
  EXPECT_LE(frames.back(), 99);
  // Both cameras of the action keep the same moments.
  EXPECT_EQ(source_frames(set, find(set, "S2", "Walking 2", "c1"), 800, 1), frames);
  // The window depends on the seed and the names, not on which subjects come first.
  SplitOptions reordered = o;
  reordered.subjects = {"S2"};
  const SequenceSet alone = prepare_sequences(d, reordered, "t.h5");
  EXPECT_EQ(source_frames(alone, find(alone, "S2", "Walking 2", "c0")), frames);
  std::set<int> starts;
  for (uint64_t seed : {1, 2, 3, 4}) {
    o.seed = seed;
    const SequenceSet s = prepare_sequences(d, o, "t.h5");
    starts.insert(source_frames(s, find(s, "S2", "Walking 2", "c0")).front());
  }
  EXPECT_GT(starts.size(), 1u);
}

TEST(PrepareSequences, SubsetAfterDownsampleStridesInsideTheWindow) {
  SplitOptions o = split({"S1"}, {"Walking 2"});
  o.downsample = 2;
  o.subset = 0.5;  // round(100 / 2 * 0.5) = 25 frames, 2 apart
  const SequenceSet set = prepare_sequences(dataset(), o, "t.h5");
  const std::vector<int> frames = source_frames(set, find(set, "S1", "Walking 2", "c0"));
  ASSERT_EQ(frames.size(), 25u);
  for (size_t i = 1; i < frames.size(); ++i) EXPECT_EQ(frames[i], frames[0] + 2 * int(i));
  o.subset = 0.001;  // at least one frame
  o.downsample = 1;
  EXPECT_EQ(prepare_sequences(dataset(), o, "t.h5").sequences.at(0).frames, 1);
}

std::string error_of(const Dataset& d, const SplitOptions& o) {
  try {
    prepare_sequences(d, o, "poses.h5");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(PrepareSequences, ActionNamesSelectExactNamesWithinThePrefixes) {
  SplitOptions o = split({"S1", "S2"});
  o.action_names = {"Walking 1"};  // not "Walking 2", although it shares the prefix
  SequenceSet set = prepare_sequences(dataset(), o, "t.h5");
  ASSERT_EQ(set.sequences.size(), 4u);  // 2 subjects x 2 cameras
  for (const auto& seq : set.sequences) EXPECT_EQ(seq.action, "Walking 1");
  o.action_prefixes = {"Eating"};  // both filters apply: nothing left
  EXPECT_THROW(prepare_sequences(dataset(), o, "t.h5"), Error);
  EXPECT_TRUE(matches_action_prefix("WalkDog 1", {"Eat", "Walk"}));
  EXPECT_FALSE(matches_action_prefix("Eating 1", {"Walk"}));
  EXPECT_TRUE(matches_action_prefix("Eating 1", {}));
}

TEST(PrepareSequences, ErrorsNameTheFileAndTheProblem) {
  Dataset d = dataset();
  const std::string unknown = error_of(d, split({"S1", "S9"}));
  EXPECT_NE(unknown.find("poses.h5"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("S9"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("S1, S2"), std::string::npos) << unknown;  // the available subjects

  const std::string nothing = error_of(d, split({"S1"}, {"Smoking"}));
  EXPECT_NE(nothing.find("poses.h5"), std::string::npos) << nothing;
  EXPECT_NE(nothing.find("Smoking"), std::string::npos) << nothing;

  d.subjects["S2"].actions["Eating 1"] = action(3, /*with_3d=*/false);
  const std::string no_3d = error_of(d, split({"S1", "S2"}));
  EXPECT_NE(no_3d.find("poses.h5"), std::string::npos) << no_3d;
  EXPECT_NE(no_3d.find("S2"), std::string::npos) << no_3d;
  EXPECT_NE(no_3d.find("Eating 1"), std::string::npos) << no_3d;

  SplitOptions optional_3d = split({"S1", "S2"});
  optional_3d.require_3d = false;
  const SequenceSet set = prepare_sequences(d, optional_3d, "poses.h5");
  EXPECT_FALSE(set.has_3d());
  EXPECT_TRUE(set.root_3d.empty());
  EXPECT_EQ(set.inputs_2d.size(), size_t(set.total_frames() * kJ * 2));

  Dataset short_3d = dataset();
  short_3d.subjects["S1"].actions["Walking 1"].positions_3d = FloatArray({9, kJ, 3});
  const std::string mismatch = error_of(short_3d, split({"S1"}));
  EXPECT_NE(mismatch.find("Walking 1"), std::string::npos) << mismatch;
  EXPECT_NE(mismatch.find("[9, 3, 3]"), std::string::npos) << mismatch;

  SplitOptions bad = split({"S1"});
  bad.downsample = 0;
  EXPECT_THROW(prepare_sequences(d, bad, "poses.h5"), Error);
  bad = split({"S1"});
  bad.subset = 0;
  EXPECT_THROW(prepare_sequences(d, bad, "poses.h5"), Error);
}

}  // namespace
}  // namespace liftkit::data

namespace liftkit::data {
namespace {

// Data-parallel shards: the ranks' shares of each batch, put side by side in rank order,
// are exactly the unsharded batch (same chunks, same order, same flips), for batch sizes
// that do and do not divide by the number of ranks, over two epochs of shuffling.
TEST(ChunkSampler, ShardsTileEveryBatchInRankOrder) {
  const SequenceSet set = encoded_set({10, 7});
  for (const int world : {2, 3}) {
    for (const int64_t batch_size : {5, 6, 34}) {
      ChunkSampler whole(set, options(batch_size, 1, 2, true, true));
      std::vector<ChunkSampler> ranks;
      for (int r = 0; r < world; ++r) {
        ranks.emplace_back(set, options(batch_size, 1, 2, true, true));
        ranks.back().set_shard(r, world);
      }
      for (int epoch = 0; epoch < 2; ++epoch) {
        const std::vector<Batch> expected = whole_epoch(whole);
        std::vector<std::vector<Batch>> shards;
        for (auto& s : ranks) shards.push_back(whole_epoch(s));
        for (size_t b = 0; b < expected.size(); ++b) {
          std::vector<float> inputs, targets;
          int64_t size = 0;
          for (int r = 0; r < world; ++r) {
            ASSERT_EQ(shards[r].size(), expected.size());
            const Batch& part = shards[r][b];
            EXPECT_EQ(part.global_size, expected[b].size);
            EXPECT_EQ(part.size, expected[b].size * (r + 1) / world - expected[b].size * r / world);
            size += part.size;
            inputs.insert(inputs.end(), part.inputs.begin(), part.inputs.end());
            targets.insert(targets.end(), part.targets.begin(), part.targets.end());
          }
          EXPECT_EQ(size, expected[b].size);
          EXPECT_EQ(inputs, expected[b].inputs) << "world " << world << " batch " << b;
          EXPECT_EQ(targets, expected[b].targets) << "world " << world << " batch " << b;
        }
      }
    }
  }
}

}  // namespace
}  // namespace liftkit::data
