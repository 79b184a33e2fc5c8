#!/usr/bin/python3
"""`liftkit export onnx` and `liftkit export triton` end to end, on checkpoints of all three
families trained here for one epoch (tiny, on small synthetic data).

Usage: test_export_cli.py LIFTKIT
Checks ONNX's full checker (python3-onnx), the operator allow-list, the declared axes and
metadata, atomic writes and refusals; the Triton config parsed strictly as Triton's
ModelConfig (triton_schema.py) and agreeing with its ONNX graph, versions, --max-batch, and
that a different interface under an existing name is refused. Numeric parity with LibTorch
is the export GoogleTest suite's job (onnx_export_test.cpp). Ends with "N passed, N failed".
"""

import os
import subprocess
import sys
import unittest

import onnx

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths, tiny_run, tiny_synth_data  # noqa: E402
import triton_schema  # noqa: E402

LIFTKIT = None
ALLOWED_OPS = {"Add", "Conv", "Identity", "LeakyRelu", "MatMul", "Mul", "Relu", "Reshape", "Slice",
               "Softmax", "Transpose"}
FAMILIES = {"videopose3d": "videopose3d_27f", "graph_attention": "graph_attention_27f",
            "gcn_attention": "gcn_attention_27f"}


def liftkit(*args):
    return subprocess.run([LIFTKIT, "--threads", "2", *args], capture_output=True, text=True, timeout=600)


