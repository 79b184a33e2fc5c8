#!/usr/bin/python3
"""Convert a VideoPose3D checkpoint (run.py's .bin) into the small HDF5 file `liftkit import
videopose3d` builds its model from.

Usage: videopose3d_checkpoint.py IN.bin OUT.h5

IN is what facebookresearch/VideoPose3D's run.py saves with torch.save: a dict with 'epoch',
'lr', 'random_state', 'optimizer', 'model_pos' (the TemporalModel state dict) and, after
semi-supervised training, 'model_traj'. Both of torch.save's formats are read: the legacy one
of the published files (pretrained_h36m_cpn.bin, PyTorch < 1.6) and the zip one of newer runs.
Only 'model_pos' and 'epoch' are used. Its layout is checked strictly (keys, ranks, shapes that
agree with each other, odd widths, finite float values); the hyper-parameters are inferred
from the shapes:
  expand_conv.weight        [C, 2*J_in, w0]          (no bias)
  layers_conv.{2i}.weight   [C, C, w_{i+1}]          block i's temporal conv
  layers_conv.{2i+1}.weight [C, C, 1]                block i's 1x1 conv
  expand_bn.*, layers_bn.{k}.*  weight, bias, running_mean, running_var [C]
                                (num_batches_tracked, PyTorch >= 0.4.1, is dropped)
  shrink.weight [3*J_out, C, 1], shrink.bias [3*J_out]
A "module." prefix (nn.DataParallel) is stripped. Whether the model was causal is not recorded
in a checkpoint: the caller says so (--causal).

OUT (written to OUT.tmp-* beside it, then renamed):
  /weights/<key>   float32, the state dict's shapes, keys without "module."
  root attributes  format = "liftkit-videopose3d-weights", version = 1 (int32),
                   filter_widths (int64 [blocks + 1]), channels, joints_in, joints_out,
                   epoch (-1 when absent) (int64), source (IN as given),
                   serialisation = "legacy" | "zip"
Any problem: "error: FILE: what was expected, what was found" on stderr, exit 1, no OUT.
Needs torch, numpy and h5py (Debian: python3-torch, python3-h5py).
"""

import argparse
import inspect
import io
import os
import pickle
import re
import sys
import tempfile
import types

try:
    import h5py
    import numpy as np
    import torch
except ImportError as e:  # say what to install rather than print a traceback
    _in = sys.argv[1] if __name__ == "__main__" and len(sys.argv) > 1 else "videopose3d_checkpoint.py"
    print(f"error: {_in}: reading a VideoPose3D checkpoint needs numpy, h5py and torch "
          f"(Debian: python3-h5py, python3-torch): {e}", file=sys.stderr)
    sys.exit(1)

FORMAT_NAME = "liftkit-videopose3d-weights"
FORMAT_VERSION = 1
BN_FIELDS = ("weight", "bias", "running_mean", "running_var")
BN_COUNTER = "num_batches_tracked"  # an int64 scalar since PyTorch 0.4.1; not a weight
DATA_PARALLEL_PREFIX = "module."
LISTED = 5  # keys named in a message before "and N more"


class ConversionFailure(Exception):
    """A problem with one file; main() prints "error: FILE: message" and returns 1."""

    def __init__(self, path, message):
        super().__init__(f"{path}: {message}")


class RefusedGlobal(pickle.UnpicklingError):
    """The pickle names a callable that a run.py checkpoint does not contain."""


# ---- Reading ---------------------------------------------------------------------------

