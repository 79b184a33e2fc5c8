#!/usr/bin/python3
"""train/videopose3d_checkpoint.py and `liftkit import videopose3d`, on checkpoints in
VideoPose3D's run.py layout written here by an independent model (vp3d_reference.py).

Usage: test_videopose3d_checkpoint.py SCRIPT [LIFTKIT]
Part A (SCRIPT): legacy and zip files, DataParallel prefixes and 27- and 243-frame models
convert with every attribute and tensor checked; each broken layout fails naming the file,
with no output left behind. Most cases call the script's main() in this process (a torch
import costs ~2.5 s); a few run it as a program to check the exit codes and stderr for real.
Part B (LIFTKIT, skipped without it): the imported checkpoint through `liftkit eval` equals the
reference model on the same synthetic data, non-causal and causal, within 1e-4 m; so does its
`liftkit export onnx` graph, with and without --tta, on ONNX Runtime (node + npm's
onnxruntime-node, export/ort/run_onnx.js) for three lengths and two batch sizes; 16 joints
and foreign files are refused. Ends with "N passed, N failed".
"""

import collections
import concurrent.futures
import contextlib
import importlib.util
import io
import json
import os
import pickle
import re
import shutil
import subprocess
import sys
import tempfile
import unittest

import h5py
import numpy as np
import onnx
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)
from suite_runner import ExitCodeAssertions, run_suite  # noqa: E402
import vp3d_reference as ref  # noqa: E402

SCRIPT, LIFTKIT = None, None
converter = None  # SCRIPT imported as a module

C = 32  # channels of the small models: fast, and enough to show layout errors
FRAMES = 60  # per action and camera of Part B's synthetic data
ACTIONS = ["Directions", "Walking"]  # Part B's evaluated action prefixes: 4 actions x 4 cameras
TOLERANCE_M = 1e-4
ORT_RUNNER = os.path.join(HERE, "..", "..", "export", "ort", "run_onnx.js")
# Human3.6M's 17 joints: left/right partners, swapped with x negated by the --tta mirror.
JOINTS_LEFT = [4, 5, 6, 11, 12, 13]
JOINTS_RIGHT = [1, 2, 3, 14, 15, 16]
ORT_EXTRA_FRAMES = (0, 7, 40)  # ONNX Runtime's lengths: T = R + each
ORT_BATCHES = (1, 3)


