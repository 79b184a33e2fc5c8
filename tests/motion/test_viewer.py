#!/usr/bin/python3
"""End-to-end test of `liftkit view`: the HTML page it writes, opened in headless Chromium.

Usage: test_viewer.py LIFTKIT
Needs Debian's `chromium` and python3-pil. Ends with "N passed, N failed".

Console errors (tests/chromium_page.py): the viewer's contract is silence; it writes to the
console only with console.error, on a parse error, so any console message from a viewer page
is a failure. A fixture page that calls console.error and throws proves that the detector
sees both.
"""

import concurrent.futures
import html
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import unittest

from PIL import Image

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from chromium_page import CHROMIUM, console_messages, load_page  # noqa: E402
from suite_runner import ExitCodeAssertions, main_with_paths  # noqa: E402


def chromium(page, fragment, out_dir, tag, virtual_time_ms=None):
    """load_page at the viewer's 800x600."""
    return load_page(page, fragment, out_dir, tag, WIDTH, HEIGHT, virtual_time_ms)


LIFTKIT = None
WIDTH, HEIGHT = 800, 600
BACKGROUND = (0x1d, 0x21, 0x26)  # the page's canvas colour
# The figure's area of a screenshot: below the file name / counter, above the control bar.
FIGURE_BOX = (0, 80, WIDTH, HEIGHT - 60)


def liftkit(*args):
    return subprocess.run([LIFTKIT, *map(str, args)], capture_output=True, text=True, timeout=120)


# ---- fixtures: BVH text written here ----

def bvh_hierarchy(root, children, root_channels, channels, newline="\n", ends=None):
    """children: {name: [(child, (x, y, z)), ...]}; a joint without children gets an End Site,
    at ends[name] or 0.35 x its own offset. Returns the text and the joints in file order."""
    lines = ["HIERARCHY"]

    def joint(keyword, name, offset, depth, chans):
        pad = "\t" * depth
        lines.append(f"{pad}{keyword} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET {offset[0]:.5f} {offset[1]:.5f} {offset[2]:.5f}")
        lines.append(f"{pad}\tCHANNELS {len(chans)} {' '.join(chans)}")
        kids = children.get(name, [])
        for child, child_offset in kids:
            joint("JOINT", child, child_offset, depth + 1, channels)
        if not kids:
            tip = (ends or {}).get(name, tuple(0.35 * v for v in offset))
            lines.extend([pad + "\tEnd Site", pad + "\t{", f"{pad}\t\tOFFSET {tip[0]:.5f} {tip[1]:.5f} {tip[2]:.5f}",
                      pad + "\t}"])
        lines.append(pad + "}")

    joint("ROOT", root, (0.0, 0.0, 0.0), 0, root_channels)
    order = []

    def walk(name):
        order.append(name)
        for child, _ in children.get(name, []):
            walk(child)
    walk(root)
    return newline.join(lines) + newline, order


def walk_bvh(neck_name="Neck"):
    """A 21-joint walker in cm facing +Z: 60 frames at 30 fps, 2 m forward, each frame's values
    wrapped over two lines; root channels Xposition Yposition Zposition Zrotation Xrotation Yrotation."""
    children = {
        "Hips": [("Spine", (0, 10, 0)), ("LeftUpLeg", (9, -5, 0)), ("RightUpLeg", (-9, -5, 0))],
        "Spine": [("Chest", (0, 20, 0))],
        "Chest": [(neck_name, (0, 20, 0)), ("LeftShoulder", (4, 17, 0)), ("RightShoulder", (-4, 17, 0))],
        neck_name: [("Head", (0, 8, 0))],
        "LeftShoulder": [("LeftArm", (14, 0, 0))], "LeftArm": [("LeftForeArm", (0, -28, 0))],
        "LeftForeArm": [("LeftHand", (0, -25, 0))],
        "RightShoulder": [("RightArm", (-14, 0, 0))], "RightArm": [("RightForeArm", (0, -28, 0))],
        "RightForeArm": [("RightHand", (0, -25, 0))],
        "LeftUpLeg": [("LeftLeg", (0, -42, 0))], "LeftLeg": [("LeftFoot", (0, -42, 0))],
        "LeftFoot": [("LeftToe", (0, -6, 13))],
        "RightUpLeg": [("RightLeg", (0, -42, 0))], "RightLeg": [("RightFoot", (0, -42, 0))],
        "RightFoot": [("RightToe", (0, -6, 13))],
    }
    rot = ["Zrotation", "Xrotation", "Yrotation"]
    text, order = bvh_hierarchy("Hips", children, ["Xposition", "Yposition", "Zposition"] + rot, rot,
                                ends={"Head": (0, 20, 2), "LeftHand": (0, -9, 0), "RightHand": (0, -9, 0)})
    frames = 60
    rows = []
    for f in range(frames):
        phase = 2 * math.pi * f / 30  # one stride cycle per second
        s = math.sin(phase)
        angles = {name: (0.0, 0.0, 0.0) for name in order}  # (z, x, y) in channel order
        angles["LeftUpLeg"] = (0, -30 * s, 0)
        angles["RightUpLeg"] = (0, 30 * s, 0)
        angles["LeftLeg"] = (0, 35 * max(0.0, s), 0)
        angles["RightLeg"] = (0, 35 * max(0.0, -s), 0)
        angles["LeftArm"] = (-8, 25 * s, 0)
        angles["RightArm"] = (8, -25 * s, 0)
        angles["LeftForeArm"] = (0, -20, 0)
        angles["RightForeArm"] = (0, -20, 0)
        values = [0.0, 97 + 2 * math.cos(2 * phase), 200.0 * f / frames, 0.0, 0.0, 10 * s]
        for name in order[1:]:
            values += angles[name]
        words = [f"{v:.4f}" for v in values]
        half = len(words) // 2
        rows += [" ".join(words[:half]), "\t".join(words[half:])]
    return text + f"MOTION\nFrames: {frames}\nFrame Time: {1 / 30:.6f}\n" + "\n".join(rows) + "\n"


