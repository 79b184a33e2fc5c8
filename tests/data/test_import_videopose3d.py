#!/usr/bin/python3
"""data/import_videopose3d.py on small npz files in VideoPose3D's structure, built here.

Usage: test_import_videopose3d.py IMPORTER LIFTKIT
Checks the 32 -> 17 joint reduction against the source columns, the cameras against
`liftkit data cameras --json`, that `liftkit data inspect` accepts the result, and that
bad inputs fail naming the file. Ends with "N passed, N failed".
"""

import json
import os
import subprocess
import sys
import unittest

import h5py
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, main_with_paths  # noqa: E402


IMPORTER, LIFTKIT = None, None

# Written out here rather than derived, so a wrong derivation in the importer shows.
KEPT_32 = [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
PARENTS_17 = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15]
CAMERAS = ["54138969", "55011271", "58860488", "60457274"]
METADATA = {"layout_name": "h36m", "num_joints": 17,
            "keypoints_symmetry": [[4, 5, 6, 11, 12, 13], [1, 2, 3, 14, 15, 16]]}

# subject -> action -> 3D frames; "Walking 1" gets 2 extra 2D frames (Human3.6M's quirk).
FRAMES = {"S1": {"Directions": 30, "Walking 1": 24, "Eating": 18},
          "S5": {"Directions": 20, "Walking": 26}}
LONGER_2D = ("S1", "Walking 1")


def make_sources(seed=7):
    rng = np.random.default_rng(seed)
    pos3d, pos2d = {}, {}
    for subject, actions in FRAMES.items():
        pos3d[subject], pos2d[subject] = {}, {}
        for action, t in actions.items():
            # Distinct values per joint: a wrong column choice cannot match by accident.
            p = rng.uniform(-0.9, 0.9, size=(t, 32, 3)) + np.arange(32)[None, :, None] * 10.0
            pos3d[subject][action] = p.astype(np.float32)
            t2 = t + 2 if (subject, action) == LONGER_2D else t
            pos2d[subject][action] = [rng.uniform(0, 1000, size=(t2, 17, 2)).astype(np.float32)
                                      for _ in CAMERAS]
    return pos3d, pos2d


def run(*args):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True)


def import_(*args):
    return run("/usr/bin/python3", IMPORTER, "--liftkit", LIFTKIT, *args)