def python(*args):
    return subprocess.run(["/usr/bin/python3", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def liftkit(*args):
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True, timeout=300)


def in_process(src, out):
    """SCRIPT's main([src, out]) here -> (exit code, stdout, stderr)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = converter.main([str(src), str(out)])
    return code, stdout.getvalue(), stderr.getvalue()


def text(value):
    return value.decode() if isinstance(value, bytes) else str(value)


def mirror(poses):
    """Poses [..., 17, D] reflected in the camera's y-z plane: x negated, left/right swapped."""
    m = poses.copy()
    m[..., 0] *= -1
    m[..., JOINTS_LEFT + JOINTS_RIGHT, :] = m[..., JOINTS_RIGHT + JOINTS_LEFT, :]
    return m


class Trap:
    """Pickles as a call of open(marker, "w"): a loader that runs what a pickle names creates
    the marker file."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return open, (self.marker, "w")


class ConverterChecks:
    """Part A: the script alone."""

    def check_output(self, out, model, src, serialisation, epoch=17):
        """Every attribute and every tensor of OUT against the model it came from."""
        state = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
        with h5py.File(out, "r") as f:
            a = f.attrs
            self.assertEqual(text(a["format"]), "liftkit-videopose3d-weights")
            self.assertEqual(int(a["version"]), 1)
            self.assertEqual(a["filter_widths"].dtype, np.int64)
            self.assertEqual(list(a["filter_widths"]), model.filter_widths)
            self.assertEqual(int(a["channels"]), model.expand_conv.out_channels)
            self.assertEqual(int(a["joints_in"]), model.expand_conv.in_channels // 2)
            self.assertEqual(int(a["joints_out"]), model.joints_out)
            self.assertEqual(int(a["epoch"]), epoch)
            self.assertEqual(text(a["source"]), str(src))
            self.assertEqual(text(a["serialisation"]), serialisation)
            self.assertEqual(sorted(f.keys()), ["weights"])
            self.assertEqual(sorted(f["weights"].keys()), sorted(state))
            for key, tensor in state.items():
                ds = f["weights"][key]
                self.assertEqual(ds.dtype, np.float32, key)
                self.assertEqual(ds.shape, tuple(tensor.shape), key)
                np.testing.assert_array_equal(ds[()], tensor.numpy(), err_msg=key)

    def convert_ok(self, src, out):
        code, stdout, stderr = in_process(src, out)
        self.assertEqual(code, 0, stderr)
        self.assertIn(f"wrote {out}", stdout)
        return stdout

    def assert_refused(self, src, *fragments, out=None):
        """Exit 1, one 'error: FILE: ...' line naming `src` and each fragment, no OUT or temp."""
        out = out or self.path(os.path.basename(str(src)) + ".h5")
        code, stdout, stderr = in_process(src, out)
        self.assertEqual(code, 1, f"expected a refusal\nstdout: {stdout}\nstderr: {stderr}")
        self.assertTrue(stderr.startswith(f"error: {src}: "), stderr)
        self.assertEqual(stderr.count("\n"), 1, stderr)
        for fragment in fragments:
            self.assertIn(fragment, stderr)
        self.assertFalse(os.path.exists(out), "a refused conversion left its output behind")
        self.assertEqual(self.temp_files(), [])
        return stderr

    def temp_files(self):
        return [n for n in os.listdir(self.tmp.name) if ".tmp-" in n]

    def save(self, name, obj, legacy=True):
        path = self.path(name)
        torch.save(obj, path, _use_new_zipfile_serialization=not legacy)
        return path

    def save_state(self, name, state, legacy=True):
        """`state` as run.py's model_pos."""
        return self.save(name, ref.run_py_dict(collections.OrderedDict(state)), legacy)

    def mutated(self, name, change):
        """The 27-frame model's state dict, changed in place by change(state), saved."""
        state = collections.OrderedDict((k, v.clone()) for k, v in self.model_27.state_dict().items())
        change(state)
        return self.save_state(name, state)

    # ---- What converts --------------------------------------------------------------

    def test_legacy_file_converts(self):
        out = self.path("legacy_27.h5")
        stdout = self.convert_ok(self.legacy_27, out)
        self.check_output(out, self.model_27, self.legacy_27, "legacy")
        self.assertIn("filter widths 3,3,3 (R = 27)", stdout)

    def test_zip_file_converts_as_a_program(self):
        out = self.path("zip_243.h5")
        r = python(SCRIPT, self.zip_243, out)
        self.assert_exit(r, 0)
        self.assertEqual(r.stderr, "")
        self.check_output(out, self.model_243, self.zip_243, "zip")
        self.assertIn("filter widths 3,3,3,3,3 (R = 243), 64 channels, 17 -> 17 joints", r.stdout)

    def test_data_parallel_prefix_is_stripped(self):
        for name, legacy in (("dp_legacy", True), ("dp_zip", False)):
            src = self.path(name + ".bin")
            model = ref.make_run_py_checkpoint(src, (3, 3, 3), C, 17, legacy=legacy, seed=3,
                                               data_parallel_prefix=True)
            self.assertTrue(all(k.startswith("module.") for k in
                                torch.load(src, weights_only=False)["model_pos"]))
            out = self.path(name + ".h5")
            self.convert_ok(src, out)
            self.check_output(out, model, src, "legacy" if legacy else "zip")

    def test_widths_and_joints_come_from_the_shapes(self):
        # Width 1 is odd, so VideoPose3D allows it; 16 joints in, 17 out is a valid layout
        # (liftkit refuses it later, not this script).
        model = ref.ReferenceTemporalModel(16, 17, (5, 1, 3), 24)
        ref.randomise_batch_norm(model, torch.Generator().manual_seed(4))
        src = self.save_state("odd_shapes.bin", model.state_dict(), legacy=False)
        out = self.path("odd_shapes.h5")
        self.assertIn("filter widths 5,1,3 (R = 15), 24 channels, 16 -> 17 joints",
                      self.convert_ok(src, out))
        self.check_output(out, model, src, "zip")

    def test_checkpoint_of_pytorch_before_0_4_1(self):
        # No num_batches_tracked buffers, and nothing but tensors (the weights_only path).
        state = {k: v for k, v in self.model_27.state_dict().items()
                 if not k.endswith("num_batches_tracked")}
        src = self.save("old_pytorch.bin", {"epoch": 3, "model_pos": collections.OrderedDict(state)})
        out = self.path("old_pytorch.h5")
        self.convert_ok(src, out)
        self.check_output(out, self.model_27, src, "legacy", epoch=3)

    def test_epoch_is_optional(self):
        src = self.save("no_epoch.bin", {"model_pos": self.model_27.state_dict()}, legacy=False)
        out = self.path("no_epoch.h5")
        self.convert_ok(src, out)
        self.check_output(out, self.model_27, src, "zip", epoch=-1)

    def test_trajectory_model_beside_the_pose_model_is_kept(self):
        traj = ref.ReferenceTemporalModel(17, 1, (3, 3), C)
        ref.randomise_batch_norm(traj, torch.Generator().manual_seed(8))
        checkpoint = ref.run_py_dict(self.model_27.state_dict())
        checkpoint["model_traj"] = traj.state_dict()
        src = self.save("with_traj.bin", checkpoint)
        out = self.path("with_traj.h5")
        self.assertIn("with model_traj", self.convert_ok(src, out))
        state = {k: v for k, v in traj.state_dict().items() if not k.endswith("num_batches_tracked")}
        with h5py.File(out, "r") as f:
            self.assertEqual(sorted(f.keys()), ["trajectory", "weights"])
            t = f["trajectory"]
            self.assertEqual(list(t.attrs["filter_widths"]), [3, 3])
            self.assertEqual(int(t.attrs["channels"]), C)
            self.assertEqual((int(t.attrs["joints_in"]), int(t.attrs["joints_out"])), (17, 1))
            self.assertEqual(sorted(t["weights"].keys()), sorted(state))
            for key, tensor in state.items():
                np.testing.assert_array_equal(t["weights"][key][()], tensor.numpy(), key)
        # A model_traj that is not a trajectory model (17 output joints) is refused by name.
        bad = ref.run_py_dict(self.model_27.state_dict())
        bad["model_traj"] = self.model_27.state_dict()
        self.assert_refused(self.save("bad_traj.bin", bad), "model_traj maps to 17 joints")

    def test_random_state_needs_the_numpy_fallback(self):
        # What makes the fallback necessary: torch's weights_only loader refuses run.py's files.
        with self.assertRaises(pickle.UnpicklingError):
            torch.load(self.legacy_27, map_location="cpu", weights_only=True)
        for src in (self.legacy_27, self.zip_243):
            checkpoint = converter.restricted_load(src)
            self.assertIsInstance(checkpoint["random_state"], np.random.RandomState)
            np.testing.assert_array_equal(checkpoint["random_state"].get_state()[1],
                                          np.random.RandomState(1234 + 1).get_state()[1]
                                          if src == self.legacy_27 else
                                          np.random.RandomState(1234 + 2).get_state()[1])

    # ---- What is refused ------------------------------------------------------------

    def test_refuses_a_pickle_that_calls_anything_else(self):
        marker = self.path("trap_sprung")
        for legacy in (True, False):
            src = self.save(f"trap_{legacy}.bin", {"epoch": 1, "model_pos": self.model_27.state_dict(),
                                                   "extra": Trap(marker)}, legacy=legacy)
            self.assert_refused(src, "the pickle calls io.open", "refused unread")
            self.assertFalse(os.path.exists(marker), "the loader ran a callable from the pickle")

    def test_refuses_unreadable_files(self):
        with open(self.legacy_27, "rb") as f:
            legacy = f.read()
        with open(self.zip_243, "rb") as f:
            zipped = f.read()
        npz = self.path("arrays.npz")
        np.savez(npz, a=np.zeros(3))
        cases = {"empty.bin": b"", "text.bin": b"epoch 17\nmodel_pos ...\n",
                 "truncated_legacy.bin": legacy[:len(legacy) // 2],
                 "truncated_zip.bin": zipped[:len(zipped) // 2]}
        for name, content in cases.items():
            with open(self.path(name), "wb") as f:
                f.write(content)
        for src in [self.path(n) for n in cases] + [npz]:
            with self.subTest(src=src):
                self.assert_refused(src, "cannot read as a PyTorch checkpoint")

    def test_refuses_a_missing_file(self):
        self.assert_refused(self.path("nope.bin"), "no such file")

    def test_refuses_what_is_not_run_py_dict(self):
        state = self.model_27.state_dict()
        cases = [
            (self.save("list.bin", [state]), ["holds a list; expected a dict"]),
            (self.save("no_model.bin", {"epoch": 3, "lr": 0.001}),
             ["no 'model_pos'", "found keys epoch, lr"]),
            (self.save("bare.bin", state), ["no 'model_pos'", "bare state dict"]),
            (self.save("traj_only.bin", {"epoch": 3, "model_traj": state}),
             ["no 'model_pos'", "trajectory model ('model_traj')"]),
            (self.save("int_model.bin", {"model_pos": 5}), ["'model_pos' is a int; expected a state dict"]),
            (self.save("str_epoch.bin", {"epoch": "17", "model_pos": state}),
             ["'epoch' is a str; expected an integer"]),
            (self.save("float_value.bin", {"model_pos": {"expand_conv.weight": 1.5}}),
             ["model_pos['expand_conv.weight'] is a float; expected a tensor"]),
        ]
        for src, fragments in cases:
            with self.subTest(src=src):
                self.assert_refused(src, *fragments)

    def test_refuses_missing_and_unexpected_keys(self):
        cases = [
            (self.mutated("missing.bin", lambda s: s.pop("layers_bn.3.running_var")),
             ["missing layers_bn.3.running_var", "for 2 block(s)"]),
            (self.mutated("conv_bias.bin", lambda s: s.update({"layers_conv.0.bias": torch.zeros(C)})),
             ["unexpected layers_conv.0.bias"]),
            (self.mutated("stranger.bin", lambda s: s.update({"head.weight": torch.zeros(3)})),
             ["unexpected head.weight"]),
            # An unpaired temporal conv: a third block without its 1x1 conv and norms.
            (self.mutated("unpaired.bin", lambda s: s.update(
                {"layers_conv.4.weight": torch.zeros(C, C, 3)})),
             ["missing layers_bn.4.bias", "and 4 more", "for 3 block(s)"]),
            (self.mutated("no_shrink.bin", lambda s: s.pop("shrink.bias")), ["missing shrink.bias"]),
        ]
        for src, fragments in cases:
            with self.subTest(src=src):
                self.assert_refused(src, *fragments)

    def test_refuses_a_key_with_and_without_prefix(self):
        src = self.mutated("twice.bin", lambda s: s.update({"module.shrink.bias": s["shrink.bias"]}))
        self.assert_refused(src, "'shrink.bias' twice")

    def test_refuses_wrong_ranks(self):
        cases = [
            ("expand_conv.weight", lambda t: t.flatten(1), "rank 2 [32, 102]; expected rank 3"),
            ("layers_bn.0.weight", lambda t: t[:, None], "rank 2 [32, 1]; expected rank 1"),
            ("shrink.bias", lambda t: t[:, None], "rank 2 [51, 1]; expected rank 1"),
        ]
        for key, change, fragment in cases:
            with self.subTest(key=key):
                src = self.mutated(f"rank_{key}.bin", lambda s: s.update({key: change(s[key])}))
                self.assert_refused(src, f"model_pos['{key}']", fragment)

    def test_refuses_inconsistent_shapes(self):
        cases = [  # key, replacement shape, fragments
            ("layers_conv.2.weight", (C, C + 8, 3), ["expected shape [32, 32, 3]", "found [32, 40, 3]"]),
            ("layers_conv.0.weight", (C - 8, C, 3), ["block 0's temporal conv", "found [24, 32, 3]"]),
            ("layers_bn.3.running_mean", (C - 1,), ["expected shape [32] (batch norm", "found [31]"]),
            ("expand_bn.bias", (C + 1,), ["expected shape [32]"]),
            ("layers_conv.3.weight", (C, C, 3), ["block 1's 1x1 conv", "found [32, 32, 3]"]),
            ("layers_conv.2.weight", (C, C, 4), ["kernel width 4; expected an odd width"]),
            ("expand_conv.weight", (C, 34, 2), ["kernel width 2; expected an odd width"]),
            ("expand_conv.weight", (C, 33, 3), ["[32, 33, 3]; expected [C >= 1, 2 * J_in, w0]"]),
            ("shrink.weight", (C, C, 1), ["32 output channels; expected 3 * J_out"]),
            ("shrink.weight", (51, C, 3), ["expected shape [51, 32, 1]"]),
            ("shrink.weight", (51, C + 8, 1), ["expected shape [51, 32, 1]"]),
            ("shrink.bias", (48,), ["'shrink.bias']: expected shape [51]"]),
        ]
        for i, (key, shape, fragments) in enumerate(cases):
            with self.subTest(key=key, shape=shape):
                src = self.mutated(f"shape_{i}.bin", lambda s: s.update({key: torch.randn(shape)}))
                self.assert_refused(src, f"model_pos['{key}']", *fragments)

    def test_refuses_1x1_and_temporal_convs_swapped(self):
        def swap(s):
            s["layers_conv.0.weight"], s["layers_conv.1.weight"] = \
                s["layers_conv.1.weight"], s["layers_conv.0.weight"]
        src = self.mutated("swapped.bin", swap)
        self.assert_refused(src, "model_pos['layers_conv.1.weight']", "1x1 conv", "found [32, 32, 3]")

    def test_refuses_bad_values(self):
        def put(key, index, value):
            return lambda s: s[key].view(-1).__setitem__(index, value)
        cases = [
            ("int.bin", lambda s: s.update({"expand_conv.weight": s["expand_conv.weight"].long()}),
             ["model_pos['expand_conv.weight']: dtype torch.int64; expected floating point"]),
            ("bool.bin", lambda s: s.update({"shrink.bias": s["shrink.bias"] > 0}),
             ["dtype torch.bool"]),
            ("nan.bin", put("layers_bn.2.running_mean", 5, float("nan")),
             ["model_pos['layers_bn.2.running_mean']: 1 non-finite value(s)"]),
            ("inf.bin", put("shrink.weight", 0, float("inf")), ["shrink.weight']: 1 non-finite"]),
            ("big.bin", lambda s: s.update({"expand_bn.weight": s["expand_bn.weight"].double() * 1e300}),
             ["expand_bn.weight']: 32 non-finite value(s) (as float32)"]),
            ("negvar.bin", put("layers_bn.1.running_var", 2, -0.5), ["negative variance -0.5"]),
            ("counter.bin", lambda s: s.update({"expand_bn.num_batches_tracked": torch.tensor(1.0)}),
             ["num_batches_tracked']: expected an integer counter"]),
        ]
        for name, change, fragments in cases:
            with self.subTest(name=name):
                self.assert_refused(self.mutated(name, change), *fragments)

    def test_float64_and_float16_weights_are_stored_as_float32(self):
        src = self.mutated("doubles.bin", lambda s: s.update(
            {"shrink.weight": s["shrink.weight"].double(), "expand_bn.bias": s["expand_bn.bias"].half()}))
        out = self.path("doubles.h5")
        self.convert_ok(src, out)
        with h5py.File(out, "r") as f:
            np.testing.assert_array_equal(f["weights/shrink.weight"][()],
                                          self.model_27.shrink.weight.detach().numpy())
            np.testing.assert_array_equal(f["weights/expand_bn.bias"][()],
                                          self.model_27.expand_bn.bias.detach().half().float().numpy())

    def test_refusal_leaves_an_existing_output_alone(self):
        out = self.path("existing.h5")
        with open(out, "w") as f:
            f.write("previous")
        src = self.mutated("for_existing.bin", lambda s: s.pop("shrink.weight"))
        code, _, stderr = in_process(src, out)
        self.assertEqual(code, 1)
        with open(out) as f:
            self.assertEqual(f.read(), "previous")
        self.assertEqual(self.temp_files(), [])

    def test_refuses_an_output_directory_that_does_not_exist(self):
        out = self.path(os.path.join("no_such_dir", "x.h5"))
        code, _, stderr = in_process(self.legacy_27, out)
        self.assertEqual(code, 1)
        self.assertTrue(stderr.startswith(f"error: {out}: cannot write: directory"), stderr)
        self.assertIn("does not exist", stderr)

    def test_exit_codes_and_stderr_as_a_program(self):
        src = self.mutated("program_shape.bin",
                           lambda s: s.update({"layers_conv.1.weight": torch.randn(C, C, 3)}))
        not_dict = self.save("program_list.bin", [1, 2, 3], legacy=False)
        runs = {name: (src_, self.path(name + ".h5")) for name, src_ in
                (("shape", src), ("not_dict", not_dict))}
        with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
            results = {n: pool.submit(python, SCRIPT, s, o) for n, (s, o) in runs.items()}
            results["usage"] = pool.submit(python, SCRIPT, src)
            results = {n: f.result() for n, f in results.items()}
        for name, (src_, out) in runs.items():
            r = results[name]
            self.assert_exit(r, 1)
            self.assertEqual(r.stdout, "")
            self.assertRegex(r.stderr, rf"^error: {re.escape(src_)}: [^\n]+\n$")
            self.assertFalse(os.path.exists(out))
        self.assertIn("1x1 conv", results["shape"].stderr)
        self.assert_exit(results["usage"], 2)

    # ---- The reference model itself --------------------------------------------------

    def test_reference_dense_output_is_per_window(self):
        # Frame t of a whole sequence equals the model on window [t, t + R) alone: the dilations
        # and crops line up (a wrong crop or dilation breaks this for some t).
        for model in (self.model_27, self.causal_27):
            x = torch.randn(1, 40, 17, 2)
            with torch.no_grad():
                whole = model(x)
                windows = torch.cat([model(x[:, t:t + 27]) for t in range(40 - 27 + 1)], dim=1)
            self.assertEqual(tuple(whole.shape), (1, 14, 17, 3))
            torch.testing.assert_close(whole, windows, rtol=0, atol=1e-5)

    def test_reference_residual_takes_the_centre_or_the_last_frames(self):
        # With every block's 1x1 branch switched off (BN weight and bias 0), the model is
        # shrink(expand layer) on the frames the residuals carry: the centre w0 frames of the
        # window, or the last w0 for a causal model.
        for model, first in ((self.model_27, 12), (self.causal_27, 24)):
            m = ref.ReferenceTemporalModel(17, 17, (3, 3, 3), C, causal=model.causal)
            m.load_state_dict(model.state_dict())
            m.eval()
            with torch.no_grad():
                for k in (1, 3):
                    m.layers_bn[k].weight.zero_()
                    m.layers_bn[k].bias.zero_()
                x = torch.randn(1, 27, 17, 2)
                frames = x[:, first:first + 3].reshape(1, 3, -1).transpose(1, 2)  # [1, 2J, 3]
                h = torch.relu(m.expand_bn(m.expand_conv(frames)))
                expected = m.shrink(h).transpose(1, 2).reshape(1, 1, 17, 3)
                torch.testing.assert_close(m(x), expected, rtol=0, atol=1e-5)

    def test_reference_outputs_are_not_trivial(self):
        # Outputs of tens of centimetres, so a 1e-4 m agreement in Part B means something.
        with torch.no_grad():
            y = self.model_27(torch.rand(1, 100, 17, 2) * 2 - 1)
        self.assertGreater(float(y.std()), 0.1)
        self.assertLess(float(y.abs().max()), 20.0)


class ProductPathChecks:
    """Part B: `liftkit import videopose3d`, then `liftkit eval`, against the reference."""

    _product = None  # shared fixtures, made by the first Part B test that runs

    def product(self):
        if LIFTKIT is None:
            self.skipTest("no LIFTKIT binary given (usage: test_videopose3d_checkpoint.py SCRIPT "
                          "LIFTKIT): Part B, the product path, not run")
        cls = type(self)
        if cls._product is None:
            p = {"data": self.path("synth.h5")}
            r = liftkit("data", "synth", "--out", p["data"], "--subjects", "S1",
                        "--frames", FRAMES, "--seed", 5, "--noise-px", 2)
            self.assert_exit(r, 0)
            for name, widths, causal, legacy in (("centred", (3, 3, 3), False, True),
                                                 ("causal", (3, 3, 3, 3, 3), True, False)):
                p[name + ".bin"] = self.path(f"vp3d_{name}.bin")
                p[name] = ref.make_run_py_checkpoint(p[name + ".bin"], widths, C, 17,
                                                     causal=causal, legacy=legacy, seed=21)
            cls._product = p
        return cls._product

    def imported(self, name):
        """The liftkit checkpoint of fixture `name`, imported once and shared by the eval and
        ONNX tests; --causal as the reference model was built."""
        p = self.product()
        if name + ".pt" not in p:
            ckpt = self.path(f"{name}.pt")
            args = ["import", "videopose3d", "--checkpoint", p[name + ".bin"], "--out", ckpt]
            r = liftkit(*args, *(["--causal"] if p[name].causal else []))
            self.assert_exit(r, 0)
            p[name + ".pt"] = ckpt
        return p[name + ".pt"]

    def import_and_evaluate(self, name):
        p = self.product()
        ckpt, predictions = self.imported(name), self.path(f"{name}_predictions.h5")
        r = liftkit("eval", "--checkpoint", ckpt, "--data", p["data"], "--subjects", "S1",
                    "--actions", ",".join(ACTIONS), "--no-tta", "--save-predictions", predictions)
        self.assert_exit(r, 0)
        return p[name], p["data"], predictions

    def compare_with_reference(self, model, data, predictions):
        """Recomputes every camera of every evaluated action as `liftkit eval` prepares it:
        2D normalised by the camera's width (x / w * 2 - 1, y / w * 2 - h / w, in double, then
        float32), the whole sequence edge padded by pad + shift frames before and pad - shift
        after (pad = (R - 1) / 2; shift = pad for a causal model, else 0), one forward pass."""
        r = model.receptive_field()
        pad = (r - 1) // 2
        shift = pad if model.causal else 0
        compared, worst, spread = 0, 0.0, []
        with h5py.File(data, "r") as d, h5py.File(predictions, "r") as p:
            actions = p["subjects/S1/actions"]
            self.assertEqual(sorted(actions), ["Directions 1", "Directions 2", "Walking 1", "Walking 2"])
            for action, group in actions.items():
                source = d[f"subjects/S1/actions/{action}"]
                source_cameras = [text(c) for c in source.attrs["cameras"]]
                predicted = group["predictions_3d"][()]  # [C, T, J, 3]
                self.assertEqual(predicted.shape[1:], (FRAMES, 17, 3))
                for i, camera in enumerate(text(c) for c in group.attrs["cameras"]):
                    attrs = d[f"subjects/S1/cameras/{camera}"].attrs
                    w, h = int(attrs["res_w"]), int(attrs["res_h"])
                    kp = source["keypoints_2d"][source_cameras.index(camera), :FRAMES].astype(np.float64)
                    kp = np.stack([kp[..., 0] / w * 2 - 1, kp[..., 1] / w * 2 - h / w], -1)
                    x = np.pad(kp.astype(np.float32), ((pad + shift, pad - shift), (0, 0), (0, 0)), "edge")
                    with torch.no_grad():
                        expected = model(torch.from_numpy(x)[None])[0].numpy()
                    worst = max(worst, float(np.abs(expected - predicted[i]).max()))
                    spread.append(float(expected.std()))
                    compared += 1
        self.assertEqual(compared, 16)
        self.assertGreater(min(spread), 0.05, "reference outputs too small to compare")
        self.assertLessEqual(worst, TOLERANCE_M, f"liftkit differs from the reference by {worst} m")

    def test_liftkit_matches_the_reference_model(self):
        model, data, predictions = self.import_and_evaluate("centred")
        self.compare_with_reference(model, data, predictions)

    def test_imported_trajectory_model_matches_the_reference(self):
        # A semi-supervised run.py checkpoint: model_traj becomes the checkpoint's trajectory
        # model; `liftkit eval --save-predictions` writes its root_3d, which must equal the
        # reference trajectory model on the same padded input.
        p = self.product()
        src = self.path("semi.bin")
        pose = ref.make_run_py_checkpoint(src, (3, 3, 3), C, 17, seed=23)
        traj = ref.ReferenceTemporalModel(17, 1, (3, 3), C)
        ref.randomise_batch_norm(traj, torch.Generator().manual_seed(9))
        traj.eval()
        checkpoint = torch.load(src, weights_only=False)
        checkpoint["model_traj"] = traj.state_dict()
        torch.save(checkpoint, src)
        ckpt, predictions = self.path("semi.pt"), self.path("semi_predictions.h5")
        self.assert_exit(liftkit("import", "videopose3d", "--checkpoint", src, "--out", ckpt), 0)
        r = liftkit("eval", "--checkpoint", ckpt, "--data", p["data"], "--subjects", "S1", "--actions", "Walking",
                    "--no-tta", "--save-predictions", predictions)
        self.assert_exit(r, 0)
        self.assertIn("Root", r.stdout)
        pad = (traj.receptive_field() - 1) // 2
        worst, compared = 0.0, 0
        with h5py.File(p["data"], "r") as d, h5py.File(predictions, "r") as f:
            for action, group in f["subjects/S1/actions"].items():
                source = d[f"subjects/S1/actions/{action}"]
                source_cameras = [text(c) for c in source.attrs["cameras"]]
                roots = group["root_3d"][()]  # [C, T, 1, 3]
                for i, camera in enumerate(text(c) for c in group.attrs["cameras"]):
                    attrs = d[f"subjects/S1/cameras/{camera}"].attrs
                    w, h = int(attrs["res_w"]), int(attrs["res_h"])
                    kp = source["keypoints_2d"][source_cameras.index(camera), :FRAMES].astype(np.float64)
                    kp = np.stack([kp[..., 0] / w * 2 - 1, kp[..., 1] / w * 2 - h / w], -1)
                    x = np.pad(kp.astype(np.float32), ((pad, pad), (0, 0), (0, 0)), "edge")
                    with torch.no_grad():
                        expected = traj(torch.from_numpy(x)[None])[0].numpy()
                    self.assertEqual(roots[i].shape, expected.shape)
                    worst = max(worst, float(np.abs(expected - roots[i]).max()))
                    compared += 1
        self.assertEqual(compared, 8)
        self.assertLessEqual(worst, TOLERANCE_M, f"the imported trajectory differs by {worst} m")
        del pose

    def test_liftkit_matches_the_causal_reference_model(self):
        model, data, predictions = self.import_and_evaluate("causal")
        self.compare_with_reference(model, data, predictions)

    def export_and_run_on_onnx_runtime(self, name):
        """Exports fixture `name` with and without --tta; checks each graph's metadata and runs
        every case of it in one node process. -> {tta: [(input [B, T, 17, 2], output dims,
        output)]}, outputs as ONNX Runtime gave them."""
        model, ckpt = self.product()[name], self.imported(name)
        r = model.receptive_field()
        rng = np.random.default_rng(31)
        inputs = [rng.normal(0, 0.4, (b, r + extra, 17, 2)).astype(np.float32)
                  for extra in ORT_EXTRA_FRAMES for b in ORT_BATCHES]  # normalised 2D, as eval feeds
        jobs = {}
        for tta in (False, True):
            stem = self.path(f"{name}{'_tta' if tta else ''}")
            liftkit_run = liftkit("export", "onnx", "--checkpoint", ckpt, "--out", stem + ".onnx",
                                  *(["--tta"] if tta else []))
            self.assert_exit(liftkit_run, 0)
            meta = {p.key: p.value for p in onnx.load(stem + ".onnx").metadata_props}
            self.assertEqual(meta["liftkit.family"], "videopose3d")
            self.assertEqual(meta["liftkit.receptive_field"], str(r))
            self.assertEqual(meta["liftkit.causal_shift"], str((r - 1) // 2 if model.causal else 0))
            self.assertEqual(meta["liftkit.tta"], "true" if tta else "false")
            cases = []
            for i, x in enumerate(inputs):
                x.astype("<f4").tofile(f"{stem}_in{i}.f32")
                cases.append({"input": f"{stem}_in{i}.f32", "dims": list(x.shape),
                              "output": f"{stem}_out{i}.f32"})
            with open(stem + "_job.json", "w") as f:
                json.dump({"model": stem + ".onnx", "threads": 1, "cases": cases}, f)
            jobs[tta] = (stem + "_job.json", cases)
        self.assertIsNotNone(shutil.which("node"), "node (Node.js) is not installed (run .ci/install)")
        with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
            runs = {tta: pool.submit(subprocess.run, ["node", ORT_RUNNER, "run", job], capture_output=True,
                                     text=True, timeout=120) for tta, (job, _) in jobs.items()}
            runs = {tta: f.result() for tta, f in runs.items()}
        results = {}
        for tta, (_, cases) in jobs.items():
            self.assert_exit(runs[tta], 0)
            outputs = json.loads(runs[tta].stdout)["outputs"]
            self.assertEqual([o["output"] for o in outputs], [c["output"] for c in cases])
            results[tta] = [(x, o["dims"], np.fromfile(o["output"], dtype="<f4"))
                            for x, o in zip(inputs, outputs)]
        return model, results

    def compare_onnx_runtime_with_reference(self, name):
        """Each output against the reference model f on the same input: f(x), or with --tta
        (f(x) + mirror(f(mirror(x)))) / 2, as VideoPose3D's evaluation averages the flip."""
        model, results = self.export_and_run_on_onnx_runtime(name)
        r = model.receptive_field()

        def f(x):
            with torch.no_grad():
                return model(torch.from_numpy(x)).numpy()

        for tta, cases in results.items():
            worst, closest_unflipped = 0.0, float("inf")
            for x, dims, got in cases:
                b, t = x.shape[:2]
                self.assertEqual(dims, [b, t - r + 1, 17, 3], f"{name}, tta {tta}, input {list(x.shape)}")
                got = got.reshape(dims)
                expected = (f(x) + mirror(f(mirror(x)))) / 2 if tta else f(x)
                self.assertGreater(float(expected.std()), 0.05, "reference outputs too small to compare")
                worst = max(worst, float(np.abs(got - expected).max()))
                if tta:  # the control: the flip changes the outputs by far more than the tolerance
                    closest_unflipped = min(closest_unflipped, float(np.abs(got - f(x)).max()))
            label = f"{name} (R = {r}){' --tta' if tta else ''}"
            control = f" (f(x) alone: >= {closest_unflipped:.2f} m)" if tta else ""
            print(f"\n  ONNX Runtime, {label}: max |diff| {worst:.2e} m{control} over T = R + "
                  f"{ORT_EXTRA_FRAMES}, B = {ORT_BATCHES}", end=" ", flush=True)
            self.assertLessEqual(worst, TOLERANCE_M, f"{label}: ONNX Runtime differs from the reference "
                                                     f"by {worst} m")
            if tta:
                self.assertGreater(closest_unflipped, 100 * TOLERANCE_M,
                                   f"{label}: the --tta graph equals the unflipped model")

    def test_onnx_export_matches_the_reference_on_onnx_runtime(self):
        self.compare_onnx_runtime_with_reference("centred")

    def test_causal_onnx_export_matches_the_reference_on_onnx_runtime(self):
        self.compare_onnx_runtime_with_reference("causal")

    def test_liftkit_refuses_16_joints_and_foreign_files(self):
        self.product()
        joints_16 = self.path("vp3d_16_joints.bin")
        ref.make_run_py_checkpoint(joints_16, (3, 3, 3), C, 16, seed=22)
        foreign = self.save("vp3d_foreign.bin", {"epoch": 1, "state_dict": {}})
        cases = {src: self.path(os.path.basename(src) + ".pt") for src in (joints_16, foreign)}
        with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
            results = {src: pool.submit(liftkit, "import", "videopose3d", "--checkpoint", src,
                                        "--out", out) for src, out in cases.items()}
            results = {src: f.result() for src, f in results.items()}
        for src, out in cases.items():
            r = results[src]
            self.assert_exit(r, 1)
            self.assertIn(src, r.stderr)
            self.assertNotIn("Traceback", r.stderr)
            self.assertFalse(os.path.exists(out), "a refused import left a checkpoint behind")
        self.assertIn("16", results[joints_16].stderr)
        self.assertIn("model_pos", results[foreign].stderr)


class VideoPose3DCheckpointTest(ConverterChecks, ProductPathChecks, ExitCodeAssertions,
                                unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.legacy_27 = os.path.join(cls.tmp.name, "legacy_27.bin")
        cls.model_27 = ref.make_run_py_checkpoint(cls.legacy_27, (3, 3, 3), C, 17, seed=1)
        cls.zip_243 = os.path.join(cls.tmp.name, "zip_243.bin")
        cls.model_243 = ref.make_run_py_checkpoint(cls.zip_243, (3, 3, 3, 3, 3), 2 * C, 17,
                                                   legacy=False, seed=2)
        cls.causal_27 = ref.make_run_py_checkpoint(os.path.join(cls.tmp.name, "causal_27.bin"),
                                                   (3, 3, 3), C, 17, causal=True, seed=1)

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def path(self, name):
        return os.path.join(self.tmp.name, name)


def main():
    global SCRIPT, LIFTKIT, converter
    if len(sys.argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    SCRIPT = os.path.abspath(sys.argv[1])
    LIFTKIT = os.path.abspath(sys.argv[2]) if len(sys.argv) == 3 else None
    spec = importlib.util.spec_from_file_location("videopose3d_checkpoint", SCRIPT)
    converter = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(converter)
    return run_suite(VideoPose3DCheckpointTest)


if __name__ == "__main__":
    sys.exit(main())
