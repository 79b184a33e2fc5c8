#!/usr/bin/python3
"""`liftkit bvh`, `liftkit infer` and `liftkit view` end to end on a tiny trained model.

Usage: test_motion_cli.py LIFTKIT
infer on a liftkit-pose sequence must predict exactly what `eval --save-predictions` does
(same normalisation, padding and flip TTA); infer on AlphaPose JSON built here from the same
2D keypoints (COCO order, dropped frames, unsure joints) must count what it filled and give
the same 3D where nothing was missing; the BVH has the documented hierarchy and frame count;
--save-3d feeds `liftkit bvh`; bad choices are usage errors. The BVH maths (fidelity, round
trips) and the viewer are tested in bvh_test / bvh_solve_test / test_viewer.py.
Ends with "N passed, N failed".
"""

import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import unittest

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths, tiny_run, tiny_synth_data  # noqa: E402

LIFTKIT = None
BVH_JOINTS = ["Hip", "RightHip", "RightKnee", "RightAnkle", "LeftHip", "LeftKnee", "LeftAnkle", "Spine", "Chest",
              "Thorax", "Neck", "Head", "LeftShoulder", "LeftUpArm", "LeftElbow", "LeftWrist", "RightShoulder",
              "RightUpArm", "RightElbow", "RightWrist"]
# H36M joint -> COCO keypoint for the joints COCO has (hips, knees, ankles, shoulders, elbows, wrists).
H36M_TO_COCO = {1: 12, 2: 14, 3: 16, 4: 11, 5: 13, 6: 15, 11: 5, 12: 7, 13: 9, 14: 6, 15: 8, 16: 10}


def liftkit(*args):
    return subprocess.run([LIFTKIT, "--threads", "2", *args], capture_output=True, text=True, timeout=600)


def bvh_summary(path):
    with open(path) as f:
        text = f.read()
    names = re.findall(r"^\s*(?:ROOT|JOINT)\s+(\S+)", text, re.M)
    frames = int(re.search(r"^Frames:\s*(\d+)", text, re.M).group(1))
    frame_time = float(re.search(r"^Frame Time:\s*(\S+)", text, re.M).group(1))
    return names, frames, frame_time, text


