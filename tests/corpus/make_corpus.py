#!/usr/bin/python3
"""The bad-input corpus (issue 9): malformed inputs for every liftkit reader, generated from a
few small valid fixtures, with the command that reads each and what liftkit must answer.

    make_corpus.py LIFTKIT OUT_DIR   writes the fixtures and the corpus, and OUT_DIR/cases.json

tests/corpus/test_bad_inputs.py imports `make_fixtures` and `build` and runs every case.
Everything is deterministic: the fixtures come from `liftkit data synth --seed 3` and one
seeded smoke-config training; every random byte comes from numpy's PCG64 seeded per case.

A case is (name, the files it writes into its own directory, the liftkit argv, the exit code,
substrings stderr must hold). The substrings always include the file's path as given, plus the
HDF5 path, line or key when the input has one. Outputs a case names are written into its own
directory, so "nothing left behind" is: the directory holds exactly the files the case wrote.
A few cases with `code == 0` are positive controls: the unmodified fixture through the same
command, so that a corpus that refuses everything cannot pass.
"""

import io
import json
import os
import shutil
import struct
import subprocess
import sys
import zipfile
from dataclasses import dataclass, field

import h5py
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SMOKE = os.path.join(ROOT, "configs", "smoke.toml")
CAMERA = "54138969"
WALK = "/subjects/S9/actions/Walking 1"


@dataclass
class Case:
    name: str
    argv: list                      # liftkit arguments (absolute paths)
    code: int                       # expected exit code: 1 data error, 2 usage error, 0 control
    mentions: list                  # substrings stderr must contain
    reader: str                     # which reader the case aims at (for the summary)
    directory: str = ""             # the case's own directory: inputs and outputs
    written: list = field(default_factory=list)  # files the corpus wrote there
    timeout_s: float = 60.0


def run(liftkit, *args, timeout=300):
    r = subprocess.run([liftkit, *map(str, args)], capture_output=True, text=True, errors="replace",
                       timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"fixture command failed: {args}\n{r.stdout}\n{r.stderr}")
    return r


# ---------------------------------------------------------------- fixtures

def copy_subset(src, dst, subjects, actions, drop_joint=None):
    """A smaller liftkit-pose file: only `subjects` and `actions`; `drop_joint` removes one leaf
    joint (and its left/right pair) to make a file of another joint count."""
    with h5py.File(src, "r") as f, h5py.File(dst, "w") as g:
        for k, v in f.attrs.items():
            g.attrs[k] = v
        sk = g.create_group("skeleton")
        for k, v in f["skeleton"].attrs.items():
            sk.attrs[k] = v
        if drop_joint is not None:
            names = list(f["skeleton"].attrs["joint_names"])
            parents = list(f["skeleton"].attrs["parents"])
            assert drop_joint == len(parents) - 1 and drop_joint not in parents
            left = list(f["skeleton"].attrs["joints_left"])
            right = list(f["skeleton"].attrs["joints_right"])
            pairs = [(a, b) for a, b in zip(left, right) if drop_joint not in (a, b)]
            sk.attrs["joint_names"] = names[:-1]
            sk.attrs["parents"] = np.asarray(parents[:-1], "i4")
            sk.attrs["joints_left"] = np.asarray([a for a, _ in pairs], "i4")
            sk.attrs["joints_right"] = np.asarray([b for _, b in pairs], "i4")
        for s in subjects:
            f.copy(f[f"subjects/{s}/cameras"], g.require_group(f"subjects/{s}"), "cameras")
            for a in actions:
                src_a = f[f"subjects/{s}/actions/{a}"]
                dst_a = g.create_group(f"subjects/{s}/actions/{a}")
                for k, v in src_a.attrs.items():
                    dst_a.attrs[k] = v
                for k, ds in src_a.items():
                    data = ds[...]
                    if drop_joint is not None:
                        data = np.delete(data, drop_joint, axis=data.ndim - 2 if k != "confidence_2d" else 2)
                    dst_a.create_dataset(k, data=data)


def make_fixtures(liftkit, base):
    """Valid inputs of every kind, in `base`: {name: path}. About 10 s on 2 cores."""
    os.makedirs(base, exist_ok=True)
    p = {k: os.path.join(base, v) for k, v in {
        "train": "train.h5", "data": "small.h5", "data16": "small16.h5", "train16": "train16.h5",
        "run": "run", "run_ga": "run_ga", "run16": "run16", "pred": "pred.h5", "bvh": "motion.bvh",
        "alphapose": "alphapose.json", "plan": "plan.toml", "config": "tiny.toml"}.items()}
    run(liftkit, "data", "synth", "--out", p["train"], "--subjects", "S1,S9", "--frames", 40, "--seed", 3)
    copy_subset(p["train"], p["data"], ["S9"], ["Walking 1", "Eating 1"])
    copy_subset(p["train"], p["train16"], ["S1", "S9"], ["Walking 1", "Eating 1", "Phoning 1"], drop_joint=16)
    copy_subset(p["train"], p["data16"], ["S9"], ["Walking 1"], drop_joint=16)
    tiny = ["--set", "train.epochs=1", "--set", "model.channels=8", "--set", 'data.subjects_train=["S1"]',
            "--set", 'data.subjects_test=["S9"]']
    run(liftkit, "--threads", 1, "train", "--config", "smoke", "--data", p["train"], "--out", p["run"], *tiny)
    run(liftkit, "--threads", 1, "train", "--config", "graph_attention_27f", "--data", p["train"],
        "--out", p["run_ga"], *tiny)
    run(liftkit, "--threads", 1, "train", "--config", "smoke", "--data", p["train16"], "--out", p["run16"], *tiny)
    p["checkpoint"] = os.path.join(p["run"], "best.pt")
    run(liftkit, "--threads", 1, "eval", "--checkpoint", p["checkpoint"], "--data", p["data"], "--subjects",
        "S9", "--no-tta", "--save-predictions", p["pred"])
    run(liftkit, "bvh", "--positions", p["data"], "--subject", "S9", "--action", "Walking 1", "--out", p["bvh"])
    rng = np.random.Generator(np.random.PCG64(7))
    detections = []
    for t in range(30):
        k = np.concatenate([rng.uniform(300, 700, (17, 2)), rng.uniform(0.6, 1.0, (17, 1))], axis=1)
        detections.append({"image_id": f"{t:06d}.jpg", "category_id": 1, "idx": 1,
                           "keypoints": [round(float(v), 3) for v in k.reshape(-1)], "score": 2.5})
    with open(p["alphapose"], "w") as f:
        json.dump(detections, f)
    with open(p["config"], "w") as f:
        f.write(TINY_CONFIG)
    with open(p["plan"], "w") as f:
        f.write(PLAN)
    return p


# A config that trains in about a second when it is valid (the controls never train: every
# config case either fails while loading or is a control run with --stop-after 0).
TINY_CONFIG = """\
description = "corpus base config"

[model]
family = "videopose3d"
channels = 8

[data]
subjects_train = ["S1"]
subjects_test = ["S9"]

[synth]
subjects = ["S1", "S9"]
frames = 30

[train]
epochs = 1
batch_size = 256
"""

PLAN = """\
description = "corpus base plan"
runs = ["a", "b"]

[shared]
set = ["train.epochs=1", "synth.frames=30", 'synth.subjects=["S1", "S9"]',
       'data.subjects_train=["S1"]', 'data.subjects_test=["S9"]']

[a]
config = "smoke"
label = "A"
set = ["model.channels=8"]

[b]
config = "smoke"
set = ["model.channels=16"]
"""


# ---------------------------------------------------------------- helpers

