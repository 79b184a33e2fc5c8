// The training loop (see trainer.h). Per epoch: schedules from the epoch number, torch
// reseeded from (seed, epoch), one pass of the sampler through train_step, validation of
// the Dense variant, then last.pt (atomic), best.pt / epoch_NNN.pt (links), metrics, plot.
#include "train/trainer.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <csignal>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <sstream>
#include <cstdio>

#include "core/error.h"
#include "data/synth.h"
#include "core/atomic_file.h"
#include "core/fault_injection.h"
#include "models/layers.h"
#include "models/precision.h"
#include "train/run_files.h"
#include "train/schedule.h"

namespace liftkit::train {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// The torch seed of epoch `epoch`: dropout masks are drawn from torch's default generator,
// so seeding it per epoch from (seed, epoch) makes every epoch reproducible on its own and
// a resumed run needs no generator state from the checkpoint.
uint64_t epoch_seed(uint64_t seed, int64_t epoch) {
  uint64_t x = seed ^ (0x9e3779b97f4a7c15ULL * static_cast<uint64_t>(epoch + 1));
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// The checkpoint's model is the config's: same family, fields and joint counts; a
// checkpoint written before joint layouts were recorded has none and matches any.
bool same_model(const models::ModelConfig& saved, const models::ModelConfig& wanted) {
  if (saved.joints.parents.empty()) {
    models::ModelConfig relaxed = wanted;
    relaxed.joints.parents.clear();
    relaxed.joints.joints_left.clear();
    relaxed.joints.joints_right.clear();
    return saved == relaxed;
  }
  return saved == wanted;
}

// SIGINT / SIGTERM (trainer.h): the handler only records the signal; the loop polls it
// after every step. SA_RESETHAND: a second signal gets the default action and kills.
volatile std::sig_atomic_t g_stop_signal = 0;

extern "C" void record_stop_signal(int signal_number) { g_stop_signal = signal_number; }

class StopSignals {
 public:
  StopSignals() {
    g_stop_signal = 0;
    struct sigaction action {};
    action.sa_handler = record_stop_signal;
    sigemptyset(&action.sa_mask);
    action.sa_flags = SA_RESETHAND;
    ::sigaction(SIGINT, &action, &old_int_);
    ::sigaction(SIGTERM, &action, &old_term_);
  }
  ~StopSignals() {
    ::sigaction(SIGINT, &old_int_, nullptr);
    ::sigaction(SIGTERM, &old_term_, nullptr);
  }
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

 private:
  struct sigaction old_int_ {}, old_term_ {};
};

const char* signal_name(int signal_number) {
  return signal_number == SIGINT ? "SIGINT" : signal_number == SIGTERM ? "SIGTERM" : "a signal";
}

// torch's default CPU generator, which draws the dropout masks.
torch::Tensor torch_rng_state() {
  auto generator = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(generator.mutex());
  return generator.get_state();
}
void set_torch_rng_state(const torch::Tensor& state) {
  auto generator = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(generator.mutex());
  generator.set_state(state);
}

// An exclusive lock on the run directory for the lifetime of the object: flock on the
// directory's own descriptor, so no lock file is left behind and the kernel releases it
// when the process dies.
class RunDirLock {
 public:
  explicit RunDirLock(const std::string& dir) {
    fd_ = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd_ < 0) throw Error(dir + ": cannot open the run directory: " + std::strerror(errno));
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      const int e = errno;
      ::close(fd_);
      if (e == EWOULDBLOCK)
        throw Error(dir + ": another liftkit process is training in this run directory (it holds the "
                          "directory's lock); wait for it to finish or choose another --out");
      throw Error(dir + ": cannot lock the run directory: " + std::strerror(e));
    }
  }
  ~RunDirLock() { ::close(fd_); }
  RunDirLock(const RunDirLock&) = delete;
  RunDirLock& operator=(const RunDirLock&) = delete;

 private:
  int fd_ = -1;
};

bool is_epoch_checkpoint_name(const std::string& name) {
  if (name.size() < 10 || name.rfind("epoch_", 0) != 0 || name.substr(name.size() - 3) != ".pt") return false;
  const std::string digits = name.substr(6, name.size() - 9);
  return !digits.empty() && digits.find_first_not_of("0123456789") == std::string::npos;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// A fresh run must not overwrite another run's files: refuses a directory holding best.pt,
// metrics.csv, loss.svg, epoch_NNN.pt or a config.toml other than `config_toml` (the same
// config.toml is what a run killed before its first epoch leaves; starting it again is safe).
void check_fresh_run_dir(const std::string& dir, const std::string& config_toml) {
  std::vector<std::string> found;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name == "best.pt" || name == "metrics.csv" || name == "loss.svg" || is_epoch_checkpoint_name(name))
      found.push_back(name);
    else if (name == "config.toml" && read_text(entry.path().string()) != config_toml)
      found.push_back(name + " (another config)");
  }
  if (found.empty()) return;
  std::sort(found.begin(), found.end());
  throw UsageError(fmt::format("{} holds files of another run ({}) but no last.pt to resume from; "
                               "training here would overwrite them: choose another --out, or remove them",
                               dir, fmt::join(found, ", ")));
}

