#!/usr/bin/python3
"""Runs the bad-input corpus (make_corpus.py) against the real liftkit binary (issue 9).

Usage: test_bad_inputs.py LIFTKIT [NAME_SUBSTRING]     (LIFTKIT_CORPUS_FULL=1: the extended corpus too)
Every case must end within its timeout (a hang fails), with its exit code (a signal fails),
with "error: " and every expected substring on stderr, none of the signs of a crash or of an
unhandled library error (LibTorch's "Exception raised from", a C++ backtrace, std::terminate,
bad_alloc, a failed internal check, a sanitizer report), a message short enough to read, and
its directory exactly as the corpus wrote it: no output, no temp file, inputs unchanged. The
shared fixtures must be unchanged afterwards too. Cases run 3 at a time.
Ends with "N passed, N failed".
"""

import collections
import concurrent.futures
import hashlib
import os
import re
import subprocess
import sys
import tempfile
import time
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)
from suite_runner import run_suite  # noqa: E402
import make_corpus  # noqa: E402

LIFTKIT = None
ONLY = ""
FULL = os.environ.get("LIFTKIT_CORPUS_FULL") == "1"  # also make_corpus.EXTENDED
WORKERS = 3
FORBIDDEN = ["Exception raised from", "terminate called", "Segmentation", "internal check failed", "bad_alloc",
             "AddressSanitizer", "runtime error:", "what():", "Aborted", "core dumped",
             "Could this error message be improved"]  # LibTorch's own boilerplate, passed through
# A C++ backtrace as LibTorch (c10::Error) or glibc print one.
BACKTRACE = re.compile(r"^(frame #\d+:|#\d+ 0x[0-9a-f]+|\s*\S+\(\+0x[0-9a-f]+\) \[0x)", re.M)
MAX_MESSAGE_CHARS = 3000


def snapshot(directory):
    """{relative path: sha1} of every file under `directory`."""
    out = {}
    for dirpath, _, files in os.walk(directory):
        for name in files:
            path = os.path.join(dirpath, name)
            if os.path.islink(path) or not os.path.isfile(path):
                out[os.path.relpath(path, directory)] = "special"
                continue
            with open(path, "rb") as f:
                out[os.path.relpath(path, directory)] = hashlib.sha1(f.read()).hexdigest()
    return out


def run_case(case):
    before = snapshot(case.directory)
    start = time.monotonic()
    try:
        r = subprocess.run([LIFTKIT, *case.argv], capture_output=True, timeout=case.timeout_s,
                           stdin=subprocess.DEVNULL, cwd=case.directory)
        code, out, err = r.returncode, r.stdout, r.stderr
    except subprocess.TimeoutExpired as e:
        code, out, err = "timeout", e.stdout or b"", e.stderr or b""
    return {"code": code, "stdout": out.decode("utf-8", "replace"), "stderr": err.decode("utf-8", "replace"),
            "seconds": time.monotonic() - start, "before": before, "after": snapshot(case.directory)}


