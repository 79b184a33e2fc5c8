// SIGINT / SIGTERM while training: the handler only records the signal; the epoch loop
// polls it after every step and stops at a step (or epoch) boundary (trainer.h).
#pragma once

#include <memory>

namespace liftkit::train {

// Installs the recording handler for SIGINT and SIGTERM for the lifetime of the object
// (SA_RESETHAND: a second signal gets the default action and kills); the previous handlers
// are restored after it. Clears the recorded signal when installed.
class StopSignals {
 public:
  StopSignals();
  ~StopSignals();
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

 private:
  struct Saved;  // the previous handlers
  std::unique_ptr<Saved> saved_;
};

// The signal recorded since the handler was installed (SIGINT or SIGTERM), else 0.
int pending_stop_signal();

// "SIGINT", "SIGTERM" or "a signal".
const char* signal_name(int signal_number);

}  // namespace liftkit::train