// "# run: key = value" lines appended to the config saved in last.pt (config.toml keeps
// the plain resolved config): facts about the run that are not config keys.
std::string run_note_line(const std::string& key, const std::string& value) {
  return "# run: " + key + " = " + value + "\n";
}
std::string run_note(const std::string& toml, const std::string& key) {
  const std::string prefix = "# run: " + key + " = ";
  std::istringstream lines(toml);
  for (std::string line; std::getline(lines, line);)
    if (line.rfind(prefix, 0) == 0) return line.substr(prefix.size());
  return "";
}

// Size and a hash (FNV-1a, 64 bit) of the first MiB: cheap, and survives copying the file.
std::string data_fingerprint(const std::string& path) {
  if (path.empty()) return "synthetic";
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec) return "unreadable";
  std::ifstream in(path, std::ios::binary);
  std::vector<char> head(1 << 20);
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  uint64_t h = 0xcbf29ce484222325ULL;
  for (std::streamsize i = 0; i < in.gcount(); ++i) {
    h ^= static_cast<unsigned char>(head[static_cast<size_t>(i)]);
    h *= 0x100000001b3ULL;
  }
  return fmt::format("{} bytes, first MiB fnv1a64 {:016x}", size, h);
}

// "table.key" -> "value" for every key line of config_to_toml's output.
std::map<std::string, std::string> toml_lines(const std::string& toml) {
  std::map<std::string, std::string> out;
  std::string table;
  std::istringstream lines(toml);
  for (std::string line; std::getline(lines, line);) {
    if (line.empty() || line[0] == '#') continue;
    if (line[0] == '[') {
      table = line.substr(1, line.find(']') - 1);
      continue;
    }
    const size_t eq = line.find(" = ");
    if (eq == std::string::npos) continue;
    std::string value = line.substr(eq + 3);
    const size_t comment = value.rfind("  # ");
    if (comment != std::string::npos) value.resize(comment);
    out[(table.empty() ? "" : table + ".") + line.substr(0, eq)] = value;
  }
  return out;
}

// The data.*, synth.* and train.* keys whose values differ between the saved config of a
// run and the one it is resumed with, as "key old -> new". train.epochs (raising it is
// supported) and train.checkpoint_every do not change results; model keys are compared by
// same_model; synth.* matter only without a data file.
std::vector<std::string> changed_keys(RunConfig saved, RunConfig wanted) {
  auto absolute = [](std::string& p) {
    if (!p.empty()) p = fs::absolute(p).lexically_normal().string();
  };
  absolute(saved.data.path);
  absolute(wanted.data.path);
  const auto a = toml_lines(config_to_toml(saved)), b = toml_lines(config_to_toml(wanted));
  std::vector<std::string> out;
  for (const auto& [key, value] : b) {
    const bool relevant = key.rfind("data.", 0) == 0 || key.rfind("train.", 0) == 0 ||
                          (key.rfind("synth.", 0) == 0 && wanted.data.path.empty());
    if (!relevant || key == "train.epochs" || key == "train.checkpoint_every") continue;
    const auto it = a.find(key);
    const std::string old = it == a.end() ? "(none)" : it->second;
    if (old != value) out.push_back(key + " " + old + " -> " + value);
  }
  return out;
}

// The epoch a checkpoint holds, or -1 when it is missing or unreadable.
int64_t checkpoint_epochs(const std::string& path) {
  if (!fs::exists(path)) return -1;
  try {
    return CheckpointReader(path).state().epochs_done;
  } catch (const std::exception&) {
    return -1;
  }
}

// What a kill after writing last.pt (and before the rest of the epoch's files) leaves
// stale, re-derived from last.pt's history: best.pt when last.pt's epoch is the best,
// last.pt's epoch_NNN.pt, metrics.csv and loss.svg.
void repair_run_files(const std::string& dir, const std::string& last_path, const TrainingState& state,
                      const TrainConfig& tc, std::ostream& out) {
  if (state.history.empty()) return;
  int64_t best_epoch = 0;
  double best = std::numeric_limits<double>::infinity();
  for (const auto& m : state.history)
    if (m.val_mpjpe_mm < best) best = m.val_mpjpe_mm, best_epoch = m.epoch;
  const std::string best_path = dir + "/best.pt";
  if (best_epoch == state.epochs_done && checkpoint_epochs(best_path) != best_epoch) {
    publish_copy(last_path, best_path);
    out << fmt::format("repaired best.pt: epoch {} (last.pt) is the best, best.pt did not hold it\n", best_epoch);
  }
  if (tc.checkpoint_every > 0 && state.epochs_done % tc.checkpoint_every == 0) {
    const std::string name = epoch_checkpoint_name(state.epochs_done);
    if (checkpoint_epochs(dir + "/" + name) != state.epochs_done) {
      publish_copy(last_path, dir + "/" + name);
      out << "repaired " << name << " from last.pt\n";
    }
  }
  if (read_text(dir + "/metrics.csv") != metrics_csv(state.history)) {
    write_run_files(dir, state.history);
    out << fmt::format("repaired metrics.csv and loss.svg from last.pt's history ({} epochs)\n",
                       state.history.size());
  }
}

