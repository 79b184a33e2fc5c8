#!/usr/bin/python3
"""End-to-end crash-safety tests of `liftkit train` (issue 9, "Crash safety"): a kill at any
file-system call of the checkpoint and run-file writers, SIGINT/SIGTERM, a full disk and an
unwritable run directory never lose the run, and resuming ends with exactly the weights and
metrics of an uninterrupted run. The same kill loop runs over `experiment run`, `export
triton`, `bvh` and `infer` (issue 17): after each kill the same command again finishes, and
its outputs equal the uninterrupted command's, with no temporary file left.

Usage: test_crash_safety.py LIFTKIT
Kills are injected with LIFTKIT_TEST_CRASH_AT (core/fault_injection.h): write:N, fsync:N,
rename:N, link:N end the process with _exit(137), as a SIGKILL would, just before the N-th
such call; "count" reports how many calls a run makes, so every point can be enumerated.
Set LIFTKIT_CRASH_POINTS=all to try every point instead of an even sample of each kind.
The weights are compared by loading the checkpoints with torch (/usr/bin/python3 has it).
Ends with "N passed, N failed".
"""

import concurrent.futures
import csv
import os
import re
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import unittest

import h5py
import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths  # noqa: E402


LIFTKIT = None
EPOCHS = 2
# Per kind of call, at most this many points are tried (the first, the last and an even
# spread between): keeps the suite near a minute on 2 cores.
MAX_POINTS_PER_KIND = 5
METRICS_EXACT_COLUMNS = 5  # epoch, train/val MPJPE, lr, BN momentum; seconds and samples/s vary


def liftkit(*args, env=None, cwd=None, preexec_fn=None):
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True, timeout=300,
                          env=env, cwd=cwd, preexec_fn=preexec_fn)


def crash_env(point):
    return dict(os.environ, LIFTKIT_TEST_CRASH_AT=point)


def clean_env():
    env = dict(os.environ)
    env.pop("LIFTKIT_TEST_CRASH_AT", None)
    return env


def metrics_rows(run_dir):
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as f:
        return [row[:METRICS_EXACT_COLUMNS] for row in list(csv.reader(f))[1:]]


def checkpoint_tensors(path):
    """{name: tensor} of a training checkpoint: weights, BN buffers, optimizer state (the
    nested archives are submodules) and the exact columns of the history."""
    module = torch.jit.load(path)
    out = {}
    for name, value in module.state_dict().items():
        if name == "liftkit.history":
            value = value[:, :METRICS_EXACT_COLUMNS]
        out[name] = value.clone()
    return out


def hdf5_datasets(group, prefix=""):
    """(path, dataset) for every dataset under an h5py group, sorted."""
    import h5py
    out = []
    for name in sorted(group.keys()):
        item = group[name]
        if isinstance(item, h5py.Dataset):
            out.append((prefix + name, item))
        else:
            out.extend(hdf5_datasets(item, prefix + name + "/"))
    return out


def equal(a, b):
    """Bytes, lists and {name: tensor or array} mappings compared exactly."""
    if isinstance(a, dict):
        return sorted(a) == sorted(b) and all(equal(a[k], b[k]) for k in a)
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.shape == b.shape and np.array_equal(a, b)
    return a == b


def sample(count):
    """1-based indices 1..count, all of them or an even spread that keeps the first and last."""
    if count <= MAX_POINTS_PER_KIND or os.environ.get("LIFTKIT_CRASH_POINTS") == "all":
        return list(range(1, count + 1))
    step = (count - 1) / (MAX_POINTS_PER_KIND - 1)
    return sorted({1 + round(i * step) for i in range(MAX_POINTS_PER_KIND)})


class CrashSafetyTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        os.chmod(cls.tmp.name, 0o755)  # the unwritable-directory case runs as another user
        cls.data = cls.path("synth.h5")
        r = liftkit("data", "synth", "--out", cls.data, "--subjects", "S1,S9", "--frames", 60,
                    "--seed", 5)
        assert r.returncode == 0, r
        # The reference: one uninterrupted run, which also counts the fault points.
        cls.reference = cls.path("reference")
        r = liftkit(*cls.fresh_args(cls.reference), env=crash_env("count"))
        assert r.returncode == 0, (r.stdout, r.stderr)
        found = re.search(r"liftkit fault points: write=(\d+) fsync=(\d+) rename=(\d+) link=(\d+)",
                          r.stderr)
        assert found, r.stderr
        cls.counts = dict(zip(("write", "fsync", "rename", "link"), map(int, found.groups())))
        cls.reference_last = checkpoint_tensors(os.path.join(cls.reference, "last.pt"))
        cls.reference_best = checkpoint_tensors(os.path.join(cls.reference, "best.pt"))
        cls.reference_rows = metrics_rows(cls.reference)
        assert len(cls.reference_rows) == EPOCHS, cls.reference_rows

    @classmethod
    def fresh_args(cls, out, *extra, channels=16):
        return ["--threads", 1, "train", "--config", "smoke", "--data", cls.data, "--out", out,
                "--set", f"train.epochs={EPOCHS}", "--set", f"model.channels={channels}",
                "--set", "train.batch_size=256", "--set", 'data.subjects_train=["S1"]',
                "--set", 'data.subjects_test=["S9"]', *extra]

    def finish(self, run, log):
        """Continues `run` as a user would after a kill: --resume when last.pt exists, else the
        same fresh command again. Returns the finishing CompletedProcess."""
        for _ in range(3):
            if os.path.exists(os.path.join(run, "last.pt")):
                r = liftkit("--threads", 1, "train", "--resume", run, env=clean_env())
            else:
                r = liftkit(*self.fresh_args(run), env=clean_env())
            log.append(r)
            if r.returncode == 0:
                return r
        self.fail("the run did not finish after a kill: " +
                  "\n".join(f"{p.args}\nexit {p.returncode}\n{p.stdout}\n{p.stderr}" for p in log))

    def assert_like_reference(self, run, context):
        """last.pt, best.pt and metrics.csv of `run` hold exactly the reference's values, and
        no temporary file is left."""
        for name, reference in (("last.pt", self.reference_last), ("best.pt", self.reference_best)):
            got = checkpoint_tensors(os.path.join(run, name))
            self.assertEqual(sorted(got), sorted(reference), f"{context}: {name} keys")
            differing = [k for k in reference if not torch.equal(got[k], reference[k])]
            self.assertEqual(differing, [], f"{context}: {name} differs from the uninterrupted run")
        self.assertEqual(metrics_rows(run), self.reference_rows, f"{context}: metrics.csv")
        with open(os.path.join(run, "loss.svg")) as f:
            self.assertIn("</svg>", f.read(), context)
        self.assertEqual([n for n in os.listdir(run) if ".tmp-" in n], [], context)

    def crash_and_resume(self, point):
        run = self.path("crash-" + point.replace(":", "-"))
        crashed = liftkit(*self.fresh_args(run), env=crash_env(point))
        log = [crashed]
        if crashed.returncode != 137:
            return f"{point}: expected exit 137 from the injected kill, got {crashed.returncode}: {crashed.stderr}"
        self.finish(run, log)
        self.assert_like_reference(run, point)
        shutil.rmtree(run)
        return None

    # A kill at every write/fsync/rename/link (sampled when there are many) or right after
    # last.pt: resuming finishes with the uninterrupted run's weights and metrics.
    def test_kill_at_any_file_call_then_resume_gives_the_reference(self):
        self.assertGreater(self.counts["write"], 0, self.counts)
        self.assertGreater(self.counts["rename"], 0, self.counts)
        self.assertGreater(self.counts["link"], 0, self.counts)  # best.pt is published by a link
        points = ["after_last_pt"] + [f"{kind}:{n}" for kind, count in self.counts.items()
                                      for n in sample(count)]
        with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
            futures = {point: pool.submit(self.crash_and_resume, point) for point in points}
            problems = []
            for point, future in futures.items():
                try:
                    problem = future.result()
                except AssertionError as e:
                    problem = str(e)
                if problem:
                    problems.append(problem)
        print(f"  {len(points)} kill points tried ({self.counts})", flush=True)
        self.assertEqual(problems, [])

    # ---- the other writers: the same command again after a kill ------------------------

    def counted(self, args):
        """Runs `args` once, uninterrupted, counting its fault points: {kind: count}."""
        r = liftkit(*args, env=crash_env("count"))
        self.assert_exit(r, 0)
        found = re.search(r"liftkit fault points: write=(\d+) fsync=(\d+) rename=(\d+) link=(\d+)", r.stderr)
        self.assertIsNotNone(found, r.stderr)
        return dict(zip(("write", "fsync", "rename", "link"), map(int, found.groups())))

    def kill_loop(self, make_args, outputs, every=(), workers=2):
        """For every sampled fault point of the command make_args(dir) (every point of the
        kinds in `every`): kill there, run the
        same command again (clean environment) and compare outputs(dir) ({name: bytes or
        tensors}) with the uninterrupted run's; no ".tmp-" name may be left under dir."""
        reference_dir = self.path(make_args.__name__ + "-reference")
        counts = self.counted(make_args(reference_dir))
        reference = outputs(reference_dir)
        points = [f"{kind}:{n}" for kind, count in counts.items()
                  for n in (range(1, count + 1) if kind in every else sample(count))]
        self.assertTrue(points, f"{make_args.__name__} makes no file-system call to kill at: {counts}")

        def one(point):
            d = self.path(make_args.__name__ + "-" + point.replace(":", "-"))
            crashed = liftkit(*make_args(d), env=crash_env(point))
            if crashed.returncode != 137:
                return f"{point}: expected exit 137 from the injected kill, got {crashed.returncode}: {crashed.stderr}"
            again = liftkit(*make_args(d), env=clean_env())
            if again.returncode != 0:
                return f"{point}: the same command again failed (exit {again.returncode}): {again.stderr}"
            got = outputs(d)
            differing = [k for k in reference if k not in got or not equal(got[k], reference[k])]
            if differing:
                return f"{point}: differs from the uninterrupted run: {differing}"
            left = [os.path.join(r, n) for r, ds, fs in os.walk(d) for n in ds + fs if ".tmp-" in n]
            if left:
                return f"{point}: temporary files left: {left}"
            shutil.rmtree(d, ignore_errors=True)
            return None

        with concurrent.futures.ThreadPoolExecutor(max_workers=workers) as pool:
            problems = [p for p in pool.map(one, points) if p]
        print(f"  {make_args.__name__}: {len(points)} kill points tried ({counts})", flush=True)
        self.assertEqual(problems, [])

    def test_experiment_run_recovers_from_a_kill_at_any_point(self):
        # LIFTKIT_TEST_CRASH_AT=rename:3 used to leave last.pt without best.pt: every rerun
        # then failed on the missing best.pt.
        plan = self.path("plan.toml")
        with open(plan, "w") as f:
            f.write('runs = ["a"]\n[shared]\nset = [\'data.subjects_train=["S1"]\', \'data.subjects_test=["S9"]\', '
                    f'"train.batch_size=256", "train.epochs={EPOCHS}", "train.checkpoint_every=0"]\n'
                    '[a]\nconfig = "smoke"\nlabel = "A"\nset = ["model.channels=16"]\n')

        def experiment(d):
            return ["--threads", 1, "experiment", "run", plan, "--data", self.data, "--out", d]

        def outputs(d):
            out = {name: checkpoint_tensors(os.path.join(d, "a", name)) for name in ("last.pt", "best.pt")}
            for name in ("mpjpe.md", "p_mpjpe.md", "a/eval.json"):
                with open(os.path.join(d, name), "rb") as f:
                    out[name] = f.read()
            out["a/metrics.csv"] = metrics_rows(os.path.join(d, "a"))
            return out

        # Every rename and link: between them lie the publications of last.pt, best.pt, the
        # metrics, eval.json and the tables.
        self.kill_loop(experiment, outputs, every=("rename", "link"))

    def motion_inputs(self):
        """A checkpoint (the reference run's) and a BVH-able dataset (the test data)."""
        return os.path.join(self.reference, "best.pt"), self.data

    def test_export_triton_recovers_from_a_kill_at_any_point(self):
        checkpoint, _ = self.motion_inputs()

        def triton(d):
            return ["--threads", 1, "export", "triton", "--checkpoint", checkpoint, "--repo", d, "--name", "m"]

        def outputs(d):
            # The newest version is the export (a kill after its rename left a complete one,
            # and the command again adds the next version, as any second export does).
            versions = sorted(int(v) for v in os.listdir(os.path.join(d, "m")) if v.isdigit())
            out = {}
            with open(os.path.join(d, "m", str(versions[-1]), "model.onnx"), "rb") as f:
                out["model.onnx"] = f.read()
            with open(os.path.join(d, "m", "config.pbtxt"), "rb") as f:
                out["config.pbtxt"] = f.read()
            return out

        self.kill_loop(triton, outputs)

    def test_bvh_and_infer_recover_from_a_kill_at_any_point(self):
        checkpoint, data = self.motion_inputs()

        def bvh(d):
            os.makedirs(d, exist_ok=True)
            return ["bvh", "--positions", data, "--subject", "S9", "--action", "Walking 1", "--out",
                    os.path.join(d, "walk.bvh")]

        def infer(d):
            os.makedirs(d, exist_ok=True)
            return ["--threads", 1, "infer", "--checkpoint", checkpoint, "--keypoints", data, "--subject", "S9",
                    "--action", "Walking 1", "--camera", "54138969", "--out", os.path.join(d, "walk.bvh"),
                    "--save-3d", os.path.join(d, "walk.h5"), "--view", os.path.join(d, "walk.html")]

        def outputs(d):
            out = {}
            for name in sorted(os.listdir(d)):
                if name.endswith(".h5"):
                    with h5py.File(os.path.join(d, name), "r") as f:
                        out[name] = {k: np.array(v) for k, v in hdf5_datasets(f)}
                else:
                    with open(os.path.join(d, name), "rb") as f:
                        out[name] = f.read()
            return out

        self.kill_loop(bvh, outputs)
        self.kill_loop(infer, outputs)

    # The point after the last call of the run: nothing to kill, the run is complete.
    def test_a_point_past_the_last_call_does_not_fire(self):
        run = self.path("past")
        r = liftkit(*self.fresh_args(run), env=crash_env(f"rename:{self.counts['rename'] + 1}"))
        self.assert_exit(r, 0)
        self.assert_like_reference(run, "past the last rename")
        r = liftkit(*self.fresh_args(self.path("typo")), env=crash_env("rename:x"))
        self.assert_exit(r, 2)
        self.assertIn("LIFTKIT_TEST_CRASH_AT", r.stderr)

    def interrupt(self, sig, name):
        run = self.path("signal-" + name)
        # The signal goes out as soon as epoch 1's line is read, so it lands inside epoch 2
        # (57 steps, a few tenths of a second).
        proc = subprocess.Popen([LIFTKIT, *map(str, self.fresh_args(run))], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=clean_env())
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("epoch 1/"):
                proc.send_signal(sig)
                break
        rest, err = proc.communicate(timeout=120)
        stdout = "".join(lines) + rest
        return run, proc.returncode, stdout, err

    # SIGINT / SIGTERM: stop after the current step with a mid-epoch last.pt, say how to
    # resume, exit 130 / 143; the resume command printed finishes with the reference weights.
    def test_sigint_and_sigterm_stop_cleanly_and_resume_bit_identically(self):
        for sig, name, code in ((signal.SIGINT, "SIGINT", 130), (signal.SIGTERM, "SIGTERM", 143)):
            with self.subTest(name):
                run, rc, stdout, err = self.interrupt(sig, name)
                self.assertEqual(rc, code, stdout + err)
                self.assertRegex(stdout, rf"stopped by {name} after step \d+ of \d+ of epoch 2/{EPOCHS}")
                self.assertEqual(len(metrics_rows(run)), 1)
                resume = re.search(r"^to continue this run: (liftkit .*)$", stdout, re.M)
                self.assertIsNotNone(resume, stdout)
                args = shlex.split(resume.group(1))
                self.assertEqual(args, ["liftkit", "--threads", "1", "train", "--resume", run])
                r = liftkit(*args[1:], env=clean_env())
                self.assert_exit(r, 0)
                self.assertRegex(r.stdout, r"resuming at step \d+ of epoch 2")
                self.assert_like_reference(run, name)

    def stopped_after_one_epoch(self, name):
        run = self.path(name)
        self.assert_exit(liftkit(*self.fresh_args(run, "--stop-after", 1)), 0)
        with open(os.path.join(run, "last.pt"), "rb") as f:
            return run, f.read()

    def assert_checkpoint_kept(self, run, before, context):
        with open(os.path.join(run, "last.pt"), "rb") as f:
            self.assertEqual(f.read(), before, f"{context}: last.pt changed")
        self.assertEqual([n for n in os.listdir(run) if ".tmp-" in n], [], context)
        r = liftkit("--threads", 1, "train", "--resume", run, env=clean_env())
        self.assert_exit(r, 0)
        self.assert_like_reference(run, context)

    # A full disk (RLIMIT_FSIZE below last.pt's size; SIGXFSZ ignored so writes fail with
    # EFBIG as on a full disk) fails naming last.pt and keeps the previous last.pt.
    def test_full_disk_keeps_the_previous_checkpoint(self):
        run, before = self.stopped_after_one_epoch("full")
        limit = len(before) // 2

        def small_disk():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

        r = liftkit("--threads", 1, "train", "--resume", run, env=clean_env(), preexec_fn=small_disk)
        self.assert_exit(r, 1)
        self.assertIn(os.path.join(run, "last.pt") + ": cannot write: File too large", r.stderr)
        self.assertIn("previous file, if any, is unchanged", r.stderr)
        self.assertNotIn("Exception raised from", r.stderr)
        self.assert_checkpoint_kept(run, before, "full disk")

    # A run directory that became unwritable fails naming the file it could not create and
    # keeps last.pt (root ignores permissions: the child then runs as nobody).
    def test_unwritable_run_directory_keeps_the_previous_checkpoint(self):
        run, before = self.stopped_after_one_epoch("readonly")
        as_root = os.geteuid() == 0
        os.chmod(run, 0o755 if as_root else 0o555)
        binary = LIFTKIT
        if as_root:
            # nobody may not reach the build tree (a clone under a 0700 directory): run a copy
            # from the test's own directory (0755; the binary links liftkit statically).
            binary = self.path("liftkit-copy")
            shutil.copy2(LIFTKIT, binary)
        try:
            r = subprocess.run([binary, "--threads", "1", "train", "--resume", run], capture_output=True,
                               text=True, timeout=300, env=clean_env(),
                               preexec_fn=(lambda: os.setuid(65534)) if as_root else None)
        finally:
            os.chmod(run, 0o755)
        self.assert_exit(r, 1)
        self.assertRegex(r.stderr, re.escape(run) + r"/[a-z.]+: cannot create temporary file")
        self.assertIn("Permission denied", r.stderr)
        self.assert_checkpoint_kept(run, before, "unwritable directory")


if __name__ == "__main__":
    sys.exit(main_with_paths(CrashSafetyTest, __doc__, sys.modules[__name__]))
