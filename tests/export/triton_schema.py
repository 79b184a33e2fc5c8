"""Checks a Triton config.pbtxt against Triton's ModelConfig schema and against its ONNX model.

load_config(path) parses the file strictly (unknown fields, wrong types and bad enum values
fail) with the subset of Triton's schema in export/triton/model_config.proto, compiled by
protoc; check_against_onnx(config, model) raises SchemaMismatch unless the config's inputs and
outputs agree with the ONNX graph in names, data types and dims.

    python3 triton_schema.py                      # self-check on hand-made fixtures
    python3 triton_schema.py CONFIG [MODEL.onnx]  # check one config (and its model)

Needs Debian's protobuf-compiler, python3-protobuf and, for ONNX, python3-onnx.
"""

import importlib.util
import os
import subprocess
import sys
import tempfile

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PROTO = os.path.join(REPO_ROOT, "export", "triton", "model_config.proto")

# ONNX TensorProto element type name -> Triton DataType (Triton's ONNX Runtime backend mapping).
ONNX_TO_TRITON = {
    "BOOL": "TYPE_BOOL",
    "UINT8": "TYPE_UINT8", "UINT16": "TYPE_UINT16", "UINT32": "TYPE_UINT32",
    "UINT64": "TYPE_UINT64",
    "INT8": "TYPE_INT8", "INT16": "TYPE_INT16", "INT32": "TYPE_INT32", "INT64": "TYPE_INT64",
    "FLOAT16": "TYPE_FP16", "FLOAT": "TYPE_FP32", "DOUBLE": "TYPE_FP64",
    "STRING": "TYPE_STRING", "BFLOAT16": "TYPE_BF16",
}


class SchemaMismatch(AssertionError):
    """The config and the ONNX model disagree (or the config is not an onnxruntime one)."""


_module = None


def config_module():
    """model_config_pb2, compiled from PROTO into a temporary directory once per process."""
    global _module
    if _module is None:
        with tempfile.TemporaryDirectory(prefix="liftkit_triton_proto_") as out:
            subprocess.run(["protoc", "--proto_path=" + os.path.dirname(PROTO),
                            "--python_out=" + out, os.path.basename(PROTO)], check=True)
            spec = importlib.util.spec_from_file_location(
                "liftkit_triton_model_config_pb2", os.path.join(out, "model_config_pb2.py"))
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        _module = module
    return _module


def parse_config(text):
    """inference.ModelConfig from protobuf text; raises text_format.ParseError on any error."""
    from google.protobuf import text_format
    return text_format.Parse(text, config_module().ModelConfig())


def load_config(path):
    """inference.ModelConfig parsed strictly from the config.pbtxt at `path`."""
    from google.protobuf import text_format
    with open(path, encoding="utf-8") as f:
        text = f.read()
    try:
        return parse_config(text)
    except text_format.ParseError as e:
        raise text_format.ParseError(f"{path}:{e}") from e


def _onnx_dims(value_info):
    """Full shape of an ONNX graph input/output, -1 for dim_param or unknown axes."""
    shape = value_info.type.tensor_type.shape
    return [d.dim_value if d.HasField("dim_value") else -1 for d in shape.dim]


def _onnx_type(value_info):
    import onnx
    name = onnx.TensorProto.DataType.Name(value_info.type.tensor_type.elem_type)
    return ONNX_TO_TRITON.get(name, "unsupported ONNX type " + name)


