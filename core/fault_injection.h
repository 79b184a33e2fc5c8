// Fault injection for the crash-safety tests (tests/cli/test_crash_safety.py): ends the
// process with _exit(137), as a SIGKILL would, at a chosen file-system call of liftkit's
// writers, so a test can prove that a kill at any of them loses nothing.
//
// LIFTKIT_TEST_CRASH_AT selects the point:
//   write:N, fsync:N, rename:N, link:N  just before the N-th (1-based) such call made by
//       core::AtomicFile (write, fsync of the file and of its directory, rename) and
//       core::publish_copy (link, rename), core::rename_no_replace (rename), counted over the whole process;
//   NAME  at crash_point(NAME), e.g. "after_last_pt" (train/trainer.cpp: right after an
//       epoch's last.pt is written);
//   count  no crash: at exit, prints "liftkit fault points: write=W fsync=F rename=R link=L"
//       to stderr, so a test can enumerate every point of a run.
// Unset (the normal case), each hook costs one load and one branch. An unparsable value
// ends the process with exit 2 and a message, so a typo cannot make a test pass silently.
// Definitions live in core/atomic_file.cpp.
#pragma once

namespace liftkit::core {

enum class FaultOp { Write = 0, Fsync = 1, Rename = 2, Link = 3 };

// Counts one call of `op`; ends the process when it is the selected one.
void fault_point(FaultOp op);

// Ends the process when LIFTKIT_TEST_CRASH_AT is exactly `name`.
void crash_point(const char* name);

}  // namespace liftkit::core
