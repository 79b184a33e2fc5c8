#!/usr/bin/python3
"""End-to-end tests of data-parallel training (issue 10): `liftkit train --nproc N` and a
torchrun-style launch from the environment, all on loopback.

Usage: test_distributed.py LIFTKIT
Checks: N = 2 matches N = 1 at the same global batch (synchronised BatchNorm, no dropout:
only the reduction order differs) and stays close with the defaults; sync_bn changes the
result (a negative control); only rank 0 writes; a killed or hung rank ends the job in a
bounded time naming the rank, leaves no process behind and keeps last.pt resumable;
--resume across a change of N; SIGINT; bad MASTER_*/WORLD_SIZE/RANK values.
Faults are injected with LIFTKIT_TEST_RANK_FAULT=R:kill:S (rank R calls _exit(137) at the
start of its S-th training step), R:hang:S (rank R sleeps forever there) or R:wait:S
(rank R creates the file LIFTKIT_TEST_FAULT_MARK names, then waits there for a signal).
Every process a test starts carries a marker variable in its environment, inherited by the
ranks, so that processes left behind are found however they were started.
Ends with "N passed, N failed".
"""

import csv
import itertools
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths, run_side_by_side  # noqa: E402


LIFTKIT = None
EPOCHS = 2
RUN_FILES = {"config.toml", "metrics.csv", "loss.svg", "last.pt", "best.pt"}
MARK = "LIFTKIT_DIST_TEST_MARK"
# What a launcher, torchrun or Slurm may have put into the test's own environment: removed
# from every process the suite starts, then set explicitly where a test needs it.
DIST_VARS = {"MASTER_ADDR", "MASTER_PORT", "WORLD_SIZE", "RANK", "LOCAL_RANK",
             "LOCAL_WORLD_SIZE", "GROUP_RANK", "LIFTKIT_TEST_RANK_FAULT", "LIFTKIT_TEST_FAULT_MARK",
             "LIFTKIT_TEST_CRASH_AT"}
RUN_TIMEOUT_S = 180  # a run that is not over by then hangs: the test fails, its processes are killed
GRACE_S = 2.0        # after the launcher exits, its ranks may take this long to be gone
# "Exact" runs: BatchNorm statistics over the global batch and no dropout, where N = 2
# computes what N = 1 does up to the order of floating-point sums (gradient all-reduce,
# BatchNorm statistics, validation). Training a tiny model with Adam can amplify rounding
# chaotically: measured on 2 epochs of 19 steps (S1 Walk*,Sit* actions), one process with
# --threads 2 against --threads 1 (a pure reduction-order change) differs in validation
# MPJPE by 1e-5 mm for seeds 1, 3, 5 but by 0.1-3 mm for seeds 2, 4 and 1234, and N = 2
# against N = 1 follows the same pattern (8e-6 mm for seed 5, 0.8-2.7 mm for seed 2). So the
# exact runs use seed 5, one of the well-conditioned ones, and the suite checks that it still
# is (test_exact_configuration_is_well_conditioned) so that a change elsewhere that makes it
# chaotic fails there, naming the cause, instead of here.
EXACT = ["--actions", "Walk,Sit", "--set", "train.seed=5", "--set", "model.dropout=0",
         "--set", "train.sync_bn=true"]
PER_RANK_BN = EXACT[:-2]  # the same runs with BatchNorm statistics per rank
# Measured differences of the exact runs: 1e-5 mm (N = 2 vs N = 1, --threads 2 vs 1);
# metrics.csv rounds to 1e-4 mm. 1e-3 mm is 10x the rounding of the file and 100x the
# measured difference; turning sync_bn off moves the same runs by 0.6-12 mm.
TIGHT_MM = 1e-3
# The defaults (BatchNorm statistics per rank over half the batch, rank 0's running
# statistics broadcast after every step, other dropout masks) move the trajectory: N = 2
# against N = 1 measured 2.1-6.8 mm for seeds 1-4 and 1234 (epochs 1 and 2, full S1 data),
# where changing the seed alone moves the validation MPJPE over a range of 10 mm (epoch 1)
# and 25 mm (epoch 2) across seeds 1-6. The bound: about what a change of seed does.
LOOSE_MM = 10.0


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_env(tag, extra=None):
    env = {k: v for k, v in os.environ.items() if k not in DIST_VARS and not k.startswith("SLURM_")}
    env[MARK] = tag
    env.update({k: str(v) for k, v in (extra or {}).items()})
    return env


