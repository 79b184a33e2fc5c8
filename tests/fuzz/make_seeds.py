#!/usr/bin/env python3
"""Writes the fuzz seed corpora under tests/fuzz/corpus/<target>/: a few valid and a few
malformed inputs per target (crashes found later are added by hand as crash-<what>). Run
with Debian's python3 (h5py for the raw HDF5 seeds): /usr/bin/python3 tests/fuzz/make_seeds.py
"""
import os
import random
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CORPUS = os.path.join(HERE, "corpus")


def put(target, name, data):
    d = os.path.join(CORPUS, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def toml_config():
    for name in ("smoke.toml", "videopose3d_27f.toml", "gcn_attention_27f.toml", "graph_attention_27f.toml"):
        with open(os.path.join(ROOT, "configs", name), "rb") as f:
            put("fuzz_toml_config", "valid-" + name, f.read())
    bad = {
        "unknown-key.toml": "[train]\nepochs = 3\nepoch = 4\n",
        "wrong-type.toml": "[model]\nchannels = \"many\"\n",
        "deep-array.toml": "[model]\nfilter_widths = " + "[" * 70 + "3" + "]" * 70 + "\n",
        "dotted.toml": "model.channels = 3\n",
        "inline-table.toml": "[data]\nsynth = { frames = 3 }\n",
        "date.toml": "description = 1979-05-27\n",
        "inf.toml": "[train]\nlr = inf\n",
        "bad-utf8.toml": b"description = \"\xff\xfe\"\n",
        "unterminated.toml": "description = \"abc\n[model\n",
        "even-width.toml": "[model]\nfamily = \"graph_attention\"\nfilter_widths = [3, 4]\nattention_layers = [0, 0]\n",
    }
    for name, text in bad.items():
        put("fuzz_toml_config", "bad-" + name, text)


def toml_set():
    good = [
        "train.epochs=5", "model.filter_widths=[3, 3, 3]", "data.subset = 0.5\0train.lr=1e-4",
        "description=\"a \\\"quoted\\\" \\u00e9 text\"", "model.family=\"gcn_attention\"\0model.channels=64",
        "data.actions=[\"Walk\", 'Sit']", "train.amsgrad=false", "synth.noise_px=+1_000.5e-3",
    ]
    bad = [
        "train.epochs", "=5", "a.b.c=1", "train.epochs=[[[[1]]]]", "train.epochs=5\nx=1",
        "model.channels=1e9", "train.lr=nan", "train.epochs = 0x7fffffffffffffff",
        "model.filter_widths=" + "[" * 80, "data.subjects_train=[]", "description = \"\\ud800\"",
    ]
    for i, s in enumerate(good):
        put("fuzz_toml_set", "valid-%02d" % i, s)
    for i, s in enumerate(bad):
        put("fuzz_toml_set", "bad-%02d" % i, s)


BVH = """HIERARCHY
ROOT Hips
{
\tOFFSET 0.0 0.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0.0 10.0 0.0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0.0 5.0 0.0
\t\t}
\t}
\tJOINT Leg
\t{
\t\tOFFSET 3.0 -1.0 0.0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t}
}
MOTION
Frames: 2
Frame Time: 0.02
0 90 0 10 20 30 1 2 3 4 5 6
1.5 90 -0.5 11 21 31 -1 -2 -3 -4 -5 -6
"""


def bvh():
    put("fuzz_bvh", "valid-two-frames.bvh", BVH)
    put("fuzz_bvh", "valid-crlf-bom.bvh", "\ufeff" + BVH.replace("\n", "\r\n"))
    put("fuzz_bvh", "valid-no-channels.bvh",
        "HIERARCHY\nROOT a\n{\nOFFSET 1 2 3\nCHANNELS 0\n}\nMOTION\nFrames: 0\nFrame Time: 0.04\n")
    put("fuzz_bvh", "bad-truncated.bvh", BVH[: len(BVH) // 2])
    put("fuzz_bvh", "bad-count.bvh", BVH.replace("Frames: 2", "Frames: 3"))
    put("fuzz_bvh", "bad-nan.bvh", BVH.replace(" 20 30 1", " nan 30 1"))
    put("fuzz_bvh", "bad-duplicate.bvh", BVH.replace("JOINT Leg", "JOINT Spine"))
    put("fuzz_bvh", "bad-channels.bvh", BVH.replace("CHANNELS 3 Xrotation", "CHANNELS 4 Xrotation"))


def alphapose():
    rng = random.Random(7)

    def detection(frame, idx=None, score=2.5):
        k = []
        for _ in range(17):
            k += [round(rng.uniform(100, 900), 2), round(rng.uniform(100, 900), 2), round(rng.uniform(0.2, 1), 3)]
        d = '{"image_id": "%06d.jpg", "category_id": 1, "keypoints": [%s], "score": %s' % (
            frame, ", ".join(str(v) for v in k), score)
        return d + (', "idx": %s}' % idx if idx is not None else "}")

    # First byte: options (0x00: highest score per frame, threshold 0; 0x81: person 1).
    put("fuzz_alphapose", "valid-untracked", b"\x00[" + ", ".join(detection(f) for f in (0, 1, 3, 4)).encode() + b"]")
    put("fuzz_alphapose", "valid-tracked", b"\x81[" + ", ".join(
        [detection(0, 1), detection(0, 2), detection(1, "[1, 3]"), detection(2, 1)]).encode() + b"]")
    put("fuzz_alphapose", "valid-threshold", b"\x48[" + detection(5).encode() + b", " + detection(9).encode() + b"]")
    put("fuzz_alphapose", "bad-object", b"\x00{\"image_id\": \"1.jpg\"}")
    put("fuzz_alphapose", "bad-short", b"\x00[{\"image_id\": \"1.jpg\", \"keypoints\": [1, 2, 3], \"score\": 1}]")
    put("fuzz_alphapose", "bad-noframe", b"\x00[" + detection(1).replace('"000001.jpg"', '"frame.jpg"').encode() + b"]")
    put("fuzz_alphapose", "bad-json", b"\x00[{\"image_id\": ")


def dataset():
    # Structure-aware: the bytes are choices; empty input builds a valid file.
    rng = random.Random(11)
    put("fuzz_dataset", "empty", b"")
    put("fuzz_dataset", "zeros", b"\0" * 64)
    put("fuzz_dataset", "ones", b"\xff" * 64)
    for i in range(4):
        put("fuzz_dataset", "random-%d" % i, bytes(rng.randrange(256) for _ in range(64 << i)))


def dataset_raw():
    try:
        import h5py
        import numpy as np
    except ImportError:
        print("make_seeds.py: no h5py/numpy: fuzz_dataset_raw seeds not written", file=sys.stderr)
        return
    import tempfile
    parents = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15]
    names = ["Hip", "RHip", "RKnee", "RFoot", "LHip", "LKnee", "LFoot", "Spine", "Thorax", "Neck", "Head",
             "LShoulder", "LElbow", "LWrist", "RShoulder", "RElbow", "RWrist"]

    def write(path, with_3d, J=17, T=3):
        with h5py.File(path, "w", libver="earliest") as f:
            f.attrs["format"] = "liftkit-pose"
            f.attrs["version"] = 1
            f.attrs["layout"] = "h36m17"
            f.attrs["fps"] = 50.0
            sk = f.create_group("skeleton")
            sk.attrs["joint_names"] = names[:J]
            sk.attrs["parents"] = np.array(parents[:J], dtype=np.int32)
            sk.attrs["joints_left"] = np.array([4, 5, 6][: max(0, min(3, J - 6))], dtype=np.int32)
            sk.attrs["joints_right"] = np.array([1, 2, 3][: max(0, min(3, J - 6))], dtype=np.int32)
            c = f.create_group("subjects/S1/cameras/54138969")
            c.attrs["res_w"] = 1000
            c.attrs["res_h"] = 1002
            c.attrs["focal_length"] = np.array([1145.0, 1144.0], dtype=np.float32)
            c.attrs["center"] = np.array([512.0, 515.0], dtype=np.float32)
            c.attrs["radial_distortion"] = np.zeros(3, dtype=np.float32)
            c.attrs["tangential_distortion"] = np.zeros(2, dtype=np.float32)
            c.attrs["orientation"] = np.array([1, 0, 0, 0], dtype=np.float32)
            c.attrs["translation"] = np.array([0, 0, 5], dtype=np.float32)
            a = f.create_group("subjects/S1/actions/Walking 1")
            a.attrs["cameras"] = ["54138969"]
            a.create_dataset("keypoints_2d", data=np.full((1, T, J, 2), 500, dtype=np.float32), track_times=False)
            if with_3d:
                a.create_dataset("positions_3d", data=np.zeros((T, J, 3), dtype=np.float32), track_times=False)

    for name, with_3d, J in (("valid-3d.h5", True, 17), ("valid-2d-only.h5", False, 17), ("valid-3-joints.h5", True, 3)):
        with tempfile.TemporaryDirectory() as tmp:
            p = os.path.join(tmp, "x.h5")
            write(p, with_3d, J)
            with open(p, "rb") as f:
                put("fuzz_dataset_raw", name, f.read())
    put("fuzz_dataset_raw", "bad-not-hdf5", b"liftkit-pose\n")
    put("fuzz_dataset_raw", "bad-empty", b"")


def zip_archives():
    """Small zips as LibTorch writes them (stored tensors, a deflated code record) and broken ones."""
    import io
    import zipfile

    def archive(entries, zip64=False):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            for name, data, method in entries:
                info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = method
                with z.open(info, "w", force_zip64=zip64) as f:
                    f.write(data)
        return buf.getvalue()
    good = archive([("archive/data.pkl", b"\x80\x02}q\x00.", zipfile.ZIP_STORED),
                    ("archive/code/m.py", b"def forward(self):\n    return 1\n" * 4, zipfile.ZIP_DEFLATED),
                    ("archive/data/0", bytes(range(64)), zipfile.ZIP_STORED)])
    put("fuzz_zip", "valid-stored-and-deflated.pt", good)
    put("fuzz_zip", "valid-zip64.pt", archive([("archive/version", b"3\n", zipfile.ZIP_STORED)], zip64=True))
    bad = bytearray(good)
    bad[30 + len("archive/data.pkl") + 2] ^= 0x5A  # inside archive/data.pkl's data
    put("fuzz_zip", "bad-flipped-byte.pt", bytes(bad))
    put("fuzz_zip", "bad-truncated.pt", good[: len(good) // 2])
    renamed = bytearray(good)
    renamed[30 + 9] ^= 0x20  # the local header's name differs from the central directory's
    put("fuzz_zip", "bad-local-name.pt", bytes(renamed))
    put("fuzz_zip", "bad-empty.pt", b"")


if __name__ == "__main__":
    zip_archives()
    toml_config()
    toml_set()
    bvh()
    alphapose()
    dataset()
    dataset_raw()
