#!/usr/bin/python3
"""End-to-end tests of seeds in `liftkit experiment run` (issue 20, first part): a plan with
`seeds` and a `baseline` trains every row once per seed into DIR/<run>/seed_<s>/; the
seeds' weights differ, the same seed reproduces bit for bit, `--seeds` replaces the plan's,
and mpjpe.md, results.json and compare.md hold what numpy computes from each seed's eval.json.

Usage: test_experiment_seeds.py LIFTKIT
About half a minute on 2 cores. Ends with "N passed, N failed".
"""

import json
import math
import os
import subprocess
import sys
import unittest

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths  # noqa: E402

LIFTKIT = None
SEEDS = [1, 2]
PLAN = """\
description = "Seeded"
runs = ["base", "wide"]
seeds = [1, 2]
baseline = "base"

[shared]
set = ['data.subjects_train=["S1"]', 'data.subjects_test=["S9"]', 'data.actions=["Walk"]',
       "train.batch_size=256", "train.epochs=1"]

[base]
config = "smoke"
label = "Base"
set = ["model.channels=16"]

[wide]
config = "smoke"
label = "Wide"
set = ["model.channels=24"]
"""


def liftkit(*args):
    return subprocess.run([LIFTKIT, "--threads", "1", *map(str, args)], capture_output=True, text=True, timeout=600)


def weights(path):
    return {k: v for k, v in torch.jit.load(path).state_dict().items() if k.startswith("model/weights.")}


def t975(df):
    """Student t's 0.975 quantile, from the density integrated numerically (independent of liftkit)."""
    xs = np.linspace(0, 60, 600001)
    c = math.gamma((df + 1) / 2) / (math.sqrt(df * math.pi) * math.gamma(df / 2))
    f = c * (1 + xs ** 2 / df) ** (-(df + 1) / 2)
    cdf = 0.5 + np.concatenate([[0], np.cumsum((f[1:] + f[:-1]) / 2 * np.diff(xs))])  # trapezoids
    return float(np.interp(0.975, cdf, xs))


class ExperimentSeedsTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()
        cls.data = cls.path("synth.h5")
        assert liftkit("data", "synth", "--out", cls.data, "--subjects", "S1,S9", "--frames", 40).returncode == 0
        cls.plan = cls.path("plan.toml")
        with open(cls.plan, "w") as f:
            f.write(PLAN)
        cls.out = cls.path("out")
        cls.r = liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.out)
        cls.again = liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.path("again"),
                            "--seeds", "2")
        # The same plan in two shards, at the same time, then `experiment report`.
        cls.sharded = cls.path("sharded")
        cls.list_before = liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.sharded, "--list")
        procs = [subprocess.Popen([LIFTKIT, "--threads", "1", "experiment", "run", cls.plan, "--data", cls.data,
                                   "--out", cls.sharded, "--shard", f"{i}/2"], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for i in (0, 1)]
        cls.shards = [p.communicate(timeout=600) + (p.returncode,) for p in procs]
        cls.files_after_shards = sorted(os.listdir(cls.sharded))
        cls.report = liftkit("experiment", "report", cls.plan, "--data", cls.data, "--out", cls.sharded)
        cls.list_after = liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.sharded, "--list")

    def eval_json(self, run, seed, out=None):
        with open(os.path.join(out or self.out, run, f"seed_{seed}", "eval.json")) as f:
            return json.load(f)

    def test_every_row_runs_once_per_seed(self):
        self.assert_exit(self.r, 0)
        for run in ("base", "wide"):
            self.assertEqual(sorted(os.listdir(os.path.join(self.out, run))), ["seed_1", "seed_2"])
        self.assertIn("== run 4/4 wide seed 2", self.r.stdout)
        self.assertTrue(os.path.exists(os.path.join(self.out, "compare.md")))

    def test_seeds_differ_and_the_same_seed_reproduces(self):
        self.assert_exit(self.again, 0)
        a = weights(os.path.join(self.out, "base", "seed_1", "last.pt"))
        b = weights(os.path.join(self.out, "base", "seed_2", "last.pt"))
        self.assertGreater(len(a), 10)
        self.assertTrue(any(not torch.equal(a[k], b[k]) for k in a), "seeds 1 and 2 trained the same weights")
        c = weights(os.path.join(self.path("again"), "base", "seed_2", "last.pt"))
        self.assertEqual([k for k in b if not torch.equal(b[k], c[k])], [])
        self.assertEqual(sorted(os.listdir(os.path.join(self.path("again"), "base"))), ["seed_2"])

    def test_tables_and_comparison_agree_with_numpy(self):
        with open(os.path.join(self.out, "results.json")) as f:
            results = json.load(f)
        self.assertEqual(results["seeds"], SEEDS)
        avg = {run: np.array([self.eval_json(run, s)["average"]["mpjpe"] for s in SEEDS]) for run in ("base", "wide")}
        for row in results["summary"]:
            v = avg[row["name"]]
            self.assertAlmostEqual(row["average"]["mpjpe"]["mean"], v.mean(), places=9)
            self.assertAlmostEqual(row["average"]["mpjpe"]["std"], v.std(ddof=1), places=9)
        with open(os.path.join(self.out, "mpjpe.md")) as f:
            md = f.read()
        v = avg["wide"]
        self.assertIn(f"| {v.mean():.1f} ± {v.std(ddof=1):.1f} |", md)
        d = avg["wide"] - avg["base"]
        half = t975(len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d))
        with open(os.path.join(self.out, "compare.md")) as f:
            row = [line for line in f.read().splitlines() if line.startswith("| Wide |")][0]
        cells = [c.strip() for c in row.strip("|").split("|")]
        self.assertEqual(cells[1].split()[0], f"{d.mean():+.1f}")
        self.assertEqual(cells[2], f"[{d.mean() - half:+.1f}, {d.mean() + half:+.1f}]")
        self.assertEqual(cells[5], "2")
        self.assertEqual(cells[1].endswith("*"), bool(d.mean() - half > 0 or d.mean() + half < 0))

    def test_shards_then_report_equal_the_whole_plan(self):
        for out, err, code in self.shards:
            self.assertEqual(code, 0, out + err)
            self.assertIn("writes the tables", out)
        self.assertEqual(self.files_after_shards, ["base", "wide"], "a shard wrote a table")
        self.assert_exit(self.report, 0)
        for name in ("mpjpe.md", "p_mpjpe.md", "compare.md"):
            with open(os.path.join(self.out, name)) as a, open(os.path.join(self.sharded, name)) as b:
                self.assertEqual(a.read(), b.read(), name)
        strip = lambda runs: [{k: v for k, v in r.items() if k not in ("train_seconds", "samples_per_s")} for r in runs]
        with open(os.path.join(self.out, "results.json")) as a, open(os.path.join(self.sharded, "results.json")) as b:
            whole, parts = json.load(a), json.load(b)
        self.assertEqual(strip(whole["runs"]), strip(parts["runs"]))
        self.assertEqual(whole["summary"], parts["summary"])

    def test_list_shows_every_run_and_its_state(self):
        self.assert_exit(self.list_before, 0)
        lines = self.list_before.stdout.splitlines()
        self.assertEqual(len(lines), 4)
        self.assertEqual(lines[3].split()[:4], ["3", "wide", "seed", "2"])
        self.assertTrue(all(line.endswith(" new") for line in lines), lines)
        self.assertTrue(all(line.endswith(" done") for line in self.list_after.stdout.splitlines()),
                        self.list_after.stdout)
        r = liftkit("experiment", "report", self.plan, "--data", self.data, "--out", self.path("empty"))
        self.assert_exit(r, 1)
        self.assertIn("no run of", r.stderr)
        r = liftkit("experiment", "run", self.plan, "--data", self.data, "--out", self.path("x"), "--shard", "2/2")
        self.assert_exit(r, 2)
        self.assertIn("expected I/N", r.stderr)

    def test_bad_seeds_are_refused(self):
        r = liftkit("experiment", "run", self.plan, "--data", self.data, "--out", self.path("bad"), "--seeds", "1,1")
        self.assert_exit(r, 2)
        self.assertIn("--seeds lists 1 twice", r.stderr)


if __name__ == "__main__":
    sys.exit(main_with_paths(ExperimentSeedsTest, __doc__, sys.modules[__name__]))
