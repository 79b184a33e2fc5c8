#!/usr/bin/python3
"""End-to-end tests of bf16 (train.precision = "bf16", `eval --precision`, `bench train` and
`bench eval` side by side with fp32).

Usage: test_precision.py LIFTKIT
One tiny model is trained once in fp32 (setUpClass) and evaluated in fp32 and bf16; the
benchmarks run a few steps/frames each. About half a minute on 2 cores.
Ends with "N passed, N failed".
"""

import json
import os
import re
import subprocess
import sys
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths, run_side_by_side  # noqa: E402

LIFTKIT = None


def liftkit(*args):
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True, timeout=300)


class PrecisionTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        t = cls.path
        cls.data = t("synth.h5")
        cls.r = {}
        cls.r["synth"] = liftkit("data", "synth", "--out", cls.data, "--subjects", "S1,S9",
                                 "--frames", 80, "--seed", "5")
        split = ["--set", 'data.subjects_train=["S1"]', "--set", 'data.subjects_test=["S9"]']
        # 64 channels: enough arithmetic for bf16 rounding to show in the predictions.
        tiny = ["--set", "model.channels=64", "--set", "train.batch_size=256", *split]
        cls.r["train"] = liftkit("--threads", "2", "train", "--config", "smoke", "--data", cls.data,
                                 "--out", t("run"), "--set", "train.epochs=2", *tiny)
        best = t("run/best.pt")

        def evaluate(name, *extra):
            return ["--threads", "1", "eval", "--checkpoint", best, "--data", cls.data,
                    "--subjects", "S9", "--json", t(name + ".json"), *extra]

        cls.r.update(run_side_by_side(liftkit, {
            "eval_fp32": evaluate("fp32"),
            "eval_bf16": evaluate("bf16", "--precision", "bf16"),
            "eval_bad": evaluate("never", "--precision", "fp16"),
            "bench_train": ["--threads", "1", "bench", "train", "--config", "smoke", "--data", cls.data,
                            "--batches", "4", "--warmup", "1", "--set", 'train.precision="bf16"', *tiny],
            "bench_profile": ["--threads", "1", "bench", "train", "--config", "smoke", "--data", cls.data,
                              "--batches", "3", "--warmup", "1", "--set", "train.precision=bf16",
                              "--profile", t("trace.json"), *tiny],
            "bench_profile_bad": ["--threads", "1", "bench", "train", "--config", "smoke", "--data", cls.data,
                                  "--batches", "1", "--warmup", "0", "--profile", t("no/such/dir/trace.json"),
                                  *tiny],
            "bench_eval": ["--threads", "1", "bench", "eval", "--config", "smoke", "--frames", "2000",
                           "--long-frames", "0", "--repeats", "2", "--precision", "bf16"],
            "bench_eval_device": ["bench", "eval", "--config", "smoke", "--device", "tpu"],
            "train_bad": ["train", "--config", "smoke", "--data", cls.data, "--out", t("never"),
                          "--set", 'train.precision="fp16"'],
        }, workers=2))

    def load(self, name):
        with open(self.path(name + ".json")) as f:
            return json.load(f)

    def test_bf16_on_a_cpu_without_fast_bf16_warns(self):
        # Read from /proc/cpuinfo here, independently of liftkit's __builtin_cpu_supports.
        with open("/proc/cpuinfo") as f:
            flags = set(next(line for line in f if line.startswith("flags")).split(":")[1].split())
        fast = "avx512_bf16" in flags or {"avx512bw", "avx512vl", "avx512dq"} <= flags
        warning = "warning: bf16 on this CPU runs oneDNN's reference kernels"
        for name in ("eval_bf16", "bench_train", "bench_eval"):
            self.assert_exit(self.r[name], 0)
            output = self.r[name].stdout + self.r[name].stderr
            self.assertEqual(warning in output, not fast, (name, sorted(f for f in flags if f.startswith("avx"))))
        for name in ("eval_fp32", "train"):
            self.assertNotIn(warning, self.r[name].stdout + self.r[name].stderr, name)

    def test_bf16_eval_within_half_a_millimetre_of_fp32(self):
        self.assert_exit(self.r["synth"], 0)
        self.assert_exit(self.r["train"], 0)
        self.assert_exit(self.r["eval_fp32"], 0)
        self.assert_exit(self.r["eval_bf16"], 0)
        fp32, bf16 = self.load("fp32")["average"]["mpjpe"], self.load("bf16")["average"]["mpjpe"]
        self.assertLess(abs(bf16 - fp32), 0.5, f"fp32 {fp32} mm, bf16 {bf16} mm")
        # bf16 really ran: rounding moves the figure a little (a run that silently stayed
        # in fp32 would print the same number to the last digit).
        self.assertNotEqual(bf16, fp32)
        # Per action (a few hundred frames each) the spread is wider: on a CPU without
        # AVX-512 BF16 (an AMD EPYC, oneDNN's other bf16 path) Sitting moved by 1.007 mm.
        for name, group in self.load("bf16")["actions"].items():
            self.assertLess(abs(group["mpjpe"] - self.load("fp32")["actions"][name]["mpjpe"]), 1.5, name)

    def test_unknown_precision_is_a_usage_error(self):
        self.assert_exit(self.r["eval_bad"], 2)
        self.assertIn("--precision", self.r["eval_bad"].stderr)
        self.assertFalse(os.path.exists(self.path("never.json")))
        self.assert_exit(self.r["train_bad"], 2)
        self.assertIn("precision", self.r["train_bad"].stderr)
        self.assertFalse(os.path.exists(self.path("never")))

    def test_bench_train_reports_both_precisions_side_by_side(self):
        r = self.r["bench_train"]
        self.assert_exit(r, 0)
        fp32 = re.search(r"^fp32 samples/s \(median step\): (\d+)", r.stdout, re.M)
        bf16 = re.search(r"^bf16 samples/s \(median step\): (\d+)", r.stdout, re.M)
        ratio = re.search(r"^bf16 / fp32 samples/s: ([\d.]+)x", r.stdout, re.M)
        self.assertTrue(fp32 and bf16 and ratio, r.stdout)
        self.assertAlmostEqual(float(ratio.group(1)), int(bf16.group(1)) / int(fp32.group(1)), delta=0.02)
        # The minor page faults of the timed steps (getrusage), per step and in MiB: no more
        # than the process's peak memory, which they would all be if nothing were reused.
        faults = re.search(r"^page faults per timed step: (\d+) \(4 KiB pages mapped afresh: ([\d.]+) MiB\)",
                           r.stdout, re.M)
        peak = re.search(r"^peak memory \(VmHWM\): (\d+) MiB", r.stdout, re.M)
        self.assertTrue(faults and peak, r.stdout)
        self.assertAlmostEqual(float(faults.group(2)), int(faults.group(1)) * 4 / 1024, delta=0.06)
        self.assertLess(int(faults.group(1)) * 4 / 1024, int(peak.group(1)))
        # The CPU tensors' peak (counted by the allocator): some, and within VmHWM.
        tensors = re.search(r"^peak tensor memory: (\d+) MiB \(CPU tensors live at once", r.stdout, re.M)
        self.assertTrue(tensors, r.stdout)
        self.assertGreater(int(tensors.group(1)), 0)
        self.assertLess(int(tensors.group(1)), int(peak.group(1)))

    # --profile: a Chrome trace (a JSON list of complete events) with one scope per timed
    # step and precision, holding the step's GEMMs; an unwritable path is an error naming it.
    def test_bench_train_profile_is_a_trace_of_the_timed_steps(self):
        r = self.r["bench_profile"]
        self.assert_exit(r, 0)
        self.assertIn("profile of the timed steps: " + self.path("trace.json"), r.stdout)
        with open(self.path("trace.json")) as f:
            events = json.load(f)
        steps = {}
        for e in events:
            if e.get("name") in ("fp32 step", "bf16 step"):
                steps.setdefault(e["name"], []).append(e)
        self.assertEqual({k: len(v) for k, v in steps.items()}, {"fp32 step": 3, "bf16 step": 3})
        # Each step scope contains its matrix products (forward and backward): ATen's mm, or
        # on an AVX-512 CPU in fp32 oneDNN's 1x1 convolutions (models::rows_matmul).
        products = ("aten::mm", "aten::addmm", "aten::convolution", "aten::convolution_backward")
        for name, scopes in steps.items():
            for s in scopes:
                inside = [e for e in events if e.get("name") in products and e.get("tid") == s["tid"]
                          and s["ts"] <= e["ts"] <= s["ts"] + s["dur"]]
                self.assertGreaterEqual(len(inside), 5, name)
        self.assertEqual([n for n in os.listdir(self.tmp.name) if n.startswith("trace.json.")], [])
        bad = self.r["bench_profile_bad"]
        self.assert_exit(bad, 2)
        self.assertIn("--profile " + self.path("no/such/dir/trace.json"), bad.stderr)
        self.assertNotIn("samples/s", bad.stdout)  # refused before any step ran

    def test_bench_eval_reports_both_precisions_and_their_difference(self):
        r = self.r["bench_eval"]
        self.assert_exit(r, 0)
        for precision in ("fp32", "bf16"):
            self.assertRegex(r.stdout, rf"dense forward\s+{precision}\s+\d+ frames/s")
            self.assertRegex(r.stdout, rf"evaluate \(\+metrics\)\s+{precision}\s+\d+ frames/s")
        self.assertRegex(r.stdout, r"bf16 / fp32 frames/s: forward [\d.]+x, evaluate [\d.]+x")
        diff = re.search(r"bf16 against fp32 predictions: ([\d.]+) mm", r.stdout)
        self.assertTrue(diff, r.stdout)
        self.assertGreater(float(diff.group(1)), 0.0)   # bf16 ran
        self.assertLess(float(diff.group(1)), 50.0)     # and is still the same model
        self.assertIn("device cpu", r.stdout)

    def test_bench_eval_refuses_an_unknown_device(self):
        self.assert_exit(self.r["bench_eval_device"], 2)
        self.assertIn("--device tpu", self.r["bench_eval_device"].stderr)


if __name__ == "__main__":
    sys.exit(main_with_paths(PrecisionTest, __doc__, sys.modules[__name__]))
