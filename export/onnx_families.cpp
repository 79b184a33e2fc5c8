// The three families as ONNX graphs. Layouts: VideoPose3D and graph attention run
// channels-first [B, C, T] through Conv; GCNAttention keeps rows [B, T, J, C] for its
// per-frame graph ops (MatMul over C) and visits [B, C, T, J] only for temporal Convs.
#include "export/onnx_families.h"

#include <fmt/format.h>

#include <limits>

#include "core/error.h"
#include "models/gcn_attention.h"

namespace liftkit::exporting {
namespace {

constexpr int64_t kToEnd = std::numeric_limits<int64_t>::max();

// conv -> BN as one Conv: weight scaled per output channel, the BN shift as the bias.
std::string conv_bn(OnnxGraph& g, const ExportSource& src, const std::string& x, const std::string& conv,
                    const std::string& bn, int64_t dilation, int64_t stride) {
  const models::BatchNormAffine a = src.bn(bn);
  const torch::Tensor w = models::fold_scale(src.at(conv + ".weight"), a.scale);
  return g.op("Conv", {x, g.constant(conv + ".folded_weight", w), g.constant(bn + ".folded_bias", a.shift)},
              {{"kernel_shape", std::vector<int64_t>{w.size(2)}},
               {"dilations", std::vector<int64_t>{dilation}},
               {"strides", std::vector<int64_t>{stride}}});
}

// [B, T, J, 2] -> [B, 2J, T]
std::string channels_first(OnnxGraph& g, const std::string& x, int64_t joints) {
  return g.transpose(g.reshape(x, {0, 0, 2 * joints}), {0, 2, 1});
}

// shrink conv, then [B, 3J, T'] -> [B, T', J, 3]
std::string shrink_conv(OnnxGraph& g, const ExportSource& src, const std::string& h, int64_t joints_out) {
  const std::string y = g.op("Conv", {h, g.constant("shrink.weight", src.at("shrink.weight")),
                                      g.constant("shrink.bias", src.at("shrink.bias"))},
                             {{"kernel_shape", std::vector<int64_t>{1}}});
  return g.reshape(g.transpose(y, {0, 2, 1}), {0, 0, joints_out, 3});
}

// softmax over the last axis of LeakyReLU(a_left . h_i + a_right . h_j) (+ bias) from the two
// score columns s = h [a_left a_right]: [..., V, 2] -> [..., V, V]. rank: s's rank.
std::string pair_attention(OnnxGraph& g, const std::string& s, int64_t rank, double negative_slope,
                           const std::string& bias) {
  std::vector<int64_t> swap(static_cast<size_t>(rank));
  for (int64_t i = 0; i < rank; ++i) swap[static_cast<size_t>(i)] = i;
  std::swap(swap[static_cast<size_t>(rank - 1)], swap[static_cast<size_t>(rank - 2)]);
  const std::string left = g.slice(s, rank - 1, 0, 1);                     // [..., V, 1]
  const std::string right = g.transpose(g.slice(s, rank - 1, 1, 2), swap);  // [..., 1, V]
  std::string e = g.op("LeakyRelu", {g.add(left, right)}, {{"alpha", static_cast<float>(negative_slope)}});
  if (!bias.empty()) e = g.add(e, bias);
  return g.op("Softmax", {e}, {{"axis", int64_t{-1}}});
}

// a [2C] as the [C, 2] matrix whose columns are a_left and a_right.
torch::Tensor score_columns(const torch::Tensor& a) { return a.view({2, a.size(0) / 2}).t(); }

// ---- videopose3d --------------------------------------------------------------------

std::string emit_videopose3d(OnnxGraph& g, const ExportSource& src, const std::string& x) {
  const auto& cfg = src.config();
  const auto& o = cfg.get<models::VideoPose3DOptions>();
  std::string h = g.relu(conv_bn(g, src, channels_first(g, x, cfg.joints.num_joints_in), "expand_conv",
                                 "expand_bn", 1, 1));
  int64_t dilation = o.filter_widths[0];
  for (size_t i = 1; i < o.filter_widths.size(); ++i) {
    const int64_t w = o.filter_widths[i], pad = (w - 1) * dilation / 2, shift = o.causal ? pad : 0;
    // The residual: the frames the block's output lines up with (causal: the right-most).
    const std::string res = g.slice(h, 2, pad + shift, pad - shift == 0 ? kToEnd : -(pad - shift));
    const size_t k = 2 * (i - 1);
    std::string y = g.relu(conv_bn(g, src, h, fmt::format("layers_conv.{}", k), fmt::format("layers_bn.{}", k),
                                   dilation, 1));
    y = g.relu(conv_bn(g, src, y, fmt::format("layers_conv.{}", k + 1), fmt::format("layers_bn.{}", k + 1), 1, 1));
    h = g.add(y, res);
    dilation *= w;
  }
  return shrink_conv(g, src, h, cfg.joints.num_joints_out);
}

// ---- graph_attention (window model) -------------------------------------------------

// Layer `layer`'s BN output h [B, C, T'] through its frame-field block (if any), then ReLU.
std::string attend_relu(OnnxGraph& g, const ExportSource& src, const std::string& h, int64_t layer) {
  const auto& o = src.config().get<models::GraphAttentionOptions>();
  int64_t block = -1;
  if (o.intrinsic || o.attention)
    for (size_t k = 0; k < o.attention_layers.size(); ++k)
      if (o.attention_layers[k] == layer) block = static_cast<int64_t>(k);
  if (block < 0) return g.relu(h);
  const std::string prefix = fmt::format("frame_attention.{}.", block);
  const std::string x = g.transpose(h, {0, 2, 1});  // [B, T', C]
  std::string m;
  if (!o.attention) {
    // softmax(IntrinA) does not depend on the data: a constant [T', T'].
    m = g.constant(prefix + "mixing", torch::softmax(src.at(prefix + "intrinsic"), -1));
  } else {
    const std::string s = g.matmul(x, g.constant(prefix + "score_columns", score_columns(src.at(prefix + "attention_vector"))));
    m = pair_attention(g, s, 3, o.negative_slope, "");  // Atten [B, T', T']
    if (o.intrinsic)
      m = g.op("Softmax", {g.mul(m, g.constant(prefix + "intrinsic", src.at(prefix + "intrinsic")))},
               {{"axis", int64_t{-1}}});
  }
  return g.transpose(g.relu(g.matmul(m, x)), {0, 2, 1});
}

std::string emit_graph_attention(OnnxGraph& g, const ExportSource& src, const std::string& x) {
  const auto& cfg = src.config();
  const auto& o = cfg.get<models::GraphAttentionOptions>();
  int64_t frames = 1;
  for (int64_t w : o.filter_widths) frames *= w;
  const int64_t w0 = o.filter_widths[0];
  frames /= w0;
  std::string h = conv_bn(g, src, channels_first(g, x, cfg.joints.num_joints_in), "expand_conv", "expand_bn", 1, w0);
  h = attend_relu(g, src, h, 0);
  for (size_t i = 1; i < o.filter_widths.size(); ++i) {
    const int64_t w = o.filter_widths[i], frames_in = frames;
    frames /= w;
    // The residual: the centre frame of each group of w.
    const std::string res = g.slice(h, 2, w / 2, frames_in, w);
    const size_t k = 2 * (i - 1);
    std::string y = conv_bn(g, src, h, fmt::format("layers_conv.{}", k), fmt::format("layers_bn.{}", k), 1, w);
    y = attend_relu(g, src, y, static_cast<int64_t>(i));
    y = g.relu(conv_bn(g, src, y, fmt::format("layers_conv.{}", k + 1), fmt::format("layers_bn.{}", k + 1), 1, 1));
    h = g.add(y, res);
  }
  return shrink_conv(g, src, h, cfg.joints.num_joints_out);
}

// ---- gcn_attention ------------------------------------------------------------------

std::string emit_gcn_attention(OnnxGraph& g, const ExportSource& src, const std::string& x) {
  const auto& cfg = src.config();
  const auto& o = cfg.get<models::GcnAttentionOptions>();
  const int64_t joints = cfg.joints.num_joints_in;
  const auto blocks = models::gcn_blocks(o);
  std::string h = x;  // [B, t, J, C_in]
  for (size_t i = 0; i < blocks.size(); ++i) {
    const models::GcnBlockSpec& b = blocks[i];
    const std::string gc = fmt::format("graph_convs.{}.", i);
    const torch::Tensor w = src.at(gc + "weight");  // [C_out, C_in]
    // BN after the mixing shared over joints: its scale folds into W, its shift is added
    // after M (rows of M are not needed to sum to 1 for that). Per joint (joint_norm): scale
    // and shift [J, C] after M. The attention scores use the unscaled h W^T, i.e.
    // h (W^T [a_left a_right]).
    const models::BatchNormAffine gbn = src.bn(fmt::format("graph_bn.{}", i));
    const std::string z =
        o.joint_norm ? g.matmul(h, g.constant(gc + "weight_t", w.t()))
                     : g.matmul(h, g.constant(gc + "folded_weight", (w * gbn.scale.unsqueeze(1)).t()));
    torch::Tensor fixed;  // IntrinA + A, the data-independent logits [J, J]
    if (o.intrinsic) fixed = src.at(gc + "intrinsic");
    if (o.skeleton) fixed = fixed.defined() ? fixed + src.at(gc + "adjacency") : src.at(gc + "adjacency");
    std::string m;
    if (o.attention) {
      const torch::Tensor a = src.at(gc + "attention_vector");
      const std::string s = g.matmul(h, g.constant(gc + "score_columns", torch::matmul(w.t(), score_columns(a))));
      if (o.attention_softmax) {  // softmax(Atten + fixed) with Atten = softmax(e)
        m = pair_attention(g, s, 4, o.negative_slope, "");
        if (fixed.defined()) m = g.add(m, g.constant(gc + "fixed_logits", fixed));
        m = g.op("Softmax", {m}, {{"axis", int64_t{-1}}});
      } else {
        m = pair_attention(g, s, 4, o.negative_slope, fixed.defined() ? g.constant(gc + "fixed_logits", fixed) : "");
      }
    } else {
      m = g.constant(gc + "mixing",
                     torch::softmax(fixed.defined() ? fixed : torch::zeros({joints, joints}), -1));
    }
    // Per-joint modulation of the messages: M (m * z); the scores and the self term use z.
    const std::string messages =
        static_cast<int64_t>(i) < o.modulation_blocks ? g.mul(z, g.constant(gc + "modulation", src.at(gc + "modulation")))
                                                       : z;
    std::string mixed = g.matmul(m, messages);  // [B, t, J, C_out]
    // gamma * z: with the shared BN folded into z, gamma multiplies the folded z alike.
    if (o.self_term) mixed = g.add(mixed, g.mul(z, g.constant(gc + "self_weight", src.at(gc + "self_weight"))));
    if (o.joint_norm) {
      mixed = g.add(g.mul(mixed, g.constant(gc + "joint_scale", gbn.scale.view({joints, b.out}))),
                    g.constant(gc + "joint_shift", gbn.shift.view({joints, b.out})));
    } else {
      mixed = g.add(mixed, g.constant(gc + "folded_bias", gbn.shift));
    }
    mixed = g.relu(mixed);
    // Temporal conv (+ BN, ReLU).
    const std::string tc = fmt::format("temporal_convs.{}", i), tb = fmt::format("temporal_bn.{}", i);
    const models::BatchNormAffine tbn = src.bn(tb);
    const torch::Tensor wt = models::fold_scale(src.at(tc + ".weight"), tbn.scale);  // [C, C, w]
    if (b.width == 1) {
      h = g.relu(g.add(g.matmul(mixed, g.constant(tc + ".folded_weight", wt.squeeze(2).t())),
                       g.constant(tb + ".folded_bias", tbn.shift)));
    } else {
      const std::string y = g.op("Conv", {g.transpose(mixed, {0, 3, 1, 2}),  // [B, C, t, J]
                                          g.constant(tc + ".folded_weight", wt.unsqueeze(3)),
                                          g.constant(tb + ".folded_bias", tbn.shift)},
                                 {{"kernel_shape", std::vector<int64_t>{b.width, 1}},
                                  {"dilations", std::vector<int64_t>{b.dilation, 1}}});
      h = g.transpose(g.relu(y), {0, 2, 3, 1});  // [B, t', J, C]
    }
  }
  return g.add(g.matmul(h, g.constant("shrink.weight", src.at("shrink.weight").t())),
               g.constant("shrink.bias", src.at("shrink.bias")));
}

}  // namespace

ExportSource::ExportSource(models::LiftingModel& model) : cfg_(model->config()) {
  for (const auto& p : model->named_parameters()) tensors_[p.key()] = p.value().detach().to(torch::kCPU).to(torch::kFloat32);
  for (const auto& p : model->named_buffers()) tensors_[p.key()] = p.value().detach().to(torch::kCPU);
  for (const auto& m : model->named_modules()) {
    if (auto bn = std::dynamic_pointer_cast<torch::nn::BatchNorm1dImpl>(m.value())) {
      models::BatchNormAffine a = models::batch_norm_affine(torch::nn::BatchNorm1d(bn));
      bn_[m.key()] = {a.scale.detach().to(torch::kCPU).to(torch::kFloat32),
                      a.shift.detach().to(torch::kCPU).to(torch::kFloat32)};
    }
  }
}

const torch::Tensor& ExportSource::at(const std::string& name) const {
  auto it = tensors_.find(name);
  if (it == tensors_.end())
    throw Error(fmt::format("ONNX export: the {} model has no tensor '{}'", cfg_.family(), name));
  return it->second;
}

models::BatchNormAffine ExportSource::bn(const std::string& name) const {
  auto it = bn_.find(name);
  if (it == bn_.end())
    throw Error(fmt::format("ONNX export: the {} model has no BatchNorm layer '{}'", cfg_.family(), name));
  return it->second;
}

const std::vector<FamilyExporter>& family_exporters() {
  static const std::vector<FamilyExporter> table{
      {models::VideoPose3DOptions::kFamily, &emit_videopose3d},
      {models::GraphAttentionOptions::kFamily, &emit_graph_attention},
      {models::GcnAttentionOptions::kFamily, &emit_gcn_attention},
  };
  return table;
}

}  // namespace liftkit::exporting
