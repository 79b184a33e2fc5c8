#!/usr/bin/python3
"""End-to-end tests of seeds in `liftkit experiment run` (issue 20, first part): a plan with
`seeds` and a `baseline` trains every row once per seed into DIR/<run>/seed_<s>/; the
seeds' weights differ, the same seed reproduces bit for bit, `--seeds` replaces the plan's,
and mpjpe.md, results.json and compare.md hold what numpy computes from each seed's eval.json.

Also sweeps, `experiment compare` and report.html, opened in headless Chromium
(tests/chromium_page.py): drawn, silent, and showing the numbers of results.json.

Usage: test_experiment_seeds.py LIFTKIT
About half a minute on 2 cores. Needs chromium and python3-pil. Ends with "N passed, N failed".
"""

import html.parser
import json
import math
import os
import subprocess
import sys
import unittest

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from chromium_page import console_messages, load_page  # noqa: E402
from suite_runner import ClassTempDir, ExitCodeAssertions, main_with_paths  # noqa: E402

LIFTKIT = None
SEEDS = [1, 2]
SHORT = {"Walking": "Walk", "WalkDog": "WalkD.", "WalkTogether": "WalkT."}
# Both plans' [shared]: one epoch of tiny models on S1, tested on S9's walks.
SHARED = """\
[shared]
set = ['data.subjects_train=["S1"]', 'data.subjects_test=["S9"]', 'data.actions=["Walk"]',
       "train.batch_size=256", "train.epochs=1"]
"""
PLAN = """\
description = "Seeded"
runs = ["base", "wide"]
seeds = [1, 2]
baseline = "base"

""" + SHARED + """
[base]
config = "smoke"
label = "Base"
set = ["model.channels=16"]

[wide]
config = "smoke"
label = "Wide"
set = ["model.channels=24"]
"""


SWEEP_PLAN = """\
runs = ["vp"]
baseline = "vp@model.channels=8,train.lr=0.001"

""" + SHARED + """
[vp]
config = "smoke"
label = "VP </script><!-- &"
sweep = { "model.channels" = [8, 12], "train.lr" = [1e-3, 2e-3] }
"""


def liftkit(*args):
    return subprocess.run([LIFTKIT, "--threads", "1", *map(str, args)], capture_output=True, text=True, timeout=600)


def weights(path):
    return {k: v for k, v in torch.jit.load(path).state_dict().items() if k.startswith("model/weights.")}