def cmu_bvh():
    """A CMU-style file (31 joints, CRLF, tabs, 120 fps, about 17 units tall): root channels
    Xposition Yposition Zposition Zrotation Yrotation Xrotation, joints Zrotation Yrotation Xrotation."""
    def arm(s, prefix, short):
        return {
            f"{prefix}Shoulder": [(f"{prefix}Arm", (s * 3.36, 1.20, -0.31))],
            f"{prefix}Arm": [(f"{prefix}ForeArm", (s * 4.98, 0, 0))],
            f"{prefix}ForeArm": [(f"{prefix}Hand", (s * 3.48, 0, 0))],
            f"{prefix}Hand": [(f"{prefix}FingerBase", (s * 0.72, 0, 0)), (f"{short}Thumb", (s * 0.51, 0, 0.51))],
            f"{prefix}FingerBase": [(f"{prefix}HandIndex1", (s * 0.72, 0, 0))],
        }

    def leg(s, prefix, short):
        return {
            f"{short}HipJoint": [(f"{prefix}UpLeg", (s * 1.36, -1.79, 0.84))],
            f"{prefix}UpLeg": [(f"{prefix}Leg", (s * 2.45, -6.73, 0))],
            f"{prefix}Leg": [(f"{prefix}Foot", (s * 2.56, -7.04, 0))],
            f"{prefix}Foot": [(f"{prefix}ToeBase", (s * 0.16, -0.43, 2.32))],
        }
    children = {
        "Hips": [("LHipJoint", (0, 0, 0)), ("RHipJoint", (0, 0, 0)), ("LowerBack", (0, 0, 0))],
        "LowerBack": [("Spine", (0.03, 2.04, -0.19))], "Spine": [("Spine1", (0.06, 2.05, -0.04))],
        "Spine1": [("Neck", (0, 0, 0)), ("LeftShoulder", (0, 0, 0)), ("RightShoulder", (0, 0, 0))],
        "Neck": [("Neck1", (-0.05, 1.75, 0.17))], "Neck1": [("Head", (0.10, 1.76, -0.12))],
    }
    children.update(arm(1, "Left", "L"))
    children.update(arm(-1, "Right", "R"))
    children.update(leg(1, "Left", "L"))
    children.update(leg(-1, "Right", "R"))
    rot = ["Zrotation", "Yrotation", "Xrotation"]
    text, order = bvh_hierarchy("Hips", children, ["Xposition", "Yposition", "Zposition"] + rot, rot,
                                newline="\r\n")
    assert len(order) == 31, len(order)
    frames = 120
    rows = []
    for f in range(frames):
        s = math.sin(2 * math.pi * f / 60)
        angles = {name: [0.0, 0.0, 0.0] for name in order}  # (z, y, x)
        angles["LeftArm"] = [-60 + 50 * s, 0, 0]   # arms from T-pose down, waving
        angles["RightArm"] = [60 - 50 * s, 0, 0]
        angles["LeftUpLeg"] = [0, 0, -20 * s]
        angles["RightUpLeg"] = [0, 0, 20 * s]
        values = [2.0 * f / frames, 17.0, 0.0, 0.0, 90.0 * f / frames, 0.0]  # turns a quarter around Y
        for name in order[1:]:
            values += angles[name]
        rows.append("\t".join(f"{v:.6f}" for v in values))
    return text + "MOTION\r\nFrames: 120\r\nFrame Time: 0.008333\r\n" + "\r\n".join(rows) + "\r\n"