// Resumed weights must be numbers: NaN weights would only show as a NaN loss later.
void check_finite_parameters(models::LiftingModel& model, const std::string& path) {
  torch::NoGradGuard no_grad;
  for (const auto& p : model->named_parameters())
    if (!torch::isfinite(p.value()).all().item<bool>())
      throw Error(path + ": parameter '" + p.key() + "' holds NaN or infinite values; the checkpoint is damaged");
  for (const auto& b : model->named_buffers())
    if (b.value().is_floating_point() && !torch::isfinite(b.value()).all().item<bool>())
      throw Error(path + ": buffer '" + b.key() + "' holds NaN or infinite values; the checkpoint is damaged");
}

void set_learning_rate(torch::optim::Adam& optimizer, double lr) {
  for (auto& group : optimizer.param_groups())
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
}

struct EpochLoss {
  double sum_m = 0;     // sum over samples of the loss, metres (all ranks)
  int64_t samples = 0;  // output frames (all ranks)
  int64_t steps = 0;    // sampler batches consumed in the epoch (Adam steps, and skipped ones)
  bool stopped = false;  // a stop signal ended the epoch before its last step
  int signal = 0;        // which (SIGINT or SIGTERM; of any rank in a data-parallel run)
};

// LIFTKIT_TEST_RANK_FAULT=R:kill:S, R:hang:S or R:wait:S (tests/cli/test_distributed.py):
// at the start of its S-th step in this process, rank R ends with _exit(137), stops
// answering, or waits until it receives a stop signal (at most 120 s). Before `wait` waits it
// creates the file named by LIFTKIT_TEST_FAULT_MARK (when set), so a test knows the job is
// inside that step before it sends the signal.
struct RankFault {
  enum class Kind { kKill, kHang, kWait };
  int rank = -1;
  Kind kind = Kind::kKill;
  int64_t step = 0;
  static RankFault from_environment() {
    RankFault f;
    const char* text = std::getenv("LIFTKIT_TEST_RANK_FAULT");
    if (text == nullptr) return f;
    char kind[8] = {};
    long long step = 0;
    if (std::sscanf(text, "%d:%7[a-z]:%lld", &f.rank, kind, &step) != 3)
      throw UsageError(std::string("LIFTKIT_TEST_RANK_FAULT=") + text + ": expected RANK:kill|hang|wait:STEP");
    const std::string k = kind;
    if (k == "kill") f.kind = Kind::kKill;
    else if (k == "hang") f.kind = Kind::kHang;
    else if (k == "wait") f.kind = Kind::kWait;
    else throw UsageError(std::string("LIFTKIT_TEST_RANK_FAULT=") + text + ": expected RANK:kill|hang|wait:STEP");
    f.step = step;
    return f;
  }
  void at_step(int rank_now, int64_t step_now) const {
    if (rank_now != rank || step_now != step) return;
    if (kind == Kind::kKill) ::_exit(137);
    if (kind == Kind::kHang)
      while (true) ::pause();
    if (const char* mark = std::getenv("LIFTKIT_TEST_FAULT_MARK")) std::ofstream(mark) << step_now << "\n";
    for (int i = 0; i < 12000 && g_stop_signal == 0; ++i) ::usleep(10000);
  }
};

// What every step of train_epoch needs beyond the model: its precision and, in a data-parallel
// run, the process group and gradient all-reduce (null alone).
struct StepContext {
  ProcessGroup* group = nullptr;
  GradientAllReduce* gradients = nullptr;
  RankFault fault;
  int64_t steps_run = 0;  // steps this process has started (for the fault)
  // Ranks > 0 reseed torch's generator (their dropout masks) before every step from this
  // epoch seed and the step number, so that a mid-epoch resume (which restores rank 0's
  // generator only) reproduces their masks too.
  uint64_t dropout_seed = 0;
  // Per-rank BatchNorm (no sync_bn): rank 0's running statistics are copied to every rank
  // after each step (as DDP's broadcast_buffers), so that validation, the saved model and a
  // resume see one set of statistics. Empty otherwise.
  torch::Tensor flat_buffers;                // [sum numel] of the float buffers
  std::vector<torch::Tensor> float_buffers;  // views into the model
  models::Precision precision = models::Precision::kFp32;  // of the training step (validation stays fp32)
  int rank() const { return group ? group->rank() : 0; }
  void broadcast_buffers() {
    if (float_buffers.empty()) return;
    torch::NoGradGuard no_grad;
    // Rank 0 packs its buffers; the broadcast overwrites the others' flat copy, which they
    // unpack.
    const bool root = rank() == 0;
    int64_t at = 0;
    if (root)
      for (const auto& b : float_buffers) {
        flat_buffers.narrow(0, at, b.numel()).copy_(b.reshape({-1}));
        at += b.numel();
      }
    group->broadcast_from_rank0(flat_buffers);
    if (root) return;
    at = 0;
    for (auto& b : float_buffers) {
      b.copy_(flat_buffers.narrow(0, at, b.numel()).view_as(b));
      at += b.numel();
    }
  }
  int world() const { return group ? group->size() : 1; }
};

