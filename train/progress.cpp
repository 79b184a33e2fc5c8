// Progress bar drawing (see progress.h). Redraws at most 10 times a second: a redraw is a
// few hundred bytes of terminal output, negligible next to a ~1 s training step.
#include "train/progress.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>

namespace liftkit::train {

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const auto s = static_cast<int64_t>(std::llround(seconds));
  char buf[32];
  if (s >= 3600)
    std::snprintf(buf, sizeof buf, "%lld:%02lld:%02lld", static_cast<long long>(s / 3600),
                  static_cast<long long>(s / 60 % 60), static_cast<long long>(s % 60));
  else
    std::snprintf(buf, sizeof buf, "%lld:%02lld", static_cast<long long>(s / 60),
                  static_cast<long long>(s % 60));
  return buf;
}

ProgressBar::ProgressBar(Mode mode, std::string label, int64_t total_steps)
    : label_(std::move(label)), total_(total_steps), start_(Clock::now()), last_draw_(start_) {
  if (mode == Mode::Auto) {
    live_ = ::isatty(STDERR_FILENO) == 1;
    plain_ = !live_;
  }
}

ProgressBar::~ProgressBar() { finish(); }

void ProgressBar::update(int64_t step, int64_t samples) {
  if (!live_ && !plain_) return;
  const auto now = Clock::now();
  const double since_draw = std::chrono::duration<double>(now - last_draw_).count();
  if (live_ && since_draw < 0.1 && step < total_) return;
  if (plain_ && since_draw < 60.0) return;
  last_draw_ = now;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const double rate = elapsed > 0 ? samples / elapsed : 0.0;
  const double eta = step > 0 ? elapsed / step * (total_ - step) : NAN;
  const double fraction = total_ > 0 ? static_cast<double>(step) / total_ : 1.0;
  if (live_) {
    constexpr int kWidth = 30;
    const int filled = static_cast<int>(fraction * kWidth);
    std::string bar(static_cast<size_t>(filled), '#');
    bar.resize(kWidth, '.');
    std::fprintf(stderr, "\r%s [%s] %3d%% %lld/%lld  %.0f samples/s  ETA %s\033[K", label_.c_str(),
                 bar.c_str(), static_cast<int>(fraction * 100), static_cast<long long>(step),
                 static_cast<long long>(total_), rate, format_duration(eta).c_str());
    drawn_ = true;
  } else {
    std::fprintf(stderr, "%s: %lld/%lld steps, %.0f samples/s, ETA %s\n", label_.c_str(),
                 static_cast<long long>(step), static_cast<long long>(total_), rate,
                 format_duration(eta).c_str());
  }
  std::fflush(stderr);
}

void ProgressBar::note(const std::string& text) {
  if (!live_) return;
  std::fprintf(stderr, "\r%s: %s\033[K", label_.c_str(), text.c_str());
  std::fflush(stderr);
  drawn_ = true;
}

void ProgressBar::finish() {
  if (drawn_) {
    std::fprintf(stderr, "\r\033[K");
    std::fflush(stderr);
    drawn_ = false;
  }
}

}  // namespace liftkit::train