def check_against_onnx(config, onnx_model):
    """Raises SchemaMismatch unless `config` (inference.ModelConfig) serves `onnx_model` (an
    onnx.ModelProto or a path): the onnxruntime runtime, the same input and output names, data
    types (FLOAT -> TYPE_FP32, ...) and dims (-1 for a dynamic axis; with max_batch_size > 0
    the ONNX axis 0 must be dynamic and is not in dims)."""
    import onnx
    if isinstance(onnx_model, (str, os.PathLike)):
        onnx_model = onnx.load(os.fspath(onnx_model))
    dtype_name = config_module().DataType.Name
    problems = []
    runtime_ok = (config.backend in ("", "onnxruntime")
                  and config.platform in ("", "onnxruntime_onnx")
                  and (config.backend or config.platform))
    if not runtime_ok:
        problems.append(f"runtime is platform '{config.platform}' backend '{config.backend}', "
                        "not onnxruntime_onnx / onnxruntime")
    graph = onnx_model.graph
    initializers = {t.name for t in graph.initializer}  # old exporters list them as inputs
    for what, declared, onnx_tensors in (
            ("input", config.input, [v for v in graph.input if v.name not in initializers]),
            ("output", config.output, list(graph.output))):
        ours = {t.name: t for t in declared}
        theirs = {v.name: v for v in onnx_tensors}
        if len(ours) != len(declared):
            problems.append(f"the config declares an {what} name twice")
        for name in sorted(set(ours) ^ set(theirs)):
            where = "config" if name in ours else "ONNX graph"
            problems.append(f"{what} '{name}' is only in the {where}")
        for name in sorted(set(ours) & set(theirs)):
            t, v = ours[name], theirs[name]
            if dtype_name(t.data_type) != _onnx_type(v):
                problems.append(f"{what} '{name}': config {dtype_name(t.data_type)}, "
                                f"ONNX {_onnx_type(v)}")
            dims = _onnx_dims(v)
            if config.max_batch_size > 0:
                if not dims or dims[0] != -1:
                    problems.append(f"{what} '{name}': max_batch_size {config.max_batch_size} "
                                    f"needs a dynamic ONNX axis 0, the graph has {dims}")
                    continue
                dims = dims[1:]
            if list(t.dims) != dims:
                problems.append(f"{what} '{name}': config dims {list(t.dims)}, ONNX {dims}"
                                + (" (batch axis left out)" if config.max_batch_size > 0 else ""))
    if problems:
        raise SchemaMismatch("; ".join(problems))


# ---------------------------------------------------------------- self-check

def _sequence_model():
    """A small ONNX graph shaped like a sequence lifter: keypoints_2d [B, T, 17, 2] float ->
    positions_3d [B, T, 17, 3] (the x coordinate appended as a third channel)."""
    from onnx import TensorProto, checker, helper
    x = helper.make_tensor_value_info("keypoints_2d", TensorProto.FLOAT, ["B", "T", 17, 2])
    y = helper.make_tensor_value_info("positions_3d", TensorProto.FLOAT, ["B", "T", 17, 3])
    consts = [helper.make_tensor(n, TensorProto.INT64, [1], [v])
              for n, v in (("start", 0), ("end", 1), ("axis", 3))]
    nodes = [helper.make_node("Slice", ["keypoints_2d", "start", "end", "axis"], ["x0"]),
             helper.make_node("Concat", ["keypoints_2d", "x0"], ["positions_3d"], axis=3)]
    graph = helper.make_graph(nodes, "lifter", [x], [y], initializer=consts)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    checker.check_model(model)
    return model


HAND_WRITTEN = """\
name: "vp3d"
platform: "onnxruntime_onnx"
backend: "onnxruntime"
max_batch_size: %(max_batch)d
input [
  {
    name: "keypoints_2d"
    data_type: TYPE_FP32
    dims: [ %(in_dims)s ]
  }
]
output [
  {
    name: "positions_3d"
    data_type: %(out_type)s
    dims: [ -1, 17, 3 ]
  }
]
%(batching)s
instance_group [
  {
    count: 2
    kind: KIND_GPU
  }
]
"""


def _expect_failure(what, f, exception):
    try:
        f()
    except exception as e:
        print(f"  ok, refused: {what}: {str(e).splitlines()[0][:150]}")
        return
    raise AssertionError(f"self-check: {what} was accepted")


def _require(condition, what):
    if not condition:
        raise AssertionError("self-check: " + what)


