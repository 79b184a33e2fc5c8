// What a model is, before it is built: each family's typed options, each with ONE list of
// its fields (key, value, comment, check) from which the TOML reader and writer, the
// checkpoint, equality, describe() and `liftkit models` are derived; and the joint layout
// the data supplies. Torch-free, so configs can be read and printed without LibTorch.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <variant>
#include <vector>

namespace liftkit::models {

// One invalid field of a model config; `key` is its name in a config's [model] table.
struct ConfigProblem {
  std::string key;      // e.g. "filter_widths"
  std::string message;  // e.g. "must be odd and >= 1 ...; got filter_widths[1] = 4"
};

// A field's check: "" when the value is valid, else what is wrong ("must be >= 1, got 0").
template <class T>
using Check = std::string (*)(const T&);

namespace checks {
std::string any_bool(const bool& v);
std::string positive(const int64_t& v);             // >= 1
std::string probability(const double& v);           // in [0, 1)
std::string non_negative(const double& v);          // >= 0, finite
std::string odd_widths(const std::vector<int64_t>& v);     // non-empty, each odd and >= 1
std::string layer_indices(const std::vector<int64_t>& v);  // each >= 0, no repeats
}  // namespace checks

// Fields are listed once, in `visit_fields(self, f)`: f(key, value&, comment, check) for each,
// in the order configs and checkpoints show them. Field types: bool, int64_t, double,
// std::vector<int64_t>.

// VideoPose3D (Pavllo et al. 2019): temporal dilated convolutions; defaults are the paper's.
struct VideoPose3DOptions {
  static constexpr const char* kFamily = "videopose3d";
  std::vector<int64_t> filter_widths{3, 3, 3};
  int64_t channels = 1024;
  double dropout = 0.25;
  bool causal = false;

  template <class Self, class F>
  static void visit_fields(Self& s, F&& f) {
    f("filter_widths", s.filter_widths,
      "temporal kernel per block, odd; receptive field = product (3,3,3: 27 frames)", &checks::odd_widths);
    f("channels", s.channels, "hidden channels of every block (1024 in the paper)", &checks::positive);
    f("dropout", s.dropout, "dropout probability after each layer, in [0, 1)", &checks::probability);
    f("causal", s.causal, "true: only past frames are seen (real-time use)", &checks::any_bool);
  }
};

// Frame-field graph attention on the single-frame (strided) VideoPose3D: after the
// convolution layers named by attention_layers, the T' frame-field features of a sample are
// mixed by X' = relu(softmax(softmax(Atten) * IntrinA) X) (docs/models.md).
struct GraphAttentionOptions {
  static constexpr const char* kFamily = "graph_attention";
  std::vector<int64_t> filter_widths{3, 3, 3};
  int64_t channels = 1024;
  double dropout = 0.25;
  bool intrinsic = true;   // learnable IntrinA [T', T']
  bool attention = true;   // data-dependent Atten from a learnable a [2C]
  std::vector<int64_t> attention_layers{0, 1};
  double negative_slope = 0.2;

