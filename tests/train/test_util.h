// Helpers shared by the train tests: temporary directories, tiny synthetic datasets and
// configs, and exact model comparison.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <string>

#include <torch/torch.h>

#include "data/synth.h"
#include "models/model.h"
#include "train/config.h"
#include "train/trainer.h"

namespace liftkit::train::testing {

// A fresh, empty directory under the system temp dir, removed by the destructor.
class TempDir {
 public:
  explicit TempDir(const std::string& name) {
    path_ = std::filesystem::temp_directory_path() /
            ("liftkit_train_test_" + name + "_" + std::to_string(::getpid()));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string str() const { return path_.string(); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  // Names of the files in the directory, sorted.
  std::vector<std::string> files() const {
    std::vector<std::string> out;
    for (const auto& e : std::filesystem::directory_iterator(path_)) out.push_back(e.path().filename());
    std::sort(out.begin(), out.end());
    return out;
  }

 private:
  std::filesystem::path path_;
};

// Training options that write only into `dir` and show no progress bar.
inline TrainOptions quiet(const std::string& dir) {
  TrainOptions o;
  o.run_dir = dir;
  o.progress = ProgressBar::Mode::Off;
  return o;
}

// S1 (train) and S9 (test), two action types, `frames` frames each: a few thousand chunks.
inline data::Dataset tiny_dataset(int64_t frames = 40) {
  data::SynthOptions o;
  o.subjects = {"S1", "S9"};
  o.frames = frames;
  o.seed = 3;
  return data::synthesize(o);
}

// A 9-frame, 16-channel model trained on tiny_dataset's S1, validated on S9.
inline RunConfig tiny_config() {
  RunConfig c;
  c.model.get<models::VideoPose3DOptions>().filter_widths = {3, 3};
  c.model.get<models::VideoPose3DOptions>().channels = 16;
  c.model.get<models::VideoPose3DOptions>().dropout = 0.25;
  c.data.subjects_train = {"S1"};
  c.data.subjects_test = {"S9"};
  c.data.actions = {"Walking", "Directions"};
  c.train.epochs = 2;
  c.train.batch_size = 128;
  c.train.seed = 7;
  return c;
}

// Every parameter and buffer bit-identical (names, shapes, values).
inline ::testing::AssertionResult identical(torch::nn::Module& a, torch::nn::Module& b) {
  auto compare = [](const torch::OrderedDict<std::string, torch::Tensor>& x,
                    const torch::OrderedDict<std::string, torch::Tensor>& y) -> ::testing::AssertionResult {
    if (x.size() != y.size()) return ::testing::AssertionFailure() << "different tensor counts";
    for (const auto& item : x) {
      const torch::Tensor* other = y.find(item.key());
      if (!other) return ::testing::AssertionFailure() << item.key() << " missing";
      if (!torch::equal(item.value(), *other))
        return ::testing::AssertionFailure()
               << item.key() << " differs (max |diff| "
               << (item.value().to(torch::kDouble) - other->to(torch::kDouble)).abs().max().item<double>() << ")";
    }
    return ::testing::AssertionSuccess();
  };
  auto p = compare(a.named_parameters(), b.named_parameters());
  if (!p) return p;
  return compare(a.named_buffers(), b.named_buffers());
}

}  // namespace liftkit::train::testing
