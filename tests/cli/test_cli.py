#!/usr/bin/python3
"""End-to-end tests of the liftkit binary: exit codes, messages, data subcommands.

Usage: test_cli.py LIFTKIT
Exit codes under test: 0 success, 1 data/runtime error, 2 usage error.
Ends with "N passed, N failed".
"""

import concurrent.futures
import json
import os
import re
import subprocess
import sys
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths  # noqa: E402


LIFTKIT = None
SUBJECTS = ["S1", "S5", "S6", "S7", "S8", "S9", "S11"]
CAMERA_KEYS = {"id", "res_w", "res_h", "focal_length", "center", "radial_distortion",
               "tangential_distortion", "orientation", "translation"}


def liftkit(*args):
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True, timeout=300)


class CliTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        # One small synthetic file, shared by the tests that only read it.
        cls.synth = os.path.join(cls.tmp.name, "synth.h5")
        cls.synth_result = liftkit("data", "synth", "--out", cls.synth, "--subjects", "S1,S5",
                                   "--frames", "40", "--seed", "3")

    # ---- usage ----

    def test_help(self):
        r = liftkit("--help")
        self.assert_exit(r, 0)
        self.assertIn("data", r.stdout)
        self.assert_exit(liftkit("data", "synth", "--help"), 0)

    def test_usage_errors_exit_2(self):
        cases = [
            ["frobnicate"],                                       # unknown subcommand
            [],                                                   # no subcommand
            ["data", "synth", "--bogus"],                         # unknown option
            ["data", "synth"],                                    # --out is required
            ["data", "synth", "--out", self.path("x.h5"), "--frames", "0"],
            ["data", "synth", "--out", self.path("x.h5"), "--subjects", "S1,S2"],
            ["data", "synth", "--out", self.path("x.h5"), "--noise-px", "-1"],
            ["data", "cameras", "--subject", "S99"],
            ["bench", "data", "--batches", "0"],
            ["bench", "data", "--data", self.path("missing.h5")],
        ]
        # Each run loads LibTorch (~1 s): run the cases side by side.
        with concurrent.futures.ThreadPoolExecutor(max_workers=4) as pool:
            results = list(pool.map(lambda args: liftkit(*args), cases))
        for args, result in zip(cases, results):
            with self.subTest(args=args):
                self.assert_exit(result, 2)
        self.assertFalse(os.path.exists(self.path("x.h5")))

    def test_nproc_beyond_the_machine_is_refused_up_front(self):
        # It used to start 1000 ranks on 2 cores and was still running after a minute.
        cores = os.cpu_count() or 1
        r = liftkit("train", "--config", "smoke", "--out", self.path("np"), "--nproc", 4 * cores + 1)
        self.assert_exit(r, 2)
        self.assertIn(f"--nproc {4 * cores + 1}: more ranks than 4 per core", r.stderr)
        r = liftkit("train", "--config", "smoke", "--out", self.path("np"), "--nproc", 2,
                    "--set", "train.batch_size=1")
        self.assert_exit(r, 2)
        self.assertIn("more ranks than train.batch_size = 1", r.stderr)
        self.assertFalse(os.path.exists(self.path("np")))

    def test_interp_bound_is_the_one_docs_bvh_md_states(self):
        docs = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "bvh.md")
        with open(docs) as f:
            stated = re.search(r"`--interp k` \(0 to (\d+)\)", f.read())
        self.assertIsNotNone(stated)
        bound = int(stated.group(1))
        r = liftkit("bvh", "--positions", self.synth, "--out", self.path("i.bvh"), "--interp", bound + 1)
        self.assert_exit(r, 2)
        self.assertIn(f"not in range 0 to {bound}", r.stderr)  # CLI11's range, as the CLI checks it
        self.assertFalse(os.path.exists(self.path("i.bvh")))

    # ---- data synth / inspect ----

    def test_synth_then_inspect(self):
        r = self.synth_result
        self.assert_exit(r, 0)
        lines = r.stdout.strip().splitlines()
        self.assertEqual(len(lines), 1, r.stdout)
        self.assertIn(self.synth, lines[0])
        self.assertIn("2 subjects", lines[0])
        self.assertIn("MB", lines[0])
        r = liftkit("data", "inspect", self.synth)
        self.assert_exit(r, 0)
        for word in ("S1", "S5", "fps", "50", "Walking", "Directions", "54138969"):
            self.assertIn(word, r.stdout)
        self.assertNotIn("S6", r.stdout)

    def test_synth_fps_option(self):
        out = self.path("fps25.h5")
        self.assert_exit(liftkit("data", "synth", "--out", out, "--subjects", "S9",
                                 "--frames", "20", "--fps", "25"), 0)
        r = liftkit("data", "inspect", out)
        self.assert_exit(r, 0)
        self.assertIn("25", r.stdout)
        self.assertIn("S9", r.stdout)

    def test_inspect_missing_file(self):
        missing = self.path("does_not_exist.h5")
        r = liftkit("data", "inspect", missing)
        self.assert_exit(r, 1)
        self.assertIn(missing, r.stderr)

    def test_inspect_not_hdf5(self):
        text = self.path("notes.h5")
        with open(text, "w") as f:
            f.write("this is not an HDF5 file\n" * 10)
        r = liftkit("data", "inspect", text)
        self.assert_exit(r, 1)
        self.assertIn(text, r.stderr)

    def test_inspect_hdf5_without_format(self):
        import h5py  # only this test needs it
        bare = self.path("bare.h5")
        with h5py.File(bare, "w") as f:
            f.create_group("subjects")
            f.attrs["version"] = 1
        r = liftkit("data", "inspect", bare)
        self.assert_exit(r, 1)
        self.assertIn(bare, r.stderr)
        self.assertIn("format", r.stderr)

    def test_synth_into_missing_directory(self):
        missing_dir = self.path("no_such_dir")
        out = os.path.join(missing_dir, "out.h5")
        r = liftkit("data", "synth", "--out", out, "--subjects", "S1", "--frames", "10")
        self.assert_exit(r, 1)
        self.assertIn(out, r.stderr)
        self.assertFalse(os.path.exists(missing_dir))

    def test_synth_replaces_existing_file(self):
        out = self.path("replace.h5")
        with open(out, "w") as f:
            f.write("old contents")
        self.assert_exit(liftkit("data", "synth", "--out", out, "--subjects", "S1",
                                 "--frames", "10"), 0)
        self.assert_exit(liftkit("data", "inspect", out), 0)
        leftovers = [n for n in os.listdir(self.tmp.name) if ".tmp-" in n]
        self.assertEqual(leftovers, [])

    # ---- data cameras ----

    def test_cameras_json(self):
        r = liftkit("data", "cameras", "--json")
        self.assert_exit(r, 0)
        cameras = json.loads(r.stdout)
        self.assertEqual(list(cameras), SUBJECTS)
        for subject, cams in cameras.items():
            self.assertEqual([c["id"] for c in cams],
                             ["54138969", "55011271", "58860488", "60457274"], subject)
            for cam in cams:
                self.assertEqual(set(cam), CAMERA_KEYS)
                self.assertEqual((cam["res_w"], cam["res_h"]) in [(1000, 1002), (1000, 1000)],
                                 True, cam)
                # Translations are metres: Human3.6M's cameras stand a few metres away.
                distance_m = sum(t * t for t in cam["translation"]) ** 0.5
                self.assertTrue(1.0 < distance_m < 10.0, (subject, cam["id"], distance_m))
                q = cam["orientation"]
                self.assertAlmostEqual(sum(v * v for v in q), 1.0, places=4)
        # Intrinsics are shared across subjects, extrinsics are not.
        self.assertEqual(cameras["S1"][0]["focal_length"], cameras["S11"][0]["focal_length"])
        self.assertNotEqual(cameras["S1"][0]["translation"], cameras["S11"][0]["translation"])

    def test_cameras_one_subject(self):
        r = liftkit("data", "cameras", "--subject", "S9", "--json")
        self.assert_exit(r, 0)
        self.assertEqual(list(json.loads(r.stdout)), ["S9"])
        r = liftkit("data", "cameras", "--subject", "S9")
        self.assert_exit(r, 0)
        self.assertIn("S9", r.stdout)
        self.assertIn("60457274", r.stdout)
        self.assertNotIn("S11", r.stdout)

    # ---- bench data ----

    def test_bench_data(self):
        r = liftkit("bench", "data", "--batches", "3")
        self.assert_exit(r, 0)
        self.assertIn("samples/s", r.stdout)

    def test_bench_data_from_file(self):
        r = liftkit("bench", "data", "--data", self.synth, "--batches", "2", "--batch-size", "64")
        self.assert_exit(r, 0)
        self.assertIn(self.synth, r.stdout)
        self.assertIn("samples/s", r.stdout)


if __name__ == "__main__":
    sys.exit(main_with_paths(CliTest, __doc__, sys.modules[__name__]))
