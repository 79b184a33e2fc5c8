"""Runs one unittest TestCase class and prints the closing line CI reads: 'N passed, N failed'.

Shared by the Python end-to-end tests (tests/cli, tests/data)."""
import os
import sys
import tempfile
import unittest


def run_suite(case_class):
    """Returns the process exit code: 1 when anything failed or nothing ran, else 0."""
    suite = unittest.defaultTestLoader.loadTestsFromTestCase(case_class)
    result = unittest.TextTestRunner(verbosity=2, stream=sys.stdout).run(suite)
    failed = len(result.failures) + len(result.errors)
    passed = max(result.testsRun - failed - len(result.skipped), 0)  # setUpClass errors run no test
    print(f"{passed} passed, {failed} failed")
    return 1 if failed or passed == 0 else 0


class ClassTempDir:
    """Mixin for unittest.TestCase (listed before it): one temporary directory for the whole
    class, cls.tmp, made by setUpClass (a subclass's setUpClass calls super().setUpClass()
    first) and removed by tearDownClass; path(name) is a path inside it."""

    @classmethod
    def setUpClass(cls):
        super().setUpClass()
        cls.tmp = tempfile.TemporaryDirectory()

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()
        super().tearDownClass()

    @classmethod
    def path(cls, name):
        return os.path.join(cls.tmp.name, name)


class ExitCodeAssertions:
    """Mixin for unittest.TestCase: assert_exit(result, code) for a subprocess.CompletedProcess,
    failing with the arguments and both output streams."""

    def assert_exit(self, result, code):
        self.assertEqual(result.returncode, code,
                         f"expected exit {code}\nargs: {result.args}\nstdout: {result.stdout}\n"
                         f"stderr: {result.stderr}")


def tiny_synth_data(liftkit, path):
    """The small data several suites share: synthetic S1 and S9, 60 frames per action, written
    to `path` by `liftkit` (the suite's runner: liftkit(*args) -> CompletedProcess)."""
    r = liftkit("data", "synth", "--out", path, "--subjects", "S1,S9", "--frames", "60")
    assert r.returncode == 0, r.stderr
    return path


def tiny_run(liftkit, data, out, config="videopose3d_27f"):
    """A 16-channel model of `config` trained for one epoch on S1 of tiny_synth_data (S9
    validates) into run directory `out`; returns the path of its last.pt."""
    r = liftkit("train", "--config", config, "--data", data, "--out", out,
                "--subjects-train", "S1", "--subjects-test", "S9", "--set", "train.epochs=1",
                "--set", "model.channels=16", "--set", "train.batch_size=512")
    assert r.returncode == 0, r.stderr
    return os.path.join(out, "last.pt")


def main_with_paths(case_class, doc, module, names=("LIFTKIT",)):
    """The `main` of a suite whose command line is the paths it tests (the liftkit binary,
    scripts): sets each module-level name in `names` to the absolute path given for it, runs
    the suite, returns the exit code. Prints `doc` (the usage) and returns 2 on a wrong count."""
    import os
    if len(sys.argv) != len(names) + 1:
        print(doc, file=sys.stderr)
        return 2
    for name, value in zip(names, sys.argv[1:]):
        setattr(module, name, os.path.abspath(value))
    return run_suite(case_class)


def reseal_zip(path):
    """Recomputes the CRC-32 of every entry of the zip at `path` in place (local headers and
    central directory), after a test edited bytes inside an entry: liftkit then sees a
    consistent archive and its own checks (tensor checksums, config fields) are the ones
    under test, not the archive check (core/zip_check.h) that any edit trips first."""
    import struct
    import zlib
    with open(path, "r+b") as f:
        data = bytearray(f.read())
        eocd = data.rfind(b"PK\x05\x06")
        assert eocd >= 0, path
        entries, cd_size, cd_offset = struct.unpack("<HII", data[eocd + 10:eocd + 20])
        p = cd_offset
        for _ in range(entries):
            assert data[p:p + 4] == b"PK\x01\x02", path
            method, = struct.unpack("<H", data[p + 10:p + 12])
            size, = struct.unpack("<I", data[p + 20:p + 24])
            name_len, extra_len, comment_len = struct.unpack("<HHH", data[p + 28:p + 34])
            local, = struct.unpack("<I", data[p + 42:p + 46])
            ln, le = struct.unpack("<HH", data[local + 26:local + 30])
            raw = bytes(data[local + 30 + ln + le:local + 30 + ln + le + size])
            crc = zlib.crc32(raw if method == 0 else zlib.decompress(raw, -15))
            data[p + 16:p + 20] = struct.pack("<I", crc)
            data[local + 14:local + 18] = struct.pack("<I", crc)
            p += 46 + name_len + extra_len + comment_len
        f.seek(0)
        f.write(bytes(data))


def run_side_by_side(run, cases, workers=3):
    """{name: args} -> {name: run(*args)}, up to `workers` at a time (each liftkit process
    spends about a second loading LibTorch, so independent runs overlap well)."""
    import concurrent.futures
    with concurrent.futures.ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {name: pool.submit(run, *args) for name, args in cases.items()}
        return {name: f.result() for name, f in futures.items()}
