#!/usr/bin/python3
"""Convert VideoPose3D's public Human3.6M npz files into a liftkit-pose HDF5 file.

Inputs (as produced by VideoPose3D's data/prepare_data_*.py):
  data_3d_h36m.npz        positions_3d[subject][action] = [T, 32, 3] world frame, metres
  data_2d_h36m_<det>.npz  positions_2d[subject][action] = 4 x [T, 17, 2] pixels, cameras in
                          the order 54138969, 55011271, 58860488, 60457274; plus metadata
The 3D skeleton is reduced to Human3.6M's 17 joints. Camera parameters come from
`liftkit data cameras --json`, so the figures live in one place (data/h36m.cpp).
The on-disk layout is docs/data-format.md. Needs only numpy and h5py.

Example:
  import_videopose3d.py --3d data_3d_h36m.npz --2d data_2d_h36m_cpn_ft_h36m_dbb.npz --out h36m.h5
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import h5py
import numpy as np

FORMAT_NAME = "liftkit-pose"
FORMAT_VERSION = 1
LAYOUT = "h36m17"
FPS = 50.0  # Human3.6M's mocap and video rate

# Human3.6M's 32-joint mocap skeleton, as VideoPose3D's h36m_dataset.py defines it.
H36M32_PARENTS = [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 12,
                  16, 17, 18, 19, 20, 19, 22, 12, 24, 25, 26, 27, 28, 27, 30]
# Static or duplicate joints: the remaining 17 are the layout every 2D detector uses.
DROPPED_JOINTS = [4, 5, 9, 10, 11, 16, 20, 21, 22, 23, 24, 28, 29, 30, 31]
KEPT_JOINTS = [j for j in range(32) if j not in DROPPED_JOINTS]

# The h36m17 layout (must equal data/h36m.cpp's h36m17_skeleton()).
H36M17_NAMES = ["Hip", "RHip", "RKnee", "RFoot", "LHip", "LKnee", "LFoot", "Spine",
                "Thorax", "Neck", "Head", "LShoulder", "LElbow", "LWrist",
                "RShoulder", "RElbow", "RWrist"]
H36M17_PARENTS = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15]
H36M17_LEFT = [4, 5, 6, 11, 12, 13]
H36M17_RIGHT = [1, 2, 3, 14, 15, 16]
THORAX = 8
SHOULDERS = [11, 14]  # their 32-joint parent (13, the neck base) is dropped

# The camera order of VideoPose3D's positions_2d lists.
CAMERA_ORDER = ["54138969", "55011271", "58860488", "60457274"]


class ImportFailure(Exception):
    """A problem with the inputs; main() prints it and exits 1."""


def reduced_parents():
    """Parents of the kept joints, re-indexed, with the shoulders hung from the thorax."""
    new_index = {old: new for new, old in enumerate(KEPT_JOINTS)}
    parents = []
    for old in KEPT_JOINTS:
        p = H36M32_PARENTS[old]
        while p != -1 and p not in new_index:  # climb past dropped joints
            p = H36M32_PARENTS[p]
        parents.append(-1 if p == -1 else new_index[p])
    for s in SHOULDERS:
        parents[s] = THORAX
    return parents


def load_npz_dict(path, key, what):
    """positions_3d / positions_2d / metadata: a pickled object stored in an npz."""
    if not os.path.isfile(path):
        raise ImportFailure(f"{path}: no such file")
    try:
        npz = np.load(path, allow_pickle=True)
    except Exception as e:  # numpy raises several types for non-npz input
        raise ImportFailure(f"{path}: cannot read as npz ({e})") from None
    with npz:
        if key not in npz.files:
            raise ImportFailure(f"{path}: missing key '{key}' (found {sorted(npz.files)}); "
                                f"expected {what}")
        value = npz[key]
        metadata = npz["metadata"].item() if "metadata" in npz.files else None
    if value.dtype != object or value.shape != ():
        raise ImportFailure(f"{path}: '{key}' is a {value.dtype} array of shape {value.shape}; "
                            f"expected a pickled dict ({what})")
    value = value.item()
    if not isinstance(value, dict):
        raise ImportFailure(f"{path}: '{key}' holds a {type(value).__name__}; expected a dict")
    return value, metadata


def check_array(path, where, array, trailing, what):
    """A finite float array of shape [T, *trailing]; returns it as float32."""
    a = np.asarray(array)
    if a.ndim != 1 + len(trailing) or tuple(a.shape[1:]) != tuple(trailing) or a.shape[0] < 1:
        expected = "[T, " + ", ".join(str(t) for t in trailing) + "]"
        raise ImportFailure(f"{path}: {where}: {what} has shape {list(a.shape)}; "
                            f"expected {expected} with T >= 1")
    if not np.issubdtype(a.dtype, np.number):
        raise ImportFailure(f"{path}: {where}: {what} has dtype {a.dtype}; expected floats")
    a = a.astype(np.float32)
    if not np.isfinite(a).all():
        raise ImportFailure(f"{path}: {where}: {what} holds non-finite values")
    return a


def check_metadata(path, metadata):
    if metadata is None:
        return
    num_joints = metadata.get("num_joints")
    if num_joints is not None and int(num_joints) != len(H36M17_NAMES):
        raise ImportFailure(f"{path}: metadata num_joints = {num_joints}; expected 17 "
                            f"(Human3.6M layout, e.g. CPN or Detectron detections)")
    symmetry = metadata.get("keypoints_symmetry")
    if symmetry is not None:
        left, right = (list(map(int, side)) for side in symmetry)
        if left != H36M17_LEFT or right != H36M17_RIGHT:
            raise ImportFailure(f"{path}: metadata keypoints_symmetry = {[left, right]}; "
                                f"expected {[H36M17_LEFT, H36M17_RIGHT]} (the h36m17 layout)")


def load_cameras(liftkit):
    if not os.path.isfile(liftkit) or not os.access(liftkit, os.X_OK):
        raise ImportFailure(f"{liftkit}: no liftkit binary there (build it, or pass --liftkit PATH)")
    result = subprocess.run([liftkit, "data", "cameras", "--json"], capture_output=True, text=True)
    if result.returncode != 0:
        raise ImportFailure(f"{liftkit} data cameras --json failed (exit {result.returncode}): "
                            f"{result.stderr.strip()}")
    try:
        cameras = json.loads(result.stdout)
    except json.JSONDecodeError as e:
        raise ImportFailure(f"{liftkit} data cameras --json: not JSON ({e})") from None
    for subject, cams in cameras.items():
        ids = [c["id"] for c in cams]
        if ids != CAMERA_ORDER:
            raise ImportFailure(f"{liftkit} data cameras --json: {subject} has cameras {ids}; "
                                f"expected {CAMERA_ORDER}, the order of VideoPose3D's 2D lists")
    return cameras


def collect_2d(path, positions_2d, subject, action):
    """The 4 cameras' keypoints as one [C, T, 17, 2] array."""
    where = f"{subject}/{action}"
    views = positions_2d[subject][action]
    if not isinstance(views, (list, tuple)) and not (isinstance(views, np.ndarray) and
                                                      views.dtype == object):
        raise ImportFailure(f"{path}: {where}: positions_2d holds a {type(views).__name__}; "
                            f"expected a list of {len(CAMERA_ORDER)} arrays, one per camera")
    if len(views) != len(CAMERA_ORDER):
        raise ImportFailure(f"{path}: {where}: positions_2d has {len(views)} cameras; "
                            f"expected {len(CAMERA_ORDER)} ({', '.join(CAMERA_ORDER)})")
    views = [check_array(path, f"{where} camera {CAMERA_ORDER[c]}", v, (17, 2), "positions_2d")
             for c, v in enumerate(views)]
    lengths = [v.shape[0] for v in views]
    if len(set(lengths)) > 1:
        # keypoints_2d is one [C, T, J, 2] array: cameras share T.
        t = min(lengths)
        print(f"note: {path}: {where}: camera lengths {lengths} differ; keeping the first "
              f"{t} frames of each", file=sys.stderr)
        views = [v[:t] for v in views]
    return np.stack(views)