class BadInputTest(unittest.TestCase):
    """One test per case (test_<case name>), plus checks of the corpus as a whole. The corpus is
    built and run once, before the tests, by prepare()."""
    tmp = fixtures = None
    cases, results = [], {}
    fixtures_before = fixtures_after = None

    def check(self, case):
        r = self.results[case.name]
        shown = (f"\nargs: liftkit {' '.join(case.argv)}\nexit: {r['code']}\nstdout: {r['stdout'][-1500:]}\n"
                 f"stderr: {r['stderr'][-1500:]}")
        self.assertNotEqual(r["code"], "timeout", f"hung for {case.timeout_s:.0f} s" + shown)
        self.assertEqual(r["code"], case.code, "exit code" + shown)
        for bad in FORBIDDEN:
            self.assertNotIn(bad, r["stderr"], shown)
        self.assertIsNone(BACKTRACE.search(r["stderr"]), "a C++ backtrace" + shown)
        leftovers = [p for p in r["after"] if ".tmp-" in os.path.basename(p)]
        self.assertEqual(leftovers, [], "temporary files left behind" + shown)
        if case.code == 0:
            return
        if case.code == 1:  # usage errors from CLI11 read "--option: problem" instead
            self.assertIn("error: ", r["stderr"], shown)
        for m in case.mentions:
            self.assertIn(m, r["stderr"], f"the message must mention {m!r}" + shown)
        self.assertLess(len(r["stderr"]), MAX_MESSAGE_CHARS, "a message too long to read" + shown)
        added = sorted(set(r["after"]) - set(r["before"]))
        self.assertEqual(added, [], "outputs written for a refused input" + shown)
        changed = sorted(p for p in r["before"] if r["after"].get(p) != r["before"][p])
        self.assertEqual(changed, [], "inputs changed or removed" + shown)

    def test_fixtures_unchanged(self):
        self.assertEqual(self.fixtures_after, self.fixtures_before)

    def test_corpus_is_large_and_deterministic(self):
        if not ONLY:
            bad = [c for c in self.cases if c.code != 0]
            self.assertGreaterEqual(len(bad), 150)
            self.assertGreaterEqual(len({c.reader for c in bad}), 8)
        # The same fixtures give the same corpus, byte for byte.
        with tempfile.TemporaryDirectory() as again:
            rebuilt = {c.name: c for c in make_corpus.build(again, self.fixtures, FULL)}
            for case in self.cases:
                self.assertEqual(self.results[case.name]["before"], snapshot(rebuilt[case.name].directory),
                                 case.name)


def prepare():
    """Builds the fixtures and the corpus, runs every case, and adds one test per case."""
    cls = BadInputTest
    cls.tmp = tempfile.TemporaryDirectory(prefix="liftkit_corpus_")
    start = time.monotonic()
    fixtures_dir = os.path.join(cls.tmp.name, "fixtures")
    cls.fixtures = make_corpus.make_fixtures(LIFTKIT, fixtures_dir)
    cls.fixtures_before = snapshot(fixtures_dir)
    built = time.monotonic()
    cls.cases = [c for c in make_corpus.build(os.path.join(cls.tmp.name, "cases"), cls.fixtures, FULL)
                 if ONLY in c.name]
    generated = time.monotonic()
    with concurrent.futures.ThreadPoolExecutor(max_workers=WORKERS) as pool:
        cls.results = dict(zip((c.name for c in cls.cases), pool.map(run_case, cls.cases)))
    cls.fixtures_after = snapshot(fixtures_dir)
    done = time.monotonic()
    per_reader = collections.Counter(c.reader for c in cls.cases)
    print(f"fixtures {built - start:.1f} s, corpus {generated - built:.1f} s, "
          f"{len(cls.cases)} cases {done - generated:.1f} s ({WORKERS} at a time): "
          + ", ".join(f"{k} {v}" for k, v in sorted(per_reader.items())), flush=True)
    slow = sorted(cls.results.items(), key=lambda kv: -kv[1]["seconds"])[:3]
    print("slowest: " + ", ".join(f"{n} {r['seconds']:.1f} s" for n, r in slow), flush=True)
    if os.environ.get("LIFTKIT_CORPUS_REPORT"):  # every case's command and answer, for review
        import json
        with open(os.environ["LIFTKIT_CORPUS_REPORT"], "w") as f:
            json.dump([{"name": c.name, "argv": c.argv, "expected": c.code, **{k: v for k, v in cls.results[
                c.name].items() if k in ("code", "stderr", "seconds")}} for c in cls.cases], f, indent=1)
    for case in cls.cases:
        setattr(cls, f"test_{case.name}", lambda self, case=case: self.check(case))


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: test_bad_inputs.py LIFTKIT [NAME_SUBSTRING]")
    LIFTKIT = os.path.abspath(sys.argv[1])
    ONLY = sys.argv[2] if len(sys.argv) == 3 else ""
    try:
        prepare()
        code = run_suite(BadInputTest)
    finally:
        if BadInputTest.tmp is not None:
            BadInputTest.tmp.cleanup()
    sys.exit(code)
