// Triton model repository tests: the exact config.pbtxt text (a known answer), the implicit
// batch axis, refused options, and the repository writer: versions 1, 2, ... in numeric order,
// interface changes refused with the file named, and nothing left behind by any failure.
// The config's schema is checked against Triton's ModelConfig by triton_schema.py.
#include <gtest/gtest.h>
#include <stdlib.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/error.h"
#include "export/triton_config.h"
#include "tests/common/test_support.h"

namespace liftkit::exporting {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------- fixtures

// VideoPose3D-style sequence model: [B, T, 17, 2] -> [B, T-R+1, 17, 3], B and T dynamic.
std::vector<TensorSpec> sequence_inputs() {
  return {{"keypoints_2d", "TYPE_FP32", {-1, -1, 17, 2}}};
}
std::vector<TensorSpec> sequence_outputs() {
  return {{"positions_3d", "TYPE_FP32", {-1, -1, 17, 3}}};
}
// Window model (graph_attention): [B, R, 17, 2] -> [B, 1, 17, 3], B dynamic.
std::vector<TensorSpec> window_inputs(int64_t r) {
  return {{"keypoints_2d", "TYPE_FP32", {-1, r, 17, 2}}};
}
std::vector<TensorSpec> window_outputs() { return {{"positions_3d", "TYPE_FP32", {-1, 1, 17, 3}}}; }

TritonOptions options(const std::string& name, int64_t max_batch = 0,
                      const std::string& kind = "cpu", int64_t instances = 1) {
  TritonOptions o;
  o.name = name;
  o.max_batch = max_batch;
  o.kind = kind;
  o.instances = instances;
  return o;
}

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

std::set<std::string> entries(const fs::path& dir) {
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
  return names;
}

// Calls `f`, expects an exception of type E whose message contains every one of `parts`.
template <typename E>
void expect_error(const std::function<void()>& f, const std::vector<std::string>& parts) {
  try {
    f();
  } catch (const E& e) {
    const std::string message = e.what();
    for (const std::string& part : parts) {
      EXPECT_NE(message.find(part), std::string::npos) << "'" << part << "' not in: " << message;
    }
    return;
  }
  ADD_FAILURE() << "no exception of the expected type";
}

// A fresh directory per test, removed afterwards.
class TritonRepoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = tmp_.path();
    repo_ = root_ / "repo";
  }

  // A stand-in for the ONNX exporter: writes `content`, remembers the path it was given.
  std::function<void(const std::string&)> onnx_writer(const std::string& content) {
    return [this, content](const std::string& path) {
      onnx_paths_.push_back(path);
      write_text(path, content);
    };
  }

  TritonModelWritten write(const TritonOptions& o, const std::vector<TensorSpec>& in,
                           const std::vector<TensorSpec>& out, const std::string& content) {
    return write_triton_model(repo_.string(), o, in, out, onnx_writer(content));
  }
  // A sequence model written by `writer`.
  TritonModelWritten write_with(const TritonOptions& o,
                                const std::function<void(const std::string&)>& writer) {
    return write_triton_model(repo_.string(), o, sequence_inputs(), sequence_outputs(), writer);
  }

  liftkit::testing::ScopedTempDir tmp_{"triton"};
  fs::path root_, repo_;
  std::vector<std::string> onnx_paths_;
};

// ---------------------------------------------------------------- triton_config_text

// protobuf's TextFormat::Printer output: fields in the schema's (Triton's) order, repeated
// numbers on one line, proto3 defaults left out (max_batch_size 0 too: Triton reads the
// absent field as 0, no implicit batch axis).
TEST(TritonConfigText, SequenceModelKeepsTheBatchAxisInDims) {
  const std::string expected =
      "# Triton model configuration (ModelConfig, protobuf text format) written by\n"
      "# `liftkit export triton`. Every version directory beside this file (1/, 2/, ...) holds a\n"
      "# model.onnx with this interface and is served with this one file; see docs/serving.md.\n"
      "name: \"vp3d_243f\"\n"
      "platform: \"onnxruntime_onnx\"\n"
      "backend: \"onnxruntime\"\n"
      "input {\n"
      "  name: \"keypoints_2d\"\n"
      "  data_type: TYPE_FP32\n"
      "  dims: [-1, -1, 17, 2]\n"
      "}\n"
      "output {\n"
      "  name: \"positions_3d\"\n"
      "  data_type: TYPE_FP32\n"
      "  dims: [-1, -1, 17, 3]\n"
      "}\n"
      "instance_group {\n"
      "  kind: KIND_CPU\n"
      "  count: 1\n"
      "}\n";
  EXPECT_EQ(triton_config_text(options("vp3d_243f"), sequence_inputs(), sequence_outputs()),
            expected);
}

