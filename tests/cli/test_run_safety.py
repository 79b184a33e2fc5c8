#!/usr/bin/python3
"""End-to-end tests of run-directory safety in `liftkit train` (issue 9: D4-D8, D11, D13-D15,
D17, D22): crash repair, refusing another run's files, the directory lock, stale temporary
files, resume input checks, thread-count warnings and argument checks.

Usage: test_run_safety.py LIFTKIT
The crash is injected with LIFTKIT_TEST_CRASH_AT=after_last_pt (train/trainer.h): the trainer
then ends with _exit(137), as a SIGKILL would, right after writing an epoch's last.pt.
Ends with "N passed, N failed".
"""

import csv
import fcntl
import filecmp
import os
import shutil
import subprocess
import sys
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths, run_side_by_side  # noqa: E402


LIFTKIT = None


def liftkit(*args, env=None, cwd=None):
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True, timeout=300,
                          env=env, cwd=cwd)


def run_all(cases):
    return run_side_by_side(liftkit, cases)


def metrics_rows(run_dir):
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as f:
        return list(csv.reader(f))[1:]


class RunSafetyTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        cls.data, cls.other_data = cls.path("synth.h5"), cls.path("other.h5")
        r = run_all({
            "synth": ["data", "synth", "--out", cls.data, "--subjects", "S1,S9", "--frames", 60,
                      "--seed", 5],
            "other": ["data", "synth", "--out", cls.other_data, "--subjects", "S1,S9",
                      "--frames", 60, "--seed", 6],
        })
        assert r["synth"].returncode == 0 and r["other"].returncode == 0, r

    def train_args(self, out, *extra, epochs=1, data=None, threads=1):
        return ["--threads", threads, "train", "--config", "smoke", "--data", data or self.data,
                "--out", out, "--set", f"train.epochs={epochs}", "--set", "model.channels=16",
                "--set", "train.batch_size=256", "--set", 'data.subjects_train=["S1"]',
                "--set", 'data.subjects_test=["S9"]', *extra]

    # D4: a kill between last.pt and best.pt / metrics.csv / loss.svg of the final epoch.
    def test_resume_repairs_a_crash_after_last_pt(self):
        run = self.path("crash")
        self.assert_exit(liftkit(*self.train_args(run)), 0)
        env = dict(os.environ, LIFTKIT_TEST_CRASH_AT="after_last_pt")
        crashed = liftkit("--threads", 1, "train", "--resume", run, "--set", "train.epochs=2", env=env)
        self.assertEqual(crashed.returncode, 137, crashed.stderr)
        self.assertEqual(len(metrics_rows(run)), 1)  # the crash left epoch 2's files unwritten
        r = liftkit("--threads", 1, "train", "--resume", run)
        self.assert_exit(r, 0)
        self.assertIn("nothing to train", r.stdout)
        self.assertIn("repaired metrics.csv and loss.svg", r.stdout)
        rows = metrics_rows(run)
        self.assertEqual([row[0] for row in rows], ["1", "2"])
        last_is_best = float(rows[1][2]) < float(rows[0][2])
        self.assertEqual(filecmp.cmp(os.path.join(run, "best.pt"), os.path.join(run, "last.pt"),
                                     shallow=False), last_is_best, r.stdout)
        with open(os.path.join(run, "loss.svg")) as f:
            self.assertIn("<svg", f.read())

    # D5: another run's files without last.pt are not overwritten.
    def test_fresh_run_refuses_another_runs_files(self):
        run = self.path("occupied")
        os.makedirs(run)
        for name in ("best.pt", "metrics.csv", "config.toml"):
            with open(os.path.join(run, name), "w") as f:
                f.write("precious\n")
        r = liftkit(*self.train_args(run))
        self.assert_exit(r, 2)
        self.assertIn("holds files of another run", r.stderr)
        self.assertIn("best.pt", r.stderr)
        for name in ("best.pt", "metrics.csv", "config.toml"):
            with open(os.path.join(run, name)) as f:
                self.assertEqual(f.read(), "precious\n", name)

    # D7: the final line lists only the files written.
    def test_final_line_lists_only_written_files(self):
        run = self.path("stop0")
        r = liftkit(*self.train_args(run, "--stop-after", 0))
        self.assert_exit(r, 0)
        final = r.stdout.strip().splitlines()[-1]
        self.assertTrue(final.startswith("run directory: " + run), final)
        self.assertNotIn("best.pt", final)
        self.assertNotIn("last.pt", final)
        self.assertIn("no epoch trained yet", final)

    # D15: a second train into a locked run directory is refused.
    def test_locked_run_directory_is_refused(self):
        run = self.path("locked")
        os.makedirs(run)
        fd = os.open(run, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            r = liftkit(*self.train_args(run))
        finally:
            os.close(fd)
        self.assert_exit(r, 1)
        self.assertIn("another liftkit process is training in this run directory", r.stderr)
        self.assertEqual(os.listdir(run), [])
        # Two real trains side by side: never both succeed into one directory.
        both = self.path("both")
        results = run_all({"one": self.train_args(both, epochs=2), "two": self.train_args(both, epochs=2)})
        codes = sorted(p.returncode for p in results.values())
        self.assertEqual(codes[0], 0, {k: p.stderr for k, p in results.items()})
        self.assertNotEqual(codes[1], 0, "both trains into one directory succeeded")

    # D14: temporary files of dead processes are removed on start and resume.
    def test_stale_temp_files_are_removed(self):
        run = self.path("stale")
        self.assert_exit(liftkit(*self.train_args(run)), 0)
        stale = os.path.join(run, "last.pt.tmp-999999999")  # above every pid_max
        with open(stale, "wb") as f:
            f.write(b"\0" * 4096)
        r = liftkit("--threads", 1, "train", "--resume", run, "--set", "train.epochs=2")
        self.assert_exit(r, 0)
        self.assertFalse(os.path.exists(stale))
        self.assertIn("removed " + stale, r.stdout)
        self.assertEqual([n for n in os.listdir(run) if ".tmp-" in n], [])

    # D6: the data path is saved absolute; a resume that changes data or recipe is refused.
    def test_resume_protects_its_inputs(self):
        work = self.path("work")
        os.makedirs(work)
        shutil.copy(self.data, os.path.join(work, "data.h5"))
        run = os.path.join(work, "run")
        r = liftkit(*self.train_args("run", data="data.h5"), cwd=work)
        self.assert_exit(r, 0)
        with open(os.path.join(run, "config.toml")) as f:
            self.assertIn('path = "%s"' % os.path.join(work, "data.h5"), f.read())
        # Resuming from elsewhere still reads the same file.
        r = liftkit("--threads", 1, "train", "--resume", run, "--set", "train.epochs=2",
                    "--stop-after", 1, cwd=self.tmp.name)
        self.assert_exit(r, 0)
        # One after another: side by side, all but one would be refused by the run
        # directory's lock (D15) before their inputs are checked.
        cases = {name: liftkit(*args) for name, args in {
            "lr": ["--threads", 1, "train", "--resume", run, "--set", "train.lr=0.01"],
            "subjects": ["--threads", 1, "train", "--resume", run, "--subjects-train", "S9",
                         "--subjects-test", "S1"],
            "data": ["--threads", 1, "train", "--resume", run, "--data", self.other_data],
        }.items()}
        for name, key in [("lr", "train.lr"), ("subjects", "data.subjects_train"), ("data", "data.path")]:
            with self.subTest(name):
                self.assert_exit(cases[name], 2)
                self.assertIn(key, cases[name].stderr)
                self.assertIn("--allow-changes", cases[name].stderr)
        # The same file name with other contents.
        shutil.copy(self.other_data, os.path.join(work, "data.h5"))
        r = liftkit("--threads", 1, "train", "--resume", run)
        self.assert_exit(r, 2)
        self.assertIn("the data file's contents", r.stderr)
        shutil.copy(self.data, os.path.join(work, "data.h5"))
        # last.pt still holds train.epochs=1 (the --stop-after 1 resume above trained nothing, so
        # wrote no checkpoint): raise it again to train the second epoch.
        r = liftkit("--threads", 1, "train", "--resume", run, "--set", "train.lr=0.01",
                    "--set", "train.epochs=2", "--allow-changes")
        self.assert_exit(r, 0)
        self.assertIn("warning: resuming with changes", r.stdout)
        self.assertEqual(len(metrics_rows(run)), 2)

    # D13: the thread count is recorded; another one on resume warns.
    def test_resume_with_other_thread_count_warns(self):
        run = self.path("threads")
        self.assert_exit(liftkit(*self.train_args(run, "--stop-after", 1, epochs=2)), 0)
        r = liftkit("--threads", 2, "train", "--resume", run)
        self.assert_exit(r, 0)
        self.assertIn("trained with 1 intra-op threads and resumes with 2", r.stdout)
        self.assertIn("not be bit-identical", r.stdout)

    # D17, D22, D8: argument and size checks, with readable messages.
    def test_bad_arguments(self):
        cases = run_all({
            "subset_nan": self.train_args(self.path("never1"), "--subset", "nan"),
            "subset_inf": self.train_args(self.path("never2"), "--subset", "inf"),
            "downsample_0": self.train_args(self.path("never3"), "--downsample", 0),
            "channels": self.train_args(self.path("never4"), "--set", "model.channels=1000000000"),
            "receptive": self.train_args(self.path("never5"), "--set", "model.filter_widths=[3,3,3,3]"),
        })
        for name in ("subset_nan", "subset_inf"):
            with self.subTest(name):
                self.assert_exit(cases[name], 2)
                self.assertIn("--subset", cases[name].stderr)
                self.assertIn("(0, 1]", cases[name].stderr)
        r = cases["downsample_0"]
        self.assert_exit(r, 2)
        self.assertIn("--downsample", r.stderr)
        self.assertIn("from 1", r.stderr)
        self.assertLess(len(r.stderr), 400, r.stderr)
        r = cases["channels"]
        self.assert_exit(r, 2)
        self.assertIn("channels", r.stderr)
        self.assertIn("limit", r.stderr)
        self.assertNotIn("Exception raised from", r.stderr)
        # 3^4 = 81 frames against sequences of 60: windows of mostly padding, refused.
        r = cases["receptive"]
        self.assert_exit(r, 2)
        self.assertIn("receptive field of 81 frames, longer than every training sequence", r.stderr)
        self.assertIn("the longest has 60 frames", r.stderr)
        for n in range(1, 6):
            self.assertFalse(os.path.exists(os.path.join(self.path("never%d" % n), "last.pt")))


if __name__ == "__main__":
    sys.exit(main_with_paths(RunSafetyTest, __doc__, sys.modules[__name__]))