def marked_pids(tag):
    """Live processes whose environment carries MARK=tag (zombies have none)."""
    needle = f"{MARK}={tag}".encode()
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as f:
                if needle in f.read().split(b"\0"):
                    pids.append(int(entry))
        except OSError:
            continue
    return pids


def lingering(tag):
    """The marked processes still alive GRACE_S after the launcher ended, as 'pid: cmdline'
    (then killed, so that one failure does not slow the rest of the suite)."""
    deadline = time.monotonic() + GRACE_S
    pids = marked_pids(tag)
    while pids and time.monotonic() < deadline:
        time.sleep(0.1)
        pids = marked_pids(tag)
    described = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                described.append(f"{pid}: " + f.read().replace(b"\0", b" ").decode(errors="replace"))
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return described


class Run:
    """One liftkit process (a launcher, or one rank of a torchrun-style job): what
    ExitCodeAssertions reads, plus the wall time and the processes it left behind."""

    def __init__(self, args, returncode, stdout, stderr, elapsed_s, left):
        self.args, self.returncode, self.stdout, self.stderr = args, returncode, stdout, stderr
        self.elapsed_s, self.left = elapsed_s, left


class Launch:
    """A liftkit process started in its own session, output to files (a rank left behind
    holding a pipe open must not delay seeing the launcher's end)."""
    counter = itertools.count(1)  # next() is atomic: launches come from several threads

    def __init__(self, name, args, env=None, cwd=None):
        self.tag = f"{os.getpid()}-{next(Launch.counter)}-{name}"
        self.args = [LIFTKIT, *map(str, args)]
        self.out, self.err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
        self.start = time.monotonic()
        self.proc = subprocess.Popen(self.args, stdout=self.out, stderr=self.err,
                                     env=test_env(self.tag, env), cwd=cwd, start_new_session=True)

    def finish(self, timeout=RUN_TIMEOUT_S, check_left=True):
        try:
            rc = self.proc.wait(timeout=max(timeout - (time.monotonic() - self.start), 0.1))
        except subprocess.TimeoutExpired:
            rc = None  # reported as a hang: the marked processes (this one too) are killed
        elapsed = time.monotonic() - self.start
        left = lingering(self.tag) if check_left or rc is None else []
        if rc is None:
            self.proc.wait()
        self.out.seek(0)
        self.err.seek(0)
        run = Run(self.args, rc, self.out.read(), self.err.read(), elapsed, left)
        self.out.close()
        self.err.close()
        return run


def liftkit(*args, env=None, cwd=None, timeout=RUN_TIMEOUT_S):
    return Launch("run", args, env=env, cwd=cwd).finish(timeout)


def metrics(run_dir):
    """[(epoch, val_mpjpe_mm)] from metrics.csv."""
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as f:
        return [(int(row["epoch"]), float(row["val_mpjpe_mm"])) for row in csv.DictReader(f)]


def metrics_rows(run_dir):
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as f:
        return [row[:5] for row in list(csv.reader(f))[1:]]  # seconds, samples/s vary


def epoch_lines(text, epoch=None):
    pattern = r"^epoch\s+%s/\d+\s+train" % (epoch if epoch is not None else r"\d+")
    return [line for line in text.splitlines() if re.match(pattern, line)]


def max_difference(a, b):
    """Largest |val MPJPE| difference over the epochs of two metrics() lists (same epochs)."""
    assert [e for e, _ in a] == [e for e, _ in b], (a, b)
    return max(abs(x - y) for (_, x), (_, y) in zip(a, b))


class DistributedTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        cls.data = cls.path("synth.h5")
        r = liftkit("data", "synth", "--out", cls.data, "--subjects", "S1,S9", "--frames", 60,
                    "--seed", 5)
        assert r.returncode == 0, (r.stdout, r.stderr)
        # The runs that several checks compare, side by side; each check asserts the exit
        # codes of the runs it reads.
        cls.clean_cwd = cls.path("cwd")
        os.makedirs(cls.clean_cwd)
        cases = {
            "n1_exact": (cls.path("n1_exact"), EXACT, None, 1),
            "n1_exact_threads2": (cls.path("n1_exact_threads2"), EXACT, None, 2),
            "n2_exact": (cls.path("n2_exact"), EXACT, 2, 1),
            "n2_per_rank_bn": (cls.path("n2_per_rank_bn"), PER_RANK_BN, 2, 1),
            "n1_default": (cls.path("n1_default"), [], None, 1),
            "n1_nproc1": (cls.path("n1_nproc1"), [], 1, 1),
            "n2_default": (cls.path("n2_default"), [], 2, 1),
        }
        cls.r = run_side_by_side(
            lambda out, extra, nproc, threads: liftkit(
                *cls.train_args(out, *extra, nproc=nproc, threads=threads), cwd=cls.clean_cwd),
            cases, workers=2)

    @classmethod
    def tearDownClass(cls):
        for pid in marked_pids_prefix(f"{os.getpid()}-"):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        super().tearDownClass()

    @classmethod
    def train_args(cls, out, *extra, nproc=None, epochs=EPOCHS, threads=1):
        """A tiny VideoPose3D on S1 (57 steps of 256 per epoch; EXACT: 19) validated on S9;
        one thread per rank."""
        return ["--threads", threads, "train", "--config", "smoke", "--data", cls.data, "--out", out,
                "--set", f"train.epochs={epochs}", "--set", "model.channels=64",
                "--set", "train.batch_size=256", "--set", 'data.subjects_train=["S1"]',
                "--set", 'data.subjects_test=["S9"]',
                *(["--nproc", nproc] if nproc is not None else []), *extra]

    def ok(self, name):
        """The setUpClass run `name`, asserted to have succeeded and left nothing behind."""
        r = self.r[name]
        self.assert_exit(r, 0)
        self.assertEqual(r.left, [], f"{name}: processes left running")
        return r

    def compare(self, a, b):
        """The setUpClass runs a and b, each asserted to have succeeded: their [(epoch, val)]
        and the largest validation difference (mm), printed."""
        self.ok(a)
        self.ok(b)
        first, second = metrics(self.path(a)), metrics(self.path(b))
        difference = max_difference(first, second)
        print(f"  {a} {first} {b} {second}: max difference {difference:.6f} mm", flush=True)
        return first, second, difference

    def steps_per_epoch(self):
        found = re.search(r"(\d+) steps of \d+ per epoch", self.ok("n1_default").stdout)
        self.assertIsNotNone(found, self.r["n1_default"].stdout)
        return int(found.group(1))

    # 1. The same global batch gives the same training: with BatchNorm statistics over the
    # global batch and no dropout, two ranks differ from one process only in the order of
    # the floating-point sums (gradient all-reduce, BatchNorm statistics, validation).
    def test_two_ranks_match_one_process(self):
        one, two, difference = self.compare("n1_exact", "n2_exact")
        self.assertEqual([e for e, _ in two], list(range(1, EPOCHS + 1)))
        self.assertLessEqual(difference, TIGHT_MM, f"N=1 {one}\nN=2 {two}")
        # The defaults: BatchNorm statistics per rank (over 128 rows instead of 256) and
        # other dropout masks change the trajectory, but not where it goes.
        one, two, difference = self.compare("n1_default", "n2_default")
        self.assertLessEqual(difference, LOOSE_MM, f"N=1 {one}\nN=2 {two}")

    # The premise of the tight comparisons: in the exact configuration a change of reduction
    # order inside one process (2 intra-op threads instead of 1) moves nothing beyond
    # TIGHT_MM. When this fails, the configuration has become chaotic (see EXACT): choose
    # another train.seed there, the distributed code is not what failed.
    def test_exact_configuration_is_well_conditioned(self):
        _, _, difference = self.compare("n1_exact", "n1_exact_threads2")
        self.assertLessEqual(difference, TIGHT_MM, "EXACT is no longer well-conditioned: pick another seed")

    # 8. The negative control of test 1: without sync_bn the two ranks normalise with their
    # own half of the batch, and the result moves well beyond the tight tolerance (else the
    # tight comparison above would not show that sync_bn works).
    def test_sync_bn_changes_the_result(self):
        synced, per_rank, difference = self.compare("n2_exact", "n2_per_rank_bn")
        self.assertGreater(difference, 10 * TIGHT_MM, f"sync {synced}\nper rank {per_rank}")

    # 2. Rank 0 alone writes and prints; --nproc 1 is the single-process run.
    def test_only_rank_zero_writes(self):
        one, two = self.ok("n1_default"), self.ok("n2_default")
        self.assertEqual(set(os.listdir(self.path("n1_default"))), RUN_FILES)
        self.assertEqual(sorted(os.listdir(self.path("n2_default"))),
                         sorted(os.listdir(self.path("n1_default"))))
        # Nothing written into the working directory the runs were started in (a rank
        # without --out would make runs/...).
        self.assertEqual(os.listdir(self.clean_cwd), [])
        for epoch in range(1, EPOCHS + 1):
            self.assertEqual(len(epoch_lines(two.stdout + two.stderr, epoch)), 1,
                             f"epoch {epoch} lines:\n{two.stdout}\n{two.stderr}")
        headers = [line for line in (two.stdout + two.stderr).splitlines() if line.startswith("run: ")]
        self.assertEqual(len(headers), 1, two.stdout + two.stderr)
        self.assertRegex(headers[0], r"\b2 (processes|ranks)\b")
        self.assertEqual(len(metrics_rows(self.path("n2_default"))), EPOCHS)
        print(f"  wall time: N=1 {one.elapsed_s:.1f} s, N=2 {two.elapsed_s:.1f} s (1 thread per rank)",
              flush=True)
        # --nproc 1 is today's run, bit for bit.
        self.ok("n1_nproc1")
        self.assertEqual(metrics_rows(self.path("n1_nproc1")), metrics_rows(self.path("n1_default")))

    def assert_job_failed(self, r, rank, bound_s, context):
        self.assertEqual(r.returncode, 1, f"{context}: expected exit 1 (None: still running after "
                                          f"{RUN_TIMEOUT_S} s)\nstdout: {r.stdout}\nstderr: {r.stderr}")
        self.assertLess(r.elapsed_s, bound_s, f"{context}: took {r.elapsed_s:.1f} s\n{r.stderr}")
        # Named as the cause, not only in the launcher's "rank R (pid P) did not stop within
        # G s ...; killing it" line about the survivors.
        naming = [line for line in r.stderr.splitlines()
                  if re.search(rf"\brank {rank}\b", line) and "did not stop within" not in line]
        self.assertNotEqual(naming, [], f"{context}: stderr does not name rank {rank}:\n{r.stderr}")
        self.assertEqual(r.left, [], f"{context}: processes left running")
        self.assertNotIn("Exception raised from", r.stderr, context)

    def fault_run(self, name, fault, *extra):
        run = self.path(name)
        r = liftkit(*self.train_args(run, "--dist-timeout", 600, *extra, nproc=2),
                    env={"LIFTKIT_TEST_RANK_FAULT": fault})
        return run, r

    # 3. A rank killed in epoch 2 ends the job at once (the 600 s collective timeout is not
    # what ends it) naming the rank; last.pt is epoch 1's, and resuming with one process
    # finishes the run with epoch 1's row unchanged.
    def test_killed_rank_ends_the_job_and_the_run_resumes(self):
        step = self.steps_per_epoch() + 10
        results = run_side_by_side(self.fault_run, {
            "rank1": ("kill1", f"1:kill:{step}"),
            "rank0": ("kill0", f"0:kill:{step}"),
        }, workers=2)
        self.ok("n2_default")
        reference = metrics_rows(self.path("n2_default"))
        for rank in (1, 0):
            with self.subTest(rank=rank):
                run, r = results[f"rank{rank}"]
                # The run's own time plus start-up and a generous margin for a busy machine.
                self.assert_job_failed(r, rank, 60, f"rank {rank} killed")
                self.assertEqual([n for n in os.listdir(run) if ".tmp" in n], [])
                rows = metrics_rows(run)
                self.assertEqual(rows, reference[:1], "epoch 1 of the killed run")
                resumed = liftkit("--threads", 1, "train", "--resume", run)
                self.assert_exit(resumed, 0)
                self.assertIn("resuming after epoch 1", resumed.stdout)
                self.assertEqual(epoch_lines(resumed.stdout, 1), [])
                rows_after = metrics_rows(run)
                self.assertEqual([row[0] for row in rows_after], [str(e) for e in range(1, EPOCHS + 1)])
                self.assertEqual(rows_after[0], rows[0])

    # 4. A hung rank (alive, never answering) ends the job once --dist-timeout passes,
    # naming the rank; the job resumes (with the same N: then exactly as if uninterrupted).
    def test_hung_rank_ends_the_job_after_the_timeout(self):
        step = self.steps_per_epoch() + 10

        def hang(name, fault):
            run = self.path(name)
            return run, liftkit(*self.train_args(run, "--dist-timeout", 5, nproc=2),
                                env={"LIFTKIT_TEST_RANK_FAULT": fault})

        results = run_side_by_side(hang, {"rank1": ("hang1", f"1:hang:{step}"),
                                          "rank0": ("hang0", f"0:hang:{step}")}, workers=2)
        self.ok("n2_default")
        reference = metrics_rows(self.path("n2_default"))
        for rank in (1, 0):
            with self.subTest(rank=rank):
                run, r = results[f"rank{rank}"]
                # Epoch 1 and start-up (a few seconds), the 5 s timeout, a margin.
                self.assert_job_failed(r, rank, 45, f"rank {rank} hung")
                self.assertEqual(len(metrics_rows(run)), 1)
                resumed = liftkit("--threads", 1, "train", "--resume", run, "--nproc", 2)
                self.assert_exit(resumed, 0)
                self.assertEqual(resumed.left, [])
                # The same two ranks continue from the epoch boundary bit for bit.
                self.assertEqual(metrics_rows(run), reference)

    # 5. --resume with another N: a checkpoint of N = 2 continued by one process, and one of
    # N = 1 continued by two; with the exact settings both end where the uninterrupted N = 1
    # run did.
    def test_resume_with_another_process_count(self):
        starts = run_side_by_side(
            lambda name, nproc: (self.path(name), liftkit(*self.train_args(
                self.path(name), "--stop-after", 1, *EXACT, nproc=nproc))),
            {"from2": ("from2", 2), "from1": ("from1", 1)}, workers=2)
        self.ok("n1_exact")
        reference = metrics(self.path("n1_exact"))
        for name, resume_nproc in (("from2", 1), ("from1", 2)):
            with self.subTest(name):
                run, r = starts[name]
                self.assert_exit(r, 0)
                self.assertEqual(len(metrics_rows(run)), 1)
                before = metrics_rows(run)
                resumed = liftkit("--threads", 1, "train", "--resume", run, "--nproc", resume_nproc)
                self.assert_exit(resumed, 0)
                self.assertEqual(resumed.left, [])
                self.assertIn("resuming after epoch 1", resumed.stdout)
                self.assertEqual(epoch_lines(resumed.stdout, 1), [])
                self.assertEqual(len(epoch_lines(resumed.stdout, 2)), 1, resumed.stdout)
                self.assertEqual(metrics_rows(run)[0], before[0])
                got = metrics(run)
                self.assertEqual([e for e, _ in got], list(range(1, EPOCHS + 1)))
                self.assertLessEqual(max_difference(got, reference), TIGHT_MM, f"{got}\n{reference}")

    # 6. A torchrun / Slurm-style launch: two processes started by the test, each given its
    # rank by the environment, train as --nproc 2 does.
    def test_launch_from_the_environment(self):
        run = self.path("torchrun")
        cwd = self.path("torchrun_cwd")
        os.makedirs(cwd)
        port = free_port()
        launches = [Launch(f"rank{rank}", self.train_args(run, *EXACT),
                           env={"MASTER_ADDR": "127.0.0.1", "MASTER_PORT": port, "WORLD_SIZE": 2,
                                "RANK": rank, "LOCAL_RANK": rank}, cwd=cwd)
                    for rank in (0, 1)]
        ranks = [launch.finish(check_left=False) for launch in launches]
        for rank, r in enumerate(ranks):
            with self.subTest(rank=rank):
                self.assert_exit(r, 0)
        self.assertEqual(lingering(launches[0].tag) + lingering(launches[1].tag), [])
        self.assertEqual(set(os.listdir(run)), RUN_FILES)
        self.assertEqual(os.listdir(cwd), [])
        self.assertEqual(len(epoch_lines(ranks[0].stdout, EPOCHS)), 1, ranks[0].stdout)
        self.assertEqual(epoch_lines(ranks[1].stdout + ranks[1].stderr), [], ranks[1].stdout)
        self.ok("n2_exact")
        self.assertLessEqual(max_difference(metrics(run), metrics(self.path("n2_exact"))), TIGHT_MM)

    # 7. Bad environment values are usage errors naming the variable, before any work.
    def test_bad_environment_is_a_usage_error(self):
        base = {"MASTER_ADDR": "127.0.0.1", "MASTER_PORT": free_port(), "WORLD_SIZE": 2}
        cases = {
            "RANK too large": ("RANK", dict(base, RANK=2)),
            "RANK negative": ("RANK", dict(base, RANK=-1)),
            "RANK text": ("RANK", dict(base, RANK="one")),
            "WORLD_SIZE text": ("WORLD_SIZE", dict(base, WORLD_SIZE="two", RANK=0)),
            "MASTER_PORT missing, rank 0": ("MASTER_PORT", {"MASTER_ADDR": "127.0.0.1",
                                                            "WORLD_SIZE": 2, "RANK": 0}),
            "MASTER_PORT missing, rank 1": ("MASTER_PORT", {"MASTER_ADDR": "127.0.0.1",
                                                            "WORLD_SIZE": 2, "RANK": 1}),
            "MASTER_PORT text": ("MASTER_PORT", dict(base, MASTER_PORT="http", RANK=1)),
        }
        results = run_side_by_side(
            lambda i, env: liftkit(*self.train_args(self.path(f"badenv{i}")), env=env, timeout=60),
            {name: (i, env) for i, (name, (_, env)) in enumerate(cases.items())}, workers=3)
        for i, (name, (variable, _)) in enumerate(cases.items()):
            with self.subTest(name):
                r = results[name]
                self.assert_exit(r, 2)
                self.assertRegex(r.stderr, rf"(?<![A-Z_]){variable}(?![A-Z_])")
                self.assertNotIn("Exception raised from", r.stderr)
                self.assertFalse(os.path.exists(os.path.join(self.path(f"badenv{i}"), "last.pt")))
        r = liftkit(*self.train_args(self.path("nproc0"), nproc=0), timeout=60)
        self.assert_exit(r, 2)
        self.assertIn("--nproc", r.stderr)
        # NCCL all-reduces GPU tensors only.
        r = liftkit(*self.train_args(self.path("nccl"), "--dist-backend", "nccl", nproc=2), timeout=60)
        self.assert_exit(r, 2)
        self.assertIn("nccl", r.stderr)
        self.assertFalse(os.path.exists(os.path.join(self.path("nccl"), "last.pt")))
        # --nproc inside a job whose ranks torchrun or Slurm already started.
        r = liftkit(*self.train_args(self.path("nested"), nproc=2), env=dict(base, RANK=0), timeout=60)
        self.assert_exit(r, 2)
        self.assertIn("WORLD_SIZE", r.stderr)
        self.assertEqual(r.left, [])

    def interrupt(self, name, to_group, waiting_rank):
        """The n2_default run sent SIGINT inside epoch 2; returns (run dir, Run, the marked
        processes seen while it ran)."""
        run = self.path(name)
        args = self.train_args(run, nproc=2)
        # The signal lands in epoch 2 whatever the machine's load: rank `waiting_rank` waits
        # for it at the start of its 5th step of epoch 2 (6th if epoch 1 skipped its last
        # batch) after creating `mark`; the other rank waits in that step's all-reduce.
        mark = self.path(f"{name}.waiting")
        wait_step = self.steps_per_epoch() + 5
        launch = Launch(name, args, env={"LIFTKIT_TEST_RANK_FAULT": f"{waiting_rank}:wait:{wait_step}",
                                         "LIFTKIT_TEST_FAULT_MARK": mark})
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while time.monotonic() < deadline and launch.proc.poll() is None and not os.path.exists(mark):
            time.sleep(0.05)
        running = marked_pids(launch.tag)
        try:
            if to_group:
                os.killpg(launch.proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C does
            else:
                launch.proc.send_signal(signal.SIGINT)
        except ProcessLookupError:
            pass  # it ended before: the checks below say how
        return run, launch.finish(), running

    # SIGINT, to the launcher alone or to the whole process group (Ctrl-C): every rank
    # stops after the same step, rank 0 writes a mid-epoch last.pt, exit 130; resuming
    # with two ranks gives the uninterrupted run's metrics bit for bit (as one process does:
    # the same ranks replay the same steps).
    def test_sigint_stops_every_rank(self):
        results = run_side_by_side(self.interrupt, {"launcher": ("sigint", False, 1),
                                                    "group": ("sigint_group", True, 0)}, workers=2)
        self.ok("n2_default")
        reference = metrics_rows(self.path("n2_default"))
        for name, (run, r, running) in results.items():
            with self.subTest(name):
                # The marker found the launcher and both ranks, so finding none after the end
                # means something.
                self.assertGreaterEqual(len(running), 3, f"marked processes while running: {running}")
                self.assertEqual(r.returncode, 130, r.stdout + r.stderr)
                self.assertEqual(r.left, [], "processes left running")
                self.assertRegex(r.stdout, rf"stopped by SIGINT after step \d+ of \d+ of epoch 2/{EPOCHS}")
                self.assertEqual(len(metrics_rows(run)), 1)
                self.assertEqual([n for n in os.listdir(run) if ".tmp" in n], [])
                resumed = liftkit("--threads", 1, "train", "--resume", run, "--nproc", 2)
                self.assert_exit(resumed, 0)
                self.assertRegex(resumed.stdout, r"resuming at step \d+ of epoch 2")
                self.assertEqual(metrics_rows(run), reference)


def marked_pids_prefix(prefix):
    needle = f"{MARK}={prefix}".encode()
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/environ", "rb") as f:
                    if any(v.startswith(needle) for v in f.read().split(b"\0")):
                        pids.append(int(entry))
            except OSError:
                pass
    return pids


if __name__ == "__main__":
    sys.exit(main_with_paths(DistributedTest, __doc__, sys.modules[__name__]))