// Sums (loss x samples, samples, SIGINTs, SIGTERMs) over the ranks of one step, so that
// every rank logs the same loss and all stop after the same step, for the same reason
// (SIGINT wins). `signal`: this rank's stop signal or 0, then the job's.
void reduce_step(StepContext& parallel, double& loss_sum_m, int64_t& samples, int& signal) {
  if (parallel.group == nullptr) return;
  torch::Tensor t = torch::tensor({loss_sum_m, static_cast<double>(samples), signal == SIGINT ? 1.0 : 0.0,
                                   signal != 0 && signal != SIGINT ? 1.0 : 0.0},
                                  torch::kDouble);
  parallel.group->all_reduce_sum(t);
  const double* v = t.data_ptr<double>();
  loss_sum_m = v[0];
  samples = static_cast<int64_t>(std::llround(v[1]));
  signal = v[2] > 0.0 ? SIGINT : v[3] > 0.0 ? SIGTERM : 0;
}

// One pass of the sampler; the caller has set lr, BN momentum, torch's seed. `resumed`
// continues a mid-epoch checkpoint: its steps are replayed through the sampler (not
// trained) and torch's generator is set to `rng` before the next step.
EpochLoss train_epoch(models::LiftingModel& model, torch::optim::Adam& optimizer,
                      data::ChunkSampler& sampler, data::Batch& batch, torch::Device device,
                      ProgressBar& progress, int64_t epoch, const EpochLoss& resumed,
                      const torch::Tensor& rng, StepContext& parallel) {
  model->train();
  sampler.start_epoch();
  EpochLoss loss = resumed;
  for (int64_t i = 0; i < resumed.steps; ++i)
    if (!sampler.next(batch))
      throw Error(fmt::format("the mid-epoch checkpoint holds {} steps of epoch {}, which has only {}",
                              resumed.steps, epoch + 1, i));
  if (resumed.steps > 0 && rng.defined()) set_torch_rng_state(rng);
  int64_t& step = loss.steps;
  const int64_t steps_per_epoch = sampler.num_batches();
  const int world = parallel.world();
  const models::Precision precision = parallel.precision;
  while (sampler.next(batch)) {
    ++step;
    // A rank needs at least two chunks (training-mode BatchNorm): a last batch smaller than
    // that on some rank is skipped by every rank (at most 2 x ranks - 1 chunks per epoch).
    const bool skip = world > 1 && batch.global_size < 2 * world;
    double loss_m = 0.0;
    if (!skip) {
      parallel.fault.at_step(parallel.rank(), ++parallel.steps_run);
      if (parallel.rank() > 0) torch::manual_seed(epoch_seed(parallel.dropout_seed, step));
      loss_m = train_step(model, optimizer, batch, device, /*times=*/nullptr, parallel.gradients, precision);
      parallel.broadcast_buffers();
    }
    if (!std::isfinite(loss_m))
      throw Error(fmt::format("epoch {} step {}: the training loss is {} although every data value is "
                              "finite and within +-1e4; lower train.lr",
                              epoch + 1, step, loss_m));
    int64_t n = skip ? 0 : batch.size * batch.output_frames;
    double sum_m = loss_m * static_cast<double>(n);
    int signal = g_stop_signal;
    reduce_step(parallel, sum_m, n, signal);
    loss.sum_m += sum_m;
    loss.samples += n;
    progress.update(step, loss.samples);
    if (signal != 0 && step < steps_per_epoch) {
      loss.stopped = true;
      loss.signal = signal;
      break;
    }
  }
  return loss;
}

}  // namespace

void copy_weights(models::LiftingModel& from, models::LiftingModel& to) {
  torch::NoGradGuard no_grad;
  auto copy_all = [](const torch::OrderedDict<std::string, torch::Tensor>& src,
                     torch::OrderedDict<std::string, torch::Tensor> dst, const char* what) {
    LIFTKIT_ASSERT(src.size() == dst.size(),
                   fmt::format("the two variants have {} and {} {}", src.size(), dst.size(), what));
    for (const auto& item : src) {
      torch::Tensor* d = dst.find(item.key());
      LIFTKIT_ASSERT(d != nullptr, std::string(what) + " '" + item.key() + "' missing in the other variant");
      LIFTKIT_ASSERT(d->sizes() == item.value().sizes(), std::string(what) + " '" + item.key() + "' shape");
      d->copy_(item.value());
    }
  };
  copy_all(from->named_parameters(), to->named_parameters(), "parameters");
  copy_all(from->named_buffers(), to->named_buffers(), "buffers");
}

