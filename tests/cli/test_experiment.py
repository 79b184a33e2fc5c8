#!/usr/bin/python3
"""End-to-end tests of `liftkit experiment run`: a plan's runs, tables and resume.

Usage: test_experiment.py LIFTKIT
A two-run plan (a tiny VideoPose3D and a tiny graph-attention model) on a small synthetic
dataset with three action prefixes runs four times into one directory: 1 epoch; 2 epochs
(both runs resume); with one eval.json deleted (only that run is evaluated); unchanged
(nothing is redone). Bad plans exit 1 naming the plan's file:line, bad options exit 2.
Ends with "N passed, N failed".
"""

import csv
import json
import math
import os
import statistics
import subprocess
import sys
import unittest
import xml.etree.ElementTree as ElementTree

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths  # noqa: E402


LIFTKIT = None
GROUPS = ["Directions", "Discussion", "Eating", "Greeting", "Phoning", "Photo", "Posing",
          "Purchases", "Sitting", "SittingDown", "Smoking", "Waiting", "WalkDog", "Walking",
          "WalkTogether"]
HEADER = ["Method", "Dir.", "Disc.", "Eat", "Greet", "Phone", "Photo", "Pose", "Purch.", "Sit",
          "SitD.", "Smoke", "Wait", "WalkD.", "Walk", "WalkT.", "Avg", "Parameters"]
# data.actions = ["Eat", "Sit", "Walk"] keeps these groups; the others are "-" in the tables.
PRESENT = {"Eating", "Sitting", "SittingDown", "WalkDog", "Walking", "WalkTogether"}
RUNS = [("vp3d", "VideoPose3D"), ("ga", "+ graph attention")]
METRICS = ["mpjpe", "p_mpjpe", "n_mpjpe", "mpjve"]

PLAN = """\
# A tiny ablation: two families, one shared split.
description = "Tiny ablation"
runs = ["vp3d", "ga"]

[shared]
set = [
  'data.subjects_train=["S1"]',
  'data.subjects_test=["S9"]',
  'data.actions=["Eat", "Sit", "Walk"]',
  "train.batch_size=256",
  "train.bn_momentum_end=0.01",
  "train.checkpoint_every=0",
]

[vp3d]
config = "smoke"
label = "VideoPose3D"
set = ["model.channels=16"]

[ga]
config = "graph_attention_27f"
label = "+ graph attention"
set = ["model.channels=16"]
"""


def liftkit(*args):
    return subprocess.run([LIFTKIT, "--threads", "1", *map(str, args)], capture_output=True,
                          text=True, timeout=600)


def read(path):
    with open(path) as f:
        return f.read()


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def markdown_rows(path):
    """The table lines of a markdown file as lists of stripped cells (header first)."""
    rows = [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in read(path).splitlines() if line.startswith("|")]
    return [rows[0]] + rows[2:]  # without the |---| rule


class ExperimentTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        t = cls.path
        cls.data, cls.plan, cls.out = t("synth.h5"), t("plan.toml"), t("exp")
        with open(cls.plan, "w") as f:
            f.write(PLAN)
        cls.r = {}
        cls.r["synth"] = liftkit("data", "synth", "--out", cls.data, "--subjects", "S1,S9",
                                 "--frames", 60, "--seed", 5)

        def run(*extra):
            return liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.out,
                           *extra)

        # 1: one epoch each. 2: two epochs, so both runs resume.
        cls.r["first"] = run("--set", "train.epochs=1")
        cls.metrics_after_first = {name: cls.metrics(name) for name, _ in RUNS}
        cls.r["second"] = run("--set", "train.epochs=2")
        cls.eval_after_second = {name: read(cls.eval_json(name)) for name, _ in RUNS}
        # 3: without ga's eval.json, only ga is evaluated again.
        cls.mtimes_before_third = cls.mtimes()
        os.remove(cls.eval_json("ga"))
        cls.r["third"] = run("--set", "train.epochs=2")
        cls.mtimes_after_third = cls.mtimes()
        cls.results_after_third = read(os.path.join(cls.out, "results.json"))
        # 4: nothing left to do.
        cls.r["fourth"] = run("--set", "train.epochs=2")
        cls.mtimes_after_fourth = cls.mtimes()
        # 5: a changed recipe is not silently mixed with the old runs.
        cls.r["changed"] = run("--set", "train.epochs=2", "--set", "train.lr=0.002")
        cls.mtimes_after_changed = cls.mtimes()

        # Bad plans: each a copy of PLAN with one mistake, and the line it is on.
        lines = PLAN.splitlines()

        def broken(name, edit):
            path, text = t(name + ".toml"), edit(list(lines))
            with open(path, "w") as f:
                f.write("\n".join(text) + "\n")
            return path

        ga_config = lines.index('config = "graph_attention_27f"')
        cls.unknown_key_line = ga_config + 1
        cls.unknown_key = broken("unknown_key", lambda ls: ls[:ga_config] + ['configs = "x"'] +
                                 ls[ga_config + 1:])
        cls.missing_config = broken("missing_config", lambda ls: ls[:ga_config] +
                                    ['config = "no_such_config"'] + ls[ga_config + 1:])
        ga_set = len(lines) - 1
        cls.epochs_disagree = broken("epochs_disagree", lambda ls: ls[:ga_set] +
                                     ['set = ["model.channels=16", "train.epochs=9"]'])
        bad = t("bad_out")
        cls.r["unknown_key"] = liftkit("experiment", "run", cls.unknown_key, "--out", bad)
        cls.r["missing_config"] = liftkit("experiment", "run", cls.missing_config, "--out", bad)
        cls.r["epochs_disagree"] = liftkit("experiment", "run", cls.epochs_disagree, "--data",
                                           cls.data, "--out", bad)
        cls.r["bad_set"] = liftkit("experiment", "run", cls.plan, "--set", "train.bogus=1",
                                   "--out", bad)
        cls.r["no_plan"] = liftkit("experiment", "run", t("missing.toml"), "--out", bad)
        cls.bad_out = bad

    @classmethod
    def eval_json(cls, run):
        return os.path.join(cls.out, run, "eval.json")

    @classmethod
    def metrics(cls, run):
        path = os.path.join(cls.out, run, "metrics.csv")
        return read_csv(path) if os.path.exists(path) else None

    @classmethod
    def mtimes(cls):
        return {(run, f): os.stat(os.path.join(cls.out, run, f)).st_mtime_ns
                for run, _ in RUNS for f in ("last.pt", "eval.json")
                if os.path.exists(os.path.join(cls.out, run, f))}


    def load(self, path):
        with open(path) as f:
            return json.load(f)

    # ---- the outputs ----

    def test_every_invocation_succeeds(self):
        self.assert_exit(self.r["synth"], 0)
        for name in ("first", "second", "third", "fourth"):
            with self.subTest(name):
                self.assert_exit(self.r[name], 0)

    def test_files(self):
        self.assertEqual(set(os.listdir(self.out)),
                         {"vp3d", "ga", "mpjpe.md", "p_mpjpe.md", "results.csv", "results.json",
                          "loss.svg", "report.html"})
        for run, _ in RUNS:
            self.assertEqual(set(os.listdir(os.path.join(self.out, run))),
                             {"config.toml", "metrics.csv", "loss.svg", "last.pt", "best.pt",
                              "eval.json"}, run)

    def test_markdown_tables(self):
        for name, key in [("mpjpe.md", "mpjpe"), ("p_mpjpe.md", "p_mpjpe")]:
            with self.subTest(name):
                rows = markdown_rows(os.path.join(self.out, name))
                self.assertEqual(rows[0], HEADER)
                self.assertEqual([row[0] for row in rows[1:]], [label for _, label in RUNS])
                for (run, _), row in zip(RUNS, rows[1:]):
                    report = self.load(self.eval_json(run))
                    self.assertEqual(len(row), len(HEADER), row)
                    for group, cell in zip(GROUPS, row[1:16]):
                        if group in PRESENT:
                            self.assertEqual(cell, f"{report['actions'][group][key]:.1f}", group)
                        else:
                            self.assertEqual(cell, "-", group)
                    self.assertEqual(row[16], f"{report['average'][key]:.1f}")
                    n = report["parameters"]  # tiny models: the exact count
                    self.assertEqual(row[17], f"{n / 1e6:.2f}M" if n >= 10000 else str(n))
        self.assertIn("Tiny ablation", read(os.path.join(self.out, "mpjpe.md")))

    def test_eval_is_on_the_plans_split(self):
        for run, _ in RUNS:
            report = self.load(self.eval_json(run))
            self.assertEqual(set(report["actions"]), PRESENT, run)
            self.assertIs(report["tta"], True)
            for group, values in report["actions"].items():
                self.assertEqual(values["frames"], 2 * 4 * 60, group)  # 2 takes x 4 cameras, S9
                for key in METRICS:
                    self.assertTrue(math.isfinite(values[key]) and values[key] > 0, (run, group, key))
        families = [self.load(self.eval_json(run))["model"] for run, _ in RUNS]
        self.assertEqual([f.split("-")[0] for f in families], ["videopose3d", "graph_attention"])

    def test_results_csv_agrees_with_eval_json(self):
        rows = read_csv(os.path.join(self.out, "results.csv"))
        header = rows[0]
        self.assertEqual(header, ["run", "label", "group", "frames", "mpjpe_mm", "p_mpjpe_mm",
                                  "n_mpjpe_mm", "mpjve_mm", "parameters", "epochs",
                                  "train_seconds", "samples_per_s"])
        by_run = {}
        for row in rows[1:]:
            by_run.setdefault(row[0], []).append(dict(zip(header, row)))
        self.assertEqual(list(by_run), [run for run, _ in RUNS])
        for run, label in RUNS:
            report = self.load(self.eval_json(run))
            got = {r["group"]: r for r in by_run[run]}
            self.assertEqual(list(got), [g for g in GROUPS if g in PRESENT] + ["Avg"])
            for group, values in report["actions"].items():
                self.assertEqual(int(got[group]["frames"]), values["frames"])
                for key in METRICS:
                    self.assertEqual(float(got[group][key + "_mm"]), values[key], (run, group, key))
            for key in METRICS:
                self.assertEqual(float(got["Avg"][key + "_mm"]), report["average"][key])
            history = read_csv(os.path.join(self.out, run, "metrics.csv"))[1:]
            for r in by_run[run]:
                self.assertEqual(r["label"], label)
                self.assertEqual(int(r["parameters"]), report["parameters"])
                self.assertEqual(int(r["epochs"]), 2)
                self.assertAlmostEqual(float(r["train_seconds"]), sum(float(h[5]) for h in history),
                                       delta=0.01)
                self.assertAlmostEqual(float(r["samples_per_s"]),
                                       statistics.median(float(h[6]) for h in history), delta=1.0)

    def test_results_json_agrees_with_eval_json(self):
        results = self.load(os.path.join(self.out, "results.json"))
        self.assertEqual(results["description"], "Tiny ablation")
        self.assertEqual(results["subjects_test"], ["S9"])
        self.assertEqual(results["epochs"], 2)
        self.assertEqual([(r["name"], r["label"]) for r in results["runs"]], RUNS)
        for run in results["runs"]:
            report = self.load(self.eval_json(run["name"]))
            for key in ("model", "parameters", "receptive_field", "tta", "actions", "average"):
                self.assertEqual(run[key], report[key], (run["name"], key))
            self.assertEqual(run["epochs"], 2)
            self.assertGreater(run["train_seconds"], 0)
            self.assertGreater(run["samples_per_s"], 0)

    def test_loss_svg_has_a_labelled_series_per_run(self):
        root = ElementTree.parse(os.path.join(self.out, "loss.svg")).getroot()
        ns = "{http://www.w3.org/2000/svg}"
        texts = [e.text for e in root.iter(ns + "text")]
        for _, label in RUNS:
            self.assertIn(label + " train", texts)
            self.assertIn(label + " val", texts)
        # Two epochs, no gaps: one polyline per curve, one colour per run.
        lines = list(root.iter(ns + "polyline"))
        self.assertEqual(len(lines), 2 * len(RUNS))
        self.assertEqual(len({e.get("stroke") for e in lines}), len(RUNS))

    # ---- continuing ----

    def test_first_invocation_trains_one_epoch(self):
        for run, _ in RUNS:
            self.assertEqual(len(self.metrics_after_first[run]), 2, run)  # header + epoch 1
        self.assertEqual(self.r["first"].stdout.count("fresh start"), len(RUNS))

    def test_second_invocation_resumes(self):
        out = self.r["second"].stdout
        self.assertEqual(out.count("resuming after epoch 1 of 2"), len(RUNS), out)
        self.assertNotIn("fresh start", out)
        for run, _ in RUNS:
            rows = self.metrics(run)
            self.assertEqual(len(rows), 3, run)
            self.assertEqual(rows[1], self.metrics_after_first[run][1], run)  # epoch 1 untouched
            self.assertEqual(rows[2][0], "2")

    def test_missing_eval_is_only_evaluated(self):
        out = self.r["third"].stdout
        self.assertIn("ga (+ graph attention)", out)
        self.assertIn("trained; evaluating", out)
        self.assertIn("up to date", out)
        self.assertNotIn("fresh start", out)  # train's header: nothing was trained
        self.assertNotIn("resuming after", out)
        for run, _ in RUNS:
            self.assertEqual(self.mtimes_after_third[(run, "last.pt")],
                             self.mtimes_before_third[(run, "last.pt")], run)
        self.assertEqual(self.mtimes_after_third[("vp3d", "eval.json")],
                         self.mtimes_before_third[("vp3d", "eval.json")])
        # The same checkpoint evaluates to the same bytes.
        self.assertEqual(read(self.eval_json("ga")), self.eval_after_second["ga"])

    def test_nothing_to_do_redoes_nothing(self):
        out = self.r["fourth"].stdout
        self.assertEqual(out.count("up to date"), len(RUNS), out)
        self.assertEqual(self.mtimes_after_fourth, self.mtimes_after_third)
        self.assertEqual(read(os.path.join(self.out, "results.json")), self.results_after_third)

    def test_changed_recipe_is_refused(self):
        r = self.r["changed"]
        self.assert_exit(r, 2)
        self.assertIn("train.lr", r.stderr)
        self.assertIn(os.path.join(self.out, "vp3d"), r.stderr)
        self.assertEqual(self.mtimes_after_changed, self.mtimes_after_fourth)

    # ---- mistakes ----

    def test_unknown_key(self):
        r = self.r["unknown_key"]
        self.assert_exit(r, 1)
        self.assertIn(f"{self.unknown_key}:{self.unknown_key_line}", r.stderr)
        self.assertIn("'configs'", r.stderr)
        self.assertIn("valid keys: config, label, set", r.stderr)

    def test_missing_config(self):
        r = self.r["missing_config"]
        self.assert_exit(r, 1)
        self.assertIn(f"{self.missing_config}:{self.unknown_key_line}", r.stderr)
        self.assertIn("no_such_config", r.stderr)
        self.assertIn("videopose3d_27f", r.stderr)  # lists the shipped configs

    def test_runs_disagreeing_on_epochs(self):
        r = self.r["epochs_disagree"]
        self.assert_exit(r, 1)
        self.assertIn(f"{self.epochs_disagree}:", r.stderr)
        self.assertIn("train.epochs = 9", r.stderr)
        self.assertIn("'ga'", r.stderr)
        self.assertIn("'vp3d'", r.stderr)

    def test_usage_errors(self):
        self.assert_exit(self.r["bad_set"], 2)
        self.assertIn("train.bogus=1", self.r["bad_set"].stderr)
        self.assert_exit(self.r["no_plan"], 2)
        self.assertFalse(os.path.exists(self.bad_out))


if __name__ == "__main__":
    sys.exit(main_with_paths(ExperimentTest, __doc__, sys.modules[__name__]))