BROKEN_BVH = "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 zero 0\n\tCHANNELS 3 Xposition Yposition Zposition\n}\n" \
             "MOTION\nFrames: 1\nFrame Time: 0.04\n0 0 0\n"

# Appended to a copy of the walk page (opened at #frame=3): drives the controls as a user
# would and leaves what it saw, as JSON, in body data-harness. Virtual time runs its timers.
INTERACTION_HARNESS = """<script>
(function () {
  var out = {}, play = document.getElementById("play"), slider = document.getElementById("slider");
  function frame() { return Number(document.body.dataset.frame); }
  out.opened = [frame(), play.textContent];
  location.hash = "#frame=20";
  setTimeout(function () {
    out.hash = frame();
    var speed = document.getElementById("speed");
    speed.value = "2";
    speed.dispatchEvent(new Event("change"));
    play.click();
    out.playing = play.textContent;
    var t0 = performance.now(), f0 = frame();
    setTimeout(function () {
      out.advanced = frame() - f0;
      out.elapsed_s = (performance.now() - t0) / 1000;
      window.dispatchEvent(new KeyboardEvent("keydown", { key: " ", code: "Space" }));
      out.space = play.textContent;
      var paused = frame();
      setTimeout(function () {
        out.still = frame() - paused;
        slider.value = "42";
        slider.dispatchEvent(new Event("input"));
        out.slider = frame();
        window.dispatchEvent(new KeyboardEvent("keydown", { key: "ArrowRight", code: "ArrowRight" }));
        out.arrow = frame();
        location.hash = "#frame=-4";
        setTimeout(function () {
          out.negative = frame();
          document.body.dataset.harness = JSON.stringify(out);
        }, 50);
      }, 300);
    }, 600);
  }, 50);
})();
</script>
"""

CONSOLE_FIXTURE = """<!DOCTYPE html><html><head><title>console fixture</title></head><body>
<script>console.error("fixture console.error 7");</script>
<script>null.fixtureProperty;</script>
</body></html>
"""


# ---- screenshot checks ----

def figure_pixels(path):
    """The figure area of a screenshot as a list of RGB tuples."""
    with Image.open(path) as im:
        im.load()
        size = im.size
        rgb = im.convert("RGB").crop(FIGURE_BOX)
        return size, list(rgb.getdata())


def foreground_count(pixels):
    return sum(1 for p in pixels if max(abs(a - b) for a, b in zip(p, BACKGROUND)) > 24)


def bone_count(pixels):
    """Saturated pixels: the bones (blue / amber / red); grid, dots and text are grey."""
    return sum(1 for p in pixels if max(p) - min(p) > 90)


def decode_data_block(page):
    """The BVH text embedded in a page, the writer's escaping undone as the page does it."""
    m = re.search(r'<script type="text/plain" id="bvh-data" data-file-name="([^"]*)">(.*?)</script', page, re.S)
    assert m, "no bvh-data block"
    raw = re.sub(r"\\(\\|x3C)", lambda g: "\\" if g.group(1) == "\\" else "<", m.group(2))
    return html.unescape(m.group(1)), raw


def attribute(dom, name):
    m = re.search(r'<body[^>]*\s' + re.escape(name) + r'="([^"]*)"', dom)
    return html.unescape(m.group(1)) if m else None


def title(dom):
    m = re.search(r"<title>(.*?)</title>", dom, re.S)
    return html.unescape(m.group(1)) if m else None


