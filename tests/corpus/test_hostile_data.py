#!/usr/bin/python3
"""Hostile data against the real liftkit binary (issue 9): full disks, huge claimed shapes,
bad camera quaternions, FIFOs, unavailable HDF5 filters, odd names, outputs that name an
input. Each case expects a clear message naming the file, exit 1 or 2, and no crash.

Usage: test_hostile_data.py LIFTKIT
Fixtures are built by the test: one `liftkit data synth` file, edited with h5py.
A full disk is simulated with RLIMIT_FSIZE (writes fail with EFBIG), which needs no root.
Ends with "N passed, N failed".
"""

import glob
import json
import os
import resource
import shutil
import signal
import stat
import subprocess
import sys
import unicodedata
import unittest

import h5py
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths  # noqa: E402


LIFTKIT = None


def display_width(text):
    """Terminal columns: 2 for East Asian wide/fullwidth characters (kanji and kana alike), 1 else."""
    return sum(2 if unicodedata.east_asian_width(ch) in ("W", "F") else 1 for ch in text)


CAMERA = "54138969"  # the first Human3.6M camera, in every synthetic subject


def liftkit(*args, file_limit_bytes=None, timeout=120):
    def limit():  # in the child, before exec: a small file-size limit, and EFBIG, not SIGXFSZ
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (file_limit_bytes, file_limit_bytes))
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True,
                          errors="replace", timeout=timeout,
                          preexec_fn=limit if file_limit_bytes is not None else None)


class HostileDataTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        cls.data = cls.path("synth.h5")
        r = liftkit("data", "synth", "--out", cls.data, "--subjects", "S1,S9", "--frames", "40",
                    "--seed", "3")
        if r.returncode != 0:
            raise RuntimeError(f"data synth failed: {r.stderr}")
        # A tiny model for the eval cases: one epoch, 8 channels (a few seconds).
        cls.run_dir = cls.path("run")
        r = liftkit("--threads", "1", "train", "--config", "smoke", "--data", cls.data,
                    "--out", cls.run_dir, "--set", "train.epochs=1", "--set", "model.channels=8",
                    "--set", 'data.subjects_train=["S1"]', "--set", 'data.subjects_test=["S9"]',
                    timeout=300)
        if r.returncode != 0:
            raise RuntimeError(f"train failed: {r.stdout}\n{r.stderr}")
        cls.checkpoint = os.path.join(cls.run_dir, "best.pt")

    def edited(self, name, edit):
        """A copy of the synthetic file with `edit(h5py.File)` applied."""
        p = self.path(name)
        shutil.copyfile(self.data, p)
        with h5py.File(p, "r+") as f:
            edit(f)
        return p

    def assert_refused(self, r, code, *mentions):
        self.assert_exit(r, code)  # a crash would be a negative return code
        self.assertIn("error: ", r.stderr)
        for m in mentions:
            self.assertIn(m, r.stderr)
        self.assertNotIn("bad_alloc", r.stderr)
        self.assertNotIn("internal check failed", r.stderr)

    def assert_nothing_left(self, out):
        self.assertFalse(os.path.exists(out), f"{out} must not exist")
        self.assertEqual(glob.glob(out + ".tmp-*"), [], "temp files left behind")

    # ---- D2: a full disk while writing HDF5 ----

    def test_full_disk_in_data_synth_is_an_error_not_a_crash(self):
        out = self.path("full_synth.h5")
        r = liftkit("data", "synth", "--out", out, "--subjects", "S1", "--frames", "200",
                    file_limit_bytes=64 * 1024)
        self.assert_refused(r, 1, out, "File too large")
        self.assert_nothing_left(out)

    def test_full_disk_in_eval_save_predictions_is_an_error_not_a_crash(self):
        out, js = self.path("full_pred.h5"), self.path("full_pred.json")
        r = liftkit("--threads", "1", "eval", "--checkpoint", self.checkpoint, "--data",
                    self.data, "--subjects", "S9", "--save-predictions", out, "--json", js,
                    file_limit_bytes=64 * 1024)
        self.assert_refused(r, 1, out, "File too large", f"could not write {out}")
        self.assertIn("MPJPE", r.stdout)  # the table was printed before the write failed
        self.assert_nothing_left(out)
        # Issue 17: what can be written still is (the JSON is a few kB).
        with open(js) as f:
            self.assertIn("average", json.load(f))

    # ---- D9: huge claimed shapes, huge --frames ----

    def test_huge_claimed_shape_is_refused_with_the_limit(self):
        def huge(f):
            g = f["subjects/S1/actions/Walking 1"]
            del g["keypoints_2d"]
            g.create_dataset("keypoints_2d", shape=(4, 10**9, 17, 2), dtype="f4")
        p = self.edited("huge.h5", huge)
        for args in (["data", "inspect", p],
                     ["--threads", "1", "eval", "--checkpoint", self.checkpoint, "--data", p,
                      "--subjects", "S9"]):
            with self.subTest(args=args[:2]):
                self.assert_refused(liftkit(*args), 1, p, "keypoints_2d",
                                    "[4, 1000000000, 17, 2]", "the limit is 2147483648")

    def test_claimed_shape_larger_than_the_file_is_refused(self):
        def unwritten(f):
            g = f["subjects/S1/actions/Walking 1"]
            del g["positions_3d"]
            g.create_dataset("positions_3d", shape=(10**7, 17, 3), dtype="f4")  # never written
        p = self.edited("unwritten.h5", unwritten)
        self.assert_refused(liftkit("data", "inspect", p), 1, p, "positions_3d",
                            "510000000 values", "but the file stores 0 bytes")

    def test_huge_synth_frames_are_refused_up_front(self):
        out = self.path("never.h5")
        r = liftkit("data", "synth", "--out", out, "--frames", "99999999999")
        self.assert_refused(r, 2, "99999999999", "at most", "GiB")
        self.assert_nothing_left(out)

    # ---- D10: camera quaternions ----

    def test_zero_quaternion_names_the_file_and_camera(self):
        def zero(f):
            f[f"subjects/S9/cameras/{CAMERA}"].attrs["orientation"] = np.zeros(4, "f4")
        p = self.edited("zero_quat.h5", zero)
        for args in (["data", "inspect", p],
                     ["--threads", "1", "eval", "--checkpoint", self.checkpoint, "--data", p,
                      "--subjects", "S9"]):
            with self.subTest(args=args[:2]):
                self.assert_refused(liftkit(*args), 1, p, f"/subjects/S9/cameras/{CAMERA}",
                                    "orientation", "unit quaternion")

    def test_scaled_quaternion_is_refused(self):
        def scaled(f):
            a = f[f"subjects/S1/cameras/{CAMERA}"].attrs
            a["orientation"] = np.asarray(a["orientation"]) * 2
        p = self.edited("scaled_quat.h5", scaled)
        self.assert_refused(liftkit("data", "inspect", p), 1, p, "with norm 2")

    # ---- D19: a FIFO with no writer ----

    def test_fifo_is_refused_without_hanging(self):
        fifo = self.path("pipe.h5")
        os.mkfifo(fifo)
        # data inspect's reader refuses it (exit 1); eval's --data is checked with every
        # command's paths before any work (a usage error, exit 2).
        for args, code, words in ((["data", "inspect", fifo], 1, ["not a regular file"]),
                                  (["--threads", "1", "eval", "--checkpoint", self.checkpoint, "--data", fifo], 2,
                                   ["--data", "expected a regular file"])):
            with self.subTest(args=args[:2]):
                self.assert_refused(liftkit(*args, timeout=60), code, fifo, "FIFO", *words)
        self.assertTrue(stat.S_ISFIFO(os.stat(fifo).st_mode))

    # ---- D20: a filter this HDF5 lacks ----

    def test_lzf_dataset_names_the_filter(self):
        def lzf(f):
            g = f["subjects/S1/actions/Walking 1"]
            kp = g["keypoints_2d"][...]
            del g["keypoints_2d"]
            g.create_dataset("keypoints_2d", data=kp, compression="lzf")
        p = self.edited("lzf.h5", lzf)
        r = liftkit("data", "inspect", p)
        self.assert_refused(r, 1, p, "/subjects/S1/actions/Walking 1/keypoints_2d",
                            "filter LZF (id 32000)", "gzip or no compression")
        self.assertNotIn("plugins", r.stderr)

    def test_gzip_dataset_still_reads(self):
        def gzip(f):
            g = f["subjects/S1/actions/Walking 1"]
            kp = g["keypoints_2d"][...]
            del g["keypoints_2d"]
            g.create_dataset("keypoints_2d", data=kp, compression="gzip", shuffle=True)
        p = self.edited("gzip.h5", gzip)
        self.assert_exit(liftkit("data", "inspect", p), 0)

    # ---- D12: odd names ----

    def test_odd_action_names_are_refused_naming_the_path(self):
        cases = {
            "tab": (b"Walk\ting 1", "contains a tab", "Walk\\ting 1"),
            "newline": (b"Walking\n1", "contains a newline", "Walking\\n1"),
            "invalid_utf8": (b"Walk\xff 1", "is not valid UTF-8", "Walk\\xff 1"),
            "leading_space": (b" Walking 1", "starts with a space", "' Walking 1'"),
        }
        for name, (new, problem, shown) in cases.items():
            with self.subTest(name=name):
                def rename(f, new=new):
                    f["subjects/S1/actions"].move("Walking 1", new)
                p = self.edited(f"name_{name}.h5", rename)
                r = liftkit("data", "inspect", p)
                self.assert_refused(r, 1, p, "/subjects/S1/actions", "action name", problem,
                                    shown)
                self.assertEqual(len(r.stderr.strip().splitlines()), 1, r.stderr)

    def test_multibyte_names_align_in_tables(self):
        def rename(f):
            for s in ("S1", "S9"):
                f[f"subjects/{s}/actions"].move("Walking 1", "Größe 1")
                f[f"subjects/{s}/actions"].move("Eating 1", "歩く 1")
        p = self.edited("multibyte.h5", rename)
        r = liftkit("data", "inspect", p)
        self.assert_exit(r, 0)
        rows = [line for line in r.stdout.splitlines()
                if line.startswith("  ") and line.split()[0] in ("Größe", "歩く", "Walking")]
        self.assertEqual(len(rows), 3, r.stdout)
        widths = {display_width(row) for row in rows}
        self.assertEqual(len(widths), 1, "\n".join(rows))

        js = self.path("multibyte.json")
        r = liftkit("--threads", "1", "eval", "--checkpoint", self.checkpoint, "--data", p,
                    "--subjects", "S9", "--json", js)
        self.assert_exit(r, 0)
        with open(js, "rb") as f:
            report = json.loads(f.read().decode("utf-8"))  # strict: valid UTF-8
        self.assertIn("Größe", report["actions"])
        self.assertIn("歩く", report["actions"])
        lines = [line for line in r.stdout.splitlines() if line.startswith(("MPJPE", "   "))]
        header = next(line for line in r.stdout.splitlines() if "Avg" in line)
        mpjpe = next(line for line in r.stdout.splitlines() if line.startswith("MPJPE"))
        self.assertEqual(display_width(header), display_width(mpjpe), f"{header}\n{mpjpe}\n{lines}")

    # ---- D16: an output that is an input ----

    def test_output_equal_to_an_input_is_refused_before_any_work(self):
        keep = self.path("keep.h5")
        shutil.copyfile(self.data, keep)
        ckpt = self.path("keep.pt")
        shutil.copyfile(self.checkpoint, ckpt)
        link = self.path("keep_link.h5")
        os.symlink(keep, link)
        before = {p: open(p, "rb").read() for p in (keep, ckpt)}
        cases = [
            (["--save-predictions", keep], "--save-predictions", "--data"),
            (["--json", ckpt], "--json", "--checkpoint"),
            (["--json", keep], "--json", "--data"),
            (["--json", self.path("x.out"), "--save-predictions", self.path("x.out")],
             "--save-predictions", "--json"),
        ]
        for extra, out_flag, in_flag in cases:
            with self.subTest(extra=extra):
                r = liftkit("--threads", "1", "eval", "--checkpoint", ckpt, "--data", keep,
                            "--subjects", "S9", *extra)
                self.assert_refused(r, 2, out_flag, in_flag)
                self.assertEqual(r.stdout, "", "refused before evaluating")
        for p, content in before.items():
            self.assertEqual(open(p, "rb").read(), content, f"{p} was changed")
        self.assert_nothing_left(self.path("x.out"))
        # An output that is a symbolic link to an input: the atomic write replaces the link,
        # and the input is untouched (issue 17).
        r = liftkit("--threads", "1", "eval", "--checkpoint", ckpt, "--data", keep, "--subjects", "S9",
                    "--save-predictions", link)
        self.assert_exit(r, 0)
        self.assertFalse(os.path.islink(link))
        for p, content in before.items():
            self.assertEqual(open(p, "rb").read(), content, f"{p} was changed")


if __name__ == "__main__":
    sys.exit(main_with_paths(HostileDataTest, __doc__, sys.modules[__name__]))
