// Local rank launcher (see launcher.h).
#include "train/launcher.h"

#include <fmt/format.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <thread>

#include "core/error.h"

namespace liftkit::train {
namespace {

volatile std::sig_atomic_t g_signal = 0;
extern "C" void record_signal(int s) { g_signal = s; }

}  // namespace

int free_loopback_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw Error(std::string("--nproc: cannot open a socket to pick a port: ") + std::strerror(errno));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof addr;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    const int e = errno;
    ::close(fd);
    throw Error(std::string("--nproc: cannot pick a free loopback port: ") + std::strerror(e));
  }
  ::close(fd);
  return ntohs(addr.sin_port);
}

namespace {

std::string describe_status(int status) {
  if (WIFEXITED(status)) return fmt::format("exited with status {}", WEXITSTATUS(status));
  if (WIFSIGNALED(status)) {
    const int s = WTERMSIG(status);
    const char* name = ::strsignal(s);
    return fmt::format("was killed by signal {} ({})", s, name ? name : "?");
  }
  return fmt::format("ended with wait status {}", status);
}

struct Rank {
  pid_t pid = -1;
  bool running = false;
  int status = 0;
};

}  // namespace

bool launched_as_rank() { return std::getenv("LIFTKIT_LAUNCHER_PID") != nullptr; }

std::vector<std::string> own_command_line() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  const std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::vector<std::string> out;
  std::string word;
  for (const char c : all) {
    if (c == '\0') {
      out.push_back(word);
      word.clear();
    } else {
      word += c;
    }
  }
  return out;
}

int launch_local_ranks(const LaunchOptions& options, std::ostream& err) {
  LIFTKIT_ASSERT(options.nproc >= 1 && !options.argv.empty(), "launch: ranks and a command line");
  const int port = free_loopback_port();
  const pid_t launcher = ::getpid();
  std::vector<std::string> args = options.argv;
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);

  // Signals: recorded here and forwarded to every rank (the ranks have their own process
  // group, so a terminal's Ctrl-C reaches them once, through this process).
  struct sigaction action {}, old_int {}, old_term {};
  action.sa_handler = record_signal;
  sigemptyset(&action.sa_mask);
  ::sigaction(SIGINT, &action, &old_int);
  ::sigaction(SIGTERM, &action, &old_term);
  g_signal = 0;

  std::vector<Rank> ranks(static_cast<size_t>(options.nproc));
  pid_t group = 0;
  for (int r = 0; r < options.nproc; ++r) {
    const pid_t pid = ::fork();
    if (pid < 0) throw Error(std::string("--nproc: fork failed: ") + std::strerror(errno));
    if (pid == 0) {
      ::setpgid(0, group);
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (::getppid() != launcher) ::_exit(137);  // the launcher is already gone
      ::signal(SIGINT, SIG_DFL);
      ::signal(SIGTERM, SIG_DFL);
      ::setenv("MASTER_ADDR", "127.0.0.1", 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(options.nproc).c_str(), 1);
      ::setenv("RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_WORLD_SIZE", std::to_string(options.nproc).c_str(), 1);
      ::setenv("LIFTKIT_LAUNCHER_PID", std::to_string(launcher).c_str(), 1);
      if (r > 0) {
        const int null = ::open("/dev/null", O_WRONLY);
        if (null >= 0) ::dup2(null, STDOUT_FILENO);
      }
      ::execv("/proc/self/exe", argv.data());
      std::fprintf(stderr, "error: rank %d: cannot run /proc/self/exe: %s\n", r, std::strerror(errno));
      ::_exit(127);
    }
    if (group == 0) group = pid;
    ::setpgid(pid, group);  // also here: whichever of parent and child runs first
    ranks[static_cast<size_t>(r)] = Rank{pid, true, 0};
  }

  using Clock = std::chrono::steady_clock;
  int failed_rank = -1, forwarded = 0, running = options.nproc;
  Clock::time_point deadline{};
  while (running > 0) {
    if (g_signal != 0 && forwarded == 0) {
      forwarded = g_signal;
      ::kill(-group, forwarded);
    }
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, WNOHANG);
    if (pid > 0) {
      for (size_t r = 0; r < ranks.size(); ++r) {
        if (ranks[r].pid != pid) continue;
        ranks[r].running = false;
        ranks[r].status = status;
        --running;
        const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
        // Stopped by the forwarded signal: exited 128 + signal after saving, or (the signal
        // arriving after it had already stopped with the others and restored the default
        // action) killed by it.
        const bool stopped = forwarded != 0 && ((WIFEXITED(status) && WEXITSTATUS(status) == 128 + forwarded) ||
                                                (WIFSIGNALED(status) && WTERMSIG(status) == forwarded));
        if (!ok && !stopped && failed_rank < 0) {
          failed_rank = static_cast<int>(r);
          err << fmt::format("error: rank {} of {} (pid {}) {}; stopping the job (the other ranks get {} s)\n", r,
                             options.nproc, pid, describe_status(status), options.grace_seconds);
          err.flush();
          deadline = Clock::now() + std::chrono::seconds(options.grace_seconds);
        }
      }
      continue;
    }
    if (failed_rank >= 0 && Clock::now() >= deadline) {
      for (size_t r = 0; r < ranks.size(); ++r) {
        if (!ranks[r].running) continue;
        err << fmt::format("error: rank {} (pid {}) did not stop within {} s of rank {}'s failure; killing it\n", r,
                           ranks[r].pid, options.grace_seconds, failed_rank);
        ::kill(ranks[r].pid, SIGKILL);
      }
      deadline = Clock::now() + std::chrono::hours(1);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ::sigaction(SIGINT, &old_int, nullptr);
  ::sigaction(SIGTERM, &old_term, nullptr);

  if (failed_rank >= 0) {
    const int status = ranks[static_cast<size_t>(failed_rank)].status;
    return WIFEXITED(status) && WEXITSTATUS(status) == 2 ? 2 : 1;
  }
  if (forwarded != 0) return 128 + forwarded;
  return 0;
}

}  // namespace liftkit::train