# Besides tensors, run.py pickles its training sampler's numpy RandomState ('random_state').
# Its reconstructors, by numpy version (the published files predate numpy 1.17):
NUMPY_GLOBALS = {
    ("numpy.random", "__RandomState_ctor"),            # numpy < 1.17
    ("numpy.random._pickle", "__randomstate_ctor"),    # numpy >= 1.17
    ("numpy.random._pickle", "__bit_generator_ctor"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("_codecs", "encode"),  # how pickle protocol 2 (torch.save's) stores an array's bytes
}
# Tensor rebuilders, for a torch without torch._weights_only_unpickler (torch 1.13's list of
# what weights_only admits, used when it is there).
TORCH_GLOBALS = {"collections.OrderedDict", "torch._utils._rebuild_tensor",
                 "torch._utils._rebuild_tensor_v2", "torch._utils._rebuild_parameter"}


def restricted_pickle_module():
    """The pickle module, except that its Unpickler resolves only tensors, containers and
    numpy's array / RandomState reconstructors, and raises RefusedGlobal for any other global."""
    try:
        from torch._weights_only_unpickler import _get_allowed_globals
        torch_globals = dict(_get_allowed_globals())
    except (ImportError, AttributeError):  # an older or newer torch: the explicit list only
        torch_globals = {}

    class Unpickler(pickle.Unpickler):
        def find_class(self, module, name):
            if f"{module}.{name}" in torch_globals:
                return torch_globals[f"{module}.{name}"]
            if f"{module}.{name}" in TORCH_GLOBALS or (module, name) in NUMPY_GLOBALS:
                return super().find_class(module, name)
            raise RefusedGlobal(f"{module}.{name}")

    module = types.ModuleType("restricted_pickle")
    module.__dict__.update({k: v for k, v in vars(pickle).items() if not k.startswith("__")})
    module.Unpickler = Unpickler
    module.load = lambda file, **kwargs: Unpickler(file, **kwargs).load()
    module.loads = lambda data, **kwargs: Unpickler(io.BytesIO(data), **kwargs).load()
    return module


def restricted_load(path):
    """torch.load(path) onto the CPU through restricted_pickle_module()."""
    module = restricted_pickle_module()
    # torch 1.13's torch.load replaces pickle_module by pickle whenever weights_only is off
    # (later versions honour it), so the module is also swapped in where torch looks it up.
    saved, torch.serialization.pickle = torch.serialization.pickle, module
    try:
        return torch.load(path, map_location="cpu", pickle_module=module, weights_only=False)
    finally:
        torch.serialization.pickle = saved


def load_checkpoint(path):
    """torch.load onto the CPU -> (object, "legacy" | "zip")."""
    if not os.path.isfile(path):
        raise ConversionFailure(path, "no such file")
    with open(path, "rb") as f:
        serialisation = "zip" if f.read(4) == b"PK\x03\x04" else "legacy"  # as torch.load tells
    try:
        try:
            if "weights_only" not in inspect.signature(torch.load).parameters:
                raise pickle.UnpicklingError("this torch has no weights_only")
            return torch.load(path, map_location="cpu", weights_only=True), serialisation
        except Exception:
            # weights_only admits tensors, containers and numbers only, and run.py's files also
            # hold a numpy RandomState. A plain torch.load would run any callable the pickle
            # names, so the retry admits exactly numpy's reconstructors on top.
            return restricted_load(path), serialisation
    except RefusedGlobal as e:
        raise ConversionFailure(path, f"the pickle calls {e}, which a VideoPose3D run.py "
                                      f"checkpoint does not contain (tensors, numbers, numpy's "
                                      f"RandomState); refused unread") from None
    except Exception as e:  # torch and pickle raise many types for foreign or truncated files
        raise ConversionFailure(path, f"cannot read as a PyTorch checkpoint (torch.save's legacy "
                                      f"or zip format): {type(e).__name__}: {e}") from None


# ---- Checking ---------------------------------------------------------------------------

def natural_key(name):
    """layers_conv.2 before layers_conv.10."""
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name)]


def some(names):
    names = sorted(names, key=natural_key)
    more = f" and {len(names) - LISTED} more" if len(names) > LISTED else ""
    return ", ".join(names[:LISTED]) + more


def shape_str(shape):
    return "[" + ", ".join(str(d) for d in shape) + "]"


def find_state_dict(path, checkpoint, entry="model_pos"):
    """run.py's dict -> (its `entry` state dict with "module." stripped, epoch or -1)."""
    if not isinstance(checkpoint, dict):
        raise ConversionFailure(path, f"holds a {type(checkpoint).__name__}; expected a dict as "
                                      f"VideoPose3D's run.py saves ('epoch', 'model_pos', ...)")
    keys = [str(k) for k in checkpoint]
    if "model_pos" not in checkpoint:
        if "model_traj" in checkpoint:
            hint = "it holds only a trajectory model ('model_traj'), which needs its pose model"
        elif any(str(k).endswith("expand_conv.weight") for k in checkpoint):
            hint = "it looks like a bare state dict, not run.py's checkpoint dict"
        else:
            hint = f"found keys {some(keys)}"
        raise ConversionFailure(path, f"no 'model_pos' entry (VideoPose3D's pose model); {hint}")
    epoch = checkpoint.get("epoch", -1)
    if isinstance(epoch, bool) or not isinstance(epoch, (int, np.integer)):
        raise ConversionFailure(path, f"'epoch' is a {type(epoch).__name__}; expected an integer")

    model = checkpoint[entry]
    if not isinstance(model, dict):
        raise ConversionFailure(path, f"'{entry}' is a {type(model).__name__}; expected a "
                                      f"state dict (parameter name -> tensor)")
    state = {}
    for key, value in model.items():
        if not isinstance(key, str):
            raise ConversionFailure(path, f"'{entry}' has a key {key!r}; expected names")
        name = key[len(DATA_PARALLEL_PREFIX):] if key.startswith(DATA_PARALLEL_PREFIX) else key
        if name in state:
            raise ConversionFailure(path, f"{entry} has '{name}' twice (with and without "
                                          f"'{DATA_PARALLEL_PREFIX}'); expected it once")
        if not isinstance(value, torch.Tensor):
            raise ConversionFailure(path, f"{entry}['{key}'] is a {type(value).__name__}; "
                                          f"expected a tensor")
        state[name] = value
    return state, int(epoch)