class ExportCli(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()  # cls.tmp
        cls.data = tiny_synth_data(liftkit, cls.path("synth.h5"))
        cls.checkpoints = {}
        for family, config in FAMILIES.items():
            cls.checkpoints[family] = tiny_run(liftkit, cls.data, cls.path(f"run-{family}"), config)

    def fresh_dir(self, name):
        d = self.path(name)
        os.makedirs(d)
        return d

    def export(self, family, out, *extra):
        r = liftkit("export", "onnx", "--checkpoint", self.checkpoints[family], "--out", out, *extra)
        self.assert_exit(r, 0)
        return onnx.load(out)

    def test_every_family_passes_the_full_checker_with_allowed_ops_only(self):
        for family in FAMILIES:
            for extra in ([], ["--tta", "--opset", "17"]):
                with self.subTest(family=family, extra=extra):
                    d = self.fresh_dir(f"onnx-{family}-{len(extra)}")
                    model = self.export(family, os.path.join(d, "model.onnx"), *extra)
                    onnx.checker.check_model(model, full_check=True)
                    inferred = onnx.shape_inference.infer_shapes(model, check_type=True, strict_mode=True)
                    self.assertEqual(inferred.graph.output[0].name, "positions_3d")
                    ops = {n.op_type for n in model.graph.node}
                    self.assertLessEqual(ops, ALLOWED_OPS, f"{family}: {ops - ALLOWED_OPS}")
                    self.assertEqual(model.opset_import[0].version, 17 if extra else 13)
                    meta = {p.key: p.value for p in model.metadata_props}
                    self.assertEqual(meta["liftkit.family"], family)
                    self.assertEqual(meta["liftkit.receptive_field"], "27")
                    self.assertEqual(meta["liftkit.tta"], "true" if extra else "false")
                    self.assertEqual(os.listdir(d), ["model.onnx"], "a temporary file was left behind")

    def test_axes_are_dynamic_where_the_issue_says(self):
        def dims(value_info):
            return [d.dim_param or d.dim_value for d in value_info.type.tensor_type.shape.dim]
        seq = self.export("gcn_attention", self.path("gcn.onnx"))
        self.assertEqual(dims(seq.graph.input[0]), ["batch", "frames", 17, 2])
        self.assertEqual(dims(seq.graph.output[0]), ["batch", "frames_out", 17, 3])
        win = self.export("graph_attention", self.path("ga.onnx"))
        self.assertEqual(dims(win.graph.input[0]), ["batch", 27, 17, 2])
        self.assertEqual(dims(win.graph.output[0]), ["batch", 1, 17, 3])

    def test_bad_opset_is_a_usage_error(self):
        for opset in ("12", "18"):
            r = liftkit("export", "onnx", "--checkpoint", self.checkpoints["videopose3d"],
                        "--out", self.path("x.onnx"), "--opset", opset)
            self.assert_exit(r, 2)
            self.assertIn("--opset", r.stderr)
        self.assertFalse(os.path.exists(self.path("x.onnx")))

    def test_a_file_that_is_not_a_checkpoint_is_refused_naming_it(self):
        bad = self.path("garbage.pt")
        with open(bad, "wb") as f:
            f.write(b"PK\x03\x04 not really a checkpoint" * 10)
        d = self.fresh_dir("garbage-out")
        r = liftkit("export", "onnx", "--checkpoint", bad, "--out", os.path.join(d, "m.onnx"))
        self.assert_exit(r, 1)
        self.assertIn(bad, r.stderr)
        self.assertEqual(os.listdir(d), [])

    def test_an_unwritable_output_is_reported_naming_it(self):
        out = self.path("no/such/dir/m.onnx")
        r = liftkit("export", "onnx", "--checkpoint", self.checkpoints["videopose3d"], "--out", out)
        self.assert_exit(r, 1)
        self.assertIn("no/such/dir", r.stderr)

    def test_triton_repository_versions_batching_and_refusal(self):
        repo = self.path("triton")

        def triton(family, *extra):
            return liftkit("export", "triton", "--checkpoint", self.checkpoints[family], "--repo", repo,
                           "--name", "lifter", *extra)

        self.assert_exit(triton("videopose3d"), 0)
        config_path = os.path.join(repo, "lifter", "config.pbtxt")
        config = triton_schema.load_config(config_path)
        triton_schema.check_against_onnx(config, onnx.load(os.path.join(repo, "lifter", "1", "model.onnx")))
        self.assertEqual(config.max_batch_size, 0)
        self.assertEqual(list(config.input[0].dims), [-1, -1, 17, 2])
        self.assertEqual(config.instance_group[0].count, 1)

        self.assert_exit(triton("videopose3d", "--max-batch", "8", "--kind", "gpu", "--instances", "2", "--tta"), 0)
        self.assertTrue(os.path.isfile(os.path.join(repo, "lifter", "1", "model.onnx")), "version 1 was replaced")
        config = triton_schema.load_config(config_path)
        model2 = onnx.load(os.path.join(repo, "lifter", "2", "model.onnx"))
        triton_schema.check_against_onnx(config, model2)
        self.assertEqual(config.max_batch_size, 8)
        self.assertEqual(list(config.input[0].dims), [-1, 17, 2])
        self.assertEqual(list(config.output[0].dims), [-1, 17, 3])
        self.assertTrue(config.HasField("dynamic_batching"))
        self.assertEqual(config.instance_group[0].count, 2)
        self.assertEqual(config.instance_group[0].kind, config.instance_group[0].KIND_GPU)

        # The window model's interface differs: the versions of one name share one config.
        r = triton("graph_attention")
        self.assert_exit(r, 1)
        self.assertIn("config.pbtxt", r.stderr)
        self.assertEqual(sorted(os.listdir(os.path.join(repo, "lifter"))), ["1", "2", "config.pbtxt"])

        # Under its own name it is served with its fixed window and an implicit batch axis.
        r = liftkit("export", "triton", "--checkpoint", self.checkpoints["graph_attention"], "--repo", repo,
                    "--name", "ga", "--max-batch", "64")
        self.assert_exit(r, 0)
        ga = triton_schema.load_config(os.path.join(repo, "ga", "config.pbtxt"))
        triton_schema.check_against_onnx(ga, onnx.load(os.path.join(repo, "ga", "1", "model.onnx")))
        self.assertEqual(list(ga.input[0].dims), [27, 17, 2])

    def test_bad_triton_arguments_are_usage_errors(self):
        base = ["export", "triton", "--checkpoint", self.checkpoints["videopose3d"], "--repo", self.path("t2")]
        for extra in (["--name", "a/b"], ["--name", ".."], ["--name", "m", "--kind", "tpu"],
                      ["--name", "m", "--instances", "0"]):
            with self.subTest(extra=extra):
                self.assert_exit(liftkit(*base, *extra), 2)
        self.assertFalse(os.path.exists(os.path.join(self.path("t2"), "m")))


if __name__ == "__main__":
    sys.exit(main_with_paths(ExportCli, __doc__, sys.modules[__name__]))
