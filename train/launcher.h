// `liftkit train --nproc N`: starts N ranks of this binary on this machine with the
// environment torchrun would give them, and watches them: the first rank that fails ends
// the job (the others get a grace period to stop, then SIGKILL), so it never hangs.
// Torch-free: plain POSIX processes.
#pragma once

#include <ostream>
#include <string>
#include <vector>

namespace liftkit::train {

struct LaunchOptions {
  int nproc = 2;                     // ranks to start (WORLD_SIZE)
  std::vector<std::string> argv;     // each rank's command line (argv[0] is ignored: /proc/self/exe runs)
  int grace_seconds = 10;            // after a rank fails, how long the others get to stop
};

// Runs the ranks to completion and returns the job's exit status: 0 when every rank
// succeeded; 128 + signal when SIGINT/SIGTERM to this process (forwarded to every rank)
// stopped them; otherwise the failing rank's status (1 or 2), with a line on `err` naming
// the rank, its pid and how it ended. Rank 0 keeps this process's stdout; the others write
// theirs to /dev/null (rank 0 alone reports). Every rank also gets LOCAL_WORLD_SIZE and
// LIFTKIT_LAUNCHER_PID (so it does not launch again), and dies with this process.
int launch_local_ranks(const LaunchOptions& options, std::ostream& err);

// A loopback TCP port nothing listens on now (the kernel's pick for port 0). Another
// process could take it before rank 0 binds it; rank 0 then fails naming the address.
int free_loopback_port();

// Whether this process was started by launch_local_ranks.
bool launched_as_rank();

// This process's command line (/proc/self/cmdline).
std::vector<std::string> own_command_line();

}  // namespace liftkit::train