# Run only with full=True (LIFTKIT_CORPUS_FULL=1): variants of a default case through the same
# code path, and the slow ones (import starts python3 with torch; a resume that trains). Every
# liftkit start costs about 1 CPU-second of LibTorch loading, so the default corpus is kept
# to about 170 cases (about a minute on 2 idle cores).
EXTENDED = {
    "root_format_two_strings", "root_version_float", "root_fps_inf", "root_fps_array", "root_fps_string",
    "skeleton_names_int", "skeleton_self_parent", "skeleton_no_joint_names", "camera_center_string",
    "camera_no_distortion", "camera_res_string", "action_cameras_int", "kp_string", "kp_rank5", "kp_3_coords",
    "kp_inf", "kp_huge_rank", "pos_int", "pos_zero_frames", "pos_rank2", "name_subject_c1_control",
    "name_action_trailing_space", "file_truncated_8_bytes", "file_truncated_last_byte", "file_text",
    "bvh_kp_nan", "bvh_camera_zero_quaternion", "bvh_kp_huge_shape", "infer_camera_zero_quaternion",
    "infer_kp_huge_shape", "train_camera_zero_quaternion", "train_kp_huge_shape", "train_kp_nan",
    "control_bvh", "pred_version_9", "pred_rank3", "pred_cameras_mismatch",
    "config_channels_bool", "config_int_bad_underscore", "config_string_bad_escape", "config_float_bad_exponent",
    "config_lr_inf", "config_filter_widths_nested", "config_array_of_tables", "config_channels_inline_table",
    "config_table_header_unclosed", "config_nul_byte", "config_channels_date",
    "set_huge_int", "set_table_value", "set_empty", "set_subset_two", "set_no_key", "set_trailing_garbage",
    "shorthand_downsample_huge", "shorthand_subset_zero",
    "ckpt_import_liftkit_checkpoint_as_videopose3d", "ckpt_truncated_1pct", "ckpt_truncated_99pct",
    "ckpt_zip_missing_version", "ckpt_onnx_zero_length", "ckpt_text", "ckpt_pytorch_tensor",
    "ckpt_flipped_byte_in_data_pkl", "resume_zero_length",
    "plan_run_name_dotdot", "plan_runs_ints", "plan_shared_unknown_key", "plan_label_not_string",
    "plan_config_not_string", "plan_set_no_equals",
    "alphapose_keypoints_nested", "alphapose_keypoints_null", "alphapose_image_id_number",
    "alphapose_list_of_numbers", "alphapose_invalid_utf8",
    "bvh_channels_count_long", "bvh_frames_overflow", "bvh_frame_time_negative", "bvh_value_huge",
    "bvh_truncated_hierarchy", "bvh_nul_bytes", "bvh_frames_text", "bvh_offset_nan", "bvh_extra_brace",
    "control_config_empty",  # trains nothing but synthesizes the default data: 10+ s
    # Moved here to keep the default run near a minute (same readers, same code paths):
    "config_channels_float", "config_channels_missing_value", "config_channels_twice", "config_filter_widths_empty",
    "config_subjects_not_array", "config_epochs_negative", "config_batch_size_zero", "config_string_unterminated",
    "config_lr_nan", "bvh_no_root", "bvh_unbalanced_braces", "bvh_channels_negative", "bvh_offset_two_numbers",
    "bvh_frames_negative", "bvh_frames_fewer_than_rows", "bvh_value_nan", "bvh_frame_time_nan",
    "alphapose_not_json", "alphapose_truncated", "alphapose_object_not_list", "alphapose_no_image_id",
    "alphapose_keypoints_not_list", "alphapose_huge_frame_id_digits", "plan_runs_not_array", "plan_run_name_shared",
    "plan_table_not_a_run", "plan_set_bad_value", "plan_set_not_array", "plan_binary_garbage",
    "ckpt_truncated_10pct", "ckpt_truncated_90pct", "ckpt_onnx_truncated", "ckpt_hdf5_file",
    "root_no_version", "root_fps_negative", "root_format_int", "skeleton_no_parents", "skeleton_parents_empty",
    "skeleton_names_short", "camera_no_res_w", "camera_translation_inf", "camera_orientation_3",
    "action_cameras_three", "kp_int", "kp_scalar", "kp_is_group", "pos_16_joints", "conf_wrong_shape",
    "name_camera_control", "file_truncated_superblock", "file_truncated_at_2kb", "file_signature_flipped",
    "eval_camera_zero_quaternion", "subject_no_actions", "set_no_value", "set_bad_int", "set_unterminated_array",
}


class Builder:
    def __init__(self, root, fixtures, full):
        self.root, self.fx, self.cases, self.full = root, fixtures, [], full

    def case(self, name, reader, argv_of, code, mentions, files=(), timeout_s=60.0):
        """`files`: [(file name, bytes or callable(path))]; `argv_of(dir, paths)` builds the argv
        from the case directory and the written paths (in `files` order); `mentions` may be a
        callable of the same arguments."""
        assert not any(c.name == name for c in self.cases), name
        if name in EXTENDED and not self.full:
            return
        d = os.path.join(self.root, name)
        os.makedirs(d)
        paths = []
        for fname, content in files:
            path = os.path.join(d, fname)
            if callable(content):
                content(path)
            else:
                with open(path, "wb") as f:
                    f.write(content)
            paths.append(path)
        argv = argv_of(d, paths)
        m = mentions(d, paths) if callable(mentions) else mentions
        self.cases.append(Case(name, [str(a) for a in argv], code, list(m), reader, d,
                               sorted(os.listdir(d)), timeout_s))


def seeded(name):
    """A generator seeded by the case name: the same bytes every run, different per case."""
    return np.random.Generator(np.random.PCG64(int.from_bytes(name.encode(), "little") % (2**63)))


def edited_h5(src, edit):
    def write(path):
        shutil.copyfile(src, path)
        with h5py.File(path, "r+") as f:
            edit(f)
    return write


def replace_dataset(group_path, name, make):
    """Edit: replace dataset `name` in `group_path` by `make(old_array, group)`."""
    def edit(f):
        g = f[group_path]
        old = g[name][...] if name in g else None
        if name in g:
            del g[name]
        make(old, g)
    return edit


def set_attr(path, name, value):
    def edit(f):
        f[path].attrs[name] = value
    return edit


def del_attr(path, name):
    def edit(f):
        del f[path].attrs[name]
    return edit


def read(path):
    with open(path, "rb") as f:
        return f.read()


def flipped(data, at, mask=0xFF):
    b = bytearray(data)
    b[at] ^= mask
    return bytes(b)


def rezip(src, dst, drop=(), add=(), replace=None):
    """Copies the zip `src` to `dst`, stored (as LibTorch writes it), without the entries in
    `drop`, with (name, bytes) entries `add` appended, and entries `replace`d by name."""
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as out:
        for info in z.infolist():
            if info.filename in drop:
                continue
            data = z.read(info.filename)
            if replace and info.filename in replace:
                data = replace[info.filename]
            out.writestr(info, data)
        for name, data in add:
            out.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), data)


# ---------------------------------------------------------------- liftkit-pose HDF5