def expected_keys(num_blocks):
    """(required, optional) state-dict keys of a TemporalModel with num_blocks blocks."""
    bn_modules = ["expand_bn"] + [f"layers_bn.{k}" for k in range(2 * num_blocks)]
    required = {"expand_conv.weight", "shrink.weight", "shrink.bias"}
    required |= {f"layers_conv.{k}.weight" for k in range(2 * num_blocks)}
    required |= {f"{m}.{f}" for m in bn_modules for f in BN_FIELDS}
    return required, {f"{m}.{BN_COUNTER}" for m in bn_modules}


def check_layout(path, state, entry="model_pos"):
    """Validates a TemporalModel state dict (run.py's `entry`) -> (weights {key: float32 array},
    hyper-parameters)."""
    # Blocks from the highest layer index; a layer missing below it shows as a missing key.
    indices = [int(m.group(1)) for k in state if (m := re.match(r"layers_(?:conv|bn)\.(\d+)\.", k))]
    num_blocks = (max(indices) // 2 + 1) if indices else 0
    required, optional = expected_keys(num_blocks)
    missing, unexpected = required - state.keys(), state.keys() - required - optional
    if missing or unexpected:
        parts = ([f"missing {some(missing)}"] if missing else []) + \
                ([f"unexpected {some(unexpected)}"] if unexpected else [])
        layers = f"layers_conv/layers_bn.0-{2 * num_blocks - 1}, " if num_blocks else ""
        raise ConversionFailure(path, f"{entry}: {'; '.join(parts)}; expected VideoPose3D's "
                                      f"TemporalModel keys for {num_blocks} block(s): expand_conv, "
                                      f"expand_bn, {layers}shrink")

    def where(key):
        return f"{entry}['{key}']"

    for key in sorted(optional & state.keys(), key=natural_key):
        t = state[key]
        if t.is_floating_point() or t.is_complex() or t.numel() != 1:
            raise ConversionFailure(path, f"{where(key)}: expected an integer counter, found "
                                          f"{t.dtype} {shape_str(t.shape)}")
    for key in sorted(required, key=natural_key):
        t, rank = state[key], (3 if key.endswith(".weight") and "_bn" not in key else 1)
        if not t.is_floating_point():
            raise ConversionFailure(path, f"{where(key)}: dtype {t.dtype}; expected floating point")
        if t.dim() != rank:
            raise ConversionFailure(path, f"{where(key)}: rank {t.dim()} {shape_str(t.shape)}; "
                                          f"expected rank {rank}")

    def expect(key, shape, what):
        if tuple(state[key].shape) != tuple(shape):
            raise ConversionFailure(path, f"{where(key)}: expected shape {shape_str(shape)} ({what}),"
                                          f" found {shape_str(state[key].shape)}")

    def odd_width(key, what):
        w = state[key].shape[2]
        if w < 1 or w % 2 == 0:
            raise ConversionFailure(path, f"{where(key)}: kernel width {w}; expected an odd width "
                                          f"({what}; VideoPose3D supports only odd widths)")
        return w

    c, in_channels, _ = state["expand_conv.weight"].shape
    if c < 1 or in_channels < 2 or in_channels % 2:
        raise ConversionFailure(path, f"{where('expand_conv.weight')}: shape "
                                      f"{shape_str(state['expand_conv.weight'].shape)}; expected "
                                      f"[C >= 1, 2 * J_in, w0] (x, y per input joint)")
    widths = [odd_width("expand_conv.weight", "the expand conv")]
    bn_modules = ["expand_bn"]
    for i in range(num_blocks):
        wide, narrow = f"layers_conv.{2 * i}.weight", f"layers_conv.{2 * i + 1}.weight"
        expect(wide, (c, c, state[wide].shape[2]),
               f"block {i}'s temporal conv: [C, C, w] with C = {c} from expand_conv.weight")
        widths.append(odd_width(wide, f"block {i}'s temporal conv"))
        expect(narrow, (c, c, 1), f"block {i}'s 1x1 conv: [C, C, 1] with C = {c}")
        bn_modules += [f"layers_bn.{2 * i}", f"layers_bn.{2 * i + 1}"]
    for m in bn_modules:
        for f in BN_FIELDS:
            expect(f"{m}.{f}", (c,), f"batch norm over C = {c} channels")
    out_channels = state["shrink.weight"].shape[0]
    expect("shrink.weight", (out_channels, c, 1), f"[3 * J_out, C, 1] with C = {c}")
    if out_channels < 3 or out_channels % 3:
        raise ConversionFailure(path, f"{where('shrink.weight')}: {out_channels} output channels; "
                                      f"expected 3 * J_out (x, y, z per output joint)")
    expect("shrink.bias", (out_channels,), "one per output channel of shrink.weight")

    weights = {}
    for key in sorted(required, key=natural_key):
        a = state[key].detach().to(torch.float32).contiguous().numpy()
        bad = int(a.size - np.isfinite(a).sum())
        if bad:
            raise ConversionFailure(path, f"{where(key)}: {bad} non-finite value(s) (as float32); "
                                          f"expected finite weights")
        if key.endswith("running_var") and (a < 0).any():
            raise ConversionFailure(path, f"{where(key)}: negative variance {a.min():g}; "
                                          f"expected running variances >= 0")
        weights[key] = a
    params = {"filter_widths": widths, "channels": c, "joints_in": in_channels // 2,
              "joints_out": out_channels // 3}
    return weights, params


# ---- Writing ----------------------------------------------------------------------------

def write_weights(out, weights, params, epoch, source, serialisation, trajectory=None):
    out_dir = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(out_dir):
        raise ConversionFailure(out, f"cannot write: directory {out_dir} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(out) + ".tmp-", dir=out_dir)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT_NAME
            f.attrs["version"] = np.int32(FORMAT_VERSION)
            f.attrs["filter_widths"] = np.array(params["filter_widths"], dtype=np.int64)
            for name in ("channels", "joints_in", "joints_out"):
                f.attrs[name] = np.int64(params[name])
            f.attrs["epoch"] = np.int64(epoch)
            f.attrs["source"] = source
            f.attrs["serialisation"] = serialisation
            group = f.create_group("weights")
            for key, array in weights.items():
                group.create_dataset(key, data=array, dtype=np.float32)
            if trajectory is not None:  # model_traj: the same layout in a group of its own
                traj_weights, traj_params = trajectory
                t = f.create_group("trajectory")
                t.attrs["filter_widths"] = np.array(traj_params["filter_widths"], dtype=np.int64)
                for name in ("channels", "joints_in", "joints_out"):
                    t.attrs[name] = np.int64(traj_params[name])
                tw = t.create_group("weights")
                for key, array in traj_weights.items():
                    tw.create_dataset(key, data=array, dtype=np.float32)
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def convert(path_in, path_out):
    checkpoint, serialisation = load_checkpoint(path_in)
    state, epoch = find_state_dict(path_in, checkpoint)
    weights, params = check_layout(path_in, state)
    trajectory = None
    if "model_traj" in checkpoint:  # semi-supervised run.py checkpoints: the trajectory model
        traj_state, _ = find_state_dict(path_in, checkpoint, "model_traj")
        trajectory = check_layout(path_in, traj_state, "model_traj")
        if trajectory[1]["joints_out"] != 1:
            raise ConversionFailure(path_in, f"model_traj maps to {trajectory[1]['joints_out']} joints; "
                                             f"expected VideoPose3D's trajectory model (1 output joint)")
    write_weights(path_out, weights, params, epoch, path_in, serialisation, trajectory)
    widths = params["filter_widths"]
    print(f"wrote {path_out}: filter widths {','.join(map(str, widths))} "
          f"(R = {int(np.prod(widths))}), {params['channels']} channels, "
          f"{params['joints_in']} -> {params['joints_out']} joints, epoch {epoch}, "
          f"{serialisation} serialisation" + (", with model_traj" if trajectory else ""))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint", metavar="IN.bin", help="VideoPose3D run.py checkpoint")
    p.add_argument("out", metavar="OUT.h5", help="HDF5 weights file to write")
    args = p.parse_args(argv)
    try:
        convert(args.checkpoint, args.out)
    except ConversionFailure as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