class ImporterTest(ClassTempDir, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        d = cls.tmp.name
        cls.pos3d, cls.pos2d = make_sources()
        cls.npz_3d = os.path.join(d, "data_3d_h36m.npz")
        cls.npz_2d = os.path.join(d, "data_2d_h36m_test.npz")
        np.savez_compressed(cls.npz_3d, positions_3d=cls.pos3d)
        np.savez_compressed(cls.npz_2d, positions_2d=cls.pos2d, metadata=METADATA)
        cls.out = os.path.join(d, "h36m.h5")
        r = import_("--3d", cls.npz_3d, "--2d", cls.npz_2d, "--out", cls.out)
        if r.returncode != 0:
            raise RuntimeError(f"importer failed:\n{r.stdout}\n{r.stderr}")
        cls.cameras = json.loads(run(LIFTKIT, "data", "cameras", "--json").stdout)

    def test_root_attributes(self):
        with h5py.File(self.out, "r") as f:
            self.assertEqual(f.attrs["format"], "liftkit-pose")
            self.assertEqual(int(f.attrs["version"]), 1)
            self.assertEqual(f.attrs["layout"], "h36m17")
            self.assertEqual(float(f.attrs["fps"]), 50.0)
            self.assertEqual(sorted(f["subjects"].keys()), ["S1", "S5"])

    def test_skeleton_reparented(self):
        with h5py.File(self.out, "r") as f:
            sk = f["skeleton"].attrs
            self.assertEqual(list(sk["parents"]), PARENTS_17)
            self.assertEqual(sk["parents"].dtype, np.int32)
            self.assertEqual(list(sk["joints_left"]), METADATA["keypoints_symmetry"][0])
            self.assertEqual(list(sk["joints_right"]), METADATA["keypoints_symmetry"][1])
            self.assertEqual(len(sk["joint_names"]), 17)

    def test_skeleton_matches_liftkit(self):
        # The importer's joint names and parents must be the C++ h36m17_skeleton().
        synth = self.path("synth.h5")
        r = run(LIFTKIT, "data", "synth", "--out", synth, "--subjects", "S1", "--frames", "20")
        self.assertEqual(r.returncode, 0, r.stderr)
        with h5py.File(self.out, "r") as a, h5py.File(synth, "r") as b:
            for key in ("joint_names", "parents", "joints_left", "joints_right"):
                self.assertEqual(list(a["skeleton"].attrs[key]), list(b["skeleton"].attrs[key]), key)

    def test_joints_are_the_kept_source_columns(self):
        with h5py.File(self.out, "r") as f:
            for subject, actions in FRAMES.items():
                for action in actions:
                    ds = f[f"subjects/{subject}/actions/{action}/positions_3d"]
                    self.assertEqual(ds.dtype, np.float32)
                    np.testing.assert_array_equal(ds[()], self.pos3d[subject][action][:, KEPT_32])

    def test_keypoints_2d_stacked_by_camera(self):
        with h5py.File(self.out, "r") as f:
            for subject, actions in FRAMES.items():
                for action in actions:
                    g = f[f"subjects/{subject}/actions/{action}"]
                    self.assertEqual(list(g.attrs["cameras"]), CAMERAS)
                    self.assertEqual(g["keypoints_2d"].dtype, np.float32)
                    np.testing.assert_array_equal(g["keypoints_2d"][()],
                                                  np.stack(self.pos2d[subject][action]))

    def test_lengths_written_as_they_are(self):
        s, a = LONGER_2D
        with h5py.File(self.out, "r") as f:
            g = f[f"subjects/{s}/actions/{a}"]
            self.assertEqual(g["positions_3d"].shape, (FRAMES[s][a], 17, 3))
            self.assertEqual(g["keypoints_2d"].shape, (4, FRAMES[s][a] + 2, 17, 2))

    def test_cameras_match_liftkit(self):
        with h5py.File(self.out, "r") as f:
            for subject in FRAMES:
                group = f[f"subjects/{subject}/cameras"]
                self.assertEqual(sorted(group.keys()), sorted(CAMERAS))
                for cam in self.cameras[subject]:
                    attrs = group[cam["id"]].attrs
                    self.assertEqual(int(attrs["res_w"]), cam["res_w"])
                    self.assertEqual(int(attrs["res_h"]), cam["res_h"])
                    for key in ("focal_length", "center", "radial_distortion",
                                "tangential_distortion", "orientation", "translation"):
                        np.testing.assert_array_equal(
                            attrs[key], np.array(cam[key], dtype=np.float32), err_msg=key)
        # S1 and S5 have different extrinsics: the per-subject table was used.
        self.assertNotEqual(self.cameras["S1"][0]["translation"],
                            self.cameras["S5"][0]["translation"])

    def test_liftkit_inspect_accepts_it(self):
        r = run(LIFTKIT, "data", "inspect", self.out)
        self.assertEqual(r.returncode, 0, r.stderr)
        for name in ("S1", "S5", "Directions", "Walking 1", "Eating", "Walking"):
            self.assertIn(name, r.stdout)

    def test_2d_only(self):
        out = self.path("2d_only.h5")
        r = import_("--2d", self.npz_2d, "--out", out)
        self.assertEqual(r.returncode, 0, r.stderr)
        with h5py.File(out, "r") as f:
            for subject, actions in FRAMES.items():
                for action in actions:
                    g = f[f"subjects/{subject}/actions/{action}"]
                    self.assertNotIn("positions_3d", g)
                    self.assertIn("keypoints_2d", g)
        r = run(LIFTKIT, "data", "inspect", out)
        self.assertEqual(r.returncode, 0, r.stderr)

    def test_subject_selection(self):
        out = self.path("s5.h5")
        r = import_("--3d", self.npz_3d, "--2d", self.npz_2d, "--out", out, "--subjects", "S5")
        self.assertEqual(r.returncode, 0, r.stderr)
        with h5py.File(out, "r") as f:
            self.assertEqual(list(f["subjects"].keys()), ["S5"])
        r = import_("--2d", self.npz_2d, "--out", self.path("s9.h5"), "--subjects", "S9")
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("S9", r.stderr)

    def assert_fails_naming(self, result, out, *names):
        self.assertNotEqual(result.returncode, 0)
        for name in names:
            self.assertIn(name, result.stderr)
        self.assertFalse(os.path.exists(out), "a failed import left its output behind")
        leftovers = [n for n in os.listdir(os.path.dirname(out)) if ".tmp-" in n]
        self.assertEqual(leftovers, [])

    def test_missing_positions_3d_key(self):
        bad = self.path("no_key.npz")
        np.savez_compressed(bad, positions=self.pos3d)
        out = self.path("no_key.h5")
        r = import_("--3d", bad, "--2d", self.npz_2d, "--out", out)
        self.assert_fails_naming(r, out, bad, "positions_3d")

    def test_wrong_joint_count(self):
        pos3d = {s: dict(a) for s, a in self.pos3d.items()}
        pos3d["S5"]["Walking"] = pos3d["S5"]["Walking"][:, :31]
        bad = self.path("31_joints.npz")
        np.savez_compressed(bad, positions_3d=pos3d)
        out = self.path("31_joints.h5")
        r = import_("--3d", bad, "--2d", self.npz_2d, "--out", out)
        self.assert_fails_naming(r, out, bad, "S5/Walking", "32")

    def test_wrong_camera_count(self):
        pos2d = {s: dict(a) for s, a in self.pos2d.items()}
        pos2d["S1"]["Eating"] = pos2d["S1"]["Eating"][:3]
        bad = self.path("3_cameras.npz")
        np.savez_compressed(bad, positions_2d=pos2d, metadata=METADATA)
        out = self.path("3_cameras.h5")
        r = import_("--3d", self.npz_3d, "--2d", bad, "--out", out)
        self.assert_fails_naming(r, out, bad, "S1/Eating")

    def test_missing_input_file(self):
        missing = self.path("nope.npz")
        out = self.path("nope.h5")
        r = import_("--2d", missing, "--out", out)
        self.assert_fails_naming(r, out, missing)


if __name__ == "__main__":
    sys.exit(main_with_paths(ImporterTest, __doc__, sys.modules[__name__], names=("IMPORTER", "LIFTKIT")))