def hdf5_cases(b):
    fx = b.fx
    src = fx["data"]
    inspect = lambda d, p: ["data", "inspect", p[0]]  # noqa: E731

    def h5(name, edit, mentions, code=1, argv=inspect, source=None):
        source = source or (fx["train"] if name.startswith("train_") else src)
        b.case(name, "hdf5", argv, code, lambda d, p: [p[0], *mentions], [("data.h5", edited_h5(source, edit))])

    # Root attributes.
    h5("root_no_format", del_attr("/", "format"), ["'format'", "liftkit-pose"])
    h5("root_format_other", set_attr("/", "format", "liftkit-posture"), ["'format'", "liftkit-posture"])
    h5("root_format_int", set_attr("/", "format", 7), ["'format'", "integer"])
    h5("root_format_two_strings", set_attr("/", "format", ["liftkit-pose", "x"]), ["'format'", "one string"])
    h5("root_no_version", del_attr("/", "version"), ["'version'"])
    h5("root_version_2", set_attr("/", "version", 2), ["'version' is 2"])
    h5("root_version_string", set_attr("/", "version", "1"), ["'version'", "string"])
    h5("root_version_float", set_attr("/", "version", 1.5), ["'version'", "floating-point"])
    h5("root_version_huge", set_attr("/", "version", np.int64(2**40)), ["'version'", "int32"])
    h5("root_no_fps", del_attr("/", "fps"), ["'fps'"])
    h5("root_fps_zero", set_attr("/", "fps", 0.0), ["'fps'", "> 0"])
    h5("root_fps_negative", set_attr("/", "fps", -50.0), ["'fps'", "> 0"])
    h5("root_fps_nan", set_attr("/", "fps", np.nan), ["'fps'", "> 0"])
    h5("root_fps_inf", set_attr("/", "fps", np.inf), ["'fps'", "> 0"])
    h5("root_fps_string", set_attr("/", "fps", "fifty"), ["'fps'", "string"])
    h5("root_fps_array", set_attr("/", "fps", np.array([50.0, 25.0])), ["'fps'", "one number"])
    h5("root_no_layout", del_attr("/", "layout"), ["'layout'"])
    h5("root_layout_empty", set_attr("/", "layout", ""), ["'layout'", "empty"])

    # Skeleton.
    def no_skeleton(f):
        del f["skeleton"]
    h5("skeleton_missing", no_skeleton, ["/skeleton", "missing group"])

    def skeleton_dataset(f):
        del f["skeleton"]
        f.create_dataset("skeleton", data=np.zeros(3))
    h5("skeleton_is_dataset", skeleton_dataset, ["/skeleton", "not a group"])
    h5("skeleton_no_parents", del_attr("skeleton", "parents"), ["/skeleton", "'parents'"])
    h5("skeleton_no_joint_names", del_attr("skeleton", "joint_names"), ["/skeleton", "'joint_names'"])
    h5("skeleton_parents_float", set_attr("skeleton", "parents", np.arange(17, dtype="f4") - 1),
       ["/skeleton", "'parents'", "floating-point"])
    h5("skeleton_parents_empty", set_attr("skeleton", "parents", np.zeros(0, "i4")), ["/skeleton", "'parents'"])
    p = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15], "i4")
    h5("skeleton_two_roots", set_attr("skeleton", "parents", np.where(np.arange(17) == 7, -1, p)),
       ["/skeleton", "2 roots"])
    # 7 -> 10 -> 9 -> 8 -> 7: one root (0), and a loop the joints above 7 never leave.
    h5("skeleton_cycle", set_attr("skeleton", "parents", np.where(np.arange(17) == 7, 10, p).astype("i4")),
       ["/skeleton", "cycle"])
    h5("skeleton_parent_out_of_range", set_attr("skeleton", "parents", np.where(np.arange(17) == 3, 40, p)
                                                .astype("i4")), ["/skeleton", "entry 3 is 40"])
    h5("skeleton_self_parent", set_attr("skeleton", "parents", np.where(np.arange(17) == 5, 5, p).astype("i4")),
       ["/skeleton", "entry 5 is 5"])
    h5("skeleton_names_short", set_attr("skeleton", "joint_names", ["Hip"] * 16), ["/skeleton", "16 names"])
    h5("skeleton_left_right_unpaired", set_attr("skeleton", "joints_left", np.array([4, 5], "i4")),
       ["/skeleton", "'joints_left' has 2 entries"])
    h5("skeleton_left_out_of_range", set_attr("skeleton", "joints_left", np.array([4, 5, 6, 11, 12, 99], "i4")),
       ["/skeleton", "'joints_left' entry 5 is 99"])
    h5("skeleton_names_int", set_attr("skeleton", "joint_names", np.arange(17)), ["/skeleton", "'joint_names'"])

    # Subjects and cameras.
    def no_subjects(f):
        del f["subjects"]
    h5("subjects_missing", no_subjects, ["/subjects", "missing group"])

    def subject_dataset(f):
        del f["subjects/S9"]
        f.create_dataset("subjects/S9", data=np.zeros(2))
    h5("subject_is_dataset", subject_dataset, ["/subjects/S9", "not a group"])

    def no_cameras(f):
        del f["subjects/S9/cameras"]
    h5("subject_no_cameras", no_cameras, ["/subjects/S9/cameras", "missing group"])

    def no_actions(f):
        del f["subjects/S9/actions"]
    h5("subject_no_actions", no_actions, ["/subjects/S9/actions", "missing group"])
    cam = f"subjects/S9/cameras/{CAMERA}"
    cam_at = "/" + cam
    h5("camera_no_res_w", del_attr(cam, "res_w"), [cam_at, "'res_w'"])
    h5("camera_res_zero", set_attr(cam, "res_w", 0), [cam_at, "'res_w'", "positive"])
    h5("camera_res_string", set_attr(cam, "res_h", "1002"), [cam_at, "'res_h'", "string"])
    h5("camera_orientation_3", set_attr(cam, "orientation", np.array([1, 0, 0], "f4")),
       [cam_at, "'orientation'", "expected 4 numbers"])
    h5("camera_orientation_zero", set_attr(cam, "orientation", np.zeros(4, "f4")),
       [cam_at, "'orientation'", "unit quaternion"])
    h5("camera_orientation_nan", set_attr(cam, "orientation", np.array([np.nan, 0, 0, 1], "f4")),
       [cam_at, "'orientation'", "finite"])
    h5("camera_translation_inf", set_attr(cam, "translation", np.array([0, np.inf, 0], "f4")),
       [cam_at, "'translation'", "finite"])
    h5("camera_focal_negative", set_attr(cam, "focal_length", np.array([-1145, 1145], "f4")),
       [cam_at, "'focal_length'", "positive"])
    h5("camera_center_string", set_attr(cam, "center", ["512", "515"]), [cam_at, "'center'", "string"])
    h5("camera_no_distortion", del_attr(cam, "radial_distortion"), [cam_at, "'radial_distortion'"])

    # Actions: attributes and datasets.
    act = WALK[1:]
    kp_at = WALK + "/keypoints_2d"
    pos_at = WALK + "/positions_3d"
    h5("action_no_cameras_attr", del_attr(act, "cameras"), [WALK, "'cameras'"])
    h5("action_cameras_empty", set_attr(act, "cameras", np.array([], dtype=h5py.string_dtype())),
       [WALK, "'cameras'", "empty"])
    h5("action_cameras_unknown", set_attr(act, "cameras", ["54138969", "55011271", "58860488", "99999999"]),
       [WALK, "'99999999'", "does not exist"])
    h5("action_cameras_twice", set_attr(act, "cameras", ["54138969", "54138969", "58860488", "60457274"]),
       [WALK, "'54138969' twice"])
    h5("action_cameras_int", set_attr(act, "cameras", np.arange(4)), [WALK, "'cameras'", "integer"])
    h5("action_cameras_three", set_attr(act, "cameras", ["54138969", "55011271", "58860488"]),
       [kp_at, "3 ("])
    h5("kp_missing", replace_dataset(act, "keypoints_2d", lambda old, g: None), [kp_at, "missing dataset"])
    h5("kp_int", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=old.astype("i4"))), [kp_at, "floating-point", "integer"])
    h5("kp_string", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=np.array(["a", "b"], dtype=h5py.string_dtype()))), [kp_at, "string"])
    h5("kp_rank3", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=old[0])), [kp_at, "rank 4"])
    h5("kp_rank5", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=old[None])), [kp_at, "rank 4"])
    h5("kp_scalar", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=np.float32(1))), [kp_at, "rank 4"])
    h5("kp_16_joints", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=old[:, :, :16])), [kp_at, "J=17", "[4, 40, 16, 2]"])
    h5("kp_3_coords", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=np.concatenate([old, old[..., :1]], axis=3))), [kp_at, "[4, 40, 17, 3]"])
    h5("kp_zero_frames", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=old[:, :0])), [kp_at, "no frames"])
    h5("kp_nan", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=np.where(np.arange(old.size).reshape(old.shape) == 1000, np.nan, old))),
       [kp_at, "frame", "nan", "finite"])
    h5("kp_inf", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=np.where(np.arange(old.size).reshape(old.shape) == 5, -np.inf, old))),
       [kp_at, "camera '54138969', frame 0, joint 2", "-inf"])
    h5("kp_is_group", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_group("keypoints_2d")),
       [kp_at])
    h5("kp_huge_shape", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", shape=(4, 10**9, 17, 2), dtype="f4")), [kp_at, "the limit is"])
    h5("kp_huge_rank", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", shape=(2**20,) * 6, dtype="f4", chunks=(1,) * 6)), [kp_at, "the limit is"])
    h5("kp_unwritten", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", shape=(4, 10**5, 17, 2), dtype="f4")), [kp_at, "but the file stores 0 bytes"])
    h5("kp_compound", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
        "keypoints_2d", data=np.zeros((4, 40, 17), dtype=[("x", "f4"), ("y", "f4")]))), [kp_at, "compound"])
    h5("kp_dangling_soft_link", replace_dataset(act, "keypoints_2d", lambda old, g: g.__setitem__(
        "keypoints_2d", h5py.SoftLink("/nowhere"))), [kp_at])
    h5("kp_external_link", replace_dataset(act, "keypoints_2d", lambda old, g: g.__setitem__(
        "keypoints_2d", h5py.ExternalLink("missing_other_file.h5", "/kp"))), [kp_at])
    h5("pos_16_joints", replace_dataset(act, "positions_3d", lambda old, g: g.create_dataset(
        "positions_3d", data=old[:, :16])), [pos_at, "J=17"])
    h5("pos_rank2", replace_dataset(act, "positions_3d", lambda old, g: g.create_dataset(
        "positions_3d", data=old.reshape(40, -1))), [pos_at, "[40, 51]"])
    h5("pos_nan", replace_dataset(act, "positions_3d", lambda old, g: g.create_dataset(
        "positions_3d", data=np.full_like(old, np.nan))), [pos_at, "frame 0, joint 0", "nan"])
    h5("pos_int", replace_dataset(act, "positions_3d", lambda old, g: g.create_dataset(
        "positions_3d", data=old.astype("i8"))), [pos_at, "integer"])
    h5("pos_ten_frames_short", replace_dataset(act, "positions_3d", lambda old, g: g.create_dataset(
        "positions_3d", data=old[:30])), [WALK, "keypoints_2d has 40 frames but positions_3d has 30"])
    h5("pos_zero_frames", replace_dataset(act, "positions_3d", lambda old, g: g.create_dataset(
        "positions_3d", data=old[:0])), [pos_at, "no frames"])
    h5("conf_out_of_range", replace_dataset(act, "confidence_2d", lambda old, g: g.create_dataset(
        "confidence_2d", data=np.full((4, 40, 17), 1.5, "f4"))), [WALK + "/confidence_2d", "1.5", "[0, 1]"])
    h5("conf_wrong_shape", replace_dataset(act, "confidence_2d", lambda old, g: g.create_dataset(
        "confidence_2d", data=np.ones((4, 39, 17), "f4"))), [WALK + "/confidence_2d", "[4, 39, 17]"])
    h5("kp_flipped_to_nan", lambda f: None, [kp_at, "nan"])  # rewritten below (raw byte edit)

    # Odd names.
    def rename(path, old, new):
        def edit(f):
            f[path].move(old, new)
        return edit
    h5("name_action_tab", rename("subjects/S9/actions", "Walking 1", "Walk\ting 1"),
       ["/subjects/S9/actions", "action name", "a tab", "Walk\\ting 1"])
    h5("name_action_trailing_space", rename("subjects/S9/actions", "Walking 1", "Walking 1 "),
       ["/subjects/S9/actions", "ends with a space"])
    h5("name_action_invalid_utf8", rename("subjects/S9/actions", "Walking 1", b"Walk\xc3( 1"),
       ["/subjects/S9/actions", "not valid UTF-8", "Walk\\xc3( 1"])
    h5("name_subject_newline", rename("subjects", "S9", "S\n9"), ["/subjects", "subject name", "a newline"])
    h5("name_camera_control", rename("subjects/S9/cameras", CAMERA, "5413\x078969"),
       ["/subjects/S9/cameras", "camera name", "U+0007"])
    h5("name_subject_c1_control", rename("subjects", "S9", "S\u00859"), ["/subjects", "U+0085"])

    # Whole-file damage.
    good = read(src)
    files = [("empty", b"", ["not an HDF5 file"]),
             ("text", b"subject,action,frame\nS9,Walking,0\n", ["not an HDF5 file"]),
             ("random_bytes", seeded("random_bytes").integers(0, 256, 4096, dtype=np.uint8).tobytes(),
              ["not an HDF5 file"]),
             ("signature_flipped", flipped(good, 1), ["not an HDF5 file"]),
             ("truncated_8_bytes", good[:8], []),
             ("truncated_superblock", good[:96], []),
             ("truncated_at_2kb", good[:2048], []),
             ("truncated_at_half", good[:len(good) // 2], []),
             ("truncated_last_byte", good[:-1], []),
             ("superblock_byte_flipped", flipped(good, 13), [])]
    for name, data, mentions in files:
        b.case(f"file_{name}", "hdf5", inspect, 1, lambda d, p, m=mentions: [p[0], *m], [("data.h5", data)])
    b.case("file_is_directory", "hdf5", lambda d, p: ["data", "inspect", d], 1, lambda d, p: [d, "directory"])
    b.case("file_missing", "hdf5", lambda d, p: ["data", "inspect", os.path.join(d, "absent.h5")], 1,
           lambda d, p: [os.path.join(d, "absent.h5"), "no such file"])
    b.case("file_predictions_not_dataset", "hdf5", lambda d, p: ["data", "inspect", fx["pred"]], 1,
           [fx["pred"], "'format'", "liftkit-pose-predictions"])

    # The same damage through the other commands that read a dataset.
    ckpt = fx["checkpoint"]
    readers = {
        "eval": lambda d, p: ["--threads", 1, "eval", "--checkpoint", ckpt, "--data", p[0], "--subjects", "S9",
                              "--no-tta", "--json", os.path.join(d, "out.json"),
                              "--save-predictions", os.path.join(d, "out.h5")],
        "train": lambda d, p: ["--threads", 1, "train", "--config", fx["config"], "--data", p[0],
                               "--out", os.path.join(d, "run")],
        "bvh": lambda d, p: ["bvh", "--positions", p[0], "--subject", "S9", "--action", "Walking 1",
                             "--out", os.path.join(d, "out.bvh")],
        "infer": lambda d, p: ["--threads", 1, "infer", "--checkpoint", ckpt, "--keypoints", p[0], "--subject",
                               "S9", "--action", "Walking 1", "--camera", CAMERA, "--out",
                               os.path.join(d, "out.bvh")],
    }
    for reader, argv in readers.items():
        h5(f"{reader}_kp_nan", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
            "keypoints_2d", data=np.where(np.arange(old.size).reshape(old.shape) == 7, np.nan, old))),
           [kp_at, "nan"], argv=argv)
        h5(f"{reader}_camera_zero_quaternion", set_attr(cam, "orientation", np.zeros(4, "f4")),
           [cam_at, "unit quaternion"], argv=argv)
        h5(f"{reader}_kp_huge_shape", replace_dataset(act, "keypoints_2d", lambda old, g: g.create_dataset(
            "keypoints_2d", shape=(4, 10**9, 17, 2), dtype="f4")), [kp_at, "the limit is"], argv=argv)
        whole = read(fx["train"]) if reader == "train" else good
        b.case(f"{reader}_truncated", "hdf5", argv, 1, lambda d, p: [p[0]], [("data.h5", whole[:len(whole) // 3])])
    # 2D only where 3D is needed.
    h5("eval_2d_only", lambda f: [f[f"subjects/S9/actions/{a}"].__delitem__("positions_3d")
                                  for a in ("Walking 1", "Eating 1")], ["3D"], argv=readers["eval"])
    h5("bvh_2d_only", replace_dataset(act, "positions_3d", lambda old, g: None), ["no positions_3d"],
       argv=readers["bvh"])
    # Another joint count than the checkpoint's, both ways.
    b.case("eval_16_joint_data_17_joint_model", "hdf5", lambda d, p: readers["eval"](d, [fx["data16"]]), 1,
           [fx["data16"], "17", "16 joints"])
    b.case("eval_17_joint_data_16_joint_model", "checkpoint", lambda d, p: [
        "--threads", 1, "eval", "--checkpoint", os.path.join(fx["run16"], "best.pt"), "--data", fx["data"],
        "--subjects", "S9", "--no-tta", "--json", os.path.join(d, "out.json")], 1,
        [os.path.join(fx["run16"], "best.pt"), "16", "17 joints"])
    b.case("infer_16_joint_data", "hdf5", lambda d, p: readers["infer"](d, [fx["data16"]]), 1,
           [fx["data16"], "16 joints"])
    b.case("eval_no_sequences_for_subject", "hdf5", lambda d, p: [
        "--threads", 1, "eval", "--checkpoint", ckpt, "--data", fx["data"], "--subjects", "S11", "--no-tta"], 1,
        [fx["data"], "S11"])

    # Controls: the fixture through every command.
    b.case("control_inspect", "control", lambda d, p: ["data", "inspect", src], 0, [])
    for reader, argv in readers.items():
        if reader != "train":  # a control train would take seconds; test_train_eval covers it
            b.case(f"control_{reader}", "control", lambda d, p, a=argv: a(d, [src]), 0, [])


def raw_flip_case(b):
    """A byte of the stored keypoints flipped to 0xFF 0xFF: the float becomes NaN, which the
    reader must find (HDF5 stores no checksum of raw data)."""
    c = next(c for c in b.cases if c.name == "kp_flipped_to_nan")
    path = os.path.join(c.directory, "data.h5")
    with h5py.File(path, "r") as f:
        ds = f[WALK + "/keypoints_2d"]
        offset = ds.id.get_offset() + 4 * 123 + 2  # the high bytes of value 123 (frame 0, joint 10, y)
    with open(path, "r+b") as f:
        f.seek(offset)
        f.write(b"\xff\xff")


# ---------------------------------------------------------------- predictions HDF5

def predictions_cases(b):
    fx = b.fx
    src = fx["pred"]
    argv = lambda d, p: ["bvh", "--positions", p[0], "--out", os.path.join(d, "out.bvh")]  # noqa: E731
    with h5py.File(src, "r") as f:
        actions = []
        f.visit(lambda n: actions.append(n) if n.endswith("predictions_3d") else None)
    first = actions[0]
    grp = first.rsplit("/", 1)[0]

    def keep_one(f):  # a single subject/action, so that bvh needs no --subject/--action
        for n in actions[1:]:
            del f[n.rsplit("/", 1)[0]]

    def pred(name, edit, mentions):
        def both(f):
            keep_one(f)
            edit(f)
        b.case(name, "predictions", argv, 1, lambda d, p: [p[0], *mentions], [("pred.h5", edited_h5(src, both))])

    pred("pred_no_format", del_attr("/", "format"), ["'format'"])
    pred("pred_version_9", set_attr("/", "version", 9), ["'version' is 9"])
    pred("pred_missing_predictions", replace_dataset(grp, "predictions_3d", lambda old, g: None),
         ["/" + grp, "predictions_3d"])
    pred("pred_rank3", replace_dataset(grp, "predictions_3d", lambda old, g: g.create_dataset(
        "predictions_3d", data=old[0])), ["/" + grp, "predictions_3d"])
    pred("pred_nan", replace_dataset(grp, "predictions_3d", lambda old, g: g.create_dataset(
        "predictions_3d", data=np.full_like(old, np.nan))), ["/" + grp + "/predictions_3d", "NaN"])
    pred("pred_cameras_mismatch", set_attr(grp, "cameras", ["a", "b", "c", "d", "e"]), ["/" + grp, "cameras"])
    pred("pred_16_joints", replace_dataset(grp, "predictions_3d", lambda old, g: g.create_dataset(
        "predictions_3d", data=old[:, :, :16])), ["/" + grp])
    pred("pred_huge_shape", replace_dataset(grp, "predictions_3d", lambda old, g: g.create_dataset(
        "predictions_3d", shape=(4, 10**9, 17, 3), dtype="f4")), ["/" + grp + "/predictions_3d", "the limit is"])
    b.case("pred_truncated", "predictions", argv, 1, lambda d, p: [p[0]], [("pred.h5", read(src)[:4000])])
    b.case("control_bvh_from_predictions", "control", lambda d, p: [
        "bvh", "--positions", src, "--subject", "S9", "--action", "Walking 1", "--camera", CAMERA,
        "--out", os.path.join(d, "out.bvh")], 0, [])


# ---------------------------------------------------------------- TOML configs and --set

def config_cases(b):
    fx = b.fx
    base = TINY_CONFIG
    lines = base.splitlines()
    line_of = lambda text: next(i + 1 for i, s in enumerate(lines) if s.startswith(text))  # noqa: E731
    train = lambda d, p: ["--threads", 1, "train", "--config", p[0], "--out", os.path.join(d, "run"),  # noqa: E731
                          "--stop-after", 0]

    def cfg(name, text, mentions, code=1, at_line=None):
        data = text if isinstance(text, bytes) else text.encode()
        def m(d, p):
            where = f"{p[0]}:{at_line}" if at_line else p[0]
            return [where, *mentions]
        b.case(f"config_{name}", "toml", train, code, m, [("config.toml", data)])

    ch = line_of("channels")
    sub = base.replace
    cfg("unknown_key", sub("channels = 8", "channels = 8\nchanels = 8"), ["chanels", "valid keys"], at_line=ch + 1)
    cfg("unknown_table", base + "\n[modle]\nchannels = 8\n", ["modle"])
    cfg("channels_string", sub("channels = 8", 'channels = "eight"'), ["channels"], at_line=ch)
    cfg("channels_float", sub("channels = 8", "channels = 8.5"), ["channels"], at_line=ch)
    cfg("channels_huge_int", sub("channels = 8", "channels = 99999999999999999999999"), ["channels"], at_line=ch)
    cfg("channels_1e9", sub("channels = 8", "channels = 1000000000"), ["channels"], at_line=ch)
    cfg("channels_negative", sub("channels = 8", "channels = -8"), ["channels"], at_line=ch)
    cfg("channels_bool", sub("channels = 8", "channels = true"), ["channels"], at_line=ch)
    cfg("channels_date", sub("channels = 8", "channels = 1979-05-27"), [], at_line=ch)
    cfg("channels_missing_value", sub("channels = 8", "channels ="), [], at_line=ch)
    cfg("channels_twice", sub("channels = 8", "channels = 8\nchannels = 16"), ["channels"], at_line=ch + 1)
    cfg("channels_inline_table", sub("channels = 8", "channels = { a = 1 }"), ["channels"], at_line=ch)
    cfg("filter_widths_mixed", sub("channels = 8", 'channels = 8\nfilter_widths = [3, "3"]'),
        ["filter_widths"], at_line=ch + 1)
    # The parser reports where it notices (the next line's "[data]"), so only the file is required.
    cfg("filter_widths_unterminated", sub("channels = 8", "channels = 8\nfilter_widths = [3, 3,"), [])
    cfg("filter_widths_empty", sub("channels = 8", "channels = 8\nfilter_widths = []"), ["filter_widths"],
        at_line=ch + 1)
    cfg("filter_widths_huge", sub("channels = 8", "channels = 8\nfilter_widths = [3, 99999999]"),
        ["filter_widths"], at_line=ch + 1)
    cfg("filter_widths_nested", sub("channels = 8", "channels = 8\nfilter_widths = [[3], [3]]"),
        ["filter_widths"], at_line=ch + 1)
    cfg("nested_200_levels", sub("channels = 8", "channels = 8\nfilter_widths = " + "[" * 200 + "]" * 200),
        ["nested more than"], at_line=ch + 1)
    cfg("family_unknown", sub('family = "videopose3d"', 'family = "videopose4d"'), ["videopose4d", "videopose3d"],
        at_line=line_of("family"))
    cfg("lr_nan", sub("batch_size = 256", "batch_size = 256\nlr = nan"), ["lr"], at_line=line_of("batch_size") + 1)
    cfg("lr_inf", sub("batch_size = 256", "batch_size = 256\nlr = inf"), ["lr"], at_line=line_of("batch_size") + 1)
    cfg("epochs_negative", sub("epochs = 1", "epochs = -1"), ["epochs"], at_line=line_of("epochs"))
    cfg("batch_size_zero", sub("batch_size = 256", "batch_size = 0"), ["batch_size"], at_line=line_of("batch_size"))
    cfg("float_bad_exponent", sub("batch_size = 256", "batch_size = 256\nlr = 1e"), [],
        at_line=line_of("batch_size") + 1)
    cfg("int_bad_underscore", sub("channels = 8", "channels = 1__0"), [], at_line=ch)
    cfg("string_unterminated", sub('description = "corpus base config"', 'description = "corpus'), [], at_line=1)
    cfg("string_bad_escape", sub('description = "corpus base config"', 'description = "a\\qb"'), [], at_line=1)
    cfg("invalid_utf8", base.encode().replace(b"corpus base", b"corpus \xff base"), ["invalid UTF-8"], at_line=1)
    cfg("nul_byte", base.encode().replace(b"corpus base", b"corpus \x00 base"), [], at_line=1)
    cfg("table_header_unclosed", sub("[train]", "[train"), [], at_line=line_of("[train]"))
    cfg("array_of_tables", base + "\n[[model]]\nchannels = 8\n", ["model"])
    cfg("subjects_not_array", sub('subjects_train = ["S1"]', 'subjects_train = "S1"'), ["subjects_train"],
        at_line=line_of("subjects_train"))
    cfg("subjects_unknown", sub('subjects = ["S1", "S9"]', 'subjects = ["S1", "S99"]'), ["S99"],
        at_line=line_of("subjects ="))
    cfg("very_long_line", sub('description = "corpus base config"', 'description = "' + "x" * 2_000_000),
        [], at_line=1)
    cfg("binary_garbage", seeded("config_garbage").integers(0, 256, 2048, dtype=np.uint8).tobytes(), [])
    # A config with no keys is every default (the published recipe): valid, so a control.
    b.case("control_config_empty", "control", train, 0, [], [("config.toml", b"# nothing here\n")])
    b.case("config_data_path_missing", "toml", train, 1,
           lambda d, p: [os.path.join(d, "no_such_file.h5"), "no such file"],
           [("config.toml", sub("[data]", '[data]\npath = "no_such_file.h5"').encode())])
    b.case("config_file_missing", "toml", lambda d, p: [
        "train", "--config", os.path.join(d, "absent.toml"), "--out", os.path.join(d, "run")], 2,
        lambda d, p: [os.path.join(d, "absent.toml")])
    b.case("config_is_directory", "toml", lambda d, p: ["train", "--config", d, "--out", os.path.join(d, "run")],
           2, lambda d, p: [d])
    # --set text, on the tiny config.
    sets = [("no_equals", "model.channels", []),
            ("no_key", "=8", []),
            ("no_value", "model.channels=", []),
            ("unknown_key", "model.chanels=8", ["chanels", "valid keys"]),
            ("unknown_table", "modle.channels=8", ["modle"]),
            ("bad_int", "model.channels=abc", ["channels"]),
            ("huge_int", "model.channels=99999999999999999999", ["channels"]),
            ("float_overflow", "train.lr=1e400", ["lr"]),
            ("lr_nan", "train.lr=nan", ["lr"]),
            ("unterminated_array", "model.filter_widths=[3,", []),
            ("mixed_array", "model.filter_widths=[3,'a']", ["filter_widths"]),
            ("trailing_garbage", "model.channels=8 9", []),
            ("subset_nan", "data.subset=nan", ["subset"]),
            ("subset_two", "data.subset=2", ["subset"]),
            ("downsample_zero", "data.downsample=0", ["downsample"]),
            ("nested", "model.filter_widths=" + "[" * 100 + "]" * 100, ["nested more than"]),
            ("table_value", "model={channels=8}", []),
            ("empty", "", [])]
    for name, text, mentions in sets:
        b.case(f"set_{name}", "set", lambda d, p, t=text: [
            "--threads", 1, "train", "--config", fx["config"], "--out", os.path.join(d, "run"), "--set", t], 2,
            [f"--set {text}"[:40], *mentions])
    b.case("set_invalid_utf8", "set", lambda d, p: [
        "train", "--config", fx["config"], "--out", os.path.join(d, "run"), "--set",
        b'description="\xfe"'.decode("utf-8", "surrogateescape")], 2, ["--set description=", "invalid UTF-8"])
    shorthands = [("subset_nan", ["--subset", "nan"], ["--subset"]),
                  ("subset_zero", ["--subset", "0"], ["--subset"]),
                  ("downsample_zero", ["--downsample", "0"], ["--downsample"]),
                  ("downsample_negative", ["--downsample", "-3"], ["--downsample"]),
                  ("downsample_huge", ["--downsample", "99999999999999999999"], ["--downsample"])]
    for name, extra, mentions in shorthands:
        b.case(f"shorthand_{name}", "set", lambda d, p, e=extra: [
            "train", "--config", fx["config"], "--out", os.path.join(d, "run"), *e], 2, mentions)


# ---------------------------------------------------------------- checkpoints

def checkpoint_cases(b):
    fx = b.fx
    good_path = fx["checkpoint"]
    good = read(good_path)

    def eval_argv(d, p):
        return ["--threads", 1, "eval", "--checkpoint", p[0], "--data", fx["data"], "--subjects", "S9", "--no-tta",
                "--json", os.path.join(d, "out.json")]

    def onnx_argv(d, p):
        return ["export", "onnx", "--checkpoint", p[0], "--out", os.path.join(d, "out.onnx")]

    def ckpt(name, content, mentions, argv=eval_argv, code=1):
        b.case(f"ckpt_{name}", "checkpoint", argv, code, lambda d, p: [p[0], *mentions], [("model.pt", content)])

    with zipfile.ZipFile(good_path) as z:
        infos = z.infolist()
    biggest = max((i for i in infos if i.filename.startswith("archive/data/")), key=lambda i: i.file_size)
    truncated = ["is the file truncated"]
    ckpt("zero_length", b"", truncated)
    ckpt("random_bytes", seeded("ckpt_random").integers(0, 256, 3000, dtype=np.uint8).tobytes(), [])
    ckpt("text", b"not a checkpoint\n", [])
    ckpt("hdf5_file", read(fx["data"]), [])
    for frac in (1, 10, 50, 90, 99):
        ckpt(f"truncated_{frac}pct", good[:len(good) * frac // 100], truncated)
    ckpt("truncated_no_central_directory", good[:len(good) - 22], truncated)

    def flip_in(name_filter, at_fraction, mask=0x40):
        def write(path):
            with zipfile.ZipFile(good_path) as z:
                info = next(i for i in z.infolist() if name_filter(i))
            data = bytearray(good)
            name_len, extra_len = struct.unpack("<HH", data[info.header_offset + 26:info.header_offset + 30])
            start = info.header_offset + 30 + name_len + extra_len
            data[start + int(info.file_size * at_fraction)] ^= mask
            with open(path, "wb") as f:
                f.write(bytes(data))
        return write

    ckpt("flipped_byte_in_weights", flip_in(lambda i: i.filename == biggest.filename, 0.5), ["damaged"])
    ckpt("flipped_byte_in_data_pkl", flip_in(lambda i: i.filename == "archive/data.pkl", 0.3), [])
    def zipped(**kw):
        return lambda path: rezip(good_path, path, **kw)

    def renamed_family(path):
        # Edited inside its archive entry, whose CRC-32 is then recomputed (the bytes edited in
        # place would be reported as damage, as zip_check does for any changed byte).
        with zipfile.ZipFile(good_path) as z:
            entry = next(i.filename for i in z.infolist() if b"videopose3d" in z.read(i.filename))
            data = z.read(entry).replace(b"videopose3d", b"videopose3x", 1)
        rezip(good_path, path, replace={entry: data})
    ckpt("family_renamed", renamed_family, ["videopose3x"])
    ckpt("family_renamed_in_place", good.replace(b"videopose3d", b"videopose3x", 1), ["damaged", "CRC-32"])
    ckpt("zip_missing_tensor", zipped(drop={biggest.filename}), [])
    ckpt("zip_missing_data_pkl", zipped(drop={"archive/data.pkl"}), [])
    ckpt("zip_missing_version", zipped(drop={"archive/version"}), [])
    ckpt("zip_tensor_too_short", zipped(replace={biggest.filename: b"\0" * 16}), [])
    ckpt("zip_only_extra_entry", lambda path: rezip(good_path, path, drop={i.filename for i in infos},
                                                    add=[("hello.txt", b"hi")]), [])
    b.case("ckpt_zip_extra_entry_is_harmless", "control", eval_argv, 0, [],
           [("model.pt", zipped(add=[("archive/extra/notes.txt", b"an unrelated entry")]))])

    # Checkpoints of other tools and families.
    def torch_save(obj, **kw):
        def write(path):
            import torch
            torch.save(obj, path, **kw)
        return write
    try:
        import torch
        state = {"model_pos": {"layer.weight": torch.zeros(3, 3)}, "epoch": 3}
        ckpt("pytorch_state_dict", torch_save(state), ["torch.save()", "liftkit import videopose3d"])
        ckpt("pytorch_tensor", torch_save(torch.ones(4)), [])
        ckpt("import_liftkit_checkpoint_as_videopose3d", good, [], argv=lambda d, p: [
            "import", "videopose3d", "--checkpoint", p[0], "--out", os.path.join(d, "out.pt")])
    except ImportError:
        pass
    for name, content, mentions in [("onnx_zero_length", b"", []),
                                    ("onnx_truncated", good[:len(good) // 2], []),
                                    ("onnx_flipped_weights", flip_in(lambda i: i.filename == biggest.filename, 0.5),
                                     ["damaged"])]:
        ckpt(name, content, mentions, argv=onnx_argv)

    # Resume with a damaged or foreign last.pt (the run's other files intact).
    def run_copy(src_run, last=None):
        def write(path):
            shutil.rmtree(path)  # `path` is the case's "run" entry: replace it by a copy
            shutil.copytree(src_run, path)
            if last is not None:
                if callable(last):
                    last(os.path.join(path, "last.pt"))
                else:
                    with open(os.path.join(path, "last.pt"), "wb") as f:
                        f.write(last)
        return lambda path: (os.makedirs(path), write(path))

    resume = lambda d, p: ["--threads", 1, "train", "--resume", p[0], "--set", "train.epochs=2"]  # noqa: E731
    for name, last, mentions in [
            ("truncated", good[:len(good) // 2], []),
            ("zero_length", b"", []),
            ("flipped_weights", flip_in(lambda i: i.filename == biggest.filename, 0.5), ["damaged"]),
            ("other_family", read(os.path.join(fx["run_ga"], "last.pt")), []),
            ("other_joint_count", read(os.path.join(fx["run16"], "last.pt")), [])]:
        b.case(f"resume_{name}", "checkpoint", resume, 1,
               lambda d, p: [os.path.join(p[0], "last.pt"), *mentions], [("run", run_copy(fx["run"], last))])


# ---------------------------------------------------------------- experiment plans

def plan_cases(b):
    fx = b.fx
    base = PLAN
    lines = base.splitlines()
    line_of = lambda text: next(i + 1 for i, s in enumerate(lines) if s.startswith(text))  # noqa: E731
    argv = lambda d, p: ["--threads", 1, "experiment", "run", p[0], "--out", os.path.join(d, "exp")]  # noqa: E731

    def plan(name, text, mentions, code=1, at_line=None, extra_files=()):
        data = text if isinstance(text, bytes) else text.encode()
        def m(d, p):
            return [f"{p[0]}:{at_line}" if at_line else p[0], *mentions]
        b.case(f"plan_{name}", "plan", argv, code, m, [("plan.toml", data), *extra_files])

    runs = line_of("runs")
    sub = base.replace
    plan("no_runs", sub('runs = ["a", "b"]\n', ""), ["no runs"])
    plan("runs_empty", sub('runs = ["a", "b"]', "runs = []"), ["runs is empty"], at_line=runs)
    plan("runs_not_array", sub('runs = ["a", "b"]', 'runs = "a"'), ["runs", "array of strings"], at_line=runs)
    plan("runs_ints", sub('runs = ["a", "b"]', "runs = [1, 2]"), ["array of strings"], at_line=runs)
    plan("runs_duplicate", sub('runs = ["a", "b"]', 'runs = ["a", "b", "a"]'), ["'a' is listed twice"],
         at_line=runs)
    plan("run_name_space", sub('runs = ["a", "b"]', 'runs = ["a", "b c"]'), ["'b c'", "run name"], at_line=runs)
    plan("run_name_shared", sub('runs = ["a", "b"]', 'runs = ["a", "shared"]'), ["'shared'"], at_line=runs)
    plan("run_name_dotdot", sub('runs = ["a", "b"]', 'runs = ["a", ".."]'), ["'..'"], at_line=runs)
    plan("run_without_table", sub('runs = ["a", "b"]', 'runs = ["a", "b", "c"]'), ["'c'", "[c]"], at_line=runs)
    plan("table_not_a_run", base + '\n[d]\nconfig = "smoke"\n', ["[d]"], at_line=len(lines) + 2)
    plan("run_no_config", sub('[b]\nconfig = "smoke"\n', "[b]\n"), ["[b] has no config"])
    plan("config_unknown", sub('[b]\nconfig = "smoke"', '[b]\nconfig = "smokey"'), ["smokey"],
         at_line=line_of("[b]") + 1)
    plan("config_not_string", sub('[b]\nconfig = "smoke"', "[b]\nconfig = 3"), ["config must be a string"],
         at_line=line_of("[b]") + 1)
    plan("run_unknown_key", sub('label = "A"', 'label = "A"\nepochs = 3'), ["'epochs'", "valid keys"],
         at_line=line_of("label") + 1)
    plan("top_unknown_key", sub("description", "descripton", 1), ["'descripton'"], at_line=1)
    plan("set_unknown_config_key", sub('set = ["model.channels=8"]', 'set = ["model.chanels=8"]'), ["chanels"],
         at_line=line_of('set = ["model.channels=8"]'))
    plan("set_bad_value", sub('set = ["model.channels=8"]', 'set = ["model.channels=eight"]'), ["channels"],
         at_line=line_of('set = ["model.channels=8"]'))
    plan("set_not_array", sub('set = ["model.channels=8"]', 'set = "model.channels=8"'), ["array of strings"],
         at_line=line_of('set = ["model.channels=8"]'))
    plan("set_no_equals", sub('set = ["model.channels=8"]', 'set = ["model.channels"]'), [],
         at_line=line_of('set = ["model.channels=8"]'))
    plan("runs_disagree_on_epochs", sub('set = ["model.channels=16"]', 'set = ["model.channels=16", '
                                        '"train.epochs=3"]'), ["train.epochs"])
    plan("label_not_string", sub('label = "A"', "label = 7"), ["label must be a string"], at_line=line_of("label"))
    plan("shared_unknown_key", sub("[shared]\n", "[shared]\nsets = []\n"), ["'sets'"], at_line=line_of("[shared]") + 1)
    plan("invalid_utf8", base.encode().replace(b"corpus base plan", b"corpus \xc3\x28 plan"), ["invalid UTF-8"],
         at_line=1)
    plan("empty_file", b"", ["no runs"])
    plan("binary_garbage", seeded("plan_garbage").integers(0, 256, 1024, dtype=np.uint8).tobytes(), [])
    b.case("plan_broken_run_config_names_it", "plan", argv, 1,
           lambda d, p: [p[1] + ":2"], [("plan.toml", sub('[b]\nconfig = "smoke"', '[b]\nconfig = "broken.toml"')
                                         .encode()), ("broken.toml", b"[model]\nchannels = = 3\n")])


# ---------------------------------------------------------------- AlphaPose JSON

def alphapose_cases(b):
    fx = b.fx
    good = json.loads(read(fx["alphapose"]))
    argv = lambda d, p: ["--threads", 1, "infer", "--checkpoint", fx["checkpoint"], "--keypoints", p[0],  # noqa
                         "--width", 1000, "--height", 1000, "--out", os.path.join(d, "out.bvh"),
                         "--save-3d", os.path.join(d, "out.h5"), "--view", os.path.join(d, "out.html")]

    def ap(name, content, mentions, code=1, extra=()):
        if not isinstance(content, bytes):
            content = json.dumps(content).encode()
        b.case(f"alphapose_{name}", "alphapose", lambda d, p: [*argv(d, p), *extra], code,
               lambda d, p: [p[0], *mentions], [("results.json", content)])

    def det(i, **changes):
        d = json.loads(json.dumps(good[i]))
        d.update(changes)
        return d

    raw = read(fx["alphapose"])
    ap("empty_file", b"", ["not valid JSON"])
    ap("not_json", b"image_id,keypoints\n0,1\n", ["not valid JSON"])
    ap("truncated", raw[:len(raw) // 2], ["not valid JSON"])
    ap("invalid_utf8", raw.replace(b"000001.jpg", b"0000\xff1.jpg"), [])
    ap("nan_literal", raw.replace(b"2.5", b"NaN", 1), ["not valid JSON"])
    ap("object_not_list", {"results": good}, ["list of detections"])
    ap("empty_list", [], ["no detections"])
    ap("list_of_numbers", [1, 2, 3], ["detection 0"])
    ap("no_image_id", [det(0)] + [{k: v for k, v in good[1].items() if k != "image_id"}], ["detection 1", "image_id"])
    ap("image_id_number", [det(0, image_id=17)], ["detection 0", "image_id"])
    ap("image_id_no_digits", [det(0, image_id="frame.jpg")], ["detection 0", "frame number"])
    ap("keypoints_50", [det(0, keypoints=good[0]["keypoints"][:50])], ["detection 0", "51 numbers"])
    ap("keypoints_not_list", [det(0, keypoints="1 2 3")], ["detection 0", "keypoints"])
    ap("keypoints_nan_string", [det(0, keypoints=["NaN"] * 51)], ["detection 0", "finite number"])
    ap("keypoints_null", [det(0, keypoints=[None] * 51)], ["detection 0", "finite number"])
    ap("keypoints_huge_number", raw.replace(b"2.5", b"1e999", 1), [])
    ap("keypoints_nested", [det(0, keypoints=[[1, 2, 3]] * 17)], ["detection 0", "51 numbers"])
    ap("detection_is_string", ["000000.jpg"], ["detection 0", "object"])
    ap("huge_frame_gap", [det(0), det(1, image_id="999999999999999.jpg")], ["frames"])
    ap("huge_frame_id_digits", [det(0, image_id="1" * 40 + ".jpg")], ["detection 0", "frame number"])
    ap("person_missing_idx", [{k: v for k, v in d.items() if k != "idx"} for d in good], ["idx"],
       extra=["--person", "3"])
    ap("person_not_present", good, ["person 3"], extra=["--person", "3"])
    ap("joint_never_confident", [det(i, keypoints=[v if j % 3 != 2 else 0.0 for j, v in enumerate(d["keypoints"])])
                                 for i, d in enumerate(good)], ["never detected"])
    ap("deeply_nested", b"[" * 100000 + b"]" * 100000, [])
    ap("score_string", [det(0, score="high")] + good[1:], ["detection 0", "'score' is a string"])
    ap("idx_two_tracks", [dict(d, idx=[1, 2]) for d in good], ["detection 0", "'idx' is a list of 2 values"],
       extra=["--person", "1"])
    ap("syntax_error_in_own_words", b'[{"image_id" 1}]', ["not valid JSON", "parse error at line 1"])
    b.case("alphapose_no_image_size", "alphapose", lambda d, p: [
        "--threads", 1, "infer", "--checkpoint", fx["checkpoint"], "--keypoints", p[0], "--out",
        os.path.join(d, "out.bvh")], 2, lambda d, p: [p[0], "--width"], [("results.json", raw)])
    b.case("control_alphapose", "control", argv, 0, [], [("results.json", raw)])


# ---------------------------------------------------------------- BVH

def bvh_cases(b):
    fx = b.fx
    good = read(fx["bvh"]).decode()
    lines = good.splitlines()
    argv = lambda d, p: ["view", p[0], "--out", os.path.join(d, "out.html")]  # noqa: E731
    line_of = lambda text: next(i + 1 for i, s in enumerate(lines) if s.strip().startswith(text))  # noqa: E731
    motion = line_of("MOTION")

    def bvh(name, text, mentions, at_line=None, code=1):
        data = text if isinstance(text, bytes) else text.encode()
        b.case(f"bvh_{name}", "bvh", argv, code,
               lambda d, p: [f"{p[0]}:{at_line}" if at_line else p[0], *mentions], [("motion.bvh", data)])

    def with_line(n, new):  # line n (1-based) replaced
        out = list(lines)
        out[n - 1] = new
        return "\n".join(out) + "\n"

    header = "\n".join(lines[:motion + 2]) + "\n"   # hierarchy, MOTION, Frames, Frame Time
    frames_line, time_line = motion + 1, motion + 2
    first_row = lines[motion + 2]
    root_channels = line_of("CHANNELS")
    bvh("empty", b"", [])
    bvh("random_bytes", seeded("bvh_random").integers(0, 256, 2000, dtype=np.uint8).tobytes(), [])
    bvh("no_hierarchy", good.replace("HIERARCHY", "HIERARCHIE", 1), ["HIERARCHY"], at_line=1)
    bvh("no_root", good.replace("ROOT", "RUT", 1), [], at_line=2)
    bvh("unbalanced_braces", good.replace("}", "", 1), [])
    bvh("extra_brace", good.replace("MOTION", "}\nMOTION", 1), [], at_line=motion)
    bvh("channels_7", with_line(root_channels, "CHANNELS 7 Xposition Yposition Zposition Zrotation Xrotation "
                                "Yrotation Xrotation"), ["channel count"], at_line=root_channels)
    bvh("channels_count_short", with_line(root_channels, "CHANNELS 6 Xposition Yposition Zposition Zrotation "
                                          "Xrotation"), ["6 channel names"], at_line=root_channels)
    bvh("channels_count_long", with_line(root_channels, "CHANNELS 2 Xposition Yposition Zposition"), [],
        at_line=root_channels)
    bvh("channel_unknown", with_line(root_channels, "CHANNELS 3 Xposition Yposition Wposition"),
        ["channel name"], at_line=root_channels)
    bvh("channel_twice", with_line(root_channels, "CHANNELS 3 Xposition Xposition Zposition"),
        ["each channel once"], at_line=root_channels)
    bvh("channels_negative", with_line(root_channels, "CHANNELS -1"), ["channel count"], at_line=root_channels)
    bvh("offset_two_numbers", with_line(line_of("OFFSET"), "OFFSET 0 0"), [])
    bvh("offset_nan", with_line(line_of("OFFSET"), "OFFSET nan 0 0"), [], at_line=line_of("OFFSET"))
    bvh("no_motion", "\n".join(lines[:motion - 1]) + "\n", ["MOTION"])
    bvh("frames_negative", with_line(frames_line, "Frames: -1"), ["frame count"], at_line=frames_line)
    bvh("frames_text", with_line(frames_line, "Frames: many"), ["frame count"], at_line=frames_line)
    bvh("frames_huge", header.replace(lines[frames_line - 1], "Frames: 99999999999999") + first_row + "\n",
        ["99999999999999"])
    bvh("frames_overflow", header.replace(lines[frames_line - 1], "Frames: 99999999999999999999999") +
        first_row + "\n", [], at_line=frames_line)
    bvh("frames_more_than_rows", with_line(frames_line, f"Frames: {len(lines) - motion - 2 + 5}"), ["values"])
    bvh("frames_fewer_than_rows", with_line(frames_line, "Frames: 2"), [])
    bvh("frame_time_zero", with_line(time_line, "Frame Time: 0"), ["frame time"], at_line=time_line)
    bvh("frame_time_negative", with_line(time_line, "Frame Time: -0.02"), ["frame time"], at_line=time_line)
    bvh("frame_time_nan", with_line(time_line, "Frame Time: nan"), ["frame time"], at_line=time_line)
    bvh("truncated_motion", good[:len(good) - len(good) // 4], ["values"])
    bvh("truncated_hierarchy", good[:good.index("MOTION") // 2], [])
    bvh("value_not_numeric", with_line(motion + 3, first_row.replace(first_row.split()[3], "abc", 1)),
        ["frame 0 channel 3"], at_line=motion + 3)
    bvh("value_nan", with_line(motion + 3, first_row.replace(first_row.split()[4], "nan", 1)),
        ["frame 0 channel 4"], at_line=motion + 3)
    bvh("value_huge", with_line(motion + 3, first_row.replace(first_row.split()[4], "1e999", 1)),
        ["frame 0 channel 4"], at_line=motion + 3)
    deep = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 0\n" + "JOINT j\n{\nOFFSET 0 0 0\nCHANNELS 0\n" * 50000 + \
        "}\n" * 50001 + "MOTION\nFrames: 0\nFrame Time: 0.02\n"
    bvh("nested_50000_joints", deep, ["nested"])
    first_joint = line_of("JOINT")
    bvh("joint_no_name", with_line(first_joint, "JOINT"), [])
    bvh("invalid_utf8_name", good.encode().replace(b"ROOT Hips", b"ROOT Hi\xffps", 1) if "ROOT Hips" in good else
        good.encode().replace(b"ROOT ", b"ROOT \xff", 1), [])
    bvh("nul_bytes", good.encode()[:200] + b"\0" * 64 + good.encode()[200:], [])
    b.case("control_view", "control", argv, 0, [], [("motion.bvh", good.encode())])


def build(root, fixtures, full=False):
    """Writes the cases under `root` (one directory each) and returns them; `full` adds EXTENDED."""
    b = Builder(root, fixtures, full)
    hdf5_cases(b)
    raw_flip_case(b)
    predictions_cases(b)
    config_cases(b)
    checkpoint_cases(b)
    plan_cases(b)
    alphapose_cases(b)
    bvh_cases(b)
    return b.cases


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: make_corpus.py LIFTKIT OUT_DIR")
    liftkit, out = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    fx = make_fixtures(liftkit, os.path.join(out, "fixtures"))
    cases = build(os.path.join(out, "cases"), fx, full=os.environ.get("LIFTKIT_CORPUS_FULL") == "1")
    with open(os.path.join(out, "cases.json"), "w") as f:
        json.dump([c.__dict__ for c in cases], f, indent=1)
    print(f"{len(cases)} cases in {out}")
