#!/usr/bin/python3
"""Every command's paths, checked before any work (core/paths.h, issue 17): no output may be
an input or another output of the same command (by file identity: `./` spellings and hard
links count; an output that is a symbolic link to an input is replaced as a link), no
output may be a directory, device or FIFO, and no input may be anything but a regular file
(a FIFO as --checkpoint used to hang forever). Each refusal is a usage error (exit 2) naming
the option(s), and every input is byte-for-byte what it was.

Usage: test_io_guards.py LIFTKIT
Ends with "N passed, N failed".
"""

import hashlib
import os
import stat
import subprocess
import sys
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import (ClassTempDir, ExitCodeAssertions, main_with_paths, run_side_by_side,  # noqa: E402
                          tiny_run, tiny_synth_data)

LIFTKIT = None


def liftkit(*args):
    return subprocess.run([LIFTKIT, "--threads", "1", *map(str, args)], capture_output=True, text=True, timeout=120)


def digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


class IoGuards(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        cls.data = tiny_synth_data(liftkit, cls.path("synth.h5"))
        cls.checkpoint = tiny_run(liftkit, cls.data, cls.path("run"))
        cls.bvh = cls.path("walk.bvh")
        r = liftkit("bvh", "--positions", cls.data, "--subject", "S1", "--action", "Walking 1", "--out", cls.bvh)
        assert r.returncode == 0, r.stderr
        cls.json = cls.path("keypoints.json")  # checked before it is read: any file will do
        with open(cls.json, "w") as f:
            f.write("[]")
        cls.inputs = [cls.data, cls.checkpoint, cls.bvh, cls.json]

    def device_node(self):
        """A character device (a copy of /dev/null's numbers) in the test's directory, or None
        where this user may not make one."""
        device = self.path("null.dev")
        try:
            if not os.path.exists(device):
                os.mknod(device, stat.S_IFCHR | 0o600, os.makedev(1, 3))
        except PermissionError:
            return None
        return device

    def assert_refused(self, result, *words):
        self.assert_exit(result, 2)
        for word in words:
            self.assertIn(word, result.stderr)

    def test_an_output_that_is_an_input_is_refused_by_every_writer(self):
        before = {p: digest(p) for p in self.inputs}
        ck, data, bvh, js = self.checkpoint, self.data, self.bvh, self.json
        dotted = os.path.join(os.path.dirname(ck), ".", os.path.basename(ck))
        hard = self.path("hard.pt")
        if not os.path.exists(hard):
            os.link(ck, hard)
        same = "is the same file as"
        a_bvh = self.path("a.bvh")
        cases = {
            "export onnx": (["export", "onnx", "--checkpoint", ck, "--out", ck], "--out", same + " --checkpoint"),
            "export onnx ./": (["export", "onnx", "--checkpoint", ck, "--out", dotted], same + " --checkpoint"),
            "export onnx hard link": (["export", "onnx", "--checkpoint", hard, "--out", ck],
                                      same + " --checkpoint"),
            "export triton": (["export", "triton", "--checkpoint", ck, "--repo", ck, "--name", "m"], "--repo",
                              "expected a directory"),
            "import videopose3d": (["import", "videopose3d", "--checkpoint", ck, "--out", ck],
                                   same + " --checkpoint"),
            "bvh": (["bvh", "--positions", data, "--out", data], same + " --positions"),
            "infer --out": (["infer", "--checkpoint", ck, "--keypoints", js, "--out", js], same + " --keypoints"),
            "infer --save-3d": (["infer", "--checkpoint", ck, "--keypoints", data, "--out", a_bvh,
                                 "--save-3d", data], "--save-3d", same + " --keypoints"),
            "infer --view": (["infer", "--checkpoint", ck, "--keypoints", js, "--out", a_bvh, "--view", ck],
                             "--view", same + " --checkpoint"),
            "infer --out = --view": (["infer", "--checkpoint", ck, "--keypoints", js, "--out", bvh, "--view", bvh],
                                     "--view", "--out", "name the same path"),
            "view": (["view", bvh, "--out", bvh], same + " bvh"),
            "eval --json": (["eval", "--checkpoint", ck, "--data", data, "--json", data], same + " --data"),
            "experiment run": (["experiment", "run", self.path("plan.toml"), "--out", data], "--out",
                               "expected a directory"),
        }
        with open(self.path("plan.toml"), "w") as f:
            f.write('name = "p"\n')
        device = self.device_node()  # never /dev/null: a writer without the guard replaces it
        if device:
            cases["data synth"] = (["data", "synth", "--out", device], "is a character device")
        results = run_side_by_side(liftkit, {name: tuple(args) for name, (args, *_) in cases.items()})
        for name, (_, *words) in cases.items():
            with self.subTest(command=name):
                self.assert_refused(results[name], *words)
        self.assertEqual({p: digest(p) for p in self.inputs}, before)
        self.assertFalse(os.path.exists(self.path("a.bvh")))

    def test_outputs_that_are_no_regular_file_are_refused(self):
        fifo, directory = self.path("out.fifo"), self.path("out.dir")
        if not os.path.exists(fifo):
            os.mkfifo(fifo)
        os.makedirs(directory, exist_ok=True)
        for out, kind in ((fifo, "named pipe (FIFO)"), (directory, "a directory")):
            with self.subTest(out=out):
                self.assert_refused(liftkit("export", "onnx", "--checkpoint", self.checkpoint, "--out", out),
                                    "--out", kind)
                self.assert_refused(liftkit("view", self.bvh, "--out", out), kind)
        self.assertTrue(stat.S_ISFIFO(os.stat(fifo).st_mode))
        # A device node (where this user may make one): left a device, not replaced by a file.
        device = self.device_node()
        if not device:
            return
        self.assert_refused(liftkit("bvh", "--positions", self.data, "--subject", "S1", "--action", "Walking 1",
                                    "--out", device), "character device")
        self.assertTrue(stat.S_ISCHR(os.stat(device).st_mode))

    def test_a_fifo_as_an_input_is_refused_at_once(self):
        fifo = self.path("in.fifo")
        if not os.path.exists(fifo):
            os.mkfifo(fifo)
        # Before the guard this blocked in open() until the 120 s timeout.
        self.assert_refused(liftkit("export", "onnx", "--checkpoint", fifo, "--out", self.path("x.onnx")),
                            "--checkpoint", "named pipe (FIFO)")
        self.assert_refused(liftkit("view", fifo, "--out", self.path("x.html")), "named pipe (FIFO)")
        self.assert_refused(liftkit("eval", "--checkpoint", self.checkpoint, "--data", fifo), "--data")

    def test_an_output_link_to_an_input_is_replaced_as_a_link(self):
        link = self.path("model.onnx")
        if os.path.lexists(link):
            os.remove(link)
        os.symlink(self.checkpoint, link)
        before = digest(self.checkpoint)
        r = liftkit("export", "onnx", "--checkpoint", self.checkpoint, "--out", link)
        self.assert_exit(r, 0)
        self.assertFalse(os.path.islink(link))
        self.assertEqual(digest(self.checkpoint), before)
        with open(link, "rb") as f:
            self.assertNotEqual(f.read(16), open(self.checkpoint, "rb").read(16))


if __name__ == "__main__":
    sys.exit(main_with_paths(IoGuards, __doc__, sys.modules[__name__]))
