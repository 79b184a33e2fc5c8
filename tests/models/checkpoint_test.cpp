// write_model -> read_model_config / read_model_weights round trips, across variants,
// and clear errors for missing keys and mismatched shapes.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <set>
#include <sstream>

#include "core/error.h"
#include "models/checksum.h"
#include "models/model.h"
#include "tests/models/model_test_util.h"

namespace liftkit::models {
namespace {

using test::random_input;
using test::small_config;

// Serialises through bytes, as a checkpoint file would.
std::string save_bytes(torch::serialize::OutputArchive& archive) {
  std::ostringstream os;
  archive.save_to(os);
  return os.str();
}

void load_bytes(torch::serialize::InputArchive& archive, const std::string& bytes) {
  std::istringstream is(bytes);
  archive.load_from(is);
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

TEST(Checkpoint, RoundTripGivesIdenticalOutputsInEitherVariant) {
  ModelConfig cfg = small_config({3, 3}, /*causal=*/true, /*dropout=*/0.3);
  cfg.get<models::VideoPose3DOptions>().channels = 24;
  auto original = make_model(cfg, Variant::Training);
  test::randomise_batch_norms(*original, 3);
  torch::serialize::OutputArchive out;
  write_model(out, original);
  const std::string bytes = save_bytes(out);

  torch::serialize::InputArchive in;
  load_bytes(in, bytes);
  const ModelConfig read = read_model_config(in);
  EXPECT_STREQ(read.family(), cfg.family());
  EXPECT_EQ(read.get<models::VideoPose3DOptions>().filter_widths, cfg.get<models::VideoPose3DOptions>().filter_widths);
  EXPECT_EQ(read.get<models::VideoPose3DOptions>().channels, cfg.get<models::VideoPose3DOptions>().channels);
  EXPECT_DOUBLE_EQ(read.get<models::VideoPose3DOptions>().dropout, cfg.get<models::VideoPose3DOptions>().dropout);
  EXPECT_EQ(read.get<models::VideoPose3DOptions>().causal, cfg.get<models::VideoPose3DOptions>().causal);
  EXPECT_EQ(read.joints.num_joints_in, cfg.joints.num_joints_in);
  EXPECT_EQ(read.joints.num_joints_out, cfg.joints.num_joints_out);

  original->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor x = random_input(3, 9, cfg, 8);
  const torch::Tensor want = original->forward(x);
  for (Variant v : {Variant::Training, Variant::Dense}) {
    auto restored = make_model(read, v);
    read_model_weights(in, restored);
    restored->eval();
    EXPECT_TRUE(torch::allclose(restored->forward(x), want, 1e-5, 1e-6));
    if (v == Variant::Training) {
      EXPECT_TRUE(torch::equal(restored->forward(x), want));
    }
  }
}

// The layout write_model had before family options and joint layouts (liftkit 0.1, commit
// 3ca1251): family, the four VideoPose3D keys, the joint counts and the weights. Such
// checkpoints must keep loading, for eval and for --resume.
TEST(Checkpoint, ReadsCheckpointsWrittenBeforeFamilyOptions) {
  const ModelConfig cfg = small_config({3, 3}, /*causal=*/true, /*dropout=*/0.3);
  auto original = make_model(cfg, Variant::Training);
  test::randomise_batch_norms(*original, 5);
  torch::serialize::OutputArchive out;
  out.write("model/config/family", c10::IValue(std::string("videopose3d")));
  out.write("model/config/filter_widths", c10::IValue(std::vector<int64_t>{3, 3}));
  out.write("model/config/channels", c10::IValue(int64_t{16}));
  out.write("model/config/dropout", c10::IValue(0.3));
  out.write("model/config/causal", c10::IValue(true));
  out.write("model/config/num_joints_in", c10::IValue(int64_t{5}));
  out.write("model/config/num_joints_out", c10::IValue(int64_t{4}));
  torch::serialize::OutputArchive weights;
  original->save(weights);
  out.write("model/weights", weights);

  torch::serialize::InputArchive in;
  load_bytes(in, save_bytes(out));
  const ModelConfig read = read_model_config(in);
  EXPECT_TRUE(read == cfg) << describe(read) << " vs " << describe(cfg);
  EXPECT_TRUE(read.joints.parents.empty());
  auto restored = make_model(read, Variant::Dense);
  read_model_weights(in, restored);
  auto dense = make_model(cfg, Variant::Dense);
  ASSERT_TRUE(test::copy_state(*original, *dense));
  restored->eval();
  dense->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor x = random_input(2, 30, cfg, 6);
  EXPECT_TRUE(torch::equal(restored->forward(x), dense->forward(x)));
}

TEST(Checkpoint, UnknownFamilyIsAClearError) {
  torch::serialize::OutputArchive out;
  out.write("model/config/family", c10::IValue(std::string("transformer9000")));
  torch::serialize::InputArchive in;
  load_bytes(in, save_bytes(out));
  const std::string msg = error_of([&] { read_model_config(in); });
  EXPECT_NE(msg.find("transformer9000"), std::string::npos) << msg;
  EXPECT_NE(msg.find("gcn_attention"), std::string::npos) << msg;
}

TEST(Checkpoint, MissingConfigKeyIsAClearError) {
  torch::serialize::OutputArchive out;
  out.write("model/config/family", c10::IValue(std::string("videopose3d")));
  torch::serialize::InputArchive in;
  load_bytes(in, save_bytes(out));
  const std::string msg = error_of([&] { read_model_config(in); });
  EXPECT_NE(msg.find("model/config/filter_widths"), std::string::npos) << msg;
  const std::string w = error_of([&] {
    auto m = make_model(small_config(), Variant::Dense);
    read_model_weights(in, m);
  });
  EXPECT_NE(w.find("model/weights"), std::string::npos) << w;
}

TEST(Checkpoint, WrongTypeIsAClearError) {
  torch::serialize::OutputArchive out;
  out.write("model/config/family", c10::IValue(std::string("videopose3d")));
  out.write("model/config/filter_widths", c10::IValue(std::vector<int64_t>{3, 3}));
  out.write("model/config/channels", c10::IValue(std::string("wide")));
  torch::serialize::InputArchive in;
  load_bytes(in, save_bytes(out));
  const std::string msg = error_of([&] { read_model_config(in); });
  EXPECT_NE(msg.find("model/config/channels"), std::string::npos) << msg;
}

TEST(Checkpoint, ShapeMismatchNamesTheTensor) {
  ModelConfig cfg = small_config();
  auto m = make_model(cfg, Variant::Dense);
  torch::serialize::OutputArchive out;
  write_model(out, m);
  torch::serialize::InputArchive in;
  load_bytes(in, save_bytes(out));
  cfg.get<models::VideoPose3DOptions>().channels = 8;
  auto other = make_model(cfg, Variant::Dense);
  const std::string msg = error_of([&] { read_model_weights(in, other); });
  EXPECT_NE(msg.find("expand_conv"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[16, 10, 3]"), std::string::npos) << msg;
  cfg = small_config({3, 3, 3, 3});  // one block more than the checkpoint
  auto deeper = make_model(cfg, Variant::Dense);
  const std::string missing = error_of([&] { read_model_weights(in, deeper); });
  EXPECT_NE(missing.find("layers_conv"), std::string::npos) << missing;
}

// Issue 9 D3: LibTorch does not check the zip's CRCs, so a flipped byte in the middle of a
// tensor used to load as a valid model (eval printed an MPJPE of 440,000 mm). The weights
// checksum written with the model catches it; so does the config checksum for a config
// value that is still in range (dropout 0.3 -> 0.30000000000000004).
std::string flip_byte_at(std::string bytes, size_t at) {
  bytes[at] = static_cast<char>(bytes[at] ^ 0x10);
  return bytes;
}

TEST(Checkpoint, FlippedByteInATensorOrAConfigValueIsDamage) {
  const ModelConfig cfg = small_config({3, 3}, /*causal=*/false, /*dropout=*/0.3);
  auto model = make_model(cfg, Variant::Training);
  torch::serialize::OutputArchive out;
  write_model(out, model);
  const std::string bytes = save_bytes(out);

  // The largest tensor's bytes, found in the file by their first 64 bytes.
  torch::Tensor largest;
  for (const auto& p : model->named_parameters())
    if (!largest.defined() || p.value().numel() > largest.numel()) largest = p.value();
  const torch::Tensor data = largest.detach().contiguous();
  const size_t nbytes = data.numel() * data.element_size();
  ASSERT_GE(nbytes, 256u);
  const size_t at = bytes.find(std::string(static_cast<const char*>(data.data_ptr()), 64));
  ASSERT_NE(at, std::string::npos);
  {
    torch::serialize::InputArchive in;
    load_bytes(in, flip_byte_at(bytes, at + nbytes / 2));
    const ModelConfig read = read_model_config(in);  // the config is intact
    auto restored = make_model(read, Variant::Dense);
    const std::string msg = error_of([&] { read_model_weights(in, restored); });
    EXPECT_NE(msg.find("the model weights (model/weights/...) do not match the checksum"),
              std::string::npos) << msg;
    EXPECT_NE(msg.find("the file is damaged"), std::string::npos) << msg;
  }
  {  // The low byte of dropout's big-endian double in the pickle.
    const double dropout = 0.3;
    std::string be(8, '\0');
    for (int i = 0; i < 8; ++i) be[i] = reinterpret_cast<const char*>(&dropout)[7 - i];
    const size_t d = bytes.find(be);
    ASSERT_NE(d, std::string::npos);
    torch::serialize::InputArchive in;
    load_bytes(in, flip_byte_at(bytes, d + 7));
    const std::string msg = error_of([&] { read_model_config(in); });
    EXPECT_NE(msg.find("the model config values (model/config/...) do not match the checksum"),
              std::string::npos) << msg;
  }
  {  // The intact bytes read, in either variant.
    torch::serialize::InputArchive in;
    load_bytes(in, bytes);
    for (Variant v : {Variant::Training, Variant::Dense}) {
      auto restored = make_model(read_model_config(in), v);
      EXPECT_EQ(error_of([&] { read_model_weights(in, restored); }), "no error");
    }
  }
}

// Every family's checksum is independent of the order its variants register tensors in.
TEST(Checkpoint, ChecksumsHoldForEveryFamilyAndVariant) {
  for (const std::string& family : model_families()) {
    ModelConfig cfg;
    cfg.options = default_options(family);
    cfg.joints = test::tiny_joints();
    std::visit([](auto& o) {
      o.channels = std::is_same_v<std::decay_t<decltype(o)>, GcnAttentionOptions> ? 32 : 16;
    }, cfg.options);
    ASSERT_FALSE(find_config_problem(cfg)) << family;
    for (Variant written : {Variant::Training, Variant::Dense}) {
      auto model = make_model(cfg, written);
      torch::serialize::OutputArchive out;
      write_model(out, model);
      torch::serialize::InputArchive in;
      load_bytes(in, save_bytes(out));
      for (Variant read : {Variant::Training, Variant::Dense}) {
        auto restored = make_model(read_model_config(in), read);
        EXPECT_EQ(error_of([&] { read_model_weights(in, restored); }), "no error") << family;
      }
    }
  }
}

// A gcn_attention checkpoint written before joint_norm, self_term, dropout_first_block,
// modulation_blocks and attention_softmax existed (the format as that code wrote it: every other key, the config checksum over
// them, the weights) reads as the model it was trained as, checksum and weights included.
TEST(Checkpoint, OldGcnCheckpointWithoutTheNewKeysReadsAsItsOwnModel) {
  ModelConfig cfg = test::tiny_config("gcn_attention", 16, 32);
  GcnAttentionOptions& o = cfg.get<GcnAttentionOptions>();
  o.joint_norm = o.self_term = false;
  o.dropout_first_block = 0;
  o.modulation_blocks = 0;
  o.attention_softmax = false;
  o.dropout = 0.1;
  auto original = make_model(cfg, Variant::Training);
  test::randomise_batch_norms(*original, 4);

  const std::set<std::string> newer{"joint_norm", "self_term", "dropout_first_block", "modulation_blocks",
                                    "attention_softmax"};
  torch::serialize::OutputArchive out;
  Checksum sum;
  out.write("model/config/family", c10::IValue(std::string("gcn_attention")));
  sum.add(std::string("gcn_attention"));
  for_each_field(cfg.options, [&](const char* key, const auto& value, const char*, auto) {
    if (newer.count(key)) return;
    out.write(std::string("model/config/") + key, c10::IValue(value));
    sum.add(std::string(key));
    sum.add(value);
  });
  const JointLayout& j = cfg.joints;
  const std::vector<int64_t> parents(j.parents.begin(), j.parents.end()),
      left(j.joints_left.begin(), j.joints_left.end()), right(j.joints_right.begin(), j.joints_right.end());
  out.write("model/config/num_joints_in", c10::IValue(j.num_joints_in));
  out.write("model/config/num_joints_out", c10::IValue(j.num_joints_out));
  out.write("model/config/joint_parents", c10::IValue(parents));
  out.write("model/config/joints_left", c10::IValue(left));
  out.write("model/config/joints_right", c10::IValue(right));
  for (int64_t v : {j.num_joints_in, j.num_joints_out}) sum.add(v);
  for (const auto* v : {&j.parents, &j.joints_left, &j.joints_right}) sum.add(*v);
  out.write("model/config_checksum", c10::IValue(sum.value()));
  torch::serialize::OutputArchive weights;
  original->save(weights);
  out.write("model/weights", weights);

  torch::serialize::InputArchive in;
  load_bytes(in, save_bytes(out));
  const ModelConfig read = read_model_config(in);  // throws "damaged" on a checksum mismatch
  EXPECT_EQ(read, cfg) << "the old reading: joint_norm, self_term off, dropout after every block, no modulation, raw scores";
  auto restored = make_model(read, Variant::Dense);
  ASSERT_EQ(error_of([&] { read_model_weights(in, restored); }), "no error");
  auto dense = make_model(cfg, Variant::Dense);
  ASSERT_TRUE(test::copy_state(*original, *dense));
  dense->eval();
  restored->eval();
  torch::NoGradGuard no_grad;
  const auto x = random_input(2, 30, cfg, 5);
  EXPECT_TRUE(torch::equal(dense->forward(x), restored->forward(x)));

}

}  // namespace
}  // namespace liftkit::models