TEST(TritonConfigText, MaxBatchDropsTheBatchAxisAndTurnsOnDynamicBatching) {
  const std::string text =
      triton_config_text(options("ga27", /*max_batch=*/64), window_inputs(27), window_outputs());
  EXPECT_NE(text.find("max_batch_size: 64\n"), std::string::npos) << text;
  EXPECT_NE(text.find("dims: [27, 17, 2]\n"), std::string::npos) << text;
  EXPECT_NE(text.find("dims: [1, 17, 3]\n"), std::string::npos) << text;
  EXPECT_NE(text.find("\ndynamic_batching {\n}\n"), std::string::npos) << text;
  EXPECT_EQ(text.find("-1"), std::string::npos) << text;  // B was the only dynamic axis

  const std::string unbatched =
      triton_config_text(options("ga27", /*max_batch=*/0), window_inputs(27), window_outputs());
  EXPECT_EQ(unbatched.find("max_batch_size"), std::string::npos) << unbatched;  // 0: the default
  EXPECT_NE(unbatched.find("dims: [-1, 27, 17, 2]\n"), std::string::npos) << unbatched;
  EXPECT_EQ(unbatched.find("dynamic_batching"), std::string::npos) << unbatched;

  // A sequence model keeps its dynamic T axis.
  const std::string sequence =
      triton_config_text(options("vp3d", /*max_batch=*/8), sequence_inputs(), sequence_outputs());
  EXPECT_NE(sequence.find("dims: [-1, 17, 2]\n"), std::string::npos) << sequence;
  EXPECT_NE(sequence.find("dims: [-1, 17, 3]\n"), std::string::npos) << sequence;
}

TEST(TritonConfigText, KindAndInstancesMakeTheInstanceGroup) {
  const std::string gpu = triton_config_text(options("m", 0, "gpu", 4), sequence_inputs(),
                                             sequence_outputs());
  EXPECT_NE(gpu.find("\ninstance_group {\n  kind: KIND_GPU\n  count: 4\n}\n"), std::string::npos)
      << gpu;
  const std::string cpu = triton_config_text(options("m", 0, "cpu", 2), sequence_inputs(),
                                             sequence_outputs());
  EXPECT_NE(cpu.find("  kind: KIND_CPU\n  count: 2\n"), std::string::npos) << cpu;
  EXPECT_EQ(cpu.find("KIND_GPU"), std::string::npos);
}

TEST(TritonConfigText, AcceptsModelNamesTritonAndFileSystemsAccept) {
  const std::vector<std::string> names = {"a", "vp3d-243f_causal.v2", "...", "-x",
                                          std::string(255, 'n')};
  for (const std::string& name : names) {
    EXPECT_NO_THROW(triton_config_text(options(name), sequence_inputs(), sequence_outputs()))
        << name;
  }
}

TEST(TritonConfigText, RefusesBadModelNames) {
  const std::vector<std::string> names = {
      "", ".", "..", "a/b", "../up", "a b", "vp3d\n", "tab\tname", "caf\xc3\xa9", "q\"uote",
      std::string(256, 'n')};
  for (const std::string& name : names) {
    expect_error<UsageError>(
        [&] { triton_config_text(options(name), sequence_inputs(), sequence_outputs()); },
        {"--name", "not a model name"});
  }
}