double validation_mpjpe_mm(models::LiftingModel& model, const data::SequenceSet& set,
                           torch::Device device, ProcessGroup* group) {
  LIFTKIT_ASSERT(set.has_3d(), "validation needs 3D targets");
  torch::NoGradGuard no_grad;
  model->eval();
  const int64_t pad = model->pad(), joints = set.num_joints;
  data::SequenceIterator sequences(set, pad, model->causal_shift());
  data::EvalSequence seq;
  double sum_m = 0;
  int64_t count = 0;
  // This rank's sequences: those whose first frame falls in its share of all frames.
  const int rank = group ? group->rank() : 0, world = group ? group->size() : 1;
  const int64_t total = set.total_frames();
  int64_t first_frame = 0;
  while (sequences.next(seq)) {
    const int64_t owner = world == 1 ? 0 : first_frame * world / std::max<int64_t>(total, 1);
    first_frame += seq.frames;
    if (owner != rank) continue;
    // inputs: [1, T + 2 pad, J, 2] -> predicted: [1, T, J, 3]
    auto inputs = torch::from_blob(seq.inputs.data(), {1, seq.frames + 2 * pad, joints, 2}).to(device);
    auto target = torch::from_blob(const_cast<float*>(seq.targets), {1, seq.frames, joints, 3}).to(device);
    auto predicted = model->forward(inputs);
    LIFTKIT_ASSERT(predicted.sizes() == target.sizes(), "Dense output must cover every frame");
    sum_m += (predicted - target).norm(2, {-1}).sum().item<double>();
    count += seq.frames * joints;
  }
  if (group != nullptr) {
    torch::Tensor t = torch::tensor({sum_m, static_cast<double>(count)}, torch::kDouble);
    group->all_reduce_sum(t);
    sum_m = t[0].item<double>();
    count = static_cast<int64_t>(std::llround(t[1].item<double>()));
  }
  LIFTKIT_ASSERT(count > 0, "no validation frames");
  return 1000.0 * sum_m / static_cast<double>(count);
}

models::ModelConfig model_config_for(const RunConfig& config, const data::Dataset& dataset) {
  models::ModelConfig m = config.model;
  m.joints = models::joint_layout(dataset.skeleton);
  return m;
}

data::Dataset load_run_data(const DataConfig& config, const std::string& path_override,
                            std::string& source) {
  const std::string path = path_override.empty() ? config.path : path_override;
  if (!path.empty()) {
    source = path;
    return data::read_dataset(path);
  }
  source = fmt::format("synthetic data (seed {}, {} frames per action)", config.synth.seed,
                       config.synth.frames);
  return data::synthesize(config.synth);
}

namespace {

// A receptive field longer than every training sequence would train on windows that are
// mostly edge padding: refused, naming the longest sequence.
void check_receptive_field(const models::LiftingModelImpl& model, const data::SequenceSet& set,
                           const std::string& source) {
  int64_t longest = 0;
  for (const data::Sequence& q : set.sequences) longest = std::max(longest, q.frames);
  if (!set.sequences.empty() && model.receptive_field() > longest)
    throw UsageError(fmt::format("model.filter_widths give a receptive field of {} frames, longer than every "
                                 "training sequence of {} (the longest has {} frames); use narrower filter_widths "
                                 "or longer sequences", model.receptive_field(), source, longest));
}

// The first line where two config texts differ, "`a` against `b`", for messages.
std::string first_difference(const std::string& a, const std::string& b) {
  std::istringstream sa(a), sb(b);
  std::string la, lb;
  while (true) {
    const bool ga = static_cast<bool>(std::getline(sa, la)), gb = static_cast<bool>(std::getline(sb, lb));
    if (!ga && !gb) return "";
    if (!ga) la = "(nothing)";
    if (!gb) lb = "(nothing)";
    if (la != lb || !ga || !gb) return "`" + la + "` against `" + lb + "`";
  }
}

// A last.pt copied in from another run would continue that run here and overwrite this
// run's best.pt and metrics.csv: its saved [model], [data] and [synth] must be those of the
// directory's config.toml ([train] may differ: a resume can extend the schedule before it
// writes last.pt again).
void check_checkpoint_belongs_to_run(const std::string& run_dir, const std::string& last_path,
                                     const RunConfig& saved) {
  const std::string toml_path = run_dir + "/config.toml";
  if (!fs::exists(toml_path)) return;
  RunConfig listed = config_from_toml(parse_toml(read_text(toml_path), toml_path));
  listed.train = saved.train;
  const std::string want = config_to_toml(listed), have = config_to_toml(saved);
  if (want != have)
    throw Error(fmt::format("{}: not this run's checkpoint: its model or data differ from {} ({}); was it copied "
                            "from another run? Resume the run it came from, or start a new one with --out",
                            last_path, toml_path, first_difference(have, want)));
}

}  // namespace

RunConfig resume_config(const std::string& run_dir, const std::vector<std::string>& overrides) {
  const std::string path = run_dir + "/last.pt";
  if (!fs::exists(path)) throw Error(path + ": no checkpoint to resume from");
  CheckpointReader reader(path);
  TomlDocument doc = parse_toml(reader.state().config_toml, path + " (saved config)");
  check_checkpoint_belongs_to_run(run_dir, path, config_from_toml(doc));
  for (const auto& o : overrides) apply_toml_override(doc, o);
  return config_from_toml(doc);
}