def self_check():
    import onnx
    from google.protobuf import text_format
    model = _sequence_model()
    with tempfile.TemporaryDirectory(prefix="liftkit_triton_schema_") as tmp:
        def config_file(**fields):
            values = dict(max_batch=0, in_dims="-1, -1, 17, 2", out_type="TYPE_FP32",
                          batching="")
            values.update(fields)
            text = HAND_WRITTEN % values
            if values["max_batch"] == 0:  # the output keeps its batch axis too
                text = text.replace("dims: [ -1, 17, 3 ]", "dims: [ -1, -1, 17, 3 ]")
            path = os.path.join(tmp, "config.pbtxt")
            with open(path, "w", encoding="utf-8") as f:
                f.write(text)
            return path

        # Agreeing configs pass: without and with Triton's implicit batch axis.
        config = load_config(config_file())
        _require(config.instance_group[0].kind == config_module().ModelInstanceGroup.KIND_GPU
                 and config.instance_group[0].count == 2, "instance_group read back")
        _require(list(config.input[0].dims) == [-1, -1, 17, 2], "input dims read back")
        check_against_onnx(config, model)
        batched = load_config(config_file(max_batch=8, in_dims="-1, 17, 2",
                                          batching="dynamic_batching { }"))
        _require(batched.HasField("dynamic_batching") and batched.max_batch_size == 8,
                 "dynamic_batching and max_batch_size read back")
        check_against_onnx(batched, model)
        path = os.path.join(tmp, "model.onnx")
        onnx.save(model, path)
        check_against_onnx(batched, path)
        print("  ok, accepted: the matching configs (max_batch_size 0 and 8)")

        # Mismatches fail.
        _expect_failure("a dims mismatch", lambda: check_against_onnx(
            load_config(config_file(in_dims="-1, 27, 17, 2")), model), SchemaMismatch)
        _expect_failure("a batch axis left in dims", lambda: check_against_onnx(
            load_config(config_file(max_batch=8, in_dims="-1, -1, 17, 2")), model),
            SchemaMismatch)
        _expect_failure("a data type mismatch", lambda: check_against_onnx(
            load_config(config_file(out_type="TYPE_FP16")), model), SchemaMismatch)
        _expect_failure("a fixed ONNX batch axis with max_batch_size", lambda: check_against_onnx(
            batched, _fixed_batch(model)), SchemaMismatch)
        renamed = parse_config(text_format.MessageToString(config))
        renamed.output[0].name = "joints"
        _expect_failure("another output name", lambda: check_against_onnx(renamed, model),
                        SchemaMismatch)
        other = parse_config(text_format.MessageToString(config))
        other.platform, other.backend = "tensorrt_plan", "tensorrt"
        _expect_failure("another runtime", lambda: check_against_onnx(other, model),
                        SchemaMismatch)

        # The schema is strict.
        _expect_failure("an unknown field", lambda: load_config(
            config_file(batching="dynamic_batching { max_queue_delay_us: 100 }")),
            text_format.ParseError)
        _expect_failure("an unknown enum value", lambda: load_config(
            config_file(out_type="TYPE_FLOAT32")), text_format.ParseError)
        _expect_failure("a misspelt top-level field", lambda: parse_config(
            'name: "m"\nmax_batch: 8\n'), text_format.ParseError)
    print("triton_schema self-check passed")


def _fixed_batch(model):
    import copy
    fixed = copy.deepcopy(model)
    fixed.graph.input[0].type.tensor_type.shape.dim[0].dim_value = 1
    return fixed


def main(argv):
    if len(argv) == 1:
        self_check()
        return 0
    if len(argv) > 3:
        print(__doc__, file=sys.stderr)
        return 2
    config = load_config(argv[1])
    if len(argv) == 3:
        check_against_onnx(config, argv[2])
    serves = f" that serves {argv[2]}" if len(argv) == 3 else ""
    print(f"{argv[1]}: a valid ModelConfig{serves}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