  template <class Self, class F>
  static void visit_fields(Self& s, F&& f) {
    f("filter_widths", s.filter_widths,
      "temporal kernel per layer, odd; receptive field = product (3,3,3: 27 frames)", &checks::odd_widths);
    f("channels", s.channels, "hidden channels of every layer (1024 as VideoPose3D)", &checks::positive);
    f("dropout", s.dropout, "dropout probability after each layer, in [0, 1)", &checks::probability);
    f("intrinsic", s.intrinsic, "learnable frame-field links IntrinA [T', T']", &checks::any_bool);
    f("attention", s.attention, "data-dependent attention Atten (LeakyReLU(a . [h_i || h_j]))",
      &checks::any_bool);
    f("attention_layers", s.attention_layers,
      "conv layers followed by a block: 0 = the expand conv (T' = 9), i = block i's wide conv "
      "(T' = 3 for i = 1)",
      &checks::layer_indices);
    f("negative_slope", s.negative_slope, "LeakyReLU slope of the attention scores (0.2 as GAT)",
      &checks::non_negative);
  }
};

// GCNAttention: every frame is a graph of the J joints (bones are edges); each block is a
// graph convolution X' = relu(BN(softmax(Atten + IntrinA + A) X W)) followed by a temporal
// convolution over frames, shared over joints (docs/models.md has the layer table).
struct GcnAttentionOptions {
  static constexpr const char* kFamily = "gcn_attention";
  int64_t channels = 512;  // the widest block; narrower blocks scale with it
  // 0: dropout on a joint's few channels before the shared head costs more than it regularises
  // (docs/models.md); the key keeps the published 0.25 a --set away.
  double dropout = 0.0;
  bool skeleton = true;    // A: the skeleton's adjacency (self loops included)
  bool intrinsic = true;   // learnable IntrinA [J, J]
  bool attention = true;   // data-dependent Atten per frame
  double negative_slope = 0.2;
  double intrinsic_init = 4.0;  // IntrinA starts as intrinsic_init * I
  // The graph conv's BatchNorm per joint (statistics and affine over J x C features): gives
  // every joint features of its own; without it the joints of a frame differ only by their
  // mixing rows and the model does not learn (docs/models.md, "Why: the joints' features collapse").
  bool joint_norm = true;
  // A learnable per-channel weight gamma [C_out] of each joint's own projected feature beside
  // the mixing: X' = sigma(BN(M X W + gamma * X W)), gamma starting spread over [-1, 1].
  bool self_term = true;
  // Dropout after the temporal convs of blocks >= this one only (0: every block). The narrow
  // early blocks (channels/8 .. channels/2) carry each joint's coordinates in few channels.
  int64_t dropout_first_block = 4;
  // Per-joint modulation of the messages in the graph convs of blocks 0 .. modulation_blocks-1
  // (7: all but the last, which would take the model past the 2.90M +-5% budget at 512 channels)
  // (Zou & Tang, ICCV 2021): joint j sends m_j * (x_j W), m [J, C_out] learnable from ones, so
  // one channel of the mix can weigh each joint's coordinates on its own (with W alone, every
  // joint's message is the same map of its input). 0: none.
  int64_t modulation_blocks = 7;
  // Atten as graph_attention defines it, softmax_j(e_ij) with e_ij = LeakyReLU(a . [h_i || h_j]):
  // each term in [0, 1] inside the outer softmax. false: the raw scores e_ij, which GAT ranks
  // the same for every row i, so as they grow every joint reads the same few joints.
  bool attention_softmax = true;