TEST(TritonConfigText, RefusesBadOptions) {
  auto refused = [](const TritonOptions& o, const std::string& part) {
    expect_error<UsageError>(
        [&] { triton_config_text(o, sequence_inputs(), sequence_outputs()); }, {part});
  };
  refused(options("m", 0, "cpu", 0), "--instances 0");
  refused(options("m", 0, "cpu", -2), "--instances -2");
  refused(options("m", 0, "cpu", int64_t(1) << 31), "--instances 2147483648");
  refused(options("m", 0, "tpu"), "--kind 'tpu'");
  refused(options("m", 0, "GPU"), "--kind 'GPU'");
  refused(options("m", 0, ""), "--kind ''");
  refused(options("m", -1), "--max-batch -1");
  refused(options("m", int64_t(1) << 31), "--max-batch 2147483648");
}

TEST(TritonConfigText, MaxBatchNeedsADynamicBatchAxisOnEveryTensor) {
  const std::vector<TensorSpec> fixed_batch = {{"positions_3d", "TYPE_FP32", {1, 1, 17, 3}}};
  expect_error<UsageError>(
      [&] { triton_config_text(options("m", 8), window_inputs(27), fixed_batch); },
      {"--max-batch 8", "output 'positions_3d'", "[1, 1, 17, 3]"});
  // Without an implicit batch axis, a fixed axis 0 is fine.
  EXPECT_NO_THROW(triton_config_text(options("m", 0), window_inputs(27), fixed_batch));
  // Rank 1: nothing would be left in dims.
  const std::vector<TensorSpec> rank1 = {{"scores", "TYPE_FP32", {-1}}};
  expect_error<UsageError>([&] { triton_config_text(options("m", 8), rank1, window_outputs()); },
                           {"input 'scores'"});
}

TEST(TritonConfigText, RefusesTensorsTritonCannotDeclare) {
  const auto in = sequence_inputs();
  const auto out = sequence_outputs();
  auto refused = [](const std::vector<TensorSpec>& i, const std::vector<TensorSpec>& o,
                    const std::string& part) {
    expect_error<Error>([&] { triton_config_text(options("m"), i, o); }, {part});
  };
  refused({}, out, "no inputs");
  refused(in, {}, "no outputs");
  refused({{"", "TYPE_FP32", {-1, 2}}}, out, "input 0 has no name");
  refused(in, {out[0], out[0]}, "output 'positions_3d' is declared twice");
  refused({{"x", "FLOAT", {-1, 2}}}, out, "data type 'FLOAT'");
  refused({{"x", "TYPE_INVALID", {-1, 2}}}, out, "data type 'TYPE_INVALID'");
  refused({{"x", "TYPE_FP32", {}}}, out, "empty shape");
  refused({{"x", "TYPE_FP32", {-1, 0, 2}}}, out, "[-1, 0, 2]");
  refused({{"x", "TYPE_FP32", {-2, 17, 2}}}, out, "[-2, 17, 2]");
  EXPECT_NO_THROW(
      triton_config_text(options("m"), {{"i", "TYPE_INT64", {-1}}, {"b", "TYPE_BOOL", {3}}}, out));
}

TEST(TritonConfigText, EscapesTensorNames) {
  const std::vector<TensorSpec> in = {{"a\"b\\c\nd\x01", "TYPE_FP32", {-1, 2}}};
  const std::string text = triton_config_text(options("m"), in, sequence_outputs());
  EXPECT_NE(text.find("name: \"a\\\"b\\\\c\\nd\\001\"\n"), std::string::npos) << text;
}

// ---------------------------------------------------------------- write_triton_model

