// Training progress on stderr: a live bar with samples/s and ETA when stderr is a terminal,
// otherwise a plain line about once a minute (logs stay readable), or nothing when disabled.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace liftkit::train {

class ProgressBar {
 public:
  enum class Mode { Off, Auto };  // Auto: live bar on a TTY, periodic lines otherwise
  ProgressBar(Mode mode, std::string label, int64_t total_steps);
  ~ProgressBar();  // clears a live bar

  // After step `step` (1-based) of total_steps, with `samples` processed so far.
  void update(int64_t step, int64_t samples);
  // Replaces a live bar with "<label>: <text>" until finish(), e.g. while validating.
  void note(const std::string& text);
  void finish();  // clears the bar (idempotent)

 private:
  using Clock = std::chrono::steady_clock;
  bool live_ = false, plain_ = false, drawn_ = false;
  std::string label_;
  int64_t total_;
  Clock::time_point start_, last_draw_;
};

// "1:05:03", "4:07", "0:09".
std::string format_duration(double seconds);

}  // namespace liftkit::train
