// The model contract, run over every row of the family table with a tiny config of each:
// shapes for several T and B, too-short input rejected, Dense == Training on every window,
// checkpoint round trip, a seconds-long overfit. Then each family's own maths: published
// parameter counts, attention rows summing to 1, finite-difference gradients.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <functional>
#include <sstream>
#include <utility>

#include "core/error.h"
#include "data/h36m.h"
#include "models/gcn_attention.h"
#include "models/graph_attention.h"
#include "models/layers.h"
#include "models/model.h"
#include "tests/models/gradcheck.h"
#include "tests/models/model_test_util.h"

namespace liftkit::models {
namespace {

// GCNAttention at 32 channels: its narrowest block has channels / 8.
ModelConfig tiny(const std::string& family) { return test::tiny_config(family, 16, 32); }

// A kernel's gradients against the ATen composition's, each within tol relative to the
// composition's largest entry: a parameter's gradient sums over every graph (and node pair),
// where float rounding grows with the count.
void expect_gradients_close(const std::vector<torch::Tensor>& got, const std::vector<torch::Tensor>& want,
                            double tol, const std::string& where) {
  ASSERT_EQ(got.size(), want.size()) << where;
  for (size_t k = 0; k < got.size(); ++k) {
    const double scale = want[k].abs().max().item<double>();
    EXPECT_LE((got[k] - want[k]).abs().max().item<double>(), tol * (1.0 + scale))
        << where << ", gradient " << k << ", largest " << scale;
  }
}

// bf16 input (what a bf16 matmul hands on): the kernel's result is float32 and equals the
// composition on the same bf16 values, gradients included (they reach the input through the
// cast, in bf16).
void expect_bf16_input_mixes_in_float(const std::function<torch::Tensor(const torch::Tensor&)>& kernel,
                                      const std::function<torch::Tensor(const torch::Tensor&)>& composed,
                                      const torch::Tensor& input) {
  auto xb = input.to(torch::kBFloat16).requires_grad_();
  auto xb_ref = xb.detach().clone().requires_grad_();
  const torch::Tensor got = kernel(xb), want = composed(xb_ref);
  EXPECT_EQ(got.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::allclose(got, want, 2e-5, 2e-5));
  got.sum().backward();
  want.sum().backward();
  EXPECT_EQ(xb.grad().scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(torch::allclose(xb.grad().to(torch::kFloat), xb_ref.grad().to(torch::kFloat), 1e-2, 1e-2));
}

class FamilyContract : public ::testing::TestWithParam<std::string> {};

INSTANTIATE_TEST_SUITE_P(EveryFamily, FamilyContract, ::testing::ValuesIn(model_families()),
                         [](const auto& info) { return info.param; });

TEST_P(FamilyContract, ShapesForSeveralLengthsAndBatches) {
  const ModelConfig cfg = tiny(GetParam());
  auto dense = make_model(cfg, Variant::Dense);
  dense->eval();
  torch::NoGradGuard no_grad;
  const int64_t R = dense->receptive_field();
  EXPECT_EQ(R, 27);
  EXPECT_EQ(dense->geometry().past + dense->geometry().future + 1, R);
  for (int64_t b : {1, 3}) {
    for (int64_t t : {R, R + 1, R + 13}) {
      const auto y = dense->forward(test::random_input(b, t, cfg, 1));
      EXPECT_EQ(y.sizes(), (std::vector<int64_t>{b, t - R + 1, 5, 3})) << "B " << b << " T " << t;
    }
  }
  EXPECT_THROW(dense->forward(test::random_input(2, R - 1, cfg, 1)), c10::Error);
  EXPECT_THROW(dense->forward(torch::zeros({1, R, 4, 2})), c10::Error);  // wrong joint count

  auto training = make_model(cfg, Variant::Training);
  training->train();
  const auto y = training->forward(test::random_input(4, R, cfg, 2));
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{4, training->training_output_frames(), 5, 3}));
  EXPECT_THROW(training->forward(test::random_input(4, R + 1, cfg, 2)), c10::Error);
}

// Frame t of the Dense model equals the Training model on input frames [t, t + R): for
// graph_attention this is the window evaluation against the training-time forward.
TEST_P(FamilyContract, DenseEqualsTrainingOnEveryWindow) {
  const ModelConfig cfg = tiny(GetParam());
  torch::manual_seed(3);
  auto training = make_model(cfg, Variant::Training);
  auto dense = make_model(cfg, Variant::Dense);
  test::randomise_batch_norms(*training, 4);
  ASSERT_TRUE(test::copy_state(*training, *dense)) << "the variants' names or shapes differ";
  training->eval();
  dense->eval();
  torch::NoGradGuard no_grad;
  const int64_t R = training->receptive_field(), T = R + 20;
  const auto x = test::random_input(2, T, cfg, 5);
  const auto all = dense->forward(x);  // [2, T - R + 1, J, 3]
  double worst = 0;
  for (int64_t t = 0; t < T - R + 1; ++t) {
    const auto one = training->forward(x.narrow(1, t, R));  // [2, 1, J, 3]
    worst = std::max(worst, (one.squeeze(1) - all.select(1, t)).abs().max().item<double>());
  }
  EXPECT_LT(worst, 2e-5) << "largest difference over all windows";
  EXPECT_GT(all.abs().max().item<double>(), 1e-3) << "a zero output would pass trivially";
}

// Evaluation without autograd takes fused paths (folded BN, in-place ReLU, GCNAttention's
// graph conv + BN + ReLU in one pass and accumulated dilated taps); with autograd the plain
// ops run. Both variants, B = 1 and 3: the same outputs.
TEST_P(FamilyContract, InferencePathEqualsTheAutogradPath) {
  std::vector<ModelConfig> cfgs = {tiny(GetParam())};
  if (GetParam() == "gcn_attention") {  // BN per joint and channel, and shared over joints
    ModelConfig shared = cfgs[0];
    shared.get<GcnAttentionOptions>().joint_norm = false;
    cfgs.push_back(shared);
  }
  for (const ModelConfig& cfg : cfgs) {
    torch::manual_seed(8);
    for (Variant variant : {Variant::Dense, Variant::Training}) {
      auto model = make_model(cfg, variant);
      test::randomise_batch_norms(*model, 6);
      model->eval();
      const int64_t R = model->receptive_field();
      for (int64_t b : {1, 3}) {
        const auto x = test::random_input(b, variant == Variant::Dense ? R + 11 : R, cfg, 9);
        const auto with_grad = model->forward(x.clone().requires_grad_()).detach();
        torch::Tensor without;
        {
          c10::InferenceMode inference;
          without = model->forward(x);
        }
        const double diff = (with_grad - without).abs().max().item<double>();
        EXPECT_LT(diff, 2e-5 * std::max(1.0, with_grad.abs().max().item<double>()))
            << (variant == Variant::Dense ? "dense" : "training") << " B " << b;
        EXPECT_GT(with_grad.abs().max().item<double>(), 1e-3) << "a zero output would pass trivially";
      }
    }
  }
}

TEST_P(FamilyContract, CheckpointRoundTripGivesIdenticalOutputs) {
  const ModelConfig cfg = tiny(GetParam());
  torch::manual_seed(6);
  auto original = make_model(cfg, Variant::Training);
  test::randomise_batch_norms(*original, 7);
  torch::serialize::OutputArchive out;
  write_model(out, original);
  std::ostringstream bytes;
  out.save_to(bytes);

  torch::serialize::InputArchive in;
  std::istringstream is(bytes.str());
  in.load_from(is);
  const ModelConfig read = read_model_config(in);
  EXPECT_TRUE(read == cfg) << describe(read) << " vs " << describe(cfg);
  auto restored = make_model(read, Variant::Dense);
  read_model_weights(in, restored);
  auto dense = make_model(cfg, Variant::Dense);
  ASSERT_TRUE(test::copy_state(*original, *dense));
  dense->eval();
  restored->eval();
  torch::NoGradGuard no_grad;
  const auto x = test::random_input(1, 40, cfg, 8);
  EXPECT_TRUE(torch::equal(dense->forward(x), restored->forward(x)));
}

TEST_P(FamilyContract, TinyModelOverfitsAFewSamples) {
  ModelConfig cfg = tiny(GetParam());
  torch::manual_seed(9);
  auto model = make_model(cfg, Variant::Training);
  model->train();
  const int64_t R = model->receptive_field(), n = 16;
  const auto x = test::random_input(n, R, cfg, 10);
  const auto lift = torch::randn({10, 15}) * 0.3;
  const auto target = torch::tanh(x.select(1, R / 2).reshape({n, 10}).mm(lift)).view({n, 1, 5, 3});
  torch::optim::Adam opt(model->parameters(), torch::optim::AdamOptions(3e-3));
  double first = 0, last = 0;
  for (int step = 0; step < 150; ++step) {
    opt.zero_grad();
    const auto loss = (model->forward(x) - target).norm(2, -1).mean();
    loss.backward();
    opt.step();
    if (step == 0) first = loss.item<double>();
    last = loss.item<double>();
  }
  EXPECT_LT(last, first / 8) << "first " << first << " last " << last;
}

TEST_P(FamilyContract, UnknownKeysAndBadValuesAreRejected) {
  ModelConfig cfg = tiny(GetParam());
  std::visit([](auto& o) { o.dropout = 1.5; }, cfg.options);
  const auto problem = find_config_problem(cfg);
  ASSERT_TRUE(problem.has_value());
  EXPECT_EQ(problem->key, "dropout");
  EXPECT_THROW(make_model(cfg, Variant::Dense), UsageError);
}

// ---- Published configurations -------------------------------------------------------

ModelConfig published(const std::string& family) {
  ModelConfig cfg;
  cfg.options = default_options(family);
  cfg.joints = joint_layout(data::h36m17_skeleton());
  return cfg;
}

int64_t parameters_of(const ModelConfig& cfg) {
  torch::NoGradGuard no_grad;
  return count_parameters(*make_model(cfg, Variant::Dense));
}

TEST(PublishedConfigs, ParameterCounts) {
  ModelConfig vp = published("videopose3d");
  EXPECT_EQ(parameters_of(vp), 8555571);
  // graph_attention adds IntrinA (9x9 + 3x3) and a (2 x 1024, twice): 4,186.
  ModelConfig ga = published("graph_attention");
  EXPECT_EQ(parameters_of(ga), 8555571 + 81 + 9 + 2 * 2048);
  ga.get<GraphAttentionOptions>().attention = false;
  EXPECT_EQ(parameters_of(ga), 8555571 + 81 + 9);
  ga.get<GraphAttentionOptions>().attention = true;
  ga.get<GraphAttentionOptions>().intrinsic = false;
  EXPECT_EQ(parameters_of(ga), 8555571 + 2 * 2048);
  ga.get<GraphAttentionOptions>().attention = false;
  EXPECT_EQ(parameters_of(ga), 8555571) << "neither term: exactly the single-frame VideoPose3D";

  ModelConfig gcn = published("gcn_attention");
  const int64_t n = parameters_of(gcn);
  // Channels of the 8 graph convs: 64 + 128 + 256 + 256 + 4 x 512.
  const int64_t graph_channels = 64 + 128 + 256 + 256 + 4 * 512;
  // The published table (2,908,171), plus BN per joint (16 more joints' gamma and beta per
  // graph conv channel), the self weight gamma (one per graph conv channel) and the message
  // modulation m (17 per channel of the graph convs of blocks 0-6, modulation_blocks = 7).
  const int64_t full = 2908171 + 2 * 16 * graph_channels + graph_channels + 17 * (graph_channels - 512);
  EXPECT_EQ(n, full);
  EXPECT_EQ(full, 3037067);
  EXPECT_NEAR(static_cast<double>(n), 2.90e6, 0.05 * 2.90e6) << "the published budget";
  gcn.get<GcnAttentionOptions>().skeleton = false;  // A is a constant: no parameters
  EXPECT_EQ(parameters_of(gcn), full);
  gcn.get<GcnAttentionOptions>().intrinsic = false;
  EXPECT_EQ(parameters_of(gcn), full - 8 * 17 * 17);
  gcn.get<GcnAttentionOptions>().attention = false;
  EXPECT_EQ(parameters_of(gcn), full - 8 * 17 * 17 - 2 * graph_channels);
  gcn.get<GcnAttentionOptions>().attention_softmax = false;  // no parameters either way
  EXPECT_EQ(parameters_of(gcn), full - 8 * 17 * 17 - 2 * graph_channels);
  gcn.get<GcnAttentionOptions>().modulation_blocks = 8;
  EXPECT_GT(parameters_of(gcn) + 8 * 17 * 17 + 2 * graph_channels, 1.05 * 2.90e6)
      << "modulating the last block too leaves the budget: why the default is 7";
  gcn.get<GcnAttentionOptions>().modulation_blocks = 0;
  gcn.get<GcnAttentionOptions>().joint_norm = false;
  gcn.get<GcnAttentionOptions>().self_term = false;
  gcn.get<GcnAttentionOptions>().intrinsic = gcn.get<GcnAttentionOptions>().attention = true;
  EXPECT_EQ(parameters_of(gcn), 2908171) << "the published table without the three additions";
  gcn.get<GcnAttentionOptions>().channels = 128;
  EXPECT_LT(parameters_of(gcn), 300000) << "channels scales every block";
}

TEST(PublishedConfigs, GcnNeedsTheSkeletonUnlessAIsOff) {
  ModelConfig gcn = published("gcn_attention");
  gcn.joints.parents.clear();
  ASSERT_TRUE(find_config_problem(gcn).has_value());
  EXPECT_EQ(find_config_problem(gcn)->key, "skeleton");
  gcn.get<GcnAttentionOptions>().skeleton = false;
  EXPECT_FALSE(find_config_problem(gcn).has_value());
}

TEST(PublishedConfigs, GraphAttentionRejectsSingleFrameFields) {
  ModelConfig ga = published("graph_attention");
  ga.get<GraphAttentionOptions>().attention_layers = {2};  // after the last layer T' = 1
  ASSERT_TRUE(find_config_problem(ga).has_value());
  EXPECT_EQ(find_config_problem(ga)->key, "attention_layers");
  ga.get<GraphAttentionOptions>().attention_layers = {3};
  EXPECT_TRUE(find_config_problem(ga).has_value());
}

// ---- The attention maths --------------------------------------------------------------

TEST(Attention, RowsSumToOne) {
  torch::manual_seed(11);
  const auto x = torch::randn({6, 9, 8});
  const auto intrinsic = torch::randn({9, 9});
  const auto a = torch::randn({16});
  for (const auto& m : {frame_field_mixing(x, intrinsic, a, 0.2), frame_field_mixing(x, {}, a, 0.2),
                        frame_field_mixing(x, intrinsic, {}, 0.2)}) {
    EXPECT_TRUE(torch::allclose(m.sum(-1), torch::ones_like(m.sum(-1)), 1e-5, 1e-6));
    EXPECT_GE(m.min().item<double>(), 0.0);
  }
  const auto adjacency = skeleton_adjacency({-1, 0, 1, 0, 3});
  const auto z = torch::randn({7, 5, 8});
  const auto m = graph_conv_mixing(z, torch::randn({5, 5}), a, adjacency, 0.2);
  EXPECT_EQ(m.sizes(), (std::vector<int64_t>{7, 5, 5}));
  EXPECT_TRUE(torch::allclose(m.sum(-1), torch::ones({7, 5}), 1e-5, 1e-6));
  // attention_softmax: softmax_j(softmax_j(e) + IntrinA + A), e computed here from its definition.
  const auto links = torch::randn({5, 5});  // IntrinA
  torch::Tensor e = torch::empty({7, 5, 5});
  for (int64_t f = 0; f < 7; ++f)
    for (int64_t i = 0; i < 5; ++i)
      for (int64_t j = 0; j < 5; ++j)
        e[f][i][j] = torch::leaky_relu(torch::dot(a.slice(0, 0, 8), z[f][i]) + torch::dot(a.slice(0, 8, 16), z[f][j]), 0.2);
  const auto nested = graph_conv_mixing(z, links, a, adjacency, 0.2, /*attention_softmax=*/true);
  EXPECT_TRUE(torch::allclose(nested, torch::softmax(torch::softmax(e, -1) + links + adjacency, -1), 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(graph_conv_mixing(z, links, a, adjacency, 0.2),
                              torch::softmax(e + links + adjacency, -1), 1e-5, 1e-6))
      << "the raw scores";
  // No term: every joint averages all joints.
  const auto uniform = graph_conv_mixing(z, {}, {}, {}, 0.2);
  EXPECT_TRUE(torch::allclose(uniform, torch::full({5, 5}, 0.2)));
}

TEST(Attention, SkeletonAdjacencyHasSelfLoopsAndBones) {
  const auto a = skeleton_adjacency({-1, 0, 1, 0, 3});
  const auto expected = torch::tensor({1, 1, 0, 1, 0,  //
                                       1, 1, 1, 0, 0,  //
                                       0, 1, 1, 0, 0,  //
                                       1, 0, 0, 1, 1,  //
                                       0, 0, 0, 1, 1},
                                      torch::kFloat32)
                            .view({5, 5});
  EXPECT_TRUE(torch::equal(a, expected));
}

// The attention score: e_ij = LeakyReLU(a_left . h_i + a_right . h_j), checked element-wise.
TEST(Attention, PairLogitsMatchTheDefinition) {
  torch::manual_seed(12);
  const auto h = torch::randn({2, 4, 3}, torch::kDouble);
  const auto a = torch::randn({6}, torch::kDouble);
  const auto e = pair_attention_logits(h, a, 0.2);
  for (int64_t n = 0; n < 2; ++n)
    for (int64_t i = 0; i < 4; ++i)
      for (int64_t j = 0; j < 4; ++j) {
        const double s = (a.narrow(0, 0, 3) * h[n][i]).sum().item<double>() +
                         (a.narrow(0, 3, 3) * h[n][j]).sum().item<double>();
        EXPECT_NEAR(e[n][i][j].item<double>(), s > 0 ? s : 0.2 * s, 1e-12);
      }
}

TEST(Gradients, MixNodesSharedAndPerGraph) {
  torch::manual_seed(13);
  auto x = torch::randn({5, 4, 7}, torch::kDouble).requires_grad_();
  auto m = torch::softmax(torch::randn({5, 4, 4}, torch::kDouble), -1).requires_grad_();
  auto shared = torch::randn({4, 4}, torch::kDouble).requires_grad_();
  EXPECT_TRUE(testing::gradcheck([](const auto& in) { return mix_nodes(in[0], in[1]); }, {m, x}));
  EXPECT_TRUE(testing::gradcheck([](const auto& in) { return mix_nodes(in[0], in[1]); }, {shared, x}));
  // Against ATen's batched matmul.
  EXPECT_TRUE(torch::allclose(mix_nodes(m, x), torch::matmul(m, x), 1e-12, 1e-12));
  EXPECT_TRUE(torch::allclose(mix_nodes(shared, x), torch::matmul(shared, x), 1e-12, 1e-12));
}

TEST(Gradients, MixNodesScaled) {
  // GCNAttention's fused graph conv: sum_j M_ij (s_j * x_j) + g * x_i, with and without each
  // of s and g, per-graph and shared M; gradients by finite differences and values against
  // the same arithmetic in ATen ops. N = 70 graphs: more than the backward's 64 chunks, so
  // some chunks hold two graphs and their accumulators sum over both.
  torch::manual_seed(15);
  auto x = torch::randn({70, 4, 3}, torch::kDouble).requires_grad_();
  auto m = torch::softmax(torch::randn({70, 4, 4}, torch::kDouble), -1).requires_grad_();
  auto shared = torch::randn({4, 4}, torch::kDouble).requires_grad_();
  auto s = (1.0 + 0.5 * torch::randn({4, 3}, torch::kDouble)).requires_grad_();
  auto g = torch::randn({3}, torch::kDouble).requires_grad_();
  for (const auto& mm : {m, shared}) {
    for (int variant = 0; variant < 4; ++variant) {
      const torch::Tensor sv = variant & 1 ? s : torch::Tensor(), gv = variant & 2 ? g : torch::Tensor();
      std::vector<torch::Tensor> in = {mm, x};
      if (sv.defined()) in.push_back(sv);
      if (gv.defined()) in.push_back(gv);
      auto f = [&](const std::vector<torch::Tensor>& t) {
        return mix_nodes_scaled(t[0], t[1], sv.defined() ? t[2] : torch::Tensor(),
                                gv.defined() ? t[sv.defined() ? 3 : 2] : torch::Tensor());
      };
      EXPECT_TRUE(testing::gradcheck(f, in)) << "variant " << variant << ", M " << mm.sizes();
      torch::Tensor want = torch::matmul(mm, sv.defined() ? x * sv : x);
      if (gv.defined()) want = want + x * gv;
      EXPECT_TRUE(torch::allclose(f(in), want, 1e-12, 1e-12)) << "variant " << variant;
    }
  }
  // float32 (the training path) against the same in ATen.
  const auto xf = x.detach().to(torch::kFloat), mf = m.detach().to(torch::kFloat);
  const auto sf = s.detach().to(torch::kFloat), gf = g.detach().to(torch::kFloat);
  EXPECT_TRUE(torch::allclose(mix_nodes_scaled(mf, xf, sf, gf), torch::matmul(mf, xf * sf) + xf * gf, 1e-5, 1e-5));
}

TEST(MixNodesScaled, ChannelBlocksAndTheirTailEqualTheComposedOps) {
  // The weighted sums run on blocks of 4 vectors of channels (64 floats, 32 doubles), then
  // single vectors (16 / 8), then the last channels in memory: C = 40, 64, 101 and 160 reach
  // every path for both types, in both directions (out = M y + g x forward; M^T grad backward).
  // The forward's sums run 4 outputs at a time, then one by one: V = 17 leaves one, V = 5 one
  // after a single group of 4. M per graph [N, V, V] and shared by all graphs [V, V].
  torch::manual_seed(22);
  const int64_t n = 70;
  for (const int64_t v : {17, 5})
  for (const bool shared : {false, true})
  for (const auto type : {torch::kFloat, torch::kDouble})
    for (const int64_t c : {40, 64, 101, 160}) {
      const double tol = type == torch::kDouble ? 1e-10 : 2e-5;
      const auto x0 = torch::randn({n, v, c}, type);
      const auto m0 = shared ? torch::softmax(torch::randn({v, v}, type), -1)
                             : torch::softmax(torch::randn({n, v, v}, type), -1);
      const auto s0 = 1.0 + 0.3 * torch::randn({v, c}, type);
      const auto g0 = torch::randn({c}, type);
      const auto upstream = torch::randn({n, v, c}, type);
      std::vector<std::vector<torch::Tensor>> grads;
      std::vector<torch::Tensor> outs;
      for (int path = 0; path < 2; ++path) {
        auto x = x0.clone().requires_grad_();
        auto m = m0.clone().requires_grad_();
        auto s = s0.clone().requires_grad_();
        auto g = g0.clone().requires_grad_();
        const torch::Tensor out = path == 0 ? mix_nodes_scaled(m, x, s, g) : torch::matmul(m, x * s) + x * g;
        (out * upstream).sum().backward();
        outs.push_back(out.detach());
        grads.push_back({x.grad(), m.grad(), s.grad(), g.grad()});
      }
      const std::string where = "V = " + std::to_string(v) + (shared ? ", shared M" : ", M per graph") +
                                ", C = " + std::to_string(c) + ", " + std::string(c10::toString(type));
      EXPECT_TRUE(torch::allclose(outs[0], outs[1], tol, tol)) << where;
      expect_gradients_close(grads[0], grads[1], tol, where + " (gradients x, M, s, g)");
      // No self term (the blocks start from zero) and the inference pass with BN and ReLU.
      EXPECT_TRUE(torch::allclose(mix_nodes(m0, x0), torch::matmul(m0, x0), tol, tol)) << where;
      const auto scale = 1.0 + 0.2 * torch::randn({v, c}, type), shift = 0.1 * torch::randn({v, c}, type);
      EXPECT_TRUE(torch::allclose(mix_nodes_scaled_affine_relu(m0, x0, s0, g0, scale, shift),
                                  torch::relu((torch::matmul(m0, x0 * s0) + x0 * g0) * scale + shift), tol, tol))
          << where;
    }
}

TEST(MixNodesScaledAffineRelu, EqualsTheComposedOpsAndRefusesGradients) {
  torch::manual_seed(16);
  const auto x = torch::randn({70, 5, 6}), m = torch::softmax(torch::randn({70, 5, 5}), -1);
  const auto s = 1.0 + 0.5 * torch::randn({5, 6}), g = torch::randn({6});
  for (const auto& [scale, shift] : {std::pair{torch::randn({5, 6}), torch::randn({5, 6})},
                                     std::pair{torch::randn({6}), torch::randn({6})}}) {
    const auto want = torch::relu((torch::matmul(m, x * s) + x * g) * scale + shift);
    const auto got = mix_nodes_scaled_affine_relu(m, x, s, g, scale, shift);
    EXPECT_TRUE(torch::allclose(got, want, 1e-5, 1e-5)) << "scale " << scale.sizes();
    EXPECT_GT((got == 0).sum().item<int64_t>(), 0) << "the ReLU must clip something";
    EXPECT_TRUE(torch::allclose(mix_nodes_scaled_affine_relu(m[0], x, {}, {}, scale, shift),
                                torch::relu(torch::matmul(m[0], x) * scale + shift), 1e-5, 1e-5));
  }
  EXPECT_THROW(mix_nodes_scaled_affine_relu(m, x, s, g, torch::randn({4, 6}), torch::randn({4, 6})), c10::Error);
  EXPECT_THROW(mix_nodes_scaled_affine_relu(m, x, s.clone().requires_grad_(), g, torch::ones({6}), torch::zeros({6})),
               c10::Error);
}

TEST(Gradients, FrameFieldAttentionBlock) {
  torch::manual_seed(14);
  auto x = torch::randn({3, 9, 4}, torch::kDouble).requires_grad_();
  auto intrinsic = (torch::eye(9, torch::kDouble) + 0.3 * torch::randn({9, 9}, torch::kDouble)).requires_grad_();
  auto a = torch::randn({8}, torch::kDouble).requires_grad_();
  auto block = [](const std::vector<torch::Tensor>& in) {
    return mix_nodes(frame_field_mixing(in[0], in[1], in[2], 0.2), in[0]);
  };
  EXPECT_TRUE(testing::gradcheck(block, {x, intrinsic, a}));
  auto attention_only = [](const std::vector<torch::Tensor>& in) {
    return mix_nodes(frame_field_mixing(in[0], {}, in[1], 0.2), in[0]);
  };
  EXPECT_TRUE(testing::gradcheck(attention_only, {x, a}));
}

// frame_field_attention_fused (the frame-field attention block as one node) against the ATen
// ops it replaces: frame_field_mixing's scores, softmaxes and products, then matmul(M, x).
torch::Tensor frame_field_composed(const torch::Tensor& x, const torch::Tensor& intrinsic, const torch::Tensor& a) {
  const torch::Tensor m = frame_field_mixing(x, intrinsic, a, 0.2);
  return torch::matmul(m, x.to(m.scalar_type()));  // bf16 x: mixed in float32, as the kernel
}

TEST(Gradients, FrameFieldAttentionFusedByFiniteDifferences) {
  torch::manual_seed(19);
  const auto dbl = torch::kDouble;
  for (const int64_t v : {9, 3}) {
    auto x = torch::randn({3, v, 4}, dbl).requires_grad_();
    auto intrinsic = (torch::eye(v, dbl) + 0.3 * torch::randn({v, v}, dbl)).requires_grad_();
    auto a = torch::randn({8}, dbl).requires_grad_();
    auto block = [](const std::vector<torch::Tensor>& in) {
      return frame_field_attention_fused(in[0], in[1], in[2], 0.2);
    };
    EXPECT_TRUE(testing::gradcheck(block, {x, intrinsic, a})) << "V = " << v;
    auto attention_only = [](const std::vector<torch::Tensor>& in) {
      return frame_field_attention_fused(in[0], {}, in[1], 0.2);
    };
    EXPECT_TRUE(testing::gradcheck(attention_only, {x, a})) << "V = " << v;
  }
}

TEST(FrameFieldAttentionFused, EqualsTheComposedOpsInValueAndGradient) {
  // Odd sizes; N = 70 samples, more than the backward's 64 chunks, so chunks sum two.
  torch::manual_seed(20);
  const int64_t n = 70, c = 37;
  for (const int64_t v : {9, 3, 17})  // 17: the kernel's 16-node paths (GraphConvFused's test)
    for (const auto type : {torch::kDouble, torch::kFloat})
      for (const bool with_intrinsic : {true, false}) {
        const double tol = type == torch::kDouble ? 1e-10 : 2e-5;
        const auto x0 = torch::randn({n, v, c}, type);
        const auto intrinsic0 = torch::eye(v, type) * 2.0 + 0.5 * torch::randn({v, v}, type);
        const auto a0 = torch::randn({2 * c}, type) * 0.3;
        const auto upstream = torch::randn({n, v, c}, type);
        std::vector<std::vector<torch::Tensor>> grads;
        std::vector<torch::Tensor> outs;
        for (int path = 0; path < 2; ++path) {
          auto x = x0.clone().requires_grad_();
          auto intrinsic = with_intrinsic ? intrinsic0.clone().requires_grad_() : torch::Tensor();
          auto a = a0.clone().requires_grad_();
          const torch::Tensor out = path == 0 ? frame_field_attention_fused(x, intrinsic, a, 0.2)
                                              : frame_field_composed(x, intrinsic, a);
          ASSERT_TRUE(out.defined());
          (out * upstream).sum().backward();
          outs.push_back(out.detach());
          grads.push_back({x.grad(), a.grad()});
          if (with_intrinsic) grads.back().push_back(intrinsic.grad());
        }
        const std::string where = "V = " + std::to_string(v) + (with_intrinsic ? " with" : " without") +
                                  " IntrinA, " + std::string(c10::toString(type));
        EXPECT_TRUE(torch::allclose(outs[0], outs[1], tol, tol)) << where;
        expect_gradients_close(grads[0], grads[1], tol, where + " (gradients x, a, IntrinA)");
      }
  EXPECT_THROW(frame_field_attention_fused(torch::randn({2, 3, 4}), {}, torch::randn({6}), 0.2), c10::Error);
  EXPECT_THROW(frame_field_attention_fused(torch::randn({2, 3, 4}), torch::eye(4), torch::randn({8}), 0.2),
               c10::Error);
}

TEST(FrameFieldAttentionFused, Bf16InputMixesInFloatAndGradientsDoNotDependOnThreads) {
  torch::manual_seed(21);
  const int64_t n = 130, v = 9, c = 24;
  const auto xf = torch::randn({n, v, c});
  const auto intrinsic = torch::eye(v) * 2.0 + 0.5 * torch::randn({v, v});
  const auto a = torch::randn({2 * c}) * 0.3;
  expect_bf16_input_mixes_in_float([&](const torch::Tensor& x) { return frame_field_attention_fused(x, intrinsic, a, 0.2); },
                                   [&](const torch::Tensor& x) { return frame_field_composed(x, intrinsic, a); }, xf);
  const int threads = at::get_num_threads();
  std::vector<torch::Tensor> runs;
  for (int k : {1, 2}) {
    at::set_num_threads(k);
    auto x = xf.clone().requires_grad_();
    auto i = intrinsic.clone().requires_grad_();
    auto av = a.clone().requires_grad_();
    (frame_field_attention_fused(x, i, av, 0.2) * xf).sum().backward();
    runs.push_back(torch::cat({x.grad().flatten(), i.grad().flatten(), av.grad()}));
  }
  at::set_num_threads(threads);
  EXPECT_TRUE(torch::equal(runs[0], runs[1]));
}

// frame_attention_bn_relu_dropout (a frame-field attention layer of training as one node)
// against the ops it replaces: batch_norm_rows, frame_field_attention_fused, relu_dropout.
struct AttentionLayerUnderTest {
  torch::nn::BatchNorm1d bn;
  torch::Tensor intrinsic, a;
};
AttentionLayerUnderTest attention_layer(int64_t v, int64_t c, torch::ScalarType type, bool with_intrinsic,
                                        const AttentionLayerUnderTest* like = nullptr) {
  AttentionLayerUnderTest t{torch::nn::BatchNorm1d(torch::nn::BatchNorm1dOptions(c).momentum(0.1)), {}, {}};
  t.bn->to(type);
  torch::NoGradGuard no_grad;
  if (like) {
    t.bn->weight.copy_(like->bn->weight);
    t.bn->bias.copy_(like->bn->bias);
    t.bn->running_mean.copy_(like->bn->running_mean);
    t.bn->running_var.copy_(like->bn->running_var);
    t.a = like->a.detach().clone().requires_grad_();
    if (like->intrinsic.defined()) t.intrinsic = like->intrinsic.detach().clone().requires_grad_();
    return t;
  }
  t.bn->weight.uniform_(0.5, 1.5);
  t.bn->bias.normal_(0.0, 0.3);
  t.bn->running_mean.normal_(0.0, 1.0);
  t.a = (torch::randn({2 * c}, type) * 0.3).requires_grad_();
  if (with_intrinsic) t.intrinsic = (torch::eye(v, type) * 2.0 + 0.5 * torch::randn({v, v}, type)).requires_grad_();
  return t;
}
torch::Tensor attention_layer_composed(const torch::Tensor& rows, AttentionLayerUnderTest& t, int64_t v, double p,
                                       uint64_t seed) {
  const int64_t c = rows.size(1);
  const torch::Tensor normalised = batch_norm_rows(rows, t.bn).view({-1, v, c});
  const torch::Tensor mixed = frame_field_attention_fused(normalised, t.intrinsic, t.a, 0.2);
  return relu_dropout_seeded(mixed.reshape({-1, c}), p, seed);
}

TEST(FrameAttentionLayer, EqualsTheComposedOpsInValueGradientAndRunningStatistics) {
  // Odd sizes; N = 70 graphs, more than the backward's 64 chunks, so chunks sum two.
  torch::manual_seed(22);
  const int64_t n = 70, c = 37;
  for (const int64_t v : {9, 3, 17})
    for (const auto type : {torch::kDouble, torch::kFloat})
      for (const bool with_intrinsic : {true, false})
        for (const double p : {0.0, 0.25}) {
          const double tol = type == torch::kDouble ? 1e-10 : 5e-5;
          const auto rows0 = torch::randn({n * v, c}, type) * 2.0 + 0.5;
          const auto upstream = torch::randn({n * v, c}, type);
          AttentionLayerUnderTest first = attention_layer(v, c, type, with_intrinsic);
          std::vector<torch::Tensor> outs, running;
          std::vector<std::vector<torch::Tensor>> grads;
          for (int path = 0; path < 2; ++path) {
            AttentionLayerUnderTest t = attention_layer(v, c, type, with_intrinsic, &first);
            auto rows = rows0.clone().requires_grad_();
            const torch::Tensor out =
                path == 0 ? frame_attention_bn_relu_dropout_seeded(rows, t.bn, t.intrinsic, t.a, 0.2, v, p, 5)
                          : attention_layer_composed(rows, t, v, p, 5);
            ASSERT_TRUE(out.defined());
            (out * upstream).sum().backward();
            outs.push_back(out.detach());
            grads.push_back({rows.grad(), t.bn->weight.grad(), t.bn->bias.grad(), t.a.grad()});
            if (with_intrinsic) grads.back().push_back(t.intrinsic.grad());
            running.push_back(torch::cat({t.bn->running_mean, t.bn->running_var}));
            EXPECT_EQ(t.bn->num_batches_tracked.item<int64_t>(), 1);
          }
          const std::string where = "V = " + std::to_string(v) + (with_intrinsic ? " with" : " without") +
                                    " IntrinA, p = " + std::to_string(p) + ", " + std::string(c10::toString(type));
          EXPECT_TRUE(torch::allclose(outs[0], outs[1], tol, tol)) << where;
          EXPECT_GT((outs[0] == 0).sum().item<int64_t>(), n * v * c / 10) << where << ": the ReLU must clip";
          EXPECT_TRUE(torch::allclose(running[0], running[1], tol, tol)) << where << " (running statistics)";
          expect_gradients_close(grads[0], grads[1], tol, where + " (gradients rows, gamma, beta, a, IntrinA)");
        }
}

TEST(FrameAttentionLayer, GradientMatchesFiniteDifferences) {
  // Every input's gradient: rows, a, the BN's gamma and beta (the node reads bn->weight and
  // bn->bias, so they point at the checked tensors) and IntrinA where it is on.
  torch::manual_seed(23);
  const auto dbl = torch::kDouble;
  for (const int64_t v : {9, 3})
    for (const bool with_intrinsic : {true, false})
      for (const double p : {0.25, 0.0}) {
        AttentionLayerUnderTest t = attention_layer(v, 5, dbl, with_intrinsic);
        auto rows = (torch::randn({4 * v, 5}, dbl) + 0.3).requires_grad_();
        const torch::Tensor gamma = t.bn->weight.detach().clone().requires_grad_();
        const torch::Tensor beta = t.bn->bias.detach().clone().requires_grad_();
        std::vector<torch::Tensor> in = {rows, t.a, gamma, beta};
        if (with_intrinsic) in.push_back(t.intrinsic);
        auto layer = [&](const std::vector<torch::Tensor>& x) {
          t.bn->weight = x[2];
          t.bn->bias = x[3];
          return frame_attention_bn_relu_dropout_seeded(x[0], t.bn, with_intrinsic ? x[4] : torch::Tensor(), x[1],
                                                        0.2, v, p, 9);
        };
        EXPECT_TRUE(testing::gradcheck(layer, in))
            << "V = " << v << (with_intrinsic ? " with" : " without") << " IntrinA, p = " << p;
      }
}

TEST(FrameAttentionLayer, DeclinesWhereTheComposedOpsRun) {
  torch::manual_seed(24);
  AttentionLayerUnderTest t = attention_layer(3, 8, torch::kFloat, true);
  const auto rows = torch::randn({12, 8});
  EXPECT_TRUE(frame_attention_bn_relu_dropout(rows, t.bn, t.intrinsic, t.a, 0.2, 3, 0.25).defined());
  const torch::Tensor bf16_rows = rows.to(torch::kBFloat16);
  EXPECT_FALSE(frame_attention_bn_relu_dropout(bf16_rows, t.bn, t.intrinsic, t.a, 0.2, 3, 0.0).defined())
      << "bf16 rows take the composition";
  t.bn->eval();
  EXPECT_FALSE(frame_attention_bn_relu_dropout(rows, t.bn, t.intrinsic, t.a, 0.2, 3, 0.0).defined())
      << "an eval-mode BN takes the composition";
  t.bn->train();
  EXPECT_THROW(frame_attention_bn_relu_dropout(torch::randn({13, 8}), t.bn, t.intrinsic, t.a, 0.2, 3, 0.0), c10::Error)
      << "rows that are not whole graphs";
  EXPECT_THROW(frame_attention_bn_relu_dropout(rows, t.bn, t.intrinsic, torch::randn({8}), 0.2, 3, 0.0), c10::Error);
}

// graph_conv_fused against the ATen ops it replaces on the CPU: graph_conv_mixing's logits and
// softmaxes, then matmul(M, s * z) + g * z. Absent terms are undefined.
struct GraphTermsUnderTest {
  torch::Tensor intrinsic, a, adjacency, s, g;
  bool attention_softmax = true;
};
torch::Tensor graph_conv_composed(const torch::Tensor& z, const GraphTermsUnderTest& t) {
  const torch::Tensor m = graph_conv_mixing(z, t.intrinsic, t.a, t.adjacency, 0.2, t.attention_softmax);
  const torch::Tensor zf = z.to(m.scalar_type());  // bf16 z: mixed in float32, as the kernel
  torch::Tensor out = torch::matmul(m, t.s.defined() ? zf * t.s.to(zf.scalar_type()) : zf);
  return t.g.defined() ? out + zf * t.g.to(zf.scalar_type()) : out;
}
torch::Tensor graph_conv_kernel(const torch::Tensor& z, const GraphTermsUnderTest& t) {
  return graph_conv_fused(z, t.intrinsic, t.a, t.adjacency, 0.2, t.attention_softmax, t.s, t.g);
}
// Every combination of the six switches (attention, its softmax, IntrinA, A, modulation,
// self term), skipping "softmax without attention", which is the same as without.
std::vector<int> graph_variants() {
  std::vector<int> out;
  for (int variant = 0; variant < 64; ++variant)
    if ((variant & 1) || !(variant & 2)) out.push_back(variant);
  return out;
}
GraphTermsUnderTest graph_terms_for(int variant, const std::vector<torch::Tensor>& p) {
  GraphTermsUnderTest t;
  if (variant & 1) t.a = p[1];
  t.attention_softmax = (variant & 2) != 0;
  if (variant & 4) t.intrinsic = p[0];
  if (variant & 8) t.adjacency = p[2];
  if (variant & 16) t.s = p[3];
  if (variant & 32) t.g = p[4];
  return t;
}

TEST(Gradients, GraphConvFusedByFiniteDifferences) {
  torch::manual_seed(16);
  const int64_t v = 5, c = 3;
  const auto dbl = torch::kDouble;
  auto z = torch::randn({3, v, c}, dbl).requires_grad_();
  const std::vector<torch::Tensor> p = {(0.5 * torch::randn({v, v}, dbl)).requires_grad_(),
                                        torch::randn({2 * c}, dbl).requires_grad_(),
                                        skeleton_adjacency({-1, 0, 1, 0, 3}).to(dbl),
                                        (1.0 + 0.3 * torch::randn({v, c}, dbl)).requires_grad_(),
                                        torch::randn({c}, dbl).requires_grad_()};
  for (int variant : graph_variants()) {
    const GraphTermsUnderTest t = graph_terms_for(variant, p);
    std::vector<torch::Tensor> in = {z};
    for (const torch::Tensor* q : {&t.intrinsic, &t.a, &t.s, &t.g})
      if (q->defined()) in.push_back(*q);
    auto f = [&](const std::vector<torch::Tensor>& x) {
      GraphTermsUnderTest u = t;
      size_t k = 1;
      for (torch::Tensor* q : {&u.intrinsic, &u.a, &u.s, &u.g})
        if (q->defined()) *q = x[k++];
      return graph_conv_kernel(x[0], u);
    };
    EXPECT_TRUE(testing::gradcheck(f, in)) << "variant " << variant;
  }
}

TEST(Gradients, GraphConvFusedBy16NodesByFiniteDifferences) {
  // V = 17: the 16-node paths of the kernels (dots16, transposed row softmaxes) and the node
  // past them; C = 18: one block of 16 channels and two past it. Every term on, attention
  // with and without its softmax.
  torch::manual_seed(23);
  const int64_t v = 17, c = 18;
  const auto dbl = torch::kDouble;
  auto z = torch::randn({2, v, c}, dbl).requires_grad_();
  auto intrinsic = (torch::eye(v, dbl) + 0.5 * torch::randn({v, v}, dbl)).requires_grad_();
  auto a = (0.3 * torch::randn({2 * c}, dbl)).requires_grad_();
  auto s = (1.0 + 0.3 * torch::randn({v, c}, dbl)).requires_grad_();
  auto g = torch::randn({c}, dbl).requires_grad_();
  const torch::Tensor adjacency = torch::eye(v, dbl);
  for (const bool softmax : {true, false}) {
    auto f = [&](const std::vector<torch::Tensor>& x) {
      return graph_conv_fused(x[0], x[1], x[2], adjacency, 0.2, softmax, x[3], x[4]);
    };
    EXPECT_TRUE(testing::gradcheck(f, {z, intrinsic, a, s, g})) << "attention softmax " << softmax;
  }
}

TEST(GraphConvFused, EqualsTheComposedOpsInValueAndGradient) {
  // Odd sizes; N = 70 graphs, more than the backward's 64 chunks, so chunks sum two graphs.
  // V >= 16 takes the kernels' 16-node paths (the dots 16 nodes at a time and their lane
  // sums, the row softmaxes' 16 x 16 transposes): V = 17 with one node past them, V = 16
  // with none and V = 33 with two blocks of 16; V = 5 and 3 the paths under 16 nodes. The
  // mixing's sums run 4 outputs at a time, then one by one: V = 17, 33 and 5 leave one, V = 3
  // has only those, V = 16 none. C = 37 and 20 leave channels past the last 16 (C = 37: two
  // vectors, then 5), C = 64 is one block of 4 vectors, C = 101 one block, two vectors and
  // 5, C = 130 two blocks and 2.
  torch::manual_seed(17);
  const int64_t n = 70;
  for (const auto& [v, c] :
       {std::pair<int64_t, int64_t>{17, 37}, {16, 20}, {33, 64}, {5, 101}, {3, 130}, {17, 101}})
  for (const auto type : {torch::kDouble, torch::kFloat}) {
    const double tol = type == torch::kDouble ? 1e-10 : 2e-5;
    const auto z0 = torch::randn({n, v, c}, type);
    const std::vector<torch::Tensor> p0 = {torch::eye(v, type) * 4.0 + 0.5 * torch::randn({v, v}, type),
                                           torch::randn({2 * c}, type) * 0.3, torch::eye(v, type),
                                           1.0 + 0.3 * torch::randn({v, c}, type), torch::randn({c}, type)};
    const auto upstream = torch::randn({n, v, c}, type);
    for (int variant : graph_variants()) {
      std::vector<std::vector<torch::Tensor>> grads;
      std::vector<torch::Tensor> outs;
      for (int path = 0; path < 2; ++path) {
        auto z = z0.clone().requires_grad_();
        std::vector<torch::Tensor> p;
        for (const auto& q : p0) p.push_back(q.clone().requires_grad_());
        const GraphTermsUnderTest t = graph_terms_for(variant, p);
        const torch::Tensor out = path == 0 ? graph_conv_kernel(z, t) : graph_conv_composed(z, t);
        ASSERT_TRUE(out.defined());
        (out * upstream).sum().backward();
        outs.push_back(out.detach());
        std::vector<torch::Tensor> g = {z.grad()};
        for (const torch::Tensor* q : {&t.intrinsic, &t.a, &t.s, &t.g})
          if (q->defined()) g.push_back(q->grad());
        grads.push_back(g);
      }
      EXPECT_TRUE(torch::allclose(outs[0], outs[1], tol, tol))
          << "V = " << v << ", C = " << c << ", variant " << variant << " " << type;
      // a's gradient sums 70 x V x V terms.
      std::ostringstream where;
      where << "V = " << v << ", C = " << c << ", variant " << variant << " " << type << " (gradient 0 = z)";
      expect_gradients_close(grads[0], grads[1], tol, where.str());
    }
  }
}

TEST(GraphConvFused, Bf16InputMixesInFloatAndGradientsDoNotDependOnThreads) {
  torch::manual_seed(18);
  const int64_t n = 130, v = 17, c = 24;
  const auto zf = torch::randn({n, v, c});
  GraphTermsUnderTest t{torch::eye(v) * 4.0, torch::randn({2 * c}) * 0.3, torch::eye(v),
                        1.0 + 0.3 * torch::randn({v, c}), torch::randn({c}), true};
  expect_bf16_input_mixes_in_float([&](const torch::Tensor& z) { return graph_conv_kernel(z, t); },
                                   [&](const torch::Tensor& z) { return graph_conv_composed(z, t); }, zf);
  // The parameter gradients are summed per chunk of graphs in chunk order: 1 and 2 threads
  // give the same bits.
  const int threads = at::get_num_threads();
  std::vector<torch::Tensor> runs;
  for (int k : {1, 2}) {
    at::set_num_threads(k);
    auto z = zf.clone().requires_grad_();
    GraphTermsUnderTest u = t;
    u.intrinsic = t.intrinsic.clone().requires_grad_();
    u.a = t.a.clone().requires_grad_();
    u.s = t.s.clone().requires_grad_();
    u.g = t.g.clone().requires_grad_();
    (graph_conv_kernel(z, u) * zf).sum().backward();
    runs.push_back(torch::cat({z.grad().flatten(), u.intrinsic.grad().flatten(), u.a.grad(), u.s.grad().flatten(),
                               u.g.grad()}));
  }
  at::set_num_threads(threads);
  EXPECT_TRUE(torch::equal(runs[0], runs[1]));
}

TEST(Gradients, GraphConvolution) {
  torch::manual_seed(15);
  auto x = torch::randn({4, 5, 3}, torch::kDouble).requires_grad_();
  auto w = torch::randn({6, 3}, torch::kDouble).requires_grad_();
  auto intrinsic = (0.5 * torch::randn({5, 5}, torch::kDouble)).requires_grad_();
  auto a = torch::randn({12}, torch::kDouble).requires_grad_();
  const auto adjacency = skeleton_adjacency({-1, 0, 1, 0, 3}).to(torch::kDouble);
  auto conv = [&](const std::vector<torch::Tensor>& in) {
    return graph_conv(in[0], in[1], in[2], in[3], adjacency, 0.2);
  };
  EXPECT_TRUE(testing::gradcheck(conv, {x, w, intrinsic, a}));
  // With the self term, the message modulation and Atten as a softmax (the defaults).
  auto gamma = torch::randn({6}, torch::kDouble).requires_grad_();
  auto m = (1.0 + 0.3 * torch::randn({5, 6}, torch::kDouble)).requires_grad_();
  auto full = [&](const std::vector<torch::Tensor>& in) {
    return graph_conv(in[0], in[1], in[2], in[3], adjacency, 0.2, in[4], in[5], /*attention_softmax=*/true);
  };
  EXPECT_TRUE(testing::gradcheck(full, {x, w, intrinsic, a, gamma, m}));
}

}  // namespace
}  // namespace liftkit::models