TEST_F(TritonRepoTest, WritesVersionOneThenVersionTwo) {
  const TritonModelWritten v1 =
      write(options("vp3d"), sequence_inputs(), sequence_outputs(), "onnx #1");
  const fs::path model = repo_ / "vp3d";
  EXPECT_EQ(v1.version, 1);
  EXPECT_EQ(v1.model_dir, model.string());
  EXPECT_EQ(v1.version_dir, (model / "1").string());
  EXPECT_EQ(v1.onnx_path, (model / "1" / "model.onnx").string());
  EXPECT_EQ(v1.config_path, (model / "config.pbtxt").string());
  EXPECT_TRUE(v1.config_written);
  EXPECT_EQ(read_text(v1.onnx_path), "onnx #1");
  EXPECT_EQ(read_text(v1.config_path),
            triton_config_text(options("vp3d"), sequence_inputs(), sequence_outputs()));
  EXPECT_EQ(entries(model), (std::set<std::string>{"1", "config.pbtxt"}));
  EXPECT_EQ(entries(model / "1"), (std::set<std::string>{"model.onnx"}));

  // The exporter wrote into a directory Triton ignores (not a number), beside the final one.
  ASSERT_EQ(onnx_paths_.size(), 1u);
  const fs::path given = onnx_paths_[0];
  EXPECT_EQ(given.filename(), "model.onnx");
  EXPECT_EQ(given.parent_path().parent_path(), model);
  EXPECT_EQ(given.parent_path().filename().string().rfind("1.tmp-", 0), 0u) << given;

  const TritonModelWritten v2 =
      write(options("vp3d"), sequence_inputs(), sequence_outputs(), "onnx #2");
  EXPECT_EQ(v2.version, 2);
  EXPECT_EQ(v2.onnx_path, (model / "2" / "model.onnx").string());
  EXPECT_FALSE(v2.config_written);  // the same config was there already
  EXPECT_EQ(read_text(model / "1" / "model.onnx"), "onnx #1");
  EXPECT_EQ(read_text(model / "2" / "model.onnx"), "onnx #2");
  EXPECT_EQ(entries(model), (std::set<std::string>{"1", "2", "config.pbtxt"}));
}

TEST_F(TritonRepoTest, CreatesMissingRepositoryDirectories) {
  repo_ = root_ / "a" / "b" / "repo";
  const TritonModelWritten v1 = write(options("m"), sequence_inputs(), sequence_outputs(), "x");
  EXPECT_EQ(v1.version, 1);
  EXPECT_TRUE(fs::is_regular_file(repo_ / "m" / "1" / "model.onnx"));
}

TEST_F(TritonRepoTest, OptionsMayChangeOnTheSameInterface) {
  write(options("ga", 0, "cpu", 1), window_inputs(27), window_outputs(), "v1");
  // --max-batch 16 drops axis 0 from dims, but the full shapes are the same interface.
  const TritonOptions changed = options("ga", 16, "gpu", 2);
  const TritonModelWritten v2 = write(changed, window_inputs(27), window_outputs(), "v2");
  EXPECT_EQ(v2.version, 2);
  EXPECT_TRUE(v2.config_written);
  EXPECT_EQ(read_text(v2.config_path),
            triton_config_text(changed, window_inputs(27), window_outputs()));
  // ... and back again.
  const TritonModelWritten v3 = write(options("ga"), window_inputs(27), window_outputs(), "v3");
  EXPECT_EQ(v3.version, 3);
  EXPECT_EQ(read_text(v3.config_path).find("max_batch_size"), std::string::npos);
}

TEST_F(TritonRepoTest, RefusesAnotherInterfaceNamingTheConfig) {
  const TritonModelWritten v1 = write(options("ga", 8), window_inputs(27), window_outputs(), "v1");
  const std::string config_before = read_text(v1.config_path);
  auto refused = [&](const TritonOptions& o, const std::vector<TensorSpec>& in,
                     const std::vector<TensorSpec>& out, const std::string& why) {
    onnx_paths_.clear();
    expect_error<Error>([&] { write(o, in, out, "v2"); },
                        {v1.config_path + ": declares another interface", why, "another --name"});
    EXPECT_TRUE(onnx_paths_.empty()) << "the exporter ran for a refused model";
    EXPECT_EQ(entries(v1.model_dir), (std::set<std::string>{"1", "config.pbtxt"}));
    EXPECT_EQ(read_text(v1.config_path), config_before);
  };
  // Another receptive field of a window model: another input shape.
  refused(options("ga", 8), window_inputs(81), window_outputs(),
          "input 'keypoints_2d' has shape [-1, 27, 17, 2] there, [-1, 81, 17, 2] now");
  // The same, even though --max-batch changed too.
  refused(options("ga", 0), window_inputs(81), window_outputs(), "[-1, 81, 17, 2] now");
  // A sequence model under a window model's name.
  refused(options("ga", 8), sequence_inputs(), sequence_outputs(),
          "output 'positions_3d' has shape [-1, 1, 17, 3] there, [-1, -1, 17, 3] now");
  // Another data type, another output name.
  refused(options("ga", 8), {{"keypoints_2d", "TYPE_FP16", {-1, 27, 17, 2}}}, window_outputs(),
          "input 'keypoints_2d' is TYPE_FP32 there, TYPE_FP16 now");
  refused(options("ga", 8), window_inputs(27), {{"joints", "TYPE_FP32", {-1, 1, 17, 3}}},
          "output 'positions_3d' is not in the new model; output 'joints' of the new model is "
          "not declared there");
}