class ViewerTest(ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        if not os.access(CHROMIUM, os.X_OK):
            raise RuntimeError(f"{CHROMIUM} not found: this test needs Debian's chromium package")
        cls.tmp = tempfile.TemporaryDirectory()
        d = cls.tmp.name
        cls.walk_text = walk_bvh()
        cls.odd_name = "odd <&'\"> name.bvh"
        files = {"walk.bvh": cls.walk_text, "cmu.bvh": cmu_bvh(), "bad.bvh": BROKEN_BVH,
                 cls.odd_name: walk_bvh(neck_name="Neck</script><!--<script>")}
        for name, text in files.items():
            with open(os.path.join(d, name), "w", newline="") as f:
                f.write(text)
        cls.view = {name: liftkit("view", os.path.join(d, name), "--out", os.path.join(d, name + ".html"))
                    for name in files}
        cls.pages = {}
        for name in files:
            if cls.view[name].returncode == 0:
                with open(os.path.join(d, name + ".html")) as f:
                    cls.pages[name] = f.read()
        # The walk page with a broken OFFSET on line 4 of its BVH: the page's own error path.
        cls.broken_page = None
        if "walk.bvh" in cls.pages:
            page = cls.pages["walk.bvh"]
            cls.broken_page = os.path.join(d, "broken.html")
            start = page.index('id="bvh-data"')
            body = page[start:]
            body = body.replace("OFFSET 0.00000 0.00000 0.00000", "OFFSET 0.00000 oops 0.00000", 1)
            with open(cls.broken_page, "w") as f:
                f.write(page[:start] + body)
            cls.interact_page = os.path.join(d, "interact.html")
            end = page.rindex("</body>")
            with open(cls.interact_page, "w") as f:
                f.write(page[:end] + INTERACTION_HARNESS + page[end:])
        fixture = os.path.join(d, "console_fixture.html")
        with open(fixture, "w") as f:
            f.write(CONSOLE_FIXTURE)

        runs = {"console": (fixture, "", None)}
        html_of = {name: os.path.join(d, name + ".html") for name in cls.pages}
        if "walk.bvh" in html_of:
            runs["walk5"] = (html_of["walk.bvh"], "frame=5", None)
            runs["walk_last"] = (html_of["walk.bvh"], "frame=1000", None)  # clamped to 59
            runs["broken"] = (cls.broken_page, "frame=0", None)
            runs["interact"] = (cls.interact_page, "frame=3", 3000)
        if "cmu.bvh" in html_of:
            runs["cmu"] = (html_of["cmu.bvh"], "frame=40", None)
        if cls.odd_name in html_of:
            runs["odd"] = (html_of[cls.odd_name], "frame=3", None)
        # A run takes 3 to 8 s; two at a time (more slows each one down as much as it saves).
        with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
            futures = {tag: pool.submit(chromium, page, frag, d, tag, vt) for tag, (page, frag, vt) in runs.items()}
            cls.runs = {tag: fut.result() for tag, fut in futures.items()}

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def run_of(self, tag):
        if tag not in self.runs:
            self.fail(f"no {tag} page: liftkit view failed: {self.view}")
        return self.runs[tag]

    def assert_silent(self, tag):
        _, _, stderr = self.run_of(tag)
        self.assertEqual(console_messages(stderr), [], f"{tag}: console output (the viewer must be silent)")

    def assert_rendered(self, tag, min_bones):
        dom, shot, stderr = self.run_of(tag)
        self.assertTrue(os.path.exists(shot), f"{tag}: no screenshot\n{stderr[-3000:]}")
        size, pixels = figure_pixels(shot)
        self.assertEqual(size, (WIDTH, HEIGHT))
        self.assertGreater(len(set(pixels)), 20, f"{tag}: too few distinct colours")
        self.assertGreater(foreground_count(pixels), 2000, f"{tag}: blank figure area")
        self.assertGreater(bone_count(pixels), min_bones, f"{tag}: no skeleton drawn")
        self.assertIsNone(attribute(dom, "data-error"))
        return dom, pixels

    # ---- the writer ----

    def test_view_writes_pages(self):
        for name in ["walk.bvh", "cmu.bvh", self.odd_name]:
            with self.subTest(name=name):
                self.assert_exit(self.view[name], 0)

    def test_page_is_self_contained(self):
        page = self.pages["walk.bvh"]
        for ref in ["http://", "https://", "<link", " src=", "import(", "fetch(", "XMLHttpRequest"]:
            self.assertNotIn(ref, page)
        name, text = decode_data_block(page)
        self.assertEqual(name, "walk.bvh")
        self.assertEqual(text, self.walk_text)

    def test_embedding_is_escaped(self):
        # A joint named "Neck</script><!--<script>" and a file name with & < > " ' both survive.
        page = self.pages[self.odd_name]
        name, text = decode_data_block(page)
        self.assertEqual(name, self.odd_name)
        with open(os.path.join(self.tmp.name, self.odd_name), newline="") as f:
            self.assertEqual(text, f.read())
        block = page[page.index('id="bvh-data"'):]
        self.assertNotIn("<", block[:block.index("</script")][1:])  # no "<" inside the block
        dom, _ = self.assert_rendered("odd", min_bones=300)
        self.assertEqual(title(dom), f"liftkit view: {self.odd_name} frame 3/60")
        self.assert_silent("odd")

    def test_malformed_bvh_exits_1_naming_the_line(self):
        r = self.view["bad.bvh"]
        self.assert_exit(r, 1)
        self.assertRegex(r.stderr, r"bad\.bvh:4: ")
        self.assertFalse(os.path.exists(os.path.join(self.tmp.name, "bad.bvh.html")))

    # ---- the page in Chromium ----

    def test_frames_render_and_differ(self):
        _, a = self.assert_rendered("walk5", min_bones=300)
        _, b = self.assert_rendered("walk_last", min_bones=300)
        changed = sum(1 for p, q in zip(a, b) if max(abs(x - y) for x, y in zip(p, q)) > 40)
        self.assertGreater(changed, 1500, "frames 5 and 59 look the same")

    def test_frame_hash_opens_that_frame(self):
        dom, _, _ = self.run_of("walk5")
        self.assertEqual(title(dom), "liftkit view: walk.bvh frame 5/60")
        self.assertEqual(attribute(dom, "data-frame"), "5")
        self.assertIn("frame 5 / 60", dom)
        self.assertIn("60 frames", dom)
        self.assertIn("30 fps", dom)
        self.assertIn(">walk.bvh<", dom)
        self.assertIn(">Play<", dom)  # paused
        dom, _, _ = self.run_of("walk_last")
        self.assertEqual(attribute(dom, "data-frame"), "59")  # #frame=1000, clamped
        self.assertEqual(title(dom), "liftkit view: walk.bvh frame 59/60")

    def test_controls(self):
        dom, _, stderr = self.run_of("interact")
        seen = attribute(dom, "data-harness")
        self.assertIsNotNone(seen, f"the harness did not finish\n{console_messages(stderr)}")
        seen = json.loads(seen)
        self.assertEqual(seen["opened"], [3, "Play"])   # #frame=3: paused there
        self.assertEqual(seen["hash"], 20)              # hashchange seeks
        self.assertEqual(seen["playing"], "Pause")
        # At 2x, 30 fps: 60 frames a second, less up to 0.25 s before the first tick.
        expected = 60 * seen["elapsed_s"]
        self.assertGreaterEqual(seen["advanced"], expected - 60 * 0.25 - 1, seen)
        self.assertLessEqual(seen["advanced"], expected + 1, seen)
        self.assertGreater(seen["advanced"], 5, seen)
        self.assertEqual(seen["space"], "Play")         # space pauses
        self.assertEqual(seen["still"], 0)
        self.assertEqual(seen["slider"], 42)
        self.assertEqual(seen["arrow"], 43)
        self.assertEqual(seen["negative"], 0)           # clamped
        self.assert_silent("interact")

    def test_cmu_file_renders(self):
        dom, _ = self.assert_rendered("cmu", min_bones=300)
        self.assertEqual(attribute(dom, "data-frame"), "40")
        self.assertIn("31 joints", dom)
        self.assertIn("120 frames", dom)
        self.assertIn("120 fps", dom)

    def test_viewer_pages_log_nothing(self):
        for tag in ["walk5", "walk_last", "cmu"]:
            with self.subTest(tag=tag):
                self.assert_silent(tag)

    def test_console_errors_are_detected(self):
        _, _, stderr = self.run_of("console")
        messages = console_messages(stderr)
        self.assertEqual(len(messages), 2, stderr[-3000:])
        self.assertTrue(messages[0].startswith('fixture console.error 7", source: file://'), messages)
        self.assertIn("Uncaught TypeError", messages[1])

    def test_parse_error_is_shown_on_the_page(self):
        dom, shot, stderr = self.run_of("broken")
        error = attribute(dom, "data-error")
        self.assertIsNotNone(error, dom[:2000])
        self.assertIn("walk.bvh: line 4: expected a Y offset", error)
        self.assertIn("Cannot read walk.bvh: line 4", dom)  # the visible message
        self.assertEqual(title(dom), "liftkit view: walk.bvh error")
        messages = console_messages(stderr)
        self.assertEqual(len(messages), 1, messages)
        self.assertIn("liftkit view: Cannot read walk.bvh: line 4", messages[0])
        with Image.open(shot) as im:
            pixels = list(im.convert("RGB").getdata())
        self.assertGreater(foreground_count(pixels), 2000, "the error page is blank")


if __name__ == "__main__":
    sys.exit(main_with_paths(ViewerTest, __doc__, sys.modules[__name__]))