namespace {

// Dropout seeds differ per rank (rank 0 keeps the single-process seed).
uint64_t rank_seed(uint64_t seed, int rank) {
  return rank == 0 ? seed : epoch_seed(seed ^ 0x5bd1e995ULL, -1 - static_cast<int64_t>(rank));
}

TrainResult train_locked(const RunConfig& config, const data::Dataset& dataset, const std::string& source,
                         const TrainOptions& options, std::ostream& out) {
  const TrainConfig& tc = config.train;
  ProcessGroup* const group = options.group;
  const int rank = group ? group->rank() : 0, world = group ? group->size() : 1;
  const bool writer = rank == 0;  // rank 0 alone writes the run's files
  const torch::Device device = options.device;
  const std::string& dir = options.run_dir;
  const std::string last_path = dir + "/last.pt";
  if (!options.resume && fs::exists(last_path))
    throw UsageError(dir + " already holds a run (last.pt); continue it with --resume " + dir +
                     " or choose another --out");
  const std::string config_text = config_to_toml(config);
  if (!options.resume) check_fresh_run_dir(dir, config_text);
  if (writer) core::remove_stale_temp_files(dir, out);

  // Data: sequences prepared once; batches are views of the sampler's reused buffers.
  const data::SequenceSet train_set = data::prepare_sequences(dataset, split_options(config, false), source);
  const data::SequenceSet test_set = data::prepare_sequences(dataset, split_options(config, true), source);
  data::check_sequence_values(train_set, source, "training");
  data::check_sequence_values(test_set, source, "validation");

  const models::ModelConfig model_cfg = model_config_for(config, dataset);
  torch::manual_seed(tc.seed);
  models::LiftingModel model = models::make_model(model_cfg, models::Variant::Training);
  models::LiftingModel dense = models::make_model(model_cfg, models::Variant::Dense);
  model->to(device);
  dense->to(device);
  torch::optim::Adam optimizer(model->parameters(),
                               torch::optim::AdamOptions(tc.lr).amsgrad(tc.amsgrad));
  data::ChunkSampler sampler(train_set, chunk_options(config, *model));
  sampler.set_shard(rank, world);
  if (sampler.num_chunks() == 0)
    throw Error(fmt::format("{}: no training frames for subjects {}", source,
                            fmt::join(config.data.subjects_train, ",")));
  check_receptive_field(*model, train_set, source);

  TrainingState state;
  const int threads = torch::get_num_threads();
  state.config_toml = config_text + "\n" + run_note_line("intra_op_threads", std::to_string(threads)) +
                      run_note_line("data_fingerprint", data_fingerprint(config.data.path)) +
                      run_note_line("processes", std::to_string(world));
  if (options.resume) {
    CheckpointReader reader(last_path, device);
    const models::ModelConfig saved = reader.model_config();
    if (!same_model(saved, model_cfg))
      throw Error(last_path + ": the checkpoint's model (" + models::describe(saved) +
                  ") differs from the config's (" + models::describe(model_cfg) + ")");
    const TrainingState saved_state = reader.state();
    // Resuming must train what the run trained: same data and recipe (D6 of issue 9).
    std::vector<std::string> changed = changed_keys(
        config_from_toml(parse_toml(saved_state.config_toml, last_path + " (saved config)")), config);
    const std::string saved_data = run_note(saved_state.config_toml, "data_fingerprint");
    const std::string now_data = run_note(state.config_toml, "data_fingerprint");
    if (!saved_data.empty() && saved_data != now_data)
      changed.push_back("the data file's contents (" + saved_data + " -> " + now_data + ")");
    if (!changed.empty()) {
      const std::string list = fmt::format("{}", fmt::join(changed, "; "));
      if (!options.allow_changes)
        throw UsageError(fmt::format("{}: resuming would change what this run trains on: {}; start a new "
                                     "run with --out, or pass --allow-changes to resume with them anyway",
                                     last_path, list));
      out << "warning: resuming with changes (--allow-changes): " << list << "\n";
    }
    const std::string saved_world = run_note(saved_state.config_toml, "processes");
    if (saved_world != std::to_string(world) && !(saved_world.empty() && world == 1))
      out << fmt::format("warning: this run was trained with {} processes and resumes with {}: it continues "
                         "from the same global batches, but the results will not be bit-identical to an "
                         "uninterrupted run\n",
                         saved_world.empty() ? "1" : saved_world, world);
    const std::string saved_threads = run_note(saved_state.config_toml, "intra_op_threads");
    if (!saved_threads.empty() && saved_threads != std::to_string(threads))
      out << fmt::format("warning: this run was trained with {} intra-op threads and resumes with {}: the "
                         "results will not be bit-identical to an uninterrupted run (use --threads {})\n",
                         saved_threads, threads, saved_threads);
    reader.load_model(model);
    check_finite_parameters(model, last_path);
    reader.load_optimizer(optimizer);
    state.epochs_done = saved_state.epochs_done;
    state.history = saved_state.history;
    state.steps_in_epoch = saved_state.steps_in_epoch;
    state.epoch_loss_sum_m = saved_state.epoch_loss_sum_m;
    state.epoch_samples = saved_state.epoch_samples;
    state.torch_rng = writer ? saved_state.torch_rng : torch::Tensor();  // rank 0's dropout stream
    sampler.set_rng_state(saved_state.sampler_rng);
    // A mid-epoch last.pt does not hold an epoch's final weights: nothing to publish from it
    // (the process that wrote it repaired best.pt and epoch_NNN.pt when it started).
    if (!writer) {
    } else if (state.steps_in_epoch == 0) {
      repair_run_files(dir, last_path, state, tc, out);
    } else {
      write_run_files(dir, state.history);
    }
  }
  if (writer) core::write_text_atomically(dir + "/config.toml", config_text);

  // Data parallel: identical replicas to start from (rank 0's), the gradient all-reduce,
  // and BatchNorm statistics over all ranks with train.sync_bn.
  std::unique_ptr<GradientAllReduce> gradients;
  std::unique_ptr<models::ScopedBatchNormSync> bn_sync;
  StepContext parallel;
  parallel.precision = models::parse_precision(tc.precision);
  if (group != nullptr) {
    torch::NoGradGuard no_grad;
    for (auto& p : model->parameters()) group->broadcast_from_rank0(p);
    for (auto& b : model->buffers()) group->broadcast_from_rank0(b);
    gradients = std::make_unique<GradientAllReduce>(model->parameters(), *group);
    if (tc.sync_bn)
      bn_sync = std::make_unique<models::ScopedBatchNormSync>([group](torch::Tensor& t) { group->all_reduce_sum(t); });
    parallel.group = group;
    parallel.gradients = gradients.get();
    if (!tc.sync_bn) {
      int64_t numel = 0;
      for (auto& b : model->buffers())
        if (b.is_floating_point()) {
          parallel.float_buffers.push_back(b);
          numel += b.numel();
        }
      // Buffers of one dtype (the model's); num_batches_tracked counts alike on every rank.
      if (numel > 0) parallel.flat_buffers = torch::empty({numel}, parallel.float_buffers[0].options());
    }
    parallel.fault = RankFault::from_environment();
  }

  out << fmt::format("model: {} | receptive field {} frames | {} parameters | {:.4f} GFLOP per training frame\n",
                     models::describe(model_cfg), model->receptive_field(), models::count_parameters(*model),
                     models::training_flops_per_frame(model_cfg) * 1e-9);
  out << fmt::format("data: {} | train {} ({} frames, {} sequences) | test {} ({} frames, {} sequences)\n",
                     source, fmt::join(config.data.subjects_train, ","), train_set.total_frames(),
                     train_set.sequences.size(), fmt::join(config.data.subjects_test, ","),
                     test_set.total_frames(), test_set.sequences.size());
  out << fmt::format("run: {} | device {}{} | {} steps of {} per epoch | {}\n", dir, device.str(),
                     group == nullptr ? std::string()
                                      : fmt::format(" | {} processes ({}, {} threads each, {:.2f} MiB of gradients "
                                                    "all-reduced per step in {} bucket{}{})",
                                                    world, group->backend(), threads,
                                                    static_cast<double>(gradients->bytes_per_step()) / (1 << 20),
                                                    gradients->buckets(), gradients->buckets() > 1 ? "s" : "",
                                                    tc.sync_bn ? ", BatchNorm synchronised" : ""),
                     sampler.num_batches(), tc.batch_size,
                     state.steps_in_epoch > 0
                         ? fmt::format("resuming at step {} of epoch {}", state.steps_in_epoch + 1,
                                       state.epochs_done + 1)
                     : state.epochs_done > 0 ? fmt::format("resuming after epoch {}", state.epochs_done)
                                             : std::string("fresh start"));
  if (state.epochs_done >= tc.epochs)
    out << fmt::format("nothing to train: {} of {} epochs are done (raise it with --set train.epochs=N)\n",
                       state.epochs_done, tc.epochs);
  out.flush();

  double best_val = std::numeric_limits<double>::infinity();
  for (const auto& m : state.history) best_val = std::min(best_val, m.val_mpjpe_mm);

  state.sampler_rng = sampler.rng_state();  // a mid-epoch checkpoint of epoch 1 needs it too
  TrainResult result;
  const StopSignals stop_signals;
  data::Batch batch;
  for (int64_t epoch = state.epochs_done; epoch < tc.epochs; ++epoch) {
    if (options.stop_after_epochs >= 0 && epoch >= options.stop_after_epochs) break;

    const auto start = Clock::now();
    const double lr = lr_at_epoch(tc, epoch), bn_momentum = bn_momentum_at_epoch(tc, epoch);
    set_learning_rate(optimizer, lr);
    model->set_bn_momentum(bn_momentum);
    torch::manual_seed(epoch_seed(tc.seed, epoch));
    parallel.dropout_seed = epoch_seed(rank_seed(tc.seed, rank), epoch);

    ProgressBar progress(writer ? options.progress : ProgressBar::Mode::Off,
                         fmt::format("epoch {}/{}", epoch + 1, tc.epochs), sampler.num_batches());
    EpochLoss resumed;
    resumed.sum_m = state.epoch_loss_sum_m;
    resumed.samples = state.epoch_samples;
    resumed.steps = state.steps_in_epoch;
    const EpochLoss loss =
        train_epoch(model, optimizer, sampler, batch, device, progress, epoch, resumed, state.torch_rng, parallel);
    state.steps_in_epoch = 0;
    state.epoch_loss_sum_m = 0;
    state.epoch_samples = 0;
    state.torch_rng = torch::Tensor();
    if (loss.stopped) {
      // A mid-epoch checkpoint: the sampler state stays the one this epoch started from.
      progress.finish();
      TrainingState partial = state;
      partial.steps_in_epoch = loss.steps;
      partial.epoch_loss_sum_m = loss.sum_m;
      partial.epoch_samples = loss.samples;
      partial.torch_rng = torch_rng_state();
      partial.lr = lr;
      partial.bn_momentum = bn_momentum;
      if (writer) write_checkpoint(last_path, model, optimizer, partial);
      result.stop_signal = loss.signal;
      out << fmt::format("stopped by {} after step {} of {} of epoch {}/{}: last.pt holds the run up to "
                         "that step (a resume continues from it bit-identically)\n",
                         signal_name(result.stop_signal), loss.steps, sampler.num_batches(), epoch + 1, tc.epochs);
      break;
    }
    const double train_seconds = seconds_since(start);
    progress.note(fmt::format("validating on {} frames", test_set.total_frames()));
    copy_weights(model, dense);
    const double val_mm = validation_mpjpe_mm(dense, test_set, device, group);
    progress.finish();

    EpochMetrics m;
    m.epoch = epoch + 1;
    m.train_mpjpe_mm = 1000.0 * loss.sum_m / static_cast<double>(loss.samples);
    m.val_mpjpe_mm = val_mm;
    m.lr = lr;
    m.bn_momentum = bn_momentum;
    m.seconds = seconds_since(start);
    m.samples_per_s = static_cast<double>(loss.samples - resumed.samples) / train_seconds;
    state.history.push_back(m);
    state.epochs_done = epoch + 1;
    state.lr = lr_at_epoch(tc, epoch + 1);
    state.bn_momentum = bn_momentum_at_epoch(tc, epoch + 1);
    state.sampler_rng = sampler.rng_state();

    if (writer) {
      write_checkpoint(last_path, model, optimizer, state);
      core::crash_point("after_last_pt");
      if (val_mm < best_val) publish_copy(last_path, dir + "/best.pt");
      if (tc.checkpoint_every > 0 && (epoch + 1) % tc.checkpoint_every == 0)
        publish_copy(last_path, dir + "/" + epoch_checkpoint_name(epoch + 1));
      write_run_files(dir, state.history);
    }
    best_val = std::min(best_val, val_mm);
    // A signal that arrived while validating or writing this epoch's files stops here; one
    // after the summary line (which a watcher may be waiting for) stops inside the next epoch.
    // Ranks agree: one rank's signal stops them all.
    int pending_signal = g_stop_signal;
    if (group != nullptr) {
      double no_loss = 0;
      int64_t no_samples = 0;
      reduce_step(parallel, no_loss, no_samples, pending_signal);
    }
    out << epoch_summary(m, tc.epochs) << "\n";
    if (pending_signal != 0 && epoch + 1 < tc.epochs) {
      result.stop_signal = pending_signal;
      out << fmt::format("stopped by {} after epoch {}/{}: last.pt holds it\n", signal_name(pending_signal),
                         epoch + 1, tc.epochs);
    }
    out.flush();
    if (result.stop_signal != 0) break;
  }

  result.history = state.history;
  result.model = model;
  return result;
}

}  // namespace

