// Error types shared by every liftkit library, and the always-on internal assert.
// User/data errors throw liftkit::Error (the CLI exits 1); usage errors throw
// liftkit::UsageError (exit 2); broken invariants throw liftkit::InternalError.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace liftkit {

// Bad input: the message names the file, the HDF5 path or line, and what was expected.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Bad command line or option value (exit code 2).
class UsageError : public Error {
 public:
  using Error::Error;
};

// A broken invariant inside liftkit: a bug, never the user's fault.
class InternalError : public std::logic_error {
 public:
  using std::logic_error::logic_error;
};

namespace detail {
[[noreturn]] inline void assert_fail(const char* expr, const char* file, int line,
                                     const std::string& msg) {
  std::ostringstream os;
  os << file << ":" << line << ": internal check failed: " << expr;
  if (!msg.empty()) os << ": " << msg;
  throw InternalError(os.str());
}
}  // namespace detail

}  // namespace liftkit

// Always on, also in Release. Second argument: a std::string-convertible message.
#define LIFTKIT_ASSERT(cond, msg)                                                   \
  do {                                                                              \
    if (!(cond)) ::liftkit::detail::assert_fail(#cond, __FILE__, __LINE__, (msg));  \
  } while (0)
