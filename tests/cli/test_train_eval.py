#!/usr/bin/python3
"""End-to-end tests of the liftkit binary: `train`, `eval` and `models`.

Usage: test_train_eval.py LIFTKIT
One small synthetic dataset and a few tiny training runs are made once (setUpClass) and
shared by the checks. Exit codes under test: 0 success, 1 data/runtime error, 2 usage error.
Ends with "N passed, N failed".
"""

import csv
import glob
import json
import math
import os
import re
import subprocess
import sys
import unittest
import xml.etree.ElementTree as ElementTree

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths, run_side_by_side  # noqa: E402


LIFTKIT = None
CONFIGS_DIR = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                            "..", "..", "configs"))
GROUPS = ["Directions", "Discussion", "Eating", "Greeting", "Phoning", "Photo", "Posing",
          "Purchases", "Sitting", "SittingDown", "Smoking", "Waiting", "WalkDog", "Walking",
          "WalkTogether"]
SHORT_NAMES = ["Dir.", "Disc.", "Eat", "Greet", "Phone", "Photo", "Pose", "Purch.", "Sit",
               "SitD.", "Smoke", "Wait", "WalkD.", "Walk", "WalkT."]
METRIC_KEYS = ["mpjpe", "p_mpjpe", "n_mpjpe", "mpjve"]
TRAIN_KEYS = ["epochs", "batch_size", "lr", "lr_decay", "amsgrad", "bn_momentum_start",
              "bn_momentum_end", "augment_flip", "seed", "checkpoint_every"]
CSV_HEADER = ["epoch", "train_mpjpe_mm", "val_mpjpe_mm", "lr", "bn_momentum", "seconds",
              "samples_per_s"]
RUN_FILES = {"config.toml", "metrics.csv", "loss.svg", "last.pt", "best.pt"}
FRAMES = 60  # per action and camera of the synthetic data


def liftkit(*args):
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True, timeout=300)


def run_all(cases):
    return run_side_by_side(liftkit, cases)


def read_metrics(run_dir):
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as f:
        return list(csv.reader(f))


def epoch_lines(stdout):
    return [line for line in stdout.splitlines() if re.match(r"^epoch\s+\d+/\d+\s+train", line)]


def reported_parameters(train_stdout):
    m = re.search(r"\| (\d+) parameters \|", train_stdout)
    return int(m.group(1)) if m else None


class TrainEvalTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        t = cls.path
        cls.data = t("synth.h5")
        cls.r = {}  # every process the checks look at, by name

        # A tiny model on S1 (train) and S9 (validation). One intra-op thread everywhere,
        # so that runs in separate processes can be compared bit for bit.
        def train(out, epochs, *extra, config="smoke", shorthand=False, channels=32):
            split = (["--subjects-train", "S1", "--subjects-test", "S9"] if shorthand else
                     ["--set", 'data.subjects_train=["S1"]', "--set", 'data.subjects_test=["S9"]'])
            return ["--threads", "1", "train", "--config", config, "--data", cls.data,
                    "--out", out, "--set", f"train.epochs={epochs}",
                    "--set", f"model.channels={channels}", "--set", "train.batch_size=256",
                    *split, *extra]

        def evaluate(checkpoint, *extra, subjects="S9"):
            return ["--threads", "1", "eval", "--checkpoint", checkpoint, "--data", cls.data,
                    "--subjects", subjects, *extra]

        with open(os.path.join(CONFIGS_DIR, "smoke.toml")) as f:
            smoke = f.read().splitlines()
        # Broken copies of smoke.toml: a line added under [train], or its epochs line replaced.
        train_index = smoke.index("[train]") + 1
        epochs_index = next(i for i, line in enumerate(smoke) if line.startswith("epochs = "))
        cls.unknown_key_toml, cls.unknown_key_line = t("unknown_key.toml"), train_index + 1
        cls.bad_value_toml, cls.bad_value_line = t("bad_value.toml"), epochs_index + 1
        cls.wrong_type_toml, cls.wrong_type_line = t("wrong_type.toml"), epochs_index + 1
        for path, index, text, replace in [(cls.unknown_key_toml, train_index, "epoch = 3", False),
                                           (cls.bad_value_toml, epochs_index, "epochs = 3x", True),
                                           (cls.wrong_type_toml, epochs_index, 'epochs = "3"', True)]:
            lines = list(smoke)
            lines[index:index + replace] = [text]
            with open(path, "w") as f:
                f.write("\n".join(lines) + "\n")
        cls.not_checkpoint = t("notes.pt")
        with open(cls.not_checkpoint, "w") as f:
            f.write("not a checkpoint\n" * 20)

        # Phase 0: the dataset, and everything that needs no run.
        cls.r.update(run_all({
            "synth": ["data", "synth", "--out", cls.data, "--subjects", "S1,S9",
                      "--frames", FRAMES, "--seed", "5"],
            "models": ["models"],
            "unknown_key": ["train", "--config", cls.unknown_key_toml, "--out", t("never1")],
            "bad_value": ["train", "--config", cls.bad_value_toml, "--out", t("never2")],
            "wrong_type": ["train", "--config", cls.wrong_type_toml, "--out", t("never3")],
            "set_bogus": ["train", "--config", "smoke", "--set", "train.bogus=1",
                          "--out", t("never4")],
            "set_bad_value": ["train", "--config", "smoke", "--set", "train.epochs=two",
                              "--out", t("never5")],
            "cuda": ["train", "--config", "smoke", "--device", "cuda", "--out", t("cuda_run"),
                     "--set", "train.epochs=1", "--set", "model.channels=8"],
        }))
        # Phase 1: run A trains 3 epochs; run B stops after epoch 2 of the same recipe (its
        # split given by the --subjects-* shorthands instead of --set).
        cls.run_a, cls.run_b, cls.run_c = t("run_a"), t("run_b"), t("run_c")
        cls.r.update(run_all({
            "train_a": train(cls.run_a, 3),
            "train_b": train(cls.run_b, 3, "--stop-after", "2", shorthand=True),
            "eval_not_checkpoint": evaluate(cls.not_checkpoint),
            "eval_hdf5_checkpoint": evaluate(cls.data),
            # The two attention families, tiny, on two actions: one epoch each.
            "train_ga": train(cls.path("run_ga"), 1, "--set", 'data.actions=["Walking","Sitting"]',
                              config="graph_attention_27f", channels=16),
            "train_gcn": train(cls.path("run_gcn"), 1, "--set", 'data.actions=["Walking","Sitting"]',
                               config="gcn_attention_27f", channels=16),
            "gcn_bad_key": train(cls.path("never6"), 1, "--set", "model.filter_widths=[3,3]",
                                 config="gcn_attention_27f"),
        }))
        cls.b_after_1 = read_metrics(cls.run_b) if os.path.exists(
            os.path.join(cls.run_b, "metrics.csv")) else None
        # Phase 2: B continues to epoch 3; C reuses A's saved config for 1 epoch.
        a_last = os.path.join(cls.run_a, "last.pt")
        cls.json_a, cls.json_a_no_tta = t("a.json"), t("a_no_tta.json")
        cls.predictions = t("predictions.h5")
        cls.r.update(run_all({
            "resume_b": ["--threads", "1", "train", "--resume", cls.run_b],
            "train_c": ["--threads", "1", "train", "--config",
                        os.path.join(cls.run_a, "config.toml"), "--out", cls.run_c,
                        "--set", "train.epochs=1"],
            "eval_a": evaluate(a_last, "--json", cls.json_a, "--save-predictions", cls.predictions),
            "eval_a_no_tta": evaluate(a_last, "--json", cls.json_a_no_tta, "--no-tta"),
            "eval_s7": evaluate(a_last, subjects="S7"),
            "train_into_a": train(cls.run_a, 3),
        }))
        # Phase 3: B's final weights.
        cls.json_b = t("b.json")
        cls.r.update(run_all({
            "eval_b": evaluate(os.path.join(cls.run_b, "last.pt"), "--json", cls.json_b),
            "eval_ga": evaluate(os.path.join(cls.path("run_ga"), "best.pt"), "--json",
                                cls.path("ga.json"), "--save-predictions", cls.path("ga.h5"),
                                "--actions", "Walking,Sitting"),
            "eval_gcn": evaluate(os.path.join(cls.path("run_gcn"), "best.pt"), "--json",
                                 cls.path("gcn.json"), "--actions", "Walking,Sitting"),
        }))


    def load_json(self, path):
        with open(path) as f:
            return json.load(f)

    # ---- models ----

    def test_models_lists_every_config(self):
        r = self.r["models"]
        self.assert_exit(r, 0)
        # Two lines per config: name family frames parameters GFLOPs description, then
        # every [model] key=value of its family.
        rows, fields_of = {}, {}
        last = None
        for line in r.stdout.splitlines():
            fields = line.split()
            if len(fields) >= 6 and fields[3].isdigit():
                rows[fields[0]] = fields
                last = fields[0]
            elif last and line.startswith(" ") and "=" in line:
                fields_of[last] = dict(kv.split("=", 1) for kv in fields)
        names = sorted(os.path.splitext(os.path.basename(p))[0]
                       for p in glob.glob(os.path.join(CONFIGS_DIR, "*.toml")))
        self.assertGreaterEqual(len(names), 12)
        self.assertEqual(sorted(rows), names, r.stdout)
        self.assertEqual(sorted(fields_of), names, r.stdout)
        self.assertEqual(int(rows["videopose3d_27f"][3]), 8555571)
        self.assertEqual(int(rows["videopose3d_243f"][3]), 16952371)
        self.assertEqual(int(rows["graph_attention_27f"][3]), 8559757)
        self.assertEqual(int(rows["gcn_attention_27f"][3]), 3037067)
        self.assertEqual(rows["videopose3d_27f"][2], "27")
        self.assertEqual(rows["videopose3d_243f"][2], "243")
        self.assertEqual(rows["gcn_attention_27f"][1], "gcn_attention")
        self.assertEqual(fields_of["smoke"]["channels"], "128")
        self.assertEqual(fields_of["graph_attention_27f_attention_only"]["intrinsic"], "false")
        self.assertEqual(fields_of["gcn_attention_27f_no_skeleton"]["skeleton"], "false")
        self.assertNotIn("filter_widths", fields_of["gcn_attention_27f"])

    # ---- the attention families ----

    def test_attention_families_train_and_evaluate(self):
        for family, name in [("graph_attention", "ga"), ("gcn_attention", "gcn")]:
            with self.subTest(family=family):
                t, e = self.r["train_" + name], self.r["eval_" + name]
                self.assert_exit(t, 0)
                self.assert_exit(e, 0)
                self.assertIn(family + " ", t.stdout)
                self.assertEqual(set(os.listdir(self.path("run_" + name))), RUN_FILES)
                report = self.load_json(self.path(name + ".json"))
                self.assertEqual(report["model"], family + "-27f")
                self.assertEqual(report["parameters"], reported_parameters(t.stdout))
                self.assertEqual(sorted(report["actions"]), ["Sitting", "SittingDown", "Walking"])  # prefixes
                for group in report["actions"].values():
                    self.assertTrue(math.isfinite(group["mpjpe"]) and group["mpjpe"] > 0)
                self.assertIn("MPJPE", e.stdout)
        self.assertTrue(os.path.getsize(self.path("ga.h5")) > 0)

    def test_family_keys_are_checked(self):
        r = self.r["gcn_bad_key"]
        self.assert_exit(r, 2)
        self.assertIn("unknown key 'filter_widths' in [model]; valid keys: family, channels", r.stderr)

    # ---- train ----

    def test_train_run_directory(self):
        r = self.r["train_a"]
        self.assert_exit(r, 0)
        files = set(os.listdir(self.run_a))
        self.assertEqual(files, RUN_FILES, "leftover or missing files in the run directory")
        self.assertIn("fresh start", r.stdout)
        self.assertIn(self.data, r.stdout)

    def test_train_metrics_csv(self):
        rows = read_metrics(self.run_a)
        self.assertEqual(rows[0], CSV_HEADER)
        self.assertEqual(len(rows), 4, rows)  # header + one row per epoch
        for i, row in enumerate(rows[1:]):
            self.assertEqual(int(row[0]), i + 1)
            values = [float(v) for v in row[1:]]
            for v in values:
                self.assertTrue(math.isfinite(v), row)
            train_mm, val_mm, lr = values[0], values[1], values[2]
            # A 32-channel model after an epoch or two: errors of centimetres to decimetres.
            self.assertTrue(1.0 < val_mm < 2000.0, row)
            self.assertTrue(1.0 < train_mm < 2000.0, row)
            self.assertAlmostEqual(lr, 1e-3 * 0.95 ** i, delta=1e-9)

    def test_train_stdout_one_line_per_epoch(self):
        r = self.r["train_a"]
        lines = epoch_lines(r.stdout)
        self.assertEqual(len(lines), 3, r.stdout)
        for i, line in enumerate(lines):
            self.assertTrue(line.startswith(f"epoch {i + 1}/3"), lines)
        # The summary's validation figure is the one in metrics.csv.
        val = re.search(r"val\s+([\d.]+) mm", lines[2]).group(1)
        self.assertAlmostEqual(float(val), float(read_metrics(self.run_a)[3][2]), delta=0.006)
        self.assertIsNotNone(reported_parameters(r.stdout), r.stdout)

    def test_train_loss_svg(self):
        root = ElementTree.parse(os.path.join(self.run_a, "loss.svg")).getroot()
        self.assertTrue(root.tag.endswith("svg"), root.tag)
        with open(os.path.join(self.run_a, "loss.svg")) as f:
            self.assertIn("<svg", f.read())

    def test_train_checkpoints(self):
        for name in ("last.pt", "best.pt"):
            self.assertGreater(os.path.getsize(os.path.join(self.run_a, name)), 1000, name)

    def test_saved_config_is_reusable(self):
        r = self.r["train_c"]
        self.assert_exit(r, 0)
        with open(os.path.join(self.run_a, "config.toml")) as f:
            saved = f.read()
        self.assertIn("channels = 32", saved)
        self.assertIn(self.data, saved)  # --data is recorded in the resolved config
        # The saved config trains the same first epoch as the command line that made it.
        a, c = read_metrics(self.run_a), read_metrics(self.run_c)
        self.assertEqual(len(c), 2, c)
        self.assertEqual(c[1][:5], a[1][:5])

    def test_train_refuses_existing_run(self):
        r = self.r["train_into_a"]
        self.assert_exit(r, 2)
        self.assertIn("--resume", r.stderr)
        self.assertIn(self.run_a, r.stderr)

    # ---- resume ----

    def test_resume_equals_uninterrupted_run(self):
        self.assert_exit(self.r["train_b"], 0)
        self.assertEqual(len(self.b_after_1), 3, self.b_after_1)  # header + epochs 1, 2
        r = self.r["resume_b"]
        self.assert_exit(r, 0)
        self.assertIn("resuming after epoch 2", r.stdout)
        lines = epoch_lines(r.stdout)
        self.assertEqual(len(lines), 1, r.stdout)
        self.assertTrue(lines[0].startswith("epoch 3/3"), lines)
        # Same epoch metrics (timings aside) as the uninterrupted run...
        a, b = read_metrics(self.run_a), read_metrics(self.run_b)
        self.assertEqual([row[:5] for row in b], [row[:5] for row in a])
        self.assertEqual(set(os.listdir(self.run_b)), RUN_FILES)
        # The resumed run saves its config with the override: that of the uninterrupted run.
        with open(os.path.join(self.run_a, "config.toml")) as fa, \
                open(os.path.join(self.run_b, "config.toml")) as fb:
            self.assertEqual(fb.read(), fa.read())
        # ... and the same weights: the evaluations agree to the byte.
        self.assert_exit(self.r["eval_a"], 0)
        self.assert_exit(self.r["eval_b"], 0)
        with open(self.json_a, "rb") as fa, open(self.json_b, "rb") as fb:
            self.assertEqual(fa.read(), fb.read())

    # ---- config errors ----

    def test_unknown_key_in_file(self):
        r = self.r["unknown_key"]
        self.assert_exit(r, 1)
        self.assertIn(f"{self.unknown_key_toml}:{self.unknown_key_line}", r.stderr)
        self.assertIn("'epoch'", r.stderr)
        self.assertIn("valid keys", r.stderr)
        for key in TRAIN_KEYS:
            self.assertIn(key, r.stderr)

    def test_unknown_key_in_set(self):
        r = self.r["set_bogus"]
        self.assert_exit(r, 2)
        self.assertIn("train.bogus=1", r.stderr)
        self.assertIn("valid keys", r.stderr)
        for key in TRAIN_KEYS:
            self.assertIn(key, r.stderr)

    def test_malformed_value_in_file(self):
        for name, path, line in [("bad_value", self.bad_value_toml, self.bad_value_line),
                                 ("wrong_type", self.wrong_type_toml, self.wrong_type_line)]:
            with self.subTest(name):
                r = self.r[name]
                self.assert_exit(r, 1)
                self.assertIn(f"{path}:{line}", r.stderr)
        self.assertIn("3x", self.r["bad_value"].stderr)
        self.assertIn("integer", self.r["wrong_type"].stderr)

    def test_malformed_value_in_set(self):
        r = self.r["set_bad_value"]
        self.assert_exit(r, 2)
        self.assertIn("train.epochs=two", r.stderr)

    # ---- eval ----

    def test_eval_json_structure(self):
        self.assert_exit(self.r["eval_a"], 0)
        report = self.load_json(self.json_a)
        self.assertEqual(list(report),
                         ["model", "parameters", "receptive_field", "tta", "actions", "average", "sequences"])
        self.assertEqual(report["model"], "videopose3d-27f")
        self.assertEqual(report["receptive_field"], 27)
        self.assertIs(report["tta"], True)
        self.assertEqual(report["parameters"], reported_parameters(self.r["train_a"].stdout))
        self.assertEqual(list(report["actions"]), GROUPS)
        for group, values in report["actions"].items():
            self.assertEqual(list(values), ["frames"] + METRIC_KEYS, group)
            self.assertEqual(values["frames"], 2 * 4 * FRAMES, group)  # 2 takes x 4 cameras
            for key in METRIC_KEYS:
                self.assertTrue(math.isfinite(values[key]) and values[key] > 0, (group, key))
        self.assertEqual(list(report["average"]), METRIC_KEYS)
        # One entry per sequence (camera of a take): 2 takes x 4 cameras per group, frames that
        # add up to the group's and means whose frame-weighted mean is the group's.
        self.assertEqual(len(report["sequences"]), len(GROUPS) * 2 * 4)
        for group, values in report["actions"].items():
            seqs = [q for q in report["sequences"] if q["action"].split(" ")[0] == group]
            self.assertEqual(len(seqs), 8, group)
            for q in seqs:
                self.assertEqual(list(q), ["subject", "action", "camera", "frames"] + METRIC_KEYS)
            self.assertEqual(sum(q["frames"] for q in seqs), values["frames"], group)
            for key in ("mpjpe", "p_mpjpe", "n_mpjpe"):
                pooled = sum(q[key] * q["frames"] for q in seqs) / values["frames"]
                self.assertAlmostEqual(pooled, values[key], delta=1e-9 * values[key], msg=(group, key))

    def test_eval_average_is_unweighted_mean(self):
        report = self.load_json(self.json_a)
        for key in METRIC_KEYS:
            per_group = [v[key] for v in report["actions"].values()]
            self.assertAlmostEqual(report["average"][key], sum(per_group) / len(per_group),
                                   delta=1e-9 * report["average"][key])

    def test_eval_no_tta(self):
        r = self.r["eval_a_no_tta"]
        self.assert_exit(r, 0)
        self.assertIn("test-time flip off", r.stdout)
        self.assertIn("test-time flip on", self.r["eval_a"].stdout)
        with_tta, without = self.load_json(self.json_a), self.load_json(self.json_a_no_tta)
        self.assertIs(without["tta"], False)
        self.assertEqual(list(without["actions"]), GROUPS)
        # Flip averaging changes the predictions of a model that is not exactly symmetric.
        self.assertNotEqual(with_tta["average"]["mpjpe"], without["average"]["mpjpe"])

    def test_eval_table(self):
        r = self.r["eval_a"]
        self.assert_exit(r, 0)
        lines = r.stdout.splitlines()
        header = [line for line in lines if line.split()[:1] == ["Dir."]]
        self.assertEqual(len(header), 1, r.stdout)
        self.assertEqual(header[0].split(), SHORT_NAMES + ["Avg"])
        rows = {line.split()[0]: line.split()[1:] for line in lines
                if line.split()[:1] in (["MPJPE"], ["P-MPJPE"], ["N-MPJPE"], ["MPJVE"])}
        self.assertEqual(sorted(rows), sorted(["MPJPE", "P-MPJPE", "N-MPJPE", "MPJVE"]), r.stdout)
        report = self.load_json(self.json_a)
        for label, key in [("MPJPE", "mpjpe"), ("P-MPJPE", "p_mpjpe"), ("N-MPJPE", "n_mpjpe"),
                           ("MPJVE", "mpjve")]:
            expected = [f"{report['actions'][g][key]:.1f}" for g in GROUPS]
            expected.append(f"{report['average'][key]:.1f}")
            self.assertEqual(rows[label], expected, label)
        self.assertIn(f"{report['parameters']:,}", lines[0])

    def test_eval_predictions_recompute_mpjpe(self):
        import h5py  # only this test needs it
        import numpy as np
        self.assert_exit(self.r["eval_a"], 0)
        report = self.load_json(self.json_a)
        sums, frames = {}, {}  # per action group: summed per-frame MPJPE (m), frames
        with h5py.File(self.predictions, "r") as f:
            self.assertEqual(f.attrs["format"], "liftkit-pose-predictions")
            self.assertEqual(list(f["subjects"]), ["S9"])
            actions = f["subjects/S9/actions"]
            self.assertEqual(len(actions), 2 * len(GROUPS))
            per_sequence = {(q["action"], q["camera"]): q for q in report["sequences"]}
            for name, action in actions.items():
                p, t = action["predictions_3d"][()], action["targets_3d"][()]
                for c, camera in enumerate(action.attrs["cameras"]):
                    camera = camera.decode() if isinstance(camera, bytes) else str(camera)
                    q = per_sequence[(name, camera)]
                    mm = 1000.0 * np.linalg.norm(p[c].astype(np.float64) - t[c], axis=-1).mean()
                    self.assertAlmostEqual(mm, q["mpjpe"], delta=0.01, msg=(name, camera))
                self.assertEqual(p.shape, (4, FRAMES, 17, 3), name)
                self.assertEqual(t.shape, p.shape, name)
                self.assertEqual(len(action.attrs["cameras"]), 4, name)
                per_frame = np.linalg.norm(p.astype(np.float64) - t, axis=-1).mean(axis=-1)
                group = name.split(" ")[0]
                sums[group] = sums.get(group, 0.0) + per_frame.sum()
                frames[group] = frames.get(group, 0) + per_frame.size
        self.assertEqual(sorted(sums), sorted(GROUPS))
        group_mm = {g: 1000.0 * sums[g] / frames[g] for g in sums}
        for g in GROUPS:
            self.assertEqual(frames[g], report["actions"][g]["frames"], g)
            self.assertAlmostEqual(group_mm[g], report["actions"][g]["mpjpe"], delta=0.01, msg=g)
        average_mm = sum(group_mm.values()) / len(group_mm)
        self.assertAlmostEqual(average_mm, report["average"]["mpjpe"], delta=0.01)

    # ---- errors ----

    def test_eval_not_a_checkpoint(self):
        for name, path in [("eval_not_checkpoint", self.not_checkpoint),
                           ("eval_hdf5_checkpoint", self.data)]:
            with self.subTest(name):
                r = self.r[name]
                self.assert_exit(r, 1)
                self.assertIn(path, r.stderr)
                self.assertIn("checkpoint", r.stderr)

    def test_eval_missing_subject(self):
        r = self.r["eval_s7"]
        self.assert_exit(r, 1)
        self.assertIn("S7", r.stderr)
        self.assertIn(self.data, r.stderr)

    def test_train_cuda_on_cpu_build(self):
        r = self.r["cuda"]
        if r.returncode == 0:  # a LibTorch build with a GPU: the run must have used it
            self.assertIn("device cuda", r.stdout)
            return
        self.assertIn(r.returncode, (1, 2), f"crashed?\nstdout: {r.stdout}\nstderr: {r.stderr}")
        self.assertIn("cuda", r.stderr)
        self.assertIn("CUDA", r.stderr)
        self.assertNotIn("internal check failed", r.stderr)
        self.assertFalse(os.path.exists(self.path("cuda_run")))


if __name__ == "__main__":
    sys.exit(main_with_paths(TrainEvalTest, __doc__, sys.modules[__name__]))