TrainResult train(const RunConfig& config, const data::Dataset& dataset, const std::string& source,
                  const TrainOptions& options, std::ostream& out) {
  const std::string& dir = options.run_dir;
  if (dir.empty()) throw UsageError("train: no run directory given");
  const bool writer = options.group == nullptr || options.group->rank() == 0;
  std::unique_ptr<RunDirLock> lock;
  if (writer) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw Error(dir + ": cannot create the run directory: " + ec.message());
    lock = std::make_unique<RunDirLock>(dir);
  }
  std::ostringstream discarded;  // ranks other than 0 write nothing
  try {
    try {
      return train_locked(config, dataset, source, options, writer ? out : discarded);
    } catch (const c10::Error& e) {
      // LibTorch's own message names no file or key and carries a C++ backtrace.
      throw Error(fmt::format("{}: training failed inside LibTorch (model {}, data {}): {}", dir,
                              config.model.family(), source, e.what_without_backtrace()));
    }
  } catch (const std::exception& e) {
    // The other ranks are waiting for this one: tell them why it stops.
    if (options.group != nullptr) options.group->report_failure(e.what());
    throw;
  }
}

void repair_run(const std::string& run_dir, const TrainConfig& train_config, std::ostream& out) {
  const std::string last_path = run_dir + "/last.pt";
  if (!fs::exists(last_path)) return;
  const RunDirLock lock(run_dir);
  core::remove_stale_temp_files(run_dir, out);
  const TrainingState state = CheckpointReader(last_path).state();
  // A mid-epoch last.pt: the process that wrote it repaired the epoch files when it started.
  if (state.steps_in_epoch == 0) repair_run_files(run_dir, last_path, state, train_config, out);
}

}  // namespace liftkit::train
