#include "export/ort_runner.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "core/error.h"

#ifndef LIFTKIT_SOURCE_DIR
#define LIFTKIT_SOURCE_DIR ""
#endif

namespace liftkit::exporting {
namespace {

namespace fs = std::filesystem;

void write_raw(const std::string& path, const torch::Tensor& t) {
  const torch::Tensor c = t.to(torch::kCPU).to(torch::kFloat32).contiguous();
  std::ofstream f(path, std::ios::binary);
  f.write(static_cast<const char*>(c.data_ptr()), static_cast<std::streamsize>(c.numel() * sizeof(float)));
  if (!f) throw Error(path + ": cannot write the ONNX Runtime input");
}

torch::Tensor read_raw(const std::string& path, const std::vector<int64_t>& dims) {
  torch::Tensor t = torch::empty(dims, torch::kFloat32);
  std::ifstream f(path, std::ios::binary);
  f.read(static_cast<char*>(t.data_ptr()), static_cast<std::streamsize>(t.numel() * sizeof(float)));
  if (!f || f.gcount() != static_cast<std::streamsize>(t.numel() * sizeof(float)))
    throw Error(path + ": ONNX Runtime output is shorter than its dims");
  return t;
}

// Writes the job, runs node, returns its parsed stdout.
nlohmann::json run_node(const std::string& runner, const std::string& mode, const std::string& work_dir,
                        const nlohmann::json& job) {
  const std::string job_path = (fs::path(work_dir) / fmt::format("job-{}.json", mode)).string();
  std::ofstream(job_path) << job.dump();
  const core::CommandResult r = core::run_command({"node", runner, mode, job_path});
  if (r.exit_code != 0)
    throw Error(fmt::format("ONNX Runtime ({}) failed: {}", runner, r.err.empty() ? "no message" : r.err));
  return nlohmann::json::parse(r.out);
}

nlohmann::json cases_for(const std::string& work_dir, const std::vector<torch::Tensor>& inputs, int repeats) {
  nlohmann::json cases = nlohmann::json::array();
  for (size_t i = 0; i < inputs.size(); ++i) {
    const std::string in = (fs::path(work_dir) / fmt::format("input-{}.f32", i)).string();
    write_raw(in, inputs[i]);
    cases.push_back({{"input", in},
                     {"dims", inputs[i].sizes().vec()},
                     {"output", (fs::path(work_dir) / fmt::format("output-{}.f32", i)).string()},
                     {"repeats", repeats},
                     {"warmup", 1}});
  }
  return cases;
}

}  // namespace

std::string find_ort_runner(const std::string& requested) {
  std::string path = requested;
  if (path.empty()) {
    const char* env = std::getenv("LIFTKIT_ORT_RUNNER");
    path = env && *env ? env : (fs::path(LIFTKIT_SOURCE_DIR) / "export/ort/run_onnx.js").string();
  }
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw Error(path + ": ONNX Runtime runner script not found (--runner)");
  if (!fs::exists(fs::path(path).parent_path() / "node_modules/onnxruntime-node/package.json", ec))
    throw Error(fmt::format("{}: onnxruntime-node is not installed beside it (run .ci/install, or npm install "
                            "--onnxruntime-node-install=skip in {})",
                            path, fs::path(path).parent_path().string()));
  if (std::system("node --version >/dev/null 2>&1") != 0) throw Error("node (Node.js) is not installed (run .ci/install)");
  return path;
}

std::vector<torch::Tensor> run_ort(const std::string& runner, const std::string& model_path,
                                   const std::string& work_dir, const std::vector<torch::Tensor>& inputs,
                                   int threads, const std::string& output_name) {
  nlohmann::json job{{"model", model_path}, {"threads", threads}, {"cases", cases_for(work_dir, inputs, 1)}};
  if (!output_name.empty()) job["output_name"] = output_name;
  const nlohmann::json result = run_node(runner, "run", work_dir, job);
  std::vector<torch::Tensor> out;
  for (const auto& o : result.at("outputs"))
    out.push_back(read_raw(o.at("output").get<std::string>(), o.at("dims").get<std::vector<int64_t>>()));
  return out;
}

std::vector<std::vector<double>> bench_ort(const std::string& runner, const std::string& model_path,
                                           const std::string& work_dir, const std::vector<torch::Tensor>& inputs,
                                           int threads, int repeats) {
  const nlohmann::json job{
      {"model", model_path}, {"threads", threads}, {"cases", cases_for(work_dir, inputs, repeats)}};
  const nlohmann::json result = run_node(runner, "bench", work_dir, job);
  std::vector<std::vector<double>> out;
  for (const auto& c : result.at("cases")) out.push_back(c.at("ms").get<std::vector<double>>());
  return out;
}

}  // namespace liftkit::exporting