  template <class Self, class F>
  static void visit_fields(Self& s, F&& f) {
    f("channels", s.channels, "width of the widest blocks (512 published); a multiple of 8",
      &checks::positive);
    f("dropout", s.dropout, "dropout probability after each temporal conv, in [0, 1)",
      &checks::probability);
    f("skeleton", s.skeleton, "add the skeleton adjacency A (self loops included) to the logits",
      &checks::any_bool);
    f("intrinsic", s.intrinsic, "learnable joint links IntrinA [J, J]", &checks::any_bool);
    f("attention", s.attention, "data-dependent attention Atten over joint pairs, per frame",
      &checks::any_bool);
    f("negative_slope", s.negative_slope, "LeakyReLU slope of the attention scores (0.2 as GAT)",
      &checks::non_negative);
    f("intrinsic_init", s.intrinsic_init,
      "IntrinA starts as this x identity: each joint first keeps mostly itself (0: uniform links)",
      &checks::non_negative);
    f("joint_norm", s.joint_norm,
      "BatchNorm after the graph conv per joint (J x C features, ST-GCN's data BN); false: shared over joints",
      &checks::any_bool);
    f("self_term", s.self_term,
      "add gamma * X W (gamma [C_out] learnable, from [-1, 1]) beside the mixing: each joint keeps its own feature",
      &checks::any_bool);
    f("dropout_first_block", s.dropout_first_block,
      "dropout after the temporal convs of this block (0..8) and later: 4, the full-width blocks; 0: every block",
      &checks::non_negative);
    f("modulation_blocks", s.modulation_blocks,
      "blocks 0..N-1 modulate their messages per joint: joint j sends m_j * (x_j W), m [J, C_out] learnable from ones (0..8; 0: none)",
      &checks::non_negative);
    f("attention_softmax", s.attention_softmax,
      "Atten = softmax_j(LeakyReLU(a . [h_i || h_j])) (graph_attention's Atten) inside the outer softmax; false: the raw scores",
      &checks::any_bool);
  }
  // Keys added after checkpoints of this family were written, with the value that reproduces
  // those checkpoints' model: a checkpoint without the key reads it as this.
  template <class F>
  static void visit_keys_absent_from_old_checkpoints(GcnAttentionOptions& s, F&& f) {
    f("joint_norm", [&s] { s.joint_norm = false; });
    f("self_term", [&s] { s.self_term = false; });
    f("dropout_first_block", [&s] { s.dropout_first_block = 0; });
    f("modulation_blocks", [&s] { s.modulation_blocks = 0; });
    f("attention_softmax", [&s] { s.attention_softmax = false; });
  }
};

// Every family's options; the family table (registry.cpp) has one row per alternative.
using FamilyOptions = std::variant<VideoPose3DOptions, GraphAttentionOptions, GcnAttentionOptions>;

// The joints a model maps, from the data's /skeleton (a model never guesses them).
struct JointLayout {
  int64_t num_joints_in = 17;
  int64_t num_joints_out = 17;
  std::vector<int> parents;      // J entries, -1 for the root; empty when unknown
  std::vector<int> joints_left;  // mirrored pairs: joints_left[i] <-> joints_right[i]
  std::vector<int> joints_right;
  bool operator==(const JointLayout& o) const;
};

struct ModelConfig {
  FamilyOptions options;  // default: VideoPose3D with the paper's hyper-parameters
  JointLayout joints;

  const char* family() const;
  template <class T>
  T& get() { return std::get<T>(options); }
  template <class T>
  const T& get() const { return std::get<T>(options); }
  bool operator==(const ModelConfig& o) const;  // family, every field, joints
  bool operator!=(const ModelConfig& o) const { return !(*this == o); }
};

// Names of the families, in table order.
std::vector<std::string> model_families();
// The default options of a family; throws liftkit::UsageError listing the known families.
FamilyOptions default_options(const std::string& family);
// The first problem of the options alone (each field's check, then the family's cross-field
// rules), or nullopt: what a config file can be checked for before the data is read. The
// config loader reports it at the key's file:line.
std::optional<ConfigProblem> find_options_problem(const FamilyOptions& options);
// find_options_problem, then the joint layout's rules (counts >= 1, a family that needs the
// skeleton has parents for every joint). The one definition of a valid config: make_model
// throws it.
std::optional<ConfigProblem> find_config_problem(const ModelConfig& cfg);
// Throws liftkit::UsageError("model config: <key> <message>").
[[noreturn]] void raise_config_problem(const ConfigProblem& problem);
// "gcn_attention channels=512 dropout=0.25 ... joints 17->17": every field, for logs.
std::string describe(const ModelConfig& cfg);
// Each field as "key=value", in list order.
std::vector<std::string> describe_fields(const FamilyOptions& options);

// Calls f(key, value&, comment, check) for each field of whichever family `options` holds.
template <class F>
void for_each_field(FamilyOptions& options, F&& f) {
  std::visit([&](auto& o) { std::decay_t<decltype(o)>::visit_fields(o, f); }, options);
}
template <class F>
void for_each_field(const FamilyOptions& options, F&& f) {
  std::visit([&](const auto& o) { std::decay_t<decltype(o)>::visit_fields(o, f); }, options);
}

}  // namespace liftkit::models
