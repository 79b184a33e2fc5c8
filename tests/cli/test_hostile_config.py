#!/usr/bin/python3
"""Hostile configs, arguments and checkpoints (issue 9: D1, D3, D17, D18, D22) against the
real liftkit binary: each is refused with a message that names what is wrong, never a crash,
a wrapped number or a silently wrong result.

Usage: test_hostile_config.py LIFTKIT
Ends with "N passed, N failed".
"""

import os
import struct
import subprocess
import sys
import unittest
import zipfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths, reseal_zip  # noqa: E402

LIFTKIT = None
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SMOKE = os.path.join(ROOT, "configs", "smoke.toml")
# A one-epoch smoke run on 40 frames per action: about 4 s on 2 cores.
TINY = ["--set", "train.epochs=1", "--set", "synth.frames=40"]


def liftkit(*args, cwd=None):
    args = [a if isinstance(a, bytes) else str(a) for a in args]
    return subprocess.run([LIFTKIT, *args], capture_output=True, timeout=300, cwd=cwd)


def text(result):
    return (result.stdout + result.stderr).decode("utf-8", "replace")


def largest_record_data(path):
    """(offset, size) of the data of the largest record in a zip (LibTorch stores them)."""
    with zipfile.ZipFile(path) as z:
        info = max(z.infolist(), key=lambda i: i.file_size)
    assert info.compress_type == zipfile.ZIP_STORED, info
    with open(path, "rb") as f:
        f.seek(info.header_offset)
        header = f.read(30)
    name_len, extra_len = struct.unpack("<HH", header[26:30])
    return info.header_offset + 30 + name_len + extra_len, info.file_size


def flip_byte(path, at, mask=0x40):
    with open(path, "r+b") as f:
        f.seek(at)
        b = f.read(1)[0]
        f.seek(at)
        f.write(bytes([b ^ mask]))


class HostileConfigTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        cls.data = os.path.join(cls.tmp.name, "s9.h5")
        cls.synth = liftkit("data", "synth", "--out", cls.data, "--subjects", "S9", "--frames", "60")
        cls.run_dir = os.path.join(cls.tmp.name, "run")
        cls.train = liftkit("train", "--config", SMOKE, "--out", cls.run_dir, *TINY)

    def copy_run(self, name):
        """A copy of the trained run directory (tests damage their own copy)."""
        dst = self.path(name)
        os.makedirs(dst)
        for f in os.listdir(self.run_dir):
            with open(os.path.join(self.run_dir, f), "rb") as src, open(os.path.join(dst, f), "wb") as out:
                out.write(src.read())
        return dst

    # ---- D1: deep nesting ----

    def test_deeply_nested_array_is_refused_not_a_crash(self):
        deep = "[" * 30000 + "3" + "]" * 30000
        with open(SMOKE) as f:
            smoke = f.read()
        config = self.path("deep.toml")
        with open(config, "w") as f:
            f.write(smoke.replace("channels = 128", "channels = 128\nfilter_widths = " + deep))
        line = smoke[:smoke.index("channels = 128")].count("\n") + 2
        r = liftkit("train", "--config", config, "--out", self.path("deep_run"))
        self.assertIn(r.returncode, (1, 2), text(r)[-300:])
        self.assertIn(f"deep.toml:{line}: arrays and inline tables nested more than 64 levels deep",
                      text(r))
        r = liftkit("train", "--config", SMOKE, "--out", self.path("deep_set"),
                    "--set", "model.filter_widths=" + deep)
        self.assert_exit(r, 2)
        self.assertIn("--set model.filter_widths=[[[", text(r))
        self.assertIn("(60021 characters): arrays and inline tables nested more than 64 levels deep",
                      text(r))
        self.assertLess(len(r.stderr), 400, "the message must not echo 60,000 brackets")
        self.assertFalse(os.path.exists(self.path("deep_set")))

    # ---- D17: invalid values ----

    def test_invalid_utf8_in_a_config_is_refused_at_its_line(self):
        config = self.path("latin1.toml")
        with open(SMOKE, "rb") as f:
            smoke = f.read()
        with open(config, "wb") as f:
            f.write(smoke.replace(b'description = "', b'description = "caf\xe9 ', 1))
        r = liftkit("train", "--config", config, "--out", self.path("latin1_run"))
        self.assertIn(r.returncode, (1, 2), text(r))
        self.assertIn("latin1.toml:6: invalid UTF-8 (byte 0xE9", text(r))
        self.assertFalse(os.path.exists(self.path("latin1_run")))
        r = liftkit("train", "--config", SMOKE, "--out", self.path("latin1_set"),
                    "--set", b'description="\xff"')
        self.assert_exit(r, 2)
        self.assertIn("invalid UTF-8 (byte 0xFF", text(r))

    def test_negative_seed_is_refused(self):
        out = self.path("negative_seed.h5")
        r = liftkit("data", "synth", "--out", out, "--seed", "-1")
        self.assert_exit(r, 2)
        self.assertIn("--seed", text(r))
        self.assertIn("must be >= 0", text(r))
        self.assertFalse(os.path.exists(out))
        self.assert_exit(liftkit("data", "synth", "--out", out, "--seed", "x1"), 2)

    # ---- D22: argument messages ----

    def test_unknown_subcommand_names_the_word_and_the_choices(self):
        for args, word, where, choice in [(["trian"], "trian", "liftkit", "train"),
                                          (["--threads", "2", "trian"], "trian", "liftkit", "train"),
                                          (["data", "sinth", "--out", "x.h5"], "sinth", "liftkit data",
                                           "synth"),
                                          (["bench", "trian"], "trian", "liftkit bench", "train")]:
            with self.subTest(args=args):
                r = liftkit(*args)
                self.assert_exit(r, 2)
                self.assertIn(f"unknown command '{word}' for {where}; valid commands: ", text(r))
                self.assertIn(choice, text(r))
                self.assertNotIn("A subcommand is required", text(r))

    def test_range_messages_have_readable_bounds(self):
        for args, expected in [(["--fps", "-1"], "must be a finite number > 0, got -1"),
                               (["--fps", "nan"], "must be a finite number > 0, got nan"),
                               (["--noise-px", "-1"], "must be a finite number >= 0, got -1"),
                               (["--frames", "0"], "must be >= 1, got 0")]:
            with self.subTest(args=args):
                r = liftkit("data", "synth", "--out", self.path("bounds.h5"), *args)
                self.assert_exit(r, 2)
                self.assertIn(expected, text(r))
                self.assertNotIn("1797", text(r))
                self.assertNotIn("9223372036854775807", text(r))

    # ---- D3 / D18: damaged checkpoints ----

    def test_flipped_byte_in_a_tensor_is_damage_for_eval_and_resume(self):
        self.assert_exit(self.train, 0)
        run = self.copy_run("flipped")
        for name in ("best.pt", "last.pt"):
            at, size = largest_record_data(os.path.join(run, name))
            flip_byte(os.path.join(run, name), at + size // 2)
            reseal_zip(os.path.join(run, name))  # past the archive's CRCs: the tensor checksums catch it
        r = liftkit("eval", "--checkpoint", os.path.join(run, "best.pt"), "--data", self.data,
                    "--subjects", "S9")
        self.assert_exit(r, 1)
        self.assertIn("do not match the checksum written with them: the file is damaged", text(r))
        self.assertNotIn("MPJPE", r.stdout.decode())
        r = liftkit("train", "--resume", run)
        self.assert_exit(r, 1)
        self.assertIn(os.path.join(run, "last.pt") + ": the model weights", text(r))
        self.assertIn("the file is damaged", text(r))
        # The intact original still evaluates.
        self.assert_exit(liftkit("eval", "--checkpoint", os.path.join(self.run_dir, "best.pt"),
                                 "--data", self.data, "--subjects", "S9", "--no-tta"), 0)

    def test_damaged_model_config_is_a_data_error_naming_the_checkpoint(self):
        self.assert_exit(self.train, 0)
        run = self.copy_run("bad_family")
        last = os.path.join(run, "last.pt")
        with open(last, "rb") as f:
            data = f.read()
        with open(last, "wb") as f:
            f.write(data.replace(b"videopose3d", b"videopose3x", 1))
        reseal_zip(last)  # a consistent archive: the config reader is under test
        r = liftkit("train", "--resume", run)
        self.assert_exit(r, 1)
        self.assertIn(last + ": 'model/config/family': unknown model family 'videopose3x'", text(r))
        r = liftkit("eval", "--checkpoint", last, "--data", self.data, "--subjects", "S9")
        self.assert_exit(r, 1)
        self.assertIn("unknown model family 'videopose3x'", text(r))


if __name__ == "__main__":
    sys.exit(main_with_paths(HostileConfigTest, __doc__, sys.modules[__name__]))