def select(names, wanted, what):
    if not wanted:
        return sorted(names)
    missing = [w for w in wanted if w not in names]
    if missing:
        raise ImportFailure(f"{what} has no subject(s) {missing}; it holds {sorted(names)}")
    return list(wanted)


def write_file(out, subjects, cameras, actions_by_subject):
    """Writes to a temporary file beside `out`, then renames it over `out`."""
    out_dir = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(out_dir):
        raise ImportFailure(f"{out}: cannot write: directory {out_dir} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(out) + ".tmp-", dir=out_dir)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT_NAME
            f.attrs["version"] = np.int32(FORMAT_VERSION)
            f.attrs["layout"] = LAYOUT
            f.attrs["fps"] = np.float64(FPS)
            sk = f.create_group("skeleton")
            sk.attrs["joint_names"] = H36M17_NAMES
            sk.attrs["parents"] = np.array(H36M17_PARENTS, dtype=np.int32)
            sk.attrs["joints_left"] = np.array(H36M17_LEFT, dtype=np.int32)
            sk.attrs["joints_right"] = np.array(H36M17_RIGHT, dtype=np.int32)
            for subject in subjects:
                g = f.create_group(f"subjects/{subject}")
                for cam in cameras[subject]:
                    c = g.create_group(f"cameras/{cam['id']}")
                    c.attrs["res_w"] = np.int32(cam["res_w"])
                    c.attrs["res_h"] = np.int32(cam["res_h"])
                    for key in ("focal_length", "center", "radial_distortion",
                                "tangential_distortion", "orientation", "translation"):
                        c.attrs[key] = np.array(cam[key], dtype=np.float32)
                actions = g.create_group("actions")
                for action, (kp2d, pos3d) in sorted(actions_by_subject[subject].items()):
                    a = actions.create_group(action)
                    a.attrs["cameras"] = CAMERA_ORDER
                    a.create_dataset("keypoints_2d", data=kp2d, dtype=np.float32)
                    if pos3d is not None:
                        a.create_dataset("positions_3d", data=pos3d, dtype=np.float32)
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def convert(args):
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):  # before minutes of loading, not after
        raise ImportFailure(f"{args.out}: cannot write: directory {out_dir} does not exist")
    cameras = load_cameras(args.liftkit)
    positions_2d, metadata = load_npz_dict(args.path_2d, "positions_2d",
                                           "VideoPose3D's data_2d_h36m_<detector>.npz")
    check_metadata(args.path_2d, metadata)
    positions_3d = None
    if args.path_3d:
        positions_3d, _ = load_npz_dict(args.path_3d, "positions_3d",
                                        "VideoPose3D's data_3d_h36m.npz")

    subjects = select(positions_2d.keys(), args.subjects, args.path_2d)
    if positions_3d is not None:
        select(positions_3d.keys(), subjects, args.path_3d)  # every subject needs 3D
    unknown = [s for s in subjects if s not in cameras]
    if unknown:
        raise ImportFailure(f"{args.path_2d}: subject(s) {unknown} have no Human3.6M cameras; "
                            f"known: {sorted(cameras)}")

    actions_by_subject = {}
    for subject in subjects:
        actions = {}
        names_2d = set(positions_2d[subject].keys())
        names_3d = set(positions_3d[subject].keys()) if positions_3d is not None else names_2d
        for action in sorted(names_2d ^ names_3d):
            # An action is 2D and 3D together, or the file would mix 2D-only sequences in.
            side = args.path_3d if action in names_2d else args.path_2d
            print(f"warning: {subject}/{action}: missing from {side}; skipped", file=sys.stderr)
        for action in sorted(names_2d & names_3d):
            kp2d = collect_2d(args.path_2d, positions_2d, subject, action)
            pos3d = None
            if positions_3d is not None:
                full = check_array(args.path_3d, f"{subject}/{action}",
                                   positions_3d[subject][action], (32, 3), "positions_3d")
                pos3d = np.ascontiguousarray(full[:, KEPT_JOINTS, :])
                # Human3.6M's videos and mocap differ by a few frames; the reader trims.
                if pos3d.shape[0] != kp2d.shape[1]:
                    print(f"note: {subject}/{action}: {kp2d.shape[1]} 2D frames, "
                          f"{pos3d.shape[0]} 3D frames", file=sys.stderr)
            actions[action] = (kp2d, pos3d)
        if not actions:
            raise ImportFailure(f"{args.path_2d}: {subject}: no actions to write")
        actions_by_subject[subject] = actions

    write_file(args.out, subjects, cameras, actions_by_subject)
    n_actions = sum(len(a) for a in actions_by_subject.values())
    frames = sum(kp.shape[1] for a in actions_by_subject.values() for kp, _ in a.values())
    print(f"wrote {args.out}: {len(subjects)} subjects, {n_actions} actions, {frames} frames"
          f"{'' if positions_3d is not None else ' (2D only)'}, "
          f"{os.path.getsize(args.out) / 1e6:.1f} MB")


def main(argv=None):
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--3d", dest="path_3d", help="data_3d_h36m.npz (omit for 2D-only data)")
    p.add_argument("--2d", dest="path_2d", required=True, help="data_2d_h36m_<detector>.npz")
    p.add_argument("--out", required=True, help="output liftkit-pose HDF5 file")
    p.add_argument("--liftkit", default=os.path.join(repo, "build", "cli", "liftkit"),
                   help="liftkit binary, for the camera parameters (default: %(default)s)")
    p.add_argument("--subjects", nargs="+", metavar="S",
                   help="subjects to convert, e.g. S1 S5 or S1,S5 (default: all in the 2D file)")
    args = p.parse_args(argv)
    if args.subjects:
        args.subjects = [s for item in args.subjects for s in item.split(",") if s]
    try:
        convert(args)
    except ImportFailure as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if reduced_parents() != H36M17_PARENTS:  # the two tables above must agree
    raise RuntimeError(f"internal: 32 -> 17 reduction gives parents {reduced_parents()}, "
                       f"expected {H36M17_PARENTS}")

if __name__ == "__main__":
    sys.exit(main())