TEST_F(TritonRepoTest, RefusesAModelServedByAnotherRuntime) {
  fs::create_directories(repo_ / "m" / "1");
  write_text(repo_ / "m" / "1" / "model.plan", "plan");
  write_text(repo_ / "m" / "config.pbtxt",
             "platform: \"tensorrt_plan\"\nmax_batch_size: 0\n"
             "input [ { name: \"keypoints_2d\" data_type: TYPE_FP32 dims: [ -1, -1, 17, 2 ] } ]\n"
             "output [ { name: \"positions_3d\" data_type: TYPE_FP32 dims: [-1, -1, 17, 3] } ]\n");
  expect_error<Error>([&] { write(options("m"), sequence_inputs(), sequence_outputs(), "v2"); },
                      {"config.pbtxt: declares another interface", "platform \"tensorrt_plan\""});
  EXPECT_EQ(entries(repo_ / "m"), (std::set<std::string>{"1", "config.pbtxt"}));
}

// A config written by hand in other legal spellings of protobuf text format is read back:
// comments, `<>`, `:` before messages, enum numbers, repeated fields one by one, `;` and
// `,` separators, concatenated and single-quoted strings, the batch axis implicit.
TEST_F(TritonRepoTest, ReadsHandWrittenConfigsBack) {
  const std::string hand_written =
      "# hand-written\n"
      "name: 'ga'  # the model\n"
      "backend: \"onnx\" \"runtime\"\n"
      "max_batch_size: 0x8;\n"
      "input: < name: \"keypoints\" '_2d', data_type: 11, dims: 27 dims: 17; dims: 2 >\n"
      "output [{ name: \"positions_3d\" data_type: TYPE_FP32 dims: [1, 17, 3] }]\n"
      "instance_group { kind: KIND_GPU count: 3 gpus: [0, 1] }\n"
      "dynamic_batching { max_queue_delay_microseconds: 100 }\n";
  fs::create_directories(repo_ / "ga" / "1");
  write_text(repo_ / "ga" / "1" / "model.onnx", "v1");
  write_text(repo_ / "ga" / "config.pbtxt", hand_written);

  const TritonModelWritten v2 = write(options("ga", 8), window_inputs(27), window_outputs(), "v2");
  EXPECT_EQ(v2.version, 2);
  EXPECT_TRUE(v2.config_written);  // rewritten in liftkit's spelling (hand edits replaced)
  EXPECT_EQ(read_text(v2.config_path),
            triton_config_text(options("ga", 8), window_inputs(27), window_outputs()));

  // Control: the reader really read the dims, so one changed dimension is refused.
  write_text(repo_ / "ga" / "config.pbtxt", hand_written);
  expect_error<Error>([&] { write(options("ga", 8), window_inputs(81), window_outputs(), "v3"); },
                      {"[-1, 27, 17, 2] there, [-1, 81, 17, 2] now"});
  EXPECT_EQ(entries(repo_ / "ga"), (std::set<std::string>{"1", "2", "config.pbtxt"}));
}

