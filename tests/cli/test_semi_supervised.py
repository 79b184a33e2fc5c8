#!/usr/bin/python3
"""End-to-end tests of the trajectory model and semi-supervised training (issue 19):
`train --subjects-unlabeled`, the run files' new columns, a SIGINT inside a semi-supervised
epoch resumed bit-identically (the unlabelled sampler's state included), data-parallel and
bf16 semi-supervised runs, and `eval` with a trajectory model: its root and absolute errors
against numpy on the saved predictions.

Usage: test_semi_supervised.py LIFTKIT
About a minute on 2 cores. Ends with "N passed, N failed".
"""

import json
import os
import re
import signal
import subprocess
import sys
import unittest

import h5py
import onnx
import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths  # noqa: E402

LIFTKIT = None
EPOCHS = 3


def liftkit(*args, env=None):
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True, timeout=300, env=env)


def clean_env():
    env = dict(os.environ)
    for key in ("LIFTKIT_TEST_CRASH_AT", "LIFTKIT_TEST_RANK_FAULT", "LIFTKIT_TEST_FAULT_MARK"):
        env.pop(key, None)
    return env


def checkpoint_tensors(path):
    """{name: tensor} of a training checkpoint (weights of both models, BN buffers, Adam
    state, the history without its wall-time columns)."""
    module = torch.jit.load(path)
    out = {}
    for name, value in module.state_dict().items():
        if name == "liftkit.history":
            keep = [c for c in range(value.shape[1]) if c not in (5, 6)]  # seconds, samples_per_s
            value = value[:, keep]
        out[name] = value.clone()
    return out


def metrics(run):
    with open(os.path.join(run, "metrics.csv")) as f:
        lines = f.read().splitlines()
    header = lines[0].split(",")
    return header, [dict(zip(header, line.split(","))) for line in lines[1:]]


class SemiSupervisedTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()
        cls.data = cls.path("synth.h5")
        r = liftkit("data", "synth", "--out", cls.data, "--subjects", "S1,S5,S9", "--frames", 60, "--seed", 5)
        assert r.returncode == 0, r.stderr
        cls.reference = cls.path("reference")
        cls.ref = liftkit(*cls.args(cls.reference), env=clean_env())
        assert cls.ref.returncode == 0, (cls.ref.stdout, cls.ref.stderr)

    @classmethod
    def args(cls, out, *extra):
        return ["--threads", 1, "train", "--config", "smoke", "--data", cls.data, "--out", out,
                "--set", f"train.epochs={EPOCHS}", "--set", "model.channels=16", "--set", "train.batch_size=256",
                "--subjects-train", "S1", "--subjects-test", "S9", "--subjects-unlabeled", "S5", *extra]

    def test_run_files_carry_the_new_terms(self):
        self.assertRegex(self.ref.stdout, r"trajectory: videopose3d .* \| unlabelled S5 \(\d+ frames")
        header, rows = metrics(self.reference)
        self.assertEqual(header[-4:], ["train_trajectory", "val_trajectory_mm", "train_projection_2d", "train_bone_m"])
        self.assertEqual(len(rows), EPOCHS)
        # Warm-up (train.warmup = 1): no unlabelled terms in epoch 1, then both.
        self.assertEqual(rows[0]["train_projection_2d"], "")
        for row in rows[1:]:
            self.assertGreater(float(row["train_projection_2d"]), 0)
            self.assertGreater(float(row["train_bone_m"]), 0)
        for row in rows:
            self.assertGreater(float(row["val_trajectory_mm"]), 0)
        with open(os.path.join(self.reference, "loss.svg")) as f:
            svg = f.read()
        self.assertIn("validation root error (mm)", svg)
        self.assertIn("train 2D reprojection", svg)
        with open(os.path.join(self.reference, "config.toml")) as f:
            self.assertIn('subjects_unlabeled = ["S5"]', f.read())

    def test_sigint_inside_a_semi_supervised_epoch_resumes_bit_identically(self):
        run = self.path("interrupted")
        proc = subprocess.Popen([LIFTKIT, *map(str, self.args(run))], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=clean_env())
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("epoch 2/"):  # epoch 3 is semi-supervised (after the warm-up)
                proc.send_signal(signal.SIGINT)
                break
        rest, err = proc.communicate(timeout=120)
        out = "".join(lines) + rest
        self.assertEqual(proc.returncode, 130, out + err)
        self.assertRegex(out, rf"stopped by SIGINT after step \d+ of \d+ of epoch 3/{EPOCHS}")
        r = liftkit("--threads", 1, "train", "--resume", run, env=clean_env())
        self.assert_exit(r, 0)
        self.assertRegex(r.stdout, r"resuming at step \d+ of epoch 3")
        ref, got = checkpoint_tensors(os.path.join(self.reference, "last.pt")), checkpoint_tensors(
            os.path.join(run, "last.pt"))
        self.assertEqual(sorted(ref), sorted(got))
        same = lambda a, b: torch.equal(a, b) or (a.is_floating_point() and a.shape == b.shape and bool(
            torch.all((a == b) | (torch.isnan(a) & torch.isnan(b)))))  # epoch 1 has no projection term: NaN
        self.assertEqual([k for k in ref if not same(ref[k], got[k])], [])
        self.assertTrue(any(k.startswith("trajectory.") for k in ref), sorted(ref)[:20])
        _, rows_ref = metrics(self.reference)
        _, rows_got = metrics(run)
        strip = lambda rows: [{k: v for k, v in row.items() if k not in ("seconds", "samples_per_s")} for row in rows]
        self.assertEqual(strip(rows_got), strip(rows_ref))

    def test_data_parallel_and_bf16_semi_supervised_runs(self):
        for name, extra in (("dp", ["--nproc", 2, "--set", "train.epochs=2"]),
                            ("bf16", ["--set", "train.precision=bf16", "--set", "train.epochs=2"])):
            with self.subTest(name):
                run = self.path(name)
                r = liftkit(*self.args(run, *extra), env=clean_env())
                self.assert_exit(r, 0)
                _, rows = metrics(run)
                self.assertEqual(len(rows), 2)
                self.assertTrue(np.isfinite(float(rows[1]["train_projection_2d"])), rows)
                self.assertTrue(np.isfinite(float(rows[1]["val_trajectory_mm"])), rows)

    def test_eval_reports_root_and_absolute_errors_that_numpy_recomputes(self):
        best = os.path.join(self.reference, "best.pt")
        pred, js = self.path("pred.h5"), self.path("eval.json")
        r = liftkit("--threads", 1, "eval", "--checkpoint", best, "--data", self.data, "--subjects", "S9",
                    "--save-predictions", pred, "--json", js)
        self.assert_exit(r, 0)
        self.assertRegex(r.stdout, r"\nRoot +\d")
        self.assertRegex(r.stdout, r"\nAbs-MPJPE +\d")
        with open(js) as f:
            report = json.load(f)
        per_frame_root, per_frame_abs, groups = [], [], {}
        with h5py.File(pred, "r") as f:
            for action, g in f["subjects/S9/actions"].items():
                p, t = g["predictions_3d"][()], g["targets_3d"][()]
                pr, tr = g["root_3d"][()], g["target_root_3d"][()]
                self.assertEqual(pr.shape, (p.shape[0], p.shape[1], 1, 3))
                root = np.linalg.norm(pr - tr, axis=-1)[..., 0] * 1000  # [C, T]
                absolute = np.linalg.norm((p + pr) - (t + tr), axis=-1).mean(-1) * 1000
                group = action.strip().split(" ")[0]
                groups.setdefault(group, ([], []))
                groups[group][0].append(root.ravel())
                groups[group][1].append(absolute.ravel())
        for group, (roots, absolutes) in groups.items():
            self.assertAlmostEqual(report["actions"][group]["root"], np.concatenate(roots).mean(), delta=1e-3)
            self.assertAlmostEqual(report["actions"][group]["abs_mpjpe"], np.concatenate(absolutes).mean(),
                                   delta=1e-3)
        mean_of_groups = np.mean([np.concatenate(r).mean() for r, _ in groups.values()])
        self.assertAlmostEqual(report["average"]["root"], mean_of_groups, delta=1e-3)
        # A checkpoint without a trajectory model reports neither.
        plain = self.path("plain")
        self.assert_exit(liftkit("--threads", 1, "train", "--config", "smoke", "--data", self.data, "--out", plain,
                                 "--set", "train.epochs=1", "--set", "model.channels=16", "--subjects-train", "S1",
                                 "--subjects-test", "S9"), 0)
        r = liftkit("--threads", 1, "eval", "--checkpoint", os.path.join(plain, "last.pt"), "--data", self.data,
                    "--subjects", "S9", "--json", self.path("plain.json"))
        self.assert_exit(r, 0)
        self.assertNotIn("Root", r.stdout)
        with open(self.path("plain.json")) as f:
            self.assertNotIn("root", json.load(f)["average"])
        header, _ = metrics(plain)
        self.assertEqual(header, ["epoch", "train_mpjpe_mm", "val_mpjpe_mm", "lr", "bn_momentum", "seconds",
                                  "samples_per_s"])

    def bvh_root_path(self, path):
        """The ROOT's Xposition, Yposition, Zposition per frame of a BVH file (cm)."""
        with open(path) as f:
            lines = f.read().splitlines()
        start = lines.index("MOTION") + 3  # MOTION, Frames:, Frame Time:
        return np.array([[float(v) for v in line.split()[:3]] for line in lines[start:] if line.strip()])

    def test_infer_moves_the_root_along_the_true_path(self):
        best = os.path.join(self.reference, "best.pt")
        action, camera = "Walking 1", "54138969"
        out = self.path("walk.bvh")
        r = liftkit("--threads", 1, "infer", "--checkpoint", best, "--keypoints", self.data, "--subject", "S1",
                    "--action", action, "--camera", camera, "--out", out, "--ground", "off",
                    "--save-3d", self.path("walk3d.h5"))
        self.assert_exit(r, 0)
        self.assertIn("the root follows its camera-frame path", r.stdout)
        path = self.bvh_root_path(out) / 100.0  # metres, BVH axes: camera (x, -y, -z)
        with h5py.File(self.data, "r") as d:
            world = d[f"subjects/S1/actions/{action}/positions_3d"][:, 0]  # [T, 3] the hip
            cam = d[f"subjects/S1/cameras/{camera}"].attrs
            w, x, y, z = [float(v) for v in cam["orientation"]]
            n = np.sqrt(w * w + x * x + y * y + z * z)
            w, x, y, z = w / n, x / n, y / n, z / n
            rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
            true_cam = (world - np.array(cam["translation"], dtype=np.float64)) @ rot  # R^T (X - t)
        true_bvh = true_cam * np.array([1, -1, -1])
        self.assertEqual(path.shape, true_bvh.shape)
        travelled = np.linalg.norm(true_bvh[-1] - true_bvh[0])
        self.assertGreater(travelled, 0.5, "the synthetic walk should cross the floor")
        predicted_travel = np.linalg.norm(path[-1] - path[0])
        self.assertGreater(predicted_travel, 0.5 * travelled, (predicted_travel, travelled))
        # Along the true path: the horizontal displacement follows the truth's, frame by frame.
        for axis in (0, 2):
            c = np.corrcoef(path[:, axis], true_bvh[:, axis])[0, 1]
            if np.ptp(true_bvh[:, axis]) > 0.3:
                self.assertGreater(c, 0.9, f"axis {axis}: correlation {c}")
        with h5py.File(self.path("walk3d.h5"), "r") as f:
            self.assertEqual(f[f"subjects/S1/actions/{action}/root_3d"].shape, (1, path.shape[0], 1, 3))
        # --ground on (the default) levels it and says by how much.
        r = liftkit("--threads", 1, "infer", "--checkpoint", best, "--keypoints", self.data, "--subject", "S1",
                    "--action", action, "--camera", camera, "--out", self.path("walk_level.bvh"))
        self.assert_exit(r, 0)
        self.assertRegex(r.stdout, r"ground: (levelled \(the floor was tilted [0-9.]+ deg|not levelled: )")
        # `bvh` on eval's predictions (with root_3d) moves the root too.
        pred = self.path("pred_s1.h5")
        self.assert_exit(liftkit("--threads", 1, "eval", "--checkpoint", best, "--data", self.data, "--subjects",
                                 "S1", "--actions", "Walking", "--save-predictions", pred), 0)
        r = liftkit("bvh", "--positions", pred, "--subject", "S1", "--action", action, "--camera", camera,
                    "--out", self.path("from_pred.bvh"), "--ground", "off")
        self.assert_exit(r, 0)
        from_pred = self.bvh_root_path(self.path("from_pred.bvh")) / 100.0
        self.assertGreater(np.linalg.norm(from_pred[-1] - from_pred[0]), 0.5 * travelled)

    def test_export_has_a_root_output(self):
        best = os.path.join(self.reference, "best.pt")
        out = self.path("semi.onnx")
        self.assert_exit(liftkit("export", "onnx", "--checkpoint", best, "--out", out), 0)
        model = onnx.load(out)
        onnx.checker.check_model(model, full_check=True)
        self.assertEqual([o.name for o in model.graph.output], ["positions_3d", "root_3d"])
        meta = {p.key: p.value for p in model.metadata_props}
        self.assertEqual(meta["liftkit.outputs"], "positions_3d,root_3d")
        self.assertIn("root_3d", meta["liftkit.trajectory"])
        repo = self.path("triton")
        self.assert_exit(liftkit("export", "triton", "--checkpoint", best, "--repo", repo, "--name", "lifter"), 0)
        with open(os.path.join(repo, "lifter", "config.pbtxt")) as f:
            config = f.read()
        self.assertIn('name: "root_3d"', config)
        self.assertIn('name: "positions_3d"', config)

    def test_bench_train_times_the_four_steps_side_by_side(self):
        r = liftkit("--threads", 1, "bench", "train", "--config", "smoke", "--data", self.data, "--batches", 2,
                    "--warmup", 1, "--set", "model.channels=16", "--set", "train.batch_size=128",
                    "--subjects-train", "S1", "--subjects-unlabeled", "S5")
        self.assert_exit(r, 0)
        for lane in ("supervised", "supervised + trajectory", "semi, no 2D/bone terms", "semi-supervised"):
            self.assertRegex(r.stdout, rf"\n{re.escape(lane)} step: [0-9.]+ ms")
        self.assertRegex(r.stdout, r"semi-supervised / supervised step time: [0-9.]+x \(pose only\), [0-9.]+x")
        self.assertRegex(r.stdout, r"projection \+ bone-length terms: forward [0-9.]+ ms")

    def test_bad_semi_supervised_configs_are_refused(self):
        r = liftkit(*self.args(self.path("leak"), "--subjects-unlabeled", "S9"))
        self.assert_exit(r, 2)  # a command-line value (--subjects-unlabeled is a --set)
        self.assertIn("subjects_unlabeled", r.stderr)
        self.assertIn("S9", r.stderr)
        r = liftkit(*self.args(self.path("missing"), "--subjects-unlabeled", "S7"))
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("S7", r.stderr)
        r = liftkit(*self.args(self.path("wide"), "--set", "trajectory.filter_widths=[3,3,3,3]"))
        self.assert_exit(r, 2)
        self.assertIn("trajectory.filter_widths", r.stderr)


if __name__ == "__main__":
    sys.exit(main_with_paths(SemiSupervisedTest, __doc__, sys.modules[__name__]))