class MotionCli(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        cls.data = tiny_synth_data(liftkit, cls.path("synth.h5"))
        cls.checkpoint = tiny_run(liftkit, cls.data, cls.path("run"))
        with h5py.File(cls.data, "r") as f:
            actions = f["subjects/S9/actions"]
            cls.action = sorted(actions.keys())[0]
            g = actions[cls.action]
            cls.cameras = [c.decode() if isinstance(c, bytes) else str(c) for c in g.attrs["cameras"]]
            cls.keypoints = np.array(g["keypoints_2d"])  # [C, T, 17, 2] pixels
            cam = f[f"subjects/S9/cameras/{cls.cameras[0]}"]
            cls.res = (int(cam.attrs["res_w"]), int(cam.attrs["res_h"]))
        cls.predictions = cls.path("eval.h5")
        r = liftkit("eval", "--checkpoint", cls.checkpoint, "--data", cls.data, "--subjects", "S9",
                    "--actions", cls.action, "--save-predictions", cls.predictions)
        assert r.returncode == 0, r.stderr

    def eval_prediction(self, camera_index=0):
        with h5py.File(self.predictions, "r") as f:
            return np.array(f[f"subjects/S9/actions/{self.action}/predictions_3d"])[camera_index]

    def saved_3d(self, path):
        with h5py.File(path, "r") as f:
            subject = list(f["subjects"].keys())[0]
            action = list(f[f"subjects/{subject}/actions"].keys())[0]
            return np.array(f[f"subjects/{subject}/actions/{action}/predictions_3d"])[0]

    def test_bvh_from_a_dataset_and_from_predictions(self):
        out = self.path("world.bvh")
        r = liftkit("bvh", "--positions", self.data, "--subject", "S9", "--action", self.action, "--out", out)
        self.assert_exit(r, 0)
        names, frames, frame_time, text = bvh_summary(out)
        self.assertEqual(names, BVH_JOINTS)
        self.assertEqual(frames, self.keypoints.shape[1])
        self.assertAlmostEqual(frame_time, 1 / 50, places=6)
        self.assertEqual(text.count("End Site"), 5)
        self.assertIn("Xposition Yposition Zposition Zrotation Xrotation Yrotation", text)

        out = self.path("camera.bvh")
        r = liftkit("bvh", "--positions", self.predictions, "--camera", self.cameras[1], "--out", out,
                    "--interp", "1", "--units", "m")
        self.assert_exit(r, 0)
        _, frames, frame_time, _ = bvh_summary(out)
        self.assertEqual(frames, 2 * self.keypoints.shape[1] - 1)
        self.assertAlmostEqual(frame_time, 1 / 100, places=6)

    def test_bvh_choices_are_usage_errors_listing_what_is_there(self):
        r = liftkit("bvh", "--positions", self.data, "--action", self.action, "--out", self.path("x.bvh"))
        self.assert_exit(r, 2)
        self.assertIn("S1", r.stderr)
        self.assertIn("S9", r.stderr)
        r = liftkit("bvh", "--positions", self.predictions, "--out", self.path("x.bvh"))
        self.assert_exit(r, 2)
        self.assertIn(self.cameras[0], r.stderr)
        r = liftkit("bvh", "--positions", self.data, "--subject", "S9", "--action", self.action,
                    "--smooth", "1", "--out", self.path("x.bvh"))
        self.assert_exit(r, 2)
        self.assertFalse(os.path.exists(self.path("x.bvh")))

    def test_infer_on_a_dataset_sequence_predicts_what_eval_does(self):
        out, saved, view = self.path("seq.bvh"), self.path("seq3d.h5"), self.path("seq.html")
        r = liftkit("infer", "--checkpoint", self.checkpoint, "--keypoints", self.data, "--subject", "S9",
                    "--action", self.action, "--camera", self.cameras[0], "--out", out, "--save-3d", saved,
                    "--view", view)
        self.assert_exit(r, 0)
        np.testing.assert_allclose(self.saved_3d(saved), self.eval_prediction(0), atol=1e-5)
        self.assertEqual(bvh_summary(out)[1], self.keypoints.shape[1])
        with open(view) as f:
            self.assertIn("HIERARCHY", f.read())
        # The saved 3D is a predictions file `liftkit bvh` takes.
        self.assert_exit(liftkit("bvh", "--positions", saved, "--out", self.path("again.bvh")), 0)

    # --precision bf16: the same sequence within a few mm of fp32's prediction, not equal to it
    # (bf16 really ran); a precision that does not exist is a usage error before any output.
    def test_infer_in_bf16_stays_close_to_fp32(self):
        args = ["infer", "--checkpoint", self.checkpoint, "--keypoints", self.data, "--subject", "S9",
                "--action", self.action, "--camera", self.cameras[0]]
        r = liftkit(*args, "--out", self.path("bf16.bvh"), "--save-3d", self.path("bf16.h5"), "--precision", "bf16")
        self.assert_exit(r, 0)
        bf16, fp32 = self.saved_3d(self.path("bf16.h5")), self.eval_prediction(0)
        distance_mm = 1000 * np.linalg.norm(bf16 - fp32, axis=-1)
        self.assertGreater(distance_mm.mean(), 0.0)
        self.assertLess(distance_mm.mean(), 5.0)
        self.assertEqual(bvh_summary(self.path("bf16.bvh"))[1], self.keypoints.shape[1])
        r = liftkit(*args, "--out", self.path("fp16.bvh"), "--precision", "fp16")
        self.assert_exit(r, 2)
        self.assertIn("--precision", r.stderr)
        self.assertFalse(os.path.exists(self.path("fp16.bvh")))

    def alphapose_json(self, drop_frames=(), unsure=()):
        """AlphaPose results for S9's first camera: COCO keypoints from the H36M 2D, the face
        placed so that liftkit's mapping gives back H36M's Neck/Nose and Head exactly."""
        k = self.keypoints[0]
        dets = []
        for t in range(k.shape[0]):
            if t in drop_frames:
                continue
            coco = np.zeros((17, 3))
            coco[:, 2] = 0.9
            for h, c in H36M_TO_COCO.items():
                coco[c, :2] = k[t, h]
            nose, head = k[t, 9], k[t, 10]
            # eyes = nose + d, ears = head - d: then ears + (eyes - nose) = head.
            d = np.array([0.0, -2.0])
            coco[0, :2] = nose
            coco[1, :2] = coco[2, :2] = nose + d
            coco[3, :2] = coco[4, :2] = head - d
            for (tt, c) in unsure:
                if tt == t:
                    coco[c, 2] = 0.05
            dets.append({"image_id": f"{t:06d}.jpg", "category_id": 1, "keypoints": coco.ravel().tolist(),
                         "score": 2.5})
            # A second, weaker person far away in every frame: must not be chosen.
            other = coco.copy()
            other[:, 0] += 300
            dets.append({"image_id": f"{t:06d}.jpg", "category_id": 1, "keypoints": other.ravel().tolist(),
                         "score": 1.0})
        path = self.path(f"alphapose-{len(drop_frames)}-{len(unsure)}.json")
        with open(path, "w") as f:
            json.dump(dets, f)
        return path

    def test_infer_on_alphapose_json(self):
        # Pelvis, thorax and spine come back as the H36M ones only approximately (synthetic H36M
        # joints are not exact midpoints), so compare with eval loosely and exactly with itself.
        complete = self.alphapose_json()
        w, h = self.res
        out = self.path("video.bvh")
        r = liftkit("infer", "--checkpoint", self.checkpoint, "--keypoints", complete, "--width", str(w),
                    "--height", str(h), "--out", out, "--save-3d", self.path("video3d.h5"))
        self.assert_exit(r, 0)
        self.assertIn("0 frames without a detection, 0 joint values", r.stdout)
        full = self.saved_3d(self.path("video3d.h5"))
        self.assertEqual(full.shape, self.eval_prediction(0).shape)
        self.assertLess(np.abs(full - self.eval_prediction(0)).mean(), 0.05)

        T = self.keypoints.shape[1]
        gaps = self.alphapose_json(drop_frames=(5, 6, 30), unsure=((10, 9), (11, 9), (12, 16)))
        r = liftkit("infer", "--checkpoint", self.checkpoint, "--keypoints", gaps, "--width", str(w),
                    "--height", str(h), "--out", self.path("gaps.bvh"), "--save-3d", self.path("gaps3d.h5"))
        self.assert_exit(r, 0)
        # 3 frames x 17 joints, plus LWrist in frames 10-11 and RAnkle in 12.
        self.assertIn(f"3 frames without a detection, {3 * 17 + 3} joint values", r.stdout)
        gapped = self.saved_3d(self.path("gaps3d.h5"))
        self.assertEqual(gapped.shape[0], T)
        far = [t for t in range(T) if min(abs(t - g) for g in (5, 6, 10, 11, 12, 30)) > 13]
        np.testing.assert_allclose(gapped[far], full[far], atol=1e-5)

    def test_absurd_or_empty_positions_are_refused_naming_the_file(self):
        # Predictions scaled by 1e30 used to become a BVH; 0 frames failed naming no file.
        scaled, empty = self.path("scaled.h5"), self.path("empty.h5")
        for path, change in ((scaled, "scale"), (empty, "empty")):
            shutil.copy(self.predictions, path)
            with h5py.File(path, "r+") as dst:
                g = dst[f"subjects/S9/actions/{self.action}"]
                for name in ("predictions_3d", "targets_3d"):
                    if name not in g:
                        continue
                    data = np.array(g[name])
                    attrs = dict(g[name].attrs)
                    del g[name]
                    data = data * 1e30 if change == "scale" else data[:, :0]
                    g.create_dataset(name, data=data.astype(np.float32))
                    for k, v in attrs.items():
                        g[name].attrs[k] = v
        pick = ["--camera", self.cameras[0]]
        r = liftkit("bvh", "--positions", scaled, *pick, "--out", self.path("scaled.bvh"))
        self.assert_exit(r, 1)
        self.assertIn(scaled, r.stderr)
        self.assertIn("expected positions in metres", r.stderr)
        self.assertFalse(os.path.exists(self.path("scaled.bvh")))
        r = liftkit("bvh", "--positions", empty, *pick, "--out", self.path("empty.bvh"))
        self.assert_exit(r, 1)
        self.assertIn(empty, r.stderr)
        self.assertFalse(os.path.exists(self.path("empty.bvh")))

    def test_eval_refuses_absurd_values_naming_the_file_and_sequence(self):
        # 3e38 in the test data used to reach a LibTorch SVD failure that named no file.
        bad = self.path("absurd.h5")
        shutil.copy(self.data, bad)
        with h5py.File(bad, "r+") as dst:
            d = dst[f"subjects/S9/actions/{self.action}/positions_3d"]
            values = np.array(d)
            values[3, 5, 0] = 3e38
            d[...] = values
        r = liftkit("eval", "--checkpoint", self.checkpoint, "--data", bad, "--subjects", "S9")
        self.assert_exit(r, 1)
        self.assertIn(bad, r.stderr)
        self.assertIn(f"test data, subject S9 action '{self.action}'", r.stderr)
        self.assertNotIn("LibTorch", r.stderr)

    def test_eval_writes_the_json_when_the_predictions_meet_a_full_disk(self):
        # A full disk for the predictions used to leave --json unwritten though the table printed.
        predictions, report = self.path("full.h5"), self.path("full.json")
        limit = 256 * 1024  # the JSON is a few kB, the predictions of S9 a few MB

        def small_disk():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

        r = subprocess.run([LIFTKIT, "--threads", "2", "eval", "--checkpoint", self.checkpoint, "--data", self.data,
                            "--subjects", "S9", "--save-predictions", predictions, "--json", report],
                           capture_output=True, text=True, timeout=600, preexec_fn=small_disk)
        self.assert_exit(r, 1)
        self.assertIn(f"could not write {predictions}", r.stderr)
        self.assertFalse(os.path.exists(predictions))
        self.assertEqual([n for n in os.listdir(self.tmp.name) if n.startswith("full.h5.tmp-")], [])
        with open(report) as f:
            self.assertIn("average", json.load(f))

    def test_a_damaged_archive_record_fails_every_checkpoint_reader(self):
        # One flipped byte in each of the checkpoint's last records (the optimizer's state, which
        # eval and export do not read): LibTorch alone did not notice; `unzip -t` does.
        import zipfile
        with zipfile.ZipFile(self.checkpoint) as z:
            entries = [i for i in z.infolist() if i.file_size > 0 and i.compress_type == zipfile.ZIP_STORED]
        for entry in entries[-3:]:
            damaged = self.path("damaged.pt")
            shutil.copy(self.checkpoint, damaged)
            with open(damaged, "r+b") as f:
                f.seek(entry.header_offset + 26)
                name_len, extra_len = np.frombuffer(f.read(4), dtype="<u2")
                at = entry.header_offset + 30 + int(name_len) + int(extra_len) + entry.file_size // 2
                f.seek(at)
                byte = f.read(1)
                f.seek(at)
                f.write(bytes([byte[0] ^ 0x5A]))
            for args in (["eval", "--checkpoint", damaged, "--data", self.data, "--subjects", "S9"],
                         ["export", "onnx", "--checkpoint", damaged, "--out", self.path("damaged.onnx")],
                         ["infer", "--checkpoint", damaged, "--keypoints", self.data, "--subject", "S9",
                          "--action", self.action, "--camera", self.cameras[0], "--out", self.path("damaged.bvh")]):
                with self.subTest(entry=entry.filename, command=args[0]):
                    r = liftkit(*args)
                    self.assert_exit(r, 1)
                    self.assertIn(f"{damaged}: damaged: the CRC-32 of archive entry '{entry.filename}'", r.stderr)
        self.assertFalse(os.path.exists(self.path("damaged.onnx")))
        self.assertFalse(os.path.exists(self.path("damaged.bvh")))

    def test_infer_argument_errors(self):
        json_path = self.alphapose_json()
        r = liftkit("infer", "--checkpoint", self.checkpoint, "--keypoints", json_path, "--out", self.path("n.bvh"))
        self.assert_exit(r, 2)
        self.assertIn("--width", r.stderr)
        r = liftkit("infer", "--checkpoint", self.checkpoint, "--keypoints", self.data, "--out", self.path("n.bvh"))
        self.assert_exit(r, 2)
        self.assertIn("--subject", r.stderr)
        bad = self.path("bad.json")
        with open(bad, "w") as f:
            f.write('[{"image_id": "1.jpg", "keypoints": [1, 2, 3]}]')
        r = liftkit("infer", "--checkpoint", self.checkpoint, "--keypoints", bad, "--width", "100", "--height",
                    "100", "--out", self.path("n.bvh"))
        self.assert_exit(r, 1)
        self.assertIn(bad, r.stderr)
        self.assertFalse(os.path.exists(self.path("n.bvh")))


if __name__ == "__main__":
    sys.exit(main_with_paths(MotionCli, __doc__, sys.modules[__name__]))