// Triton's fields outside liftkit's schema subset (written by hand or by other tools) are
// skipped, nested ones and list spellings included, and the interface is still compared.
TEST_F(TritonRepoTest, AcceptsFieldsLiftkitDoesNotKnow) {
  const std::string tensors =
      "input [ { name: \"keypoints_2d\" data_type: TYPE_FP32 dims: [27, 17, 2] } ]\n"
      "output [ { name: \"positions_3d\" data_type: TYPE_FP32 dims: [1, 17, 3] } ]\n";
  const std::string extras =
      "version_policy: { latest: { num_versions: 2 } }\n"
      "optimization { execution_accelerators { gpu_execution_accelerator: [ {\n"
      "  name: \"tensorrt\" parameters { key: \"precision_mode\" value: \"FP16\" } } ] } }\n"
      "batch_output: [ { target_name: \"o\" kind: BATCH_SCATTER_WITH_INPUT_SHAPE } ]\n"
      "instance_group [ { kind: KIND_GPU count: 2\n"
      "  rate_limiter { resources: [ { name: \"r\" count: 1 } ] priority: 2 } } ]\n"
      "parameters { key: \"intra_op_thread_count\" value: { string_value: \"1\" } }\n"
      "model_warmup [ { name: \"zeros\" batch_size: 1 inputs { key: \"keypoints_2d\"\n"
      "  value: { data_type: TYPE_FP32 dims: [27, 17, 2] zero_data: true } } } ]\n"
      "response_cache { enable: true }\n";
  const std::string hand_written =
      "name: \"ga\"\nbackend: \"onnxruntime\"\nmax_batch_size: 8\n" + tensors + extras;
  fs::create_directories(repo_ / "ga" / "1");
  write_text(repo_ / "ga" / "1" / "model.onnx", "v1");
  write_text(repo_ / "ga" / "config.pbtxt", hand_written);

  const TritonModelWritten v2 = write(options("ga", 8), window_inputs(27), window_outputs(), "v2");
  EXPECT_EQ(v2.version, 2);
  EXPECT_TRUE(v2.config_written);  // rewritten from the options: hand edits are replaced
  EXPECT_EQ(read_text(v2.config_path),
            triton_config_text(options("ga", 8), window_inputs(27), window_outputs()));

  // Controls: the tensors beside those fields are still compared.
  write_text(repo_ / "ga" / "config.pbtxt", hand_written);
  expect_error<Error>([&] { write(options("ga", 8), window_inputs(81), window_outputs(), "v3"); },
                      {"[-1, 27, 17, 2] there, [-1, 81, 17, 2] now"});
  std::string numbered = hand_written;  // proto3 reads an enum number the schema does not name
  numbered.replace(numbered.find("TYPE_FP32"), 9, "99");
  write_text(repo_ / "ga" / "config.pbtxt", numbered);
  expect_error<Error>([&] { write(options("ga", 8), window_inputs(27), window_outputs(), "v3"); },
                      {"input 'keypoints_2d' is 99 there, TYPE_FP32 now"});
  EXPECT_EQ(entries(repo_ / "ga"), (std::set<std::string>{"1", "2", "config.pbtxt"}));
}

// protobuf's parser errors are reported at the file's 1-based line:column.
TEST_F(TritonRepoTest, RefusesAConfigItCannotRead) {
  fs::create_directories(repo_ / "m");
  auto refused = [&](const std::string& text, const std::vector<std::string>& parts) {
    write_text(repo_ / "m" / "config.pbtxt", text);
    expect_error<Error>([&] { write(options("m"), sequence_inputs(), sequence_outputs(), "v1"); },
                        parts);
  };
  refused("max_batch_size: 0\ninput [\n  { name: \"keypoints_2d\"\n    dims: [ -1 -1 ]\n",
          {"config.pbtxt:4:16: cannot read it as protobuf text format", "Expected \",\""});
  refused("input { name: \"x\" data_type: TYPE_FP99 dims: 1 }\n", {"config.pbtxt:1:", "TYPE_FP99"});
  refused("name: \"m\"\nmax_batch_size: \"8\"\n", {"config.pbtxt:2:17:", "Expected integer"});
  refused("name: \"m\"\nname: \"n\"\n", {"config.pbtxt:2:", "specified multiple times"});
  // An unknown field in list form without a colon cannot be skipped (protobuf 3.21): the
  // message says how to write it.
  refused("name: \"m\"\n\nbatch_input [ { kind: BATCH_ELEMENT_COUNT target_name: \"n\" } ]\n",
          {"config.pbtxt:3:13:", "no field named \"batch_input\"", "`field: [ ... ]`"});
  EXPECT_EQ(entries(repo_ / "m"), (std::set<std::string>{"config.pbtxt"}));
  EXPECT_TRUE(onnx_paths_.empty());
}