def splitmix64(seed, counters):
    """SplitMix64's output number `counters` from state `seed` (numpy uint64, wrapping)."""
    with np.errstate(over="ignore"):
        z = np.uint64(seed) + (counters + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def bootstrap(sequences, resamples=10000, seed=20):
    """The paired bootstrap of experiments/stats.h, written again in numpy: `sequences` is
    [(group, frames, difference)] in the baseline's order; returns (Avg, lo, hi, share better)."""
    groups = sorted({g for g, _, _ in sequences})
    n = len(sequences)
    u = (splitmix64(seed, np.arange(resamples * n, dtype=np.uint64)) >> np.uint64(11)).astype(np.float64) * 2.0 ** -53
    u = u.reshape(resamples, n)
    stats, point, offset = [], [], 0
    for g in groups:
        f = np.array([fr for gg, fr, _ in sequences if gg == g], dtype=np.float64)
        d = np.array([dd for gg, _, dd in sequences if gg == g])
        m = len(f)
        idx = np.minimum((u[:, offset:offset + m] * m).astype(np.int64), m - 1)
        stats.append((f[idx] * d[idx]).sum(axis=1) / f[idx].sum(axis=1))
        point.append((f * d).sum() / f.sum())
        offset += m
    avg = np.mean(stats, axis=0)
    lo, hi = np.quantile(avg, [0.025, 0.975])
    return float(np.mean(point)), float(lo), float(hi), float(np.mean([d < 0 for _, _, d in sequences]))


def sequence_diffs(rows, bases, key):
    """Per sequence, the mean over paired seeds of row minus baseline (eval.json dicts)."""
    out = []
    for i, q in enumerate(bases[0]["sequences"]):
        d = [r["sequences"][i][key] - b["sequences"][i][key] for r, b in zip(rows, bases)]
        for r in rows:
            assert (r["sequences"][i]["action"], r["sequences"][i]["camera"]) == (q["action"], q["camera"])
        out.append((q["action"].split(" ")[0], q["frames"], sum(d) / len(d)))
    return out


class Node:
    def __init__(self, tag, attrs, parent):
        self.tag, self.attrs, self.parent, self.children, self.parts = tag, dict(attrs), parent, [], []

    def text(self):
        return "".join(p if isinstance(p, str) else p.text() for p in self.parts)

    def has_class(self, name):
        return name in (self.attrs.get("class") or "").split()


class Dom(html.parser.HTMLParser):
    """A dumped page as a tree of Nodes; find() walks it."""
    VOID = {"meta", "link", "br", "hr", "img", "input"}

    def __init__(self, text):
        super().__init__(convert_charrefs=True)
        self.root = self.current = Node("#root", {}, None)
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        node = Node(tag, attrs, self.current)
        self.current.children.append(node)
        self.current.parts.append(node)
        if tag not in self.VOID:
            self.current = node

    def handle_endtag(self, tag):
        node = self.current
        while node is not self.root and node.tag != tag:
            node = node.parent
        if node is not self.root:
            self.current = node.parent

    def handle_data(self, data):
        self.current.parts.append(data)

    def find(self, tag, within=None, cls=None, **attrs):
        """Every `tag` below `within` (or the page) with class `cls` and the attributes given
        (None: present with any value)."""
        out, stack = [], [within or self.root]
        while stack:
            node = stack.pop()
            for child in reversed(node.children):
                stack.append(child)
            if node.tag == tag and (cls is None or node.has_class(cls)) and all(
                    k in node.attrs and (v is None or node.attrs[k] == v) for k, v in attrs.items()):
                out.append(node)
        return out


def t975(df):
    """Student t's 0.975 quantile, from the density integrated numerically (independent of liftkit)."""
    xs = np.linspace(0, 60, 600001)
    c = math.gamma((df + 1) / 2) / (math.sqrt(df * math.pi) * math.gamma(df / 2))
    f = c * (1 + xs ** 2 / df) ** (-(df + 1) / 2)
    cdf = 0.5 + np.concatenate([[0], np.cumsum((f[1:] + f[:-1]) / 2 * np.diff(xs))])  # trapezoids
    return float(np.interp(0.975, cdf, xs))


class ExperimentSeedsTest(ClassTempDir, ExitCodeAssertions, unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()
        cls.data = cls.path("synth.h5")
        assert liftkit("data", "synth", "--out", cls.data, "--subjects", "S1,S9", "--frames", 40).returncode == 0
        cls.plan = cls.path("plan.toml")
        with open(cls.plan, "w") as f:
            f.write(PLAN)
        cls.out = cls.path("out")
        cls.r = liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.out)
        cls.again = liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.path("again"),
                            "--seeds", "2")
        # The same plan in two shards, at the same time, then `experiment report`.
        cls.sharded = cls.path("sharded")
        cls.list_before = liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.sharded, "--list")
        procs = [subprocess.Popen([LIFTKIT, "--threads", "1", "experiment", "run", cls.plan, "--data", cls.data,
                                   "--out", cls.sharded, "--shard", f"{i}/2"], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for i in (0, 1)]
        cls.shards = [p.communicate(timeout=600) + (p.returncode,) for p in procs]
        cls.files_after_shards = sorted(os.listdir(cls.sharded))
        cls.report = liftkit("experiment", "report", cls.plan, "--data", cls.data, "--out", cls.sharded)
        cls.list_after = liftkit("experiment", "run", cls.plan, "--data", cls.data, "--out", cls.sharded, "--list")

    def eval_json(self, run, seed, out=None):
        with open(os.path.join(out or self.out, run, f"seed_{seed}", "eval.json")) as f:
            return json.load(f)

    def test_every_row_runs_once_per_seed(self):
        self.assert_exit(self.r, 0)
        for run in ("base", "wide"):
            self.assertEqual(sorted(os.listdir(os.path.join(self.out, run))), ["seed_1", "seed_2"])
        self.assertIn("== run 4/4 wide seed 2", self.r.stdout)
        self.assertTrue(os.path.exists(os.path.join(self.out, "compare.md")))
        # loss.svg: each row's mean curves (train, val) over a min..max band of its seeds.
        with open(os.path.join(self.out, "loss.svg")) as f:
            svg = f.read()
        self.assertEqual(svg.count("<polygon"), 4)
        self.assertEqual(svg.count("<polyline"), 4)
        self.assertIn("mean over seeds, band min to max", svg)

    def test_seeds_differ_and_the_same_seed_reproduces(self):
        self.assert_exit(self.again, 0)
        a = weights(os.path.join(self.out, "base", "seed_1", "last.pt"))
        b = weights(os.path.join(self.out, "base", "seed_2", "last.pt"))
        self.assertGreater(len(a), 10)
        self.assertTrue(any(not torch.equal(a[k], b[k]) for k in a), "seeds 1 and 2 trained the same weights")
        c = weights(os.path.join(self.path("again"), "base", "seed_2", "last.pt"))
        self.assertEqual([k for k in b if not torch.equal(b[k], c[k])], [])
        self.assertEqual(sorted(os.listdir(os.path.join(self.path("again"), "base"))), ["seed_2"])

    def test_tables_and_comparison_agree_with_numpy(self):
        with open(os.path.join(self.out, "results.json")) as f:
            results = json.load(f)
        self.assertEqual(results["seeds"], SEEDS)
        avg = {run: np.array([self.eval_json(run, s)["average"]["mpjpe"] for s in SEEDS]) for run in ("base", "wide")}
        for row in results["summary"]:
            v = avg[row["name"]]
            self.assertAlmostEqual(row["average"]["mpjpe"]["mean"], v.mean(), places=9)
            self.assertAlmostEqual(row["average"]["mpjpe"]["std"], v.std(ddof=1), places=9)
        with open(os.path.join(self.out, "mpjpe.md")) as f:
            md = f.read()
        v = avg["wide"]
        self.assertIn(f"| {v.mean():.1f} ± {v.std(ddof=1):.1f} |", md)
        d = avg["wide"] - avg["base"]
        half = t975(len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d))
        with open(os.path.join(self.out, "compare.md")) as f:
            row = [line for line in f.read().splitlines() if line.startswith("| Wide |")][0]
        cells = [c.strip() for c in row.strip("|").split("|")]
        t_excludes = bool(d.mean() - half > 0 or d.mean() + half < 0)
        self.assertEqual(cells[1].split()[0], f"{d.mean():+.1f}")
        self.assertEqual(cells[2], f"[{d.mean() - half:+.1f}, {d.mean() + half:+.1f}]" + (" *" if t_excludes else ""))
        self.assertEqual(cells[9], "2")
        # The bootstrap over test sequences, recomputed in numpy from the seeds' eval.json.
        rows = [self.eval_json("wide", s) for s in SEEDS]
        bases = [self.eval_json("base", s) for s in SEEDS]
        compare = results["compare"][0]
        self.assertEqual(results["baseline"], "base")
        self.assertEqual(compare["name"], "wide")
        for key, column in (("mpjpe", 3), ("p_mpjpe", 7)):
            seqs = sequence_diffs(rows, bases, key)
            self.assertGreaterEqual(len(seqs), 12)
            mean, lo, hi, better = bootstrap(seqs)
            got = compare[key]
            self.assertEqual(got["sequences"], len(seqs))
            self.assertAlmostEqual(got["bootstrap"][0], lo, places=9)
            self.assertAlmostEqual(got["bootstrap"][1], hi, places=9)
            self.assertAlmostEqual(got["share_better"], better, places=12)
            self.assertAlmostEqual(got["mean"], mean, places=9)  # the bootstrap's centre is the t mean
            self.assertEqual(cells[column], f"[{lo:+.1f}, {hi:+.1f}]" + (" *" if lo > 0 or hi < 0 else ""))
            self.assertEqual(cells[column + 1], f"{100 * better:.0f}%")
        self.assertEqual(cells[10], str(len(sequence_diffs(rows, bases, "mpjpe"))))
        self.assertEqual(cells[1].endswith("*"), t_excludes or "*" in cells[3])

    def test_shards_then_report_equal_the_whole_plan(self):
        for out, err, code in self.shards:
            self.assertEqual(code, 0, out + err)
            self.assertIn("writes the tables", out)
        self.assertEqual(self.files_after_shards, ["base", "wide"], "a shard wrote a table")
        self.assert_exit(self.report, 0)
        for name in ("mpjpe.md", "p_mpjpe.md", "compare.md"):
            with open(os.path.join(self.out, name)) as a, open(os.path.join(self.sharded, name)) as b:
                self.assertEqual(a.read(), b.read(), name)
        strip = lambda runs: [{k: v for k, v in r.items() if k not in ("train_seconds", "samples_per_s")} for r in runs]
        with open(os.path.join(self.out, "results.json")) as a, open(os.path.join(self.sharded, "results.json")) as b:
            whole, parts = json.load(a), json.load(b)
        self.assertEqual(strip(whole["runs"]), strip(parts["runs"]))
        self.assertEqual(whole["summary"], parts["summary"])

    # ---- sweeps ----

    def test_a_sweep_runs_one_row_per_combination(self):
        plan = self.path("sweep.toml")
        with open(plan, "w") as f:
            f.write(SWEEP_PLAN)
        out = self.path("sweep")
        listed = liftkit("experiment", "run", plan, "--data", self.data, "--out", out, "--list")
        self.assert_exit(listed, 0)
        names = [f"vp@model.channels={c},train.lr={lr}" for c in (8, 12) for lr in ("0.001", "0.002")]
        self.assertEqual([line.split()[1] for line in listed.stdout.splitlines()], names)
        r = liftkit("experiment", "run", plan, "--data", self.data, "--out", out)
        self.assert_exit(r, 0)
        self.assertEqual(sorted(os.listdir(out)), sorted(names + ["compare.md", "loss.svg", "mpjpe.md", "p_mpjpe.md", "report.html",
                                                                  "results.csv", "results.json"]))
        with open(os.path.join(out, "results.json")) as f:
            results = json.load(f)
        self.assertEqual([run["name"] for run in results["runs"]], names)
        self.assertEqual(results["runs"][3]["sweep"], {"model.channels": "12", "train.lr": "0.002"})
        self.assertEqual(results["runs"][1]["label"], "VP </script><!-- & (model.channels=8, train.lr=0.002)")
        for run in results["runs"]:  # each row trained what its name says
            with open(os.path.join(out, run["name"], "config.toml")) as f:
                config = f.read()
            self.assertIn(f"\nchannels = {run['sweep']['model.channels']}  #", config)
            self.assertIn(f"\nlr = {run['sweep']['train.lr']}\n", config)
        self.assertEqual(results["runs"][0]["parameters"] < results["runs"][2]["parameters"], True)
        with open(os.path.join(out, "mpjpe.md")) as f:
            self.assertIn("| VP &lt;/script&gt;&lt;!-- &amp; (model.channels=12, train.lr=0.001) |", f.read())
        with open(os.path.join(out, "compare.md")) as f:
            self.assertEqual(len([line for line in f if line.startswith("| VP &lt;/script&gt;")]), 3)
        # The report shows the label as text: nothing in it ends the data block or opens a comment.
        dom, _, err = load_page(os.path.join(out, "report.html"), "", self.tmp.name, "sweep", 1000, 2400)
        self.assertEqual(console_messages(err), [])
        page = Dom(dom)
        rows = page.find("tr", **{"data-row": None})
        self.assertEqual(len(rows), 2 * 4)  # two tables
        self.assertEqual(rows[1].children[0].text(), "VP </script><!-- & (model.channels=8, train.lr=0.002)")

    # ---- report.html ----

    def test_report_page_draws_the_results(self):
        self.assert_exit(self.r, 0)
        avg = {run: np.array([self.eval_json(run, s)["average"]["mpjpe"] for s in SEEDS]) for run in ("base", "wide")}
        # Sorted by Avg in the direction that reverses the plan's order (base, wide).
        descending = avg["base"].mean() < avg["wide"].mean()
        dom, shot, err = load_page(os.path.join(self.out, "report.html"), "sort=-Avg" if descending else "sort=Avg",
                                   self.tmp.name, "report", 1000, 2400)
        self.assertEqual(console_messages(err), [], "the report page must be silent")
        page = Dom(dom)
        with open(os.path.join(self.out, "results.json")) as f:
            results = json.load(f)
        # Two sortable tables, sorted as the fragment asks.
        tables = page.find("table", cls="sortable")
        self.assertEqual([t.attrs["data-metric"] for t in tables], ["mpjpe", "p_mpjpe"])
        header = [th.text() for th in page.find("th", within=tables[0])]
        self.assertEqual(header[0], "Method")
        self.assertEqual(header[-3:], ["Avg", "Seeds", "Parameters"])
        avg_th = page.find("th", within=tables[0])[header.index("Avg")]
        self.assertTrue(avg_th.has_class("sorted-desc" if descending else "sorted-asc"), avg_th.attrs)
        rows = page.find("tr", within=tables[0], **{"data-row": None})
        self.assertEqual([r.attrs["data-row"] for r in rows], ["wide", "base"])
        for r in rows:
            v = avg[r.attrs["data-row"]]
            self.assertEqual(r.children[header.index("Avg")].text(), f"{v.mean():.1f} \u00b1 {v.std(ddof=1):.1f}")
            self.assertEqual(r.children[header.index("Seeds")].text(), "2")
        # The comparison: the difference and both intervals of results.json, drawn.
        charts = page.find("svg", cls="compare-chart")
        self.assertEqual([c.attrs["data-metric"] for c in charts], ["mpjpe", "p_mpjpe"])
        for chart in charts:
            got = results["compare"][0][chart.attrs["data-metric"]]
            dots = page.find("circle", within=chart, cls="difference")
            self.assertEqual(len(dots), 1)
            self.assertAlmostEqual(float(dots[0].attrs["data-value"]), got["mean"], places=9)
            for kind in ("t", "bootstrap"):
                bars = page.find("line", within=chart, cls=kind)
                self.assertEqual(len(bars), 1, kind)
                self.assertAlmostEqual(float(bars[0].attrs["data-lo"]), got[kind][0], places=9)
                self.assertAlmostEqual(float(bars[0].attrs["data-hi"]), got[kind][1], places=9)
        # Per-action bars: every row in every group and Avg; bar heights ordered as the means.
        groups = list(self.eval_json("base", 1)["actions"])
        bars = page.find("rect", cls="bar")
        self.assertEqual(len(bars), 2 * (len(groups) + 1))
        for bar in bars:
            self.assertGreater(float(bar.attrs["height"]), 0)
        # Loss curves: train and validation per row, each over a band of its two seeds.
        curves = page.find("svg", cls="loss-curves")[0]
        self.assertEqual(len(page.find("polyline", within=curves, cls="curve")), 4)
        self.assertEqual(len(page.find("polygon", within=curves, cls="band")), 4)
        # Drawn: both rows' colours are on the screen.
        from PIL import Image
        with Image.open(shot) as im:
            colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
        count = {c: n for n, c in colours}
        self.assertGreater(count.get((0x1f, 0x77, 0xb4), 0), 200)
        self.assertGreater(count.get((0xff, 0x7f, 0x0e), 0), 200)

    def test_runs_may_train_data_parallel(self):
        plan = self.path("nproc.toml")
        with open(plan, "w") as f:
            f.write(SWEEP_PLAN.replace('"train.lr" = [1e-3, 2e-3]', '"train.lr" = [1e-3]'))
        out = self.path("nproc")
        r = liftkit("experiment", "run", plan, "--data", self.data, "--out", out, "--nproc", "2")
        self.assert_exit(r, 0)
        self.assertEqual(r.stdout.count("| 2 processes (gloo"), 2, r.stdout)  # both rows, two ranks each
        for name in ("vp@model.channels=8,train.lr=0.001", "vp@model.channels=12,train.lr=0.001"):
            self.assertTrue(os.path.exists(os.path.join(out, name, "eval.json")), name)
        self.assertIn("| VP &lt;/script&gt;", open(os.path.join(out, "mpjpe.md")).read())

    # ---- experiment compare ----

    def compare_rows(self, stdout):
        """{protocol: {action: cells}} from `experiment compare`'s tables."""
        tables, current = {}, None
        for line in stdout.splitlines():
            if line in ("MPJPE", "P-MPJPE"):
                current = tables.setdefault(line, {})
            elif current is not None and line.startswith("| ") and not line.startswith("| Action") \
                    and not line.startswith("| :"):
                cells = [c.strip() for c in line.strip("|").split("|")]
                current[cells[0]] = cells
        return tables

    def write_shifted(self, name, source, shift):
        """`source`'s eval.json with every error `shift` mm larger."""
        with open(source) as f:
            report = json.load(f)
        for entry in [*report["actions"].values(), report["average"], *report["sequences"]]:
            for key in ("mpjpe", "p_mpjpe", "n_mpjpe"):
                entry[key] += shift
        path = self.path(name)
        with open(path, "w") as f:
            json.dump(report, f)
        return path

    def test_compare_two_rows_by_seed(self):
        self.assert_exit(self.r, 0)
        out_md = self.path("compare_rows.md")
        r = liftkit("experiment", "compare", os.path.join(self.out, "base"), os.path.join(self.out, "wide"),
                    "--out", out_md)
        self.assert_exit(r, 0)
        self.assertIn("2 paired runs (by seed)", r.stdout)
        with open(out_md) as f:
            self.assertEqual(f.read(), r.stdout)
        tables = self.compare_rows(r.stdout)
        rows = [self.eval_json("wide", s) for s in SEEDS]
        bases = [self.eval_json("base", s) for s in SEEDS]
        for protocol, key in (("MPJPE", "mpjpe"), ("P-MPJPE", "p_mpjpe")):
            seqs = sequence_diffs(rows, bases, key)
            mean, lo, hi, better = bootstrap(seqs)
            avg = tables[protocol]["**Avg**"]
            self.assertEqual(avg[1], str(len(seqs)))
            self.assertEqual(avg[4], f"{mean:+.1f}")
            self.assertEqual(avg[6], f"[{lo:+.1f}, {hi:+.1f}]" + (" *" if lo > 0 or hi < 0 else ""))
            self.assertEqual(avg[7], f"{100 * better:.0f}%")
            # Per action: the group's frame-weighted difference.
            for group, values in bases[0]["actions"].items():
                g = [(f, d) for gg, f, d in seqs if gg == group]
                expected = sum(f * d for f, d in g) / sum(f for f, _ in g)
                self.assertEqual(tables[protocol][SHORT[group]][4], f"{expected:+.1f}", (protocol, group))

    def test_compare_identical_and_shifted_models(self):
        self.assert_exit(self.r, 0)
        base = os.path.join(self.out, "base", "seed_1", "eval.json")
        r = liftkit("experiment", "compare", base, base)
        self.assert_exit(r, 0)
        for protocol in ("MPJPE", "P-MPJPE"):
            avg = self.compare_rows(r.stdout)[protocol]["**Avg**"]
            self.assertEqual(avg[4:8], ["+0.0", "-", "[+0.0, +0.0]", "0%"], r.stdout)
        r = liftkit("experiment", "compare", base, self.write_shifted("shifted.json", base, 10.0))
        self.assert_exit(r, 0)
        for protocol in ("MPJPE", "P-MPJPE"):
            rows = self.compare_rows(r.stdout)[protocol]
            self.assertEqual(rows["**Avg**"][4:8], ["+10.0", "-", "[+10.0, +10.0] *", "0%"], r.stdout)
            for cells in rows.values():
                self.assertEqual(cells[4], "+10.0")

    def test_compare_a_predictions_file(self):
        self.assert_exit(self.r, 0)
        run = os.path.join(self.out, "wide", "seed_2")
        predictions = self.path("wide2.h5")
        e = liftkit("eval", "--checkpoint", os.path.join(run, "best.pt"), "--data", self.data, "--subjects", "S9",
                    "--actions", "Walk", "--save-predictions", predictions)
        self.assert_exit(e, 0)
        # The predictions file against the run's own eval.json: the same errors, recomputed.
        r = liftkit("experiment", "compare", run, predictions)
        self.assert_exit(r, 0)
        avg = self.compare_rows(r.stdout)["MPJPE"]["**Avg**"]
        self.assertIn(avg[4], ("+0.0", "-0.0"), r.stdout)
        with open(os.path.join(run, "eval.json")) as f:
            self.assertEqual(avg[2], f"{json.load(f)['average']['mpjpe']:.1f}")

    def test_compare_refuses_what_cannot_be_paired(self):
        self.assert_exit(self.r, 0)
        missing = self.path("nothing-here")
        r = liftkit("experiment", "compare", missing, os.path.join(self.out, "base"))
        self.assert_exit(r, 1)
        self.assertIn(missing, r.stderr)
        with open(os.path.join(self.out, "base", "seed_1", "eval.json")) as f:
            report = json.load(f)
        report["sequences"] = report["sequences"][1:]
        fewer = self.path("fewer.json")
        with open(fewer, "w") as f:
            json.dump(report, f)
        r = liftkit("experiment", "compare", os.path.join(self.out, "base", "seed_1"), fewer)
        self.assert_exit(r, 1)
        self.assertIn("cannot be paired over test sequences", r.stderr)
        # A row directory (two seeds) against one run: no common seed.
        r = liftkit("experiment", "compare", os.path.join(self.out, "base"), fewer)
        self.assert_exit(r, 1)
        self.assertIn("share no seed", r.stderr)

    def test_list_shows_every_run_and_its_state(self):
        self.assert_exit(self.list_before, 0)
        lines = self.list_before.stdout.splitlines()
        self.assertEqual(len(lines), 4)
        self.assertEqual(lines[3].split()[:4], ["3", "wide", "seed", "2"])
        self.assertTrue(all(line.endswith(" new") for line in lines), lines)
        self.assertTrue(all(line.endswith(" done") for line in self.list_after.stdout.splitlines()),
                        self.list_after.stdout)
        r = liftkit("experiment", "report", self.plan, "--data", self.data, "--out", self.path("empty"))
        self.assert_exit(r, 1)
        self.assertIn("no run of", r.stderr)
        r = liftkit("experiment", "run", self.plan, "--data", self.data, "--out", self.path("x"), "--shard", "2/2")
        self.assert_exit(r, 2)
        self.assertIn("expected I/N", r.stderr)

    def test_bad_seeds_are_refused(self):
        r = liftkit("experiment", "run", self.plan, "--data", self.data, "--out", self.path("bad"), "--seeds", "1,1")
        self.assert_exit(r, 2)
        self.assertIn("--seeds lists 1 twice", r.stderr)


if __name__ == "__main__":
    sys.exit(main_with_paths(ExperimentSeedsTest, __doc__, sys.modules[__name__]))