TEST_F(TritonRepoTest, NonNumericSubdirectoriesAreIgnored) {
  const fs::path model = repo_ / "m";
  // Versions 2 and 10 (numeric order, not text order); everything else is not a version to
  // Triton: leading zeros, names with letters, temporary directories, and files. A temporary
  // directory of a live process (pid 1) is kept; one of a process that is gone is removed.
  for (const char* dir : {"2", "10", "0", "007", "latest", "3a", "12.tmp-1", "13.tmp-999999999", ".11"}) {
    fs::create_directories(model / dir);
  }
  write_text(model / "99", "a file, not a version directory");
  const TritonModelWritten v = write(options("m"), sequence_inputs(), sequence_outputs(), "v11");
  EXPECT_EQ(v.version, 11);
  EXPECT_EQ(read_text(model / "11" / "model.onnx"), "v11");
  EXPECT_TRUE(fs::is_directory(model / "12.tmp-1"));           // a live writer's: left alone
  EXPECT_FALSE(fs::exists(model / "13.tmp-999999999"));        // a killed writer's: removed
}

TEST_F(TritonRepoTest, WriteOnnxThrowingLeavesNothingBehind) {
  auto failing = [this](const std::string& path) {
    onnx_paths_.push_back(path);
    write_text(path, "half an ONNX fi");
    throw std::runtime_error("disk full");
  };
  // A new repository: the directories this call created go again.
  expect_error<std::runtime_error>(
      [&] { write_with(options("m"), failing); },
      {"disk full"});
  ASSERT_EQ(onnx_paths_.size(), 1u);
  EXPECT_FALSE(fs::exists(onnx_paths_[0]));
  EXPECT_TRUE(entries(root_).empty()) << *entries(root_).begin();

  // An existing model: version 1 and its config stay as they were.
  const TritonModelWritten v1 = write(options("m"), sequence_inputs(), sequence_outputs(), "v1");
  const std::string config = read_text(v1.config_path);
  expect_error<std::runtime_error>(
      [&] { write_with(options("m", 4), failing); },
      {"disk full"});
  EXPECT_EQ(entries(v1.model_dir), (std::set<std::string>{"1", "config.pbtxt"}));
  EXPECT_EQ(read_text(v1.config_path), config);
  EXPECT_EQ(read_text(v1.onnx_path), "v1");
}

TEST_F(TritonRepoTest, WriteOnnxWritingNothingIsCaught) {
  expect_error<InternalError>([&] { write_with(options("m"), [](const std::string&) {}); },
                              {"write_onnx returned without writing"});
  EXPECT_TRUE(entries(root_).empty());
}

// config.pbtxt is written after the version directory is in place; if that write fails, the
// new version goes again, so Triton never serves a model.onnx its config does not describe.
TEST_F(TritonRepoTest, ConfigWriteFailureRemovesTheNewVersion) {
  const fs::path model = repo_ / "m";
  auto sabotage = [&](const std::string& path) {
    write_text(path, "v1");
    fs::create_directories(model / "config.pbtxt");  // a directory: the rename over it fails
  };
  expect_error<Error>(
      [&] { write_with(options("m"), sabotage); },
      {"config.pbtxt: cannot rename"});
  EXPECT_EQ(entries(model), (std::set<std::string>{"config.pbtxt"}));
  EXPECT_TRUE(entries(model / "config.pbtxt").empty());
}

TEST_F(TritonRepoTest, RefusesAModelPathThatIsAFile) {
  fs::create_directories(repo_);
  write_text(repo_ / "m", "not a directory");
  expect_error<Error>([&] { write(options("m"), sequence_inputs(), sequence_outputs(), "v1"); },
                      {(repo_ / "m").string()});
  EXPECT_EQ(read_text(repo_ / "m"), "not a directory");
}

TEST_F(TritonRepoTest, EscapedTensorNamesRoundTrip) {
  const std::vector<TensorSpec> in = {{"key\"points\\2d\n\xc3\xa9", "TYPE_FP32", {-1, -1, 17, 2}}};
  write(options("m"), in, sequence_outputs(), "v1");
  const TritonModelWritten v2 = write(options("m"), in, sequence_outputs(), "v2");  // same names
  EXPECT_EQ(v2.version, 2);
  expect_error<Error>([&] { write(options("m"), sequence_inputs(), sequence_outputs(), "v3"); },
                      {"input 'keypoints_2d' of the new model is not declared there"});
}

}  // namespace
}  // namespace liftkit::exporting
