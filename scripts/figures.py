#!/usr/bin/env python3
"""Every measured figure that README.md, docs/*.md and bench/README.md print, generated
from the committed outputs of the runs that produced it, so that no figure is typed by
hand and none can drift from its run:

- tests/baselines/study/: the golden outputs of pipelines/validation.toml (which includes
  the study). CI recomputes them from nothing and compares (scripts/regression.sh), so a
  figure generated from them is the figure today's code produces.
- tests/baselines/figures/*.json: figures other tests measure (a calibration case, the
  coefficients of a tumbling drop, a perturbed station), which those tests compare with
  the committed files (tests/common/figures.rs), so they are current too;
- bench/results/*.json: the benchmark runs, each with its date, commit and machine.

In the Markdown files a figure sits between markers that do not render:

    inline:  ... within <!--fig:study.cd_dev_max-->2.77 %<!--/fig--> of the truth ...
    block:   <!--figures:study.fraction_table-->
             | the generated table |
             <!--/figures-->

`python3 scripts/figures.py` rewrites the text between the markers and docs/figures.md;
`python3 scripts/figures.py --check` writes nothing and exits 1, naming the file, line and
figure, where the committed text differs from what it would write (CI runs it). A marker
naming a figure that is not defined here is an error, as is a figure whose source file
is missing, so a renamed key cannot leave a stale number behind.

The functions below pick and format, and at most divide two recorded numbers (a ratio, a
share of a total): every measurement is dragflow's (the validation report's keys are
recomputed from exported tables in tests/study.rs), a test's or a benchmark script's.

Usage: scripts/figures.py [--check] [--root DIR]
"""

import argparse
import json
import os
import re
import sys

STUDY = "tests/baselines/study"
VALIDATION_JSON = f"{STUDY}/validation/report/validation.json"
VALIDATION_MD = f"{STUDY}/validation/report/validation.md"
RECON_BANK_JSON = f"{STUDY}/cube_views_reconstructed/views/bank.json"
BASELINE_JSON = f"{STUDY}/baseline.json"
FIGURES_MD = "docs/figures.md"
# Files whose markers are filled (docs/figures.md is written whole).
MARKED = ["README.md", "bench/README.md"]
MARKED_GLOB_DIRS = ["docs"]

INLINE = re.compile(r"<!--fig:([A-Za-z0-9_.\-]+)-->(.*?)<!--/fig-->")
# A block's markers stand on lines of their own, indented alike (a table inside a list
# item); the generated lines get the same indentation.
BLOCK = re.compile(r"^([ \t]*)<!--figures:([A-Za-z0-9_.\-]+)-->\n(.*?)^[ \t]*<!--/figures-->", re.S | re.M)


class FigureError(Exception):
    """A figure that cannot be made: a missing source or key."""


class Sources:
    """The committed run outputs, read once when first used."""

    def __init__(self, root):
        self.root = root
        self._cache = {}

    def _load(self, rel, how):
        if rel not in self._cache:
            path = os.path.join(self.root, rel)
            if not os.path.isfile(path):
                raise FigureError(f"{rel} is missing (see scripts/figures.py's docstring)")
            with open(path, encoding="utf-8") as f:
                self._cache[rel] = how(f)
        return self._cache[rel]

    def json(self, rel):
        return self._load(rel, json.load)

    def text(self, rel):
        return self._load(rel, lambda f: f.read())

    def v(self, key):
        """A key of the validation report."""
        v = self.json(VALIDATION_JSON)
        if key not in v or v[key] is None:
            raise FigureError(f"{VALIDATION_JSON} has no value at `{key}`")
        return v[key]

    def row(self, table, field, name):
        """The row of validation table `table` whose `field` is `name`."""
        for r in self.v(table):
            if r.get(field) == name:
                return r
        raise FigureError(f"{VALIDATION_JSON}: `{table}` has no row with {field} = {name}")

    def bench(self, suite):
        """bench/results/SUITE.json."""
        return self.json(f"bench/results/{suite}.json")


# ---- formatting ---------------------------------------------------------------------------


def fixed(x, digits):
    """`x` with `digits` decimals."""
    return f"{x:.{digits}f}"


def pct(x, digits=2):
    return f"{x:.{digits}f} %"


def deg(x, digits=2):
    return f"{x:.{digits}f}°"


def thousands(n):
    """1 234 567: digits grouped by spaces, as the docs write them."""
    return f"{int(n):,}".replace(",", " ")


def ktext(n):
    """308 278 -> '308 k'."""
    return f"{round(n / 1000):d} k"


FRACTION_NAMES = {
    "plastics": "3D plastics",
    "cardboard": "cardboard",
    "foils": "foils",
    "textiles": "textiles",
}


def md_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


# ---- the figures ----------------------------------------------------------------------------
# name -> (what it is, function of the sources returning the text). Inline figures return
# one line; blocks (tables) end with a newline.

FIGURES = {}


def figure(name, what):
    def register(f):
        FIGURES[name] = (what, f)
        return f

    return register


# Keys of the validation report printed as they are, in %: (figure, what, key, decimals).
REPORT_PERCENTAGES = [
    ("study.cd_dev_max", "worst fraction's |mean c_D − true mean| / true mean", "fraction_cd_mean_dev_pct_max", 2),
    ("study.cl_dev_max", "worst fraction's |mean c_L − true mean| / true mean", "fraction_cl_mean_dev_pct_max", 2),
    ("study.cd_dev_max_paper", "worst fraction's c_D deviation with the paper's constant-velocity balance",
     "fraction_cd_mean_dev_pct_max_paper", 1),
    ("study.cl_dev_max_paper", "worst fraction's c_L deviation with the paper's balance",
     "fraction_cl_mean_dev_pct_max_paper", 0),
    ("study.cd_dev_max_fixed", "worst fraction's c_D deviation with the paper's fixed 40 DN threshold",
     "fraction_cd_mean_dev_pct_max_fixed", 2),
    ("study.cl_dev_max_fixed", "worst fraction's c_L deviation with the paper's fixed threshold",
     "fraction_cl_mean_dev_pct_max_fixed", 2),
    ("sphere.cd_dev", "the validation's falling sphere: |mean c_D − truth| / truth", "sphere_cd_dev_pct", 3),
    ("tracking.position_dev", "static sphere 0.6–4.0 m: mean position deviation", "position_mean_dev_pct", 3),
    ("tracking.terminal_dev", "falling sphere: terminal velocity against √(2mg/(ρAc_D))",
     "terminal_velocity_dev_pct", 3),
    ("tracking.terminal_truth_dev", "falling sphere: terminal velocity against the simulated velocity",
     "terminal_velocity_truth_dev_pct", 3),
    ("matching.reconstructed_flow", "the cube's flow area through the reconstructed mesh",
     "flow_area_median_err_pct_reconstructed", 2),
]
for _name, _what, _key, _digits in REPORT_PERCENTAGES:
    FIGURES[_name] = (_what, (lambda k, d: lambda s: pct(s.v(k), d))(_key, _digits))


@figure("study.frames", "kept frames of the four RDF fractions together")
def _(s):
    return str(sum(int(r["frames"]) for r in s.v("fraction_table")))


@figure("study.fraction_table", "per-fraction means against the truth (docs/study.md)")
def _(s):
    rows = []
    for r in s.v("fraction_table"):
        rows.append(
            [
                FRACTION_NAMES.get(r["fraction"], r["fraction"]),
                str(r["frames"]),
                f"{fixed(r['cd_mean'], 3)} ({fixed(r['cd_true_mean'], 3)})",
                pct(r["cd_dev_pct"]),
                f"{fixed(r['cl_mean'], 3)} ({fixed(r['cl_true_mean'], 3)})",
                pct(r["cl_dev_pct"]),
                f"{fixed(r['vy_mean'], 2)} ({fixed(r['vy_true_mean'], 2)})",
                f"{pct(r['cd_dev_pct_paper'], 1)}, {pct(r['cl_dev_pct_paper'], 0)}",
                f"{r['frames_fixed']} frames: {pct(r['cd_dev_pct_fixed'], 2)}, {pct(r['cl_dev_pct_fixed'], 2)}",
            ]
        )
    return md_table(
        [
            "fraction",
            "frames",
            "c_D mean (truth)",
            "deviation",
            "c_L mean (truth)",
            "deviation",
            "v_y (truth), m/s",
            "paper's balance: c_D, c_L deviation",
            "paper's fixed 40 DN threshold: frames, c_D, c_L deviation",
        ],
        rows,
    )


@figure("study.model_table", "the model particles' c_D against truth and literature")
def _(s):
    rows = []
    for r in s.v("model_table"):
        lo, hi = r.get("literature_lo"), r.get("literature_hi")
        lit = "" if lo is None else (fixed(lo, 2) if lo == hi else f"{fixed(lo, 2)}–{fixed(hi, 2)}")
        if "within_literature" in r:
            verdict = "within" if r["within_literature"] else "outside"
        elif "literature_dev_pct" in r:
            verdict = f"{pct(r['literature_dev_pct'])} off"
        else:
            verdict = ""
        rows.append(
            [
                r["particle"],
                str(r["frames"]),
                fixed(r["cd_mean"], 4),
                fixed(r["cd_true_mean"], 4),
                pct(r["cd_dev_pct"]),
                lit,
                verdict,
            ]
        )
    return md_table(
        ["particle", "frames", "c_D mean", "truth", "deviation", "literature", ""], rows
    )


for _f in FRACTION_NAMES:
    FIGURES[f"study.{_f}_cd_dev_paper"] = (
        f"{_f}: mean c_D deviation with the paper's constant-velocity balance",
        (lambda fr: lambda s: pct(s.row("fraction_table", "fraction", fr)["cd_dev_pct_paper"], 0))(_f),
    )


def model(s, name):
    return s.row("model_table", "particle", name)


@figure("study.model_sphere", "the study's sphere: mean c_D (truth)")
def _(s):
    r = model(s, "sphere")
    return f"{fixed(r['cd_mean'], 4)} (truth {fixed(r['cd_true_mean'], 4)})"


@figure("study.model_cube", "the study's cube: mean c_D (truth)")
def _(s):
    r = model(s, "cube")
    return f"{fixed(r['cd_mean'], 3)} (truth {fixed(r['cd_true_mean'], 3)})"


@figure("study.model_cylinder", "the study's cylinder: mean c_D (truth)")
def _(s):
    r = model(s, "cylinder")
    return f"{fixed(r['cd_mean'], 3)} (truth {fixed(r['cd_true_mean'], 3)})"


@figure("sphere.cd", "the validation's falling sphere: mean c_D against the truth's")
def _(s):
    return f"{fixed(s.v('sphere_cd_mean'), 4)} against {fixed(s.v('sphere_cd_truth'), 4)}"


@figure("sphere.cd_frames_skipped", "the falling sphere's frames without a valid track point")
def _(s):
    return str(s.v("sphere_cd_frames_skipped"))


@figure("sphere.cd_frames", "the frames it is averaged over")
def _(s):
    return str(s.v("sphere_cd_frames"))


def geometry_key(name, quantity):
    """|deviation| of a validation particle's area, volume or worst inertia element."""
    key = f"{name}_inertia_dev_pct_max" if quantity == "inertia" else f"{name}_{quantity}_dev_pct"
    return lambda s: pct(s.v(key), 3 if quantity == "volume" else 2)


for _name in ["cube", "sphere", "foil"]:
    for _q in ["area", "volume", "inertia"]:
        FIGURES[f"geometry.{_name}_{_q}"] = (
            f"the validation's {_name} through photogrammetry: {_q} deviation (signed in the table)",
            geometry_key(_name, _q),
        )


@figure("geometry.table", "Table 1 through the simulated photogrammetry chain")
def _(s):
    rows = []
    for r in s.v("geometry_table"):
        rows.append(
            [
                r["particle"],
                r["quantity"],
                f"{r['model']:.4g} {r['unit']}",
                f"{r['actual']:.4g} {r['unit']}",
                f"{r['deviation_pct']:+.3f} %",
            ]
        )
    return md_table(["particle", "quantity", "measured", "truth", "deviation"], rows)


GEOMETRY_LABELS = {
    "cube": "20 mm cube, 0.245 g (paper: 4.58 %, 3.03–4.61 %)",
    "sphere": "30 mm sphere, 0.3 g",
    "foil": "foil 80 × 50 × 0.1 mm (ball pivoting)",
}


@figure("geometry.validation_table", "area, volume and worst inertia element of the validation's particles")
def _(s):
    rows = []
    table = s.v("geometry_table")
    for name, label in GEOMETRY_LABELS.items():
        mine = [r for r in table if r["particle"] == name]
        if not mine:
            raise FigureError(f"{VALIDATION_JSON}: geometry_table has no {name}")
        area = next(r for r in mine if r["quantity"] == "surface area")
        vol = next(r for r in mine if r["quantity"] == "volume")
        inertia = max((r for r in mine if r["quantity"].startswith("inertia")), key=lambda r: abs(r["deviation_pct"]))
        rows.append([
            label,
            f"{area['deviation_pct']:+.2f} % ({area['model']:.1f} vs {area['actual']:.1f} {area['unit']})",
            f"{vol['deviation_pct']:+.3f} %",
            f"{inertia['deviation_pct']:+.3f} % ({inertia['quantity'][len('inertia '):]})",
        ])
    return md_table(["particle", "area", "volume", "inertia (worst element)"], rows)


@figure("tracking.terminal_reference", "the terminal-velocity reference from the drop's truth")
def _(s):
    return f"{fixed(s.v('terminal_velocity_reference_mps'), 3)} m/s"


@figure("tracking.terminal_skipped", "the falling sphere's frames within 2 m the track lost, of all")
def _(s):
    skipped = s.v("terminal_velocity_frames_skipped")
    return f"{skipped} of {skipped + s.v('terminal_velocity_frames')}"


@figure("tracking.velocity_rms", "RMS velocity error: eq. 7 (ptv) / the fit, and their ratio")
def _(s):
    r = s.v("velocity_rms_error_mps")
    return f"{fixed(r['ptv'], 3)} / {fixed(r['fit'], 4)} m/s ({r['ptv_over_fit']:.1f}×)"


def orientation_row(s, shape, method="refined", views=2000, flow=False, mesh="synth.shape"):
    """A row of the validation's orientation_table: an orientation row, or with `flow` a
    flow-area row (those name the mesh the bank was rendered from)."""
    for r in s.v("orientation_table"):
        if r["shape"] == shape and r["method"] == method and r["views"] == views:
            if flow == ("flow_area_median_err_pct" in r) and (not flow or r.get("mesh") == mesh):
                return r
    raise FigureError(f"{VALIDATION_JSON}: no orientation_table row for {shape}, {method}, N = {views}")


for _shape in ["cube", "cylinder"]:
    FIGURES[f"matching.{_shape}_orientation"] = (
        f"tumbling {_shape}: median orientation error, refined matcher, N = 2000",
        (lambda sh: lambda s: deg(orientation_row(s, sh)["orientation_median_err_deg"]))(_shape),
    )
    FIGURES[f"matching.{_shape}_orientation_paper"] = (
        f"tumbling {_shape}: the same by the paper's Hu-moment matching",
        (lambda sh: lambda s: deg(orientation_row(s, sh, "paper")["orientation_median_err_deg"], 1))(_shape),
    )
    FIGURES[f"matching.{_shape}_flow"] = (
        f"tumbling {_shape}: median flow-area error, refined matcher",
        (lambda sh: lambda s: pct(orientation_row(s, sh, flow=True)["flow_area_median_err_pct"]))(_shape),
    )
    FIGURES[f"matching.{_shape}_flow_paper"] = (
        f"tumbling {_shape}: median flow-area error by eq. 8 from the paper's orientations",
        (lambda sh: lambda s: pct(orientation_row(s, sh, "paper", flow=True)["flow_area_eq8_median_err_pct"], 1))(_shape),
    )
    FIGURES[f"matching.{_shape}_ambiguous"] = (
        f"tumbling {_shape}: frames flagged ambiguous, of those matched",
        (lambda sh: lambda s: "{} of {}".format(orientation_row(s, sh)["ambiguous_frames"],
                                                orientation_row(s, sh)["matched_frames"]))(_shape),
    )
    FIGURES[f"matching.{_shape}_frames"] = (
        f"tumbling {_shape}: frames matched",
        (lambda sh: lambda s: str(orientation_row(s, sh)["matched_frames"]))(_shape),
    )


@figure("matching.validation_table", "orientation and flow area of the validation's tumbling drops")
def _(s):
    bank = s.json(RECON_BANK_JSON)["simplification"]
    rows = []
    for shape, seed in [("cube", 31), ("cylinder", 32)]:
        r, p = orientation_row(s, shape), orientation_row(s, shape, "paper")
        f, fp = orientation_row(s, shape, flow=True), orientation_row(s, shape, "paper", flow=True)
        rows.append([
            f"{shape}, seed {seed}", "the simulated mesh",
            f"{deg(r['orientation_median_err_deg'])} ({r['matched_frames']} frames)",
            deg(p["orientation_median_err_deg"], 1),
            pct(f["flow_area_median_err_pct"]), pct(fp["flow_area_eq8_median_err_pct"], 1),
        ])
        if shape == "cube":
            fr = orientation_row(s, shape, flow=True, mesh="mesh.reconstruct poisson")
            rows.append([
                f"{shape}, seed {seed}",
                f"the photogrammetry chain's mesh, {thousands(bank['faces_full'])} faces, the bank drawn "
                f"from {thousands(bank['faces'])}",
                "— (another body frame)", "—", pct(fr["flow_area_median_err_pct"]), "—",
            ])
    return md_table(["drop", "mesh", "refined orientation", "paper orientation", "flow area (refined)",
                     "flow area (paper, eq. 8)"], rows)


@figure("matching.reconstructed_faces", "faces of the reconstructed cube's mesh")
def _(s):
    return thousands(s.json(RECON_BANK_JSON)["simplification"]["faces_full"])


@figure("matching.reconstructed_faces_k", "the same, rounded")
def _(s):
    return ktext(s.json(RECON_BANK_JSON)["simplification"]["faces_full"])


@figure("matching.reconstructed_bank_faces", "faces of its simplified copy the bank is drawn from")
def _(s):
    return thousands(s.json(RECON_BANK_JSON)["simplification"]["faces"])


@figure("matching.simplification", "the reconstructed cube's simplified copy: faces and silhouette-area errors")
def _(s):
    b = s.json(RECON_BANK_JSON)["simplification"]
    return (f"{thousands(b['faces'])} faces of {thousands(b['faces_full'])}, a worst area error of "
            f"{pct(b['max_area_error_pct'])} and a mean one of {pct(b['mean_area_error_pct'], 3)}")


@figure("matching.views_sweep", "median orientation error against the bank size N")
def _(s):
    rows, sizes = [], []
    for shape in ["cube", "cylinder"]:
        by_n = {r["views"]: r["orientation_median_err_deg"] for r in s.v("orientation_table")
                if r["shape"] == shape and r["method"] == "refined" and "orientation_median_err_deg" in r}
        sizes = sorted(by_n)
        rows.append([shape] + [deg(by_n[n]) for n in sizes])
    return md_table(["shape"] + [f"N = {n}" for n in sizes], rows)


@figure("validation.paper_vs_dragflow", "every validation figure beside the paper's")
def _(s):
    return s.text(VALIDATION_MD)


@figure("validation.revision", "the dragflow revision that saved the study's baseline")
def _(s):
    return s.json(BASELINE_JSON)["program"]["revision"]


# ---- figures the tests record (tests/baselines/figures/NAME.json, tests/common/figures.rs) ----


def tested(s, name):
    return s.json(f"tests/baselines/figures/{name}.json")


TUMBLING = [("coefficients_cube", "20 mm cube, 0.245 g"), ("coefficients_cylinder", "10 × 30 mm cylinder, 0.3 g")]


@figure("coefficients.tumbling_table", "c_D and c_L of two tumbling drops against the truth (tests/coefficients.rs)")
def _(s):
    rows = []
    for name, label in TUMBLING:
        f = tested(s, name)
        t = f["truth_cd_median"]
        rows.append([
            f"{label}, seed {f['seed']}", fixed(t, 3),
            f"{fixed(f['full_cd_median_abs_err'], 3)} ({pct(100 * f['full_cd_median_abs_err'] / t, 1)})",
            fixed(f["full_cl_median_abs_err"], 3),
            f"{fixed(f['paper_cd_median_abs_err'], 3)} ({pct(100 * f['paper_cd_median_abs_err'] / t, 1)})",
            fixed(f["paper_cl_median_abs_err"], 4),
            pct(100 * f["full_cd_within_2sigma"], 0),
        ])
    return md_table(["drop", "truth median c_D", "full: c_D", "full: c_L", "paper: c_D", "paper: c_L",
                     "|Δc_D| < 2σ (full)"], rows)


@figure("matching.second_pair_table", "orientation and flow area of the drops of tests/matching.rs")
def _(s):
    f = tested(s, "matching_seeds_41_42")
    return md_table(
        ["drop", "refined orientation", "paper orientation", "flow area (refined)", "flow area (paper, eq. 8)"],
        [
            [f"cube, seed {f['cube_seed']}",
             f"{deg(f['cube_orientation_median_deg'])} ({f['cube_frames']} frames)",
             deg(f["cube_orientation_median_deg_paper"], 1), pct(f["cube_flow_area_median_pct"]),
             pct(f["cube_flow_area_eq8_median_pct_paper"], 1)],
            [f"cylinder, seed {f['cylinder_seed']}",
             f"{deg(f['cylinder_orientation_median_deg'])} ({f['cylinder_frames']} frames)",
             "—", pct(f["cylinder_flow_area_median_pct"]), "—"],
        ],
    )


@figure("matching.second_pair_ambiguous", "frames flagged ambiguous in tests/matching.rs")
def _(s):
    f = tested(s, "matching_seeds_41_42")
    return f"{f['ambiguous_frames']} of {f['frames']}"


CALIBRATION_CASES = [
    ("calibration_noisy", "default rig, 20 pairs, 0.2 px-equivalent noise (blur 1.5 px, read noise 10 DN, "
                          "gain 0.5 DN/e⁻)"),
    ("calibration_distorted", "strongly distorted lenses (k1 = −0.22 / −0.20), default noise"),
    ("calibration_second_rig", "second rig: 1280×1024, f = 8 mm, 5.3 µm, b = 0.35 m, principal point offset, "
                               "1 % focal difference, k1 = +0.08, 7×5 board"),
    ("calibration_out_of_sync", "10 pairs from disk after the two pairs out of sync were dropped"),
]


def worst_intrinsic(f, prefixes=("left_", "right_")):
    """(relative error, 'cy right') of the worst of fx, fy, cx, cy."""
    best = None
    for side in prefixes:
        for p in ["fx", "fy", "cx", "cy"]:
            v = f[f"{side}{p}_rel"]
            if best is None or v > best[0]:
                best = (v, f"{p} {side.rstrip('_')}".strip())
    return best


@figure("calibration.accuracy_table", "stereo and mono calibration against the simulated rig (tests/calibration.rs)")
def _(s):
    rows = []
    for name, label in CALIBRATION_CASES:
        f = tested(s, name)
        v, which = worst_intrinsic(f)
        rows.append([label, f"{pct(100 * v, 3)} ({which})", pct(100 * f["baseline_rel"], 4),
                     deg(f["rotation_deg"], 4), f"{f['rms_stereo_px']:.3f} px",
                     f"{f['views']} used, {f['rejected']} rejected"])
    m = tested(s, "calibration_mono")
    v, which = worst_intrinsic(m, prefixes=("",))
    rows.append(["`calibrate.mono`, 10 views of the default rig", f"{pct(100 * v, 3)} ({which})", "", "", "", ""])
    return md_table(["case", "worst of fx, fy, cx, cy (both cameras)", "|T|", "rotation between the cameras",
                     "stereo RMS", "views"], rows)


@figure("tracking.second_rig", "position and terminal velocity on the second rig (tests/tracking.rs)")
def _(s):
    f = tested(s, "tracking_second_rig")
    gain = f["velocity_rms_error_ptv_mps"] / f["velocity_rms_error_fit_mps"]
    return (f"position {pct(f['position_mean_dev_pct'], 3)} over {f['depths']} depths, terminal velocity "
            f"{pct(f['terminal_velocity_dev_pct'], 3)} ({pct(f['terminal_velocity_truth_dev_pct'], 3)} against the "
            f"simulated velocity), eq. 7's RMS velocity error {gain:.1f}× the fit's")


PERTURBED_SCENES = {
    "default scene": "default (albedo 0.85, black background, read noise 0.3 DN)",
    "dark particle (albedo 0.35)": "dark particle (albedo 0.35)",
    "bright background (70 DN)": "bright background (black level 70 DN)",
    "noisy sensor (read 6 DN, gain 0.12)": "noisy sensor (read noise 6 DN, gain 0.12 DN/e⁻)",
    "all three": "all three at once",
}


@figure("tracking.perturbed_table", "the static sphere's position in scenes the defaults were not chosen for")
def _(s):
    cells = {}
    for f in tested(s, "tracking_perturbed"):
        d = f["position_mean_dev_pct"]
        if d is None or f["depths_found"] == 0:
            text = "no depth found"
        else:
            text = pct(d, 3)
            if f["depths_found"] < f["depths"]:
                text += f", {f['depths_found']} of {f['depths']} depths"
        cells[(f["scene"], f["method"])] = text
    rows = [[label] + [cells.get((scene, m), "—") for m in ["fixed", "otsu", "auto"]]
            for scene, label in PERTURBED_SCENES.items()]
    return md_table(["scene", "`fixed` (40 DN)", "`otsu`", "`auto`"], rows)


for _name, _file in [("cube", "coefficients_cube"), ("cylinder", "coefficients_cylinder")]:
    FIGURES[f"coefficients.{_name}_within_2sigma"] = (
        f"tumbling {_name}: share of the frames whose |Δc_D| is under the node's 2σ",
        (lambda fi: lambda s: pct(100 * tested(s, fi)["full_cd_within_2sigma"], 0))(_file),
    )


STATIONS = {
    "defaults": "defaults (noise 0.02 mm, 200 k points)",
    "noise_015": "noise 0.15 mm",
    "noise_010_outliers_10": "noise 0.10 mm, outliers 10 %",
    "rim_20_grey_10_45": "rim points 20 %, background grey 10–45",
    "bright_background": "bright background 20–70, rim 20 %, particle albedo 0.6",
    "points_60k": "60 k dense points",
    "points_400k": "400 k dense points",
    "green_yellow_rod_60": "green and yellow targets, rod 60 mm",
    "rod_10_noise_005": "rod 10 mm with a 5 mm shadow, noise 0.05 mm",
    "sphere_noise_010": "30 mm sphere, noise 0.10 mm",
    "all_at_once": "all at once: noise 0.15, outliers 10 %, rim 20 %, grey 10–45, magenta and cyan "
                   "targets, 150 k points, rod 45 mm",
    "noise_015_fixed_depth_8": "counter-example: noise 0.15 mm with the old fixed depth 8",
}


@figure("geometry.stations_table", "the photogrammetry chain on perturbed stations (tests/station.rs)")
def _(s):
    rows = []
    for st in tested(s, "stations"):
        name = st["station"]
        if st["depth_rule"] == "auto":
            res = f"depth {st['depth']}, {st['cell_over_rule']:.2f}"
        else:
            res = f"depth {st['depth']} (given), {st['filter_passes']:.1f} filter passes"
        rows.append([
            STATIONS.get(name, name), f"{st['area_dev_pct']:+.2f} %", f"{st['volume_dev_pct']:+.3f} %",
            f"{st['scale_dev_pct']:+.4f} %", f"{st['dark_threshold']:.0f}", res,
        ])
    return md_table(["station (what differs from the defaults)", "area", "volume", "scale", "dark threshold",
                     "resolution (cell / √(σs))"], rows)


@figure("geometry.stations_area_max", "the largest area error over the stations the defaults hold on")
def _(s):
    worst = max(abs(st["area_dev_pct"]) for st in tested(s, "stations") if st["depth_rule"] == "auto")
    return pct(worst)


for _which in ["full", "paper"]:
    FIGURES[f"coefficients.cylinder_{_which}_cd"] = (
        f"tumbling cylinder: median |Δc_D| of the {_which} balance, of the truth's median c_D",
        (lambda w: lambda s: pct(100 * tested(s, "coefficients_cylinder")[f"{w}_cd_median_abs_err"]
                                 / tested(s, "coefficients_cylinder")["truth_cd_median"], 1))(_which),
    )
    FIGURES[f"coefficients.cube_{_which}_cd"] = (
        f"tumbling cube: median |Δc_D| of the {_which} balance, of the truth's median c_D",
        (lambda w: lambda s: pct(100 * tested(s, "coefficients_cube")[f"{w}_cd_median_abs_err"]
                                 / tested(s, "coefficients_cube")["truth_cd_median"], 1))(_which),
    )


# ---- benchmarks (bench/results/SUITE.json, written through bench/meta.py) -------------------


def duration(seconds):
    """7 min 58 s; 6.3 s; 0.39 s."""
    if seconds >= 60:
        m, s = divmod(round(seconds), 60)
        return f"{m} min {s} s"
    if seconds >= 10:
        return f"{seconds:.0f} s"
    if seconds >= 1:
        return f"{seconds:.1f} s"
    return f"{seconds:.2f} s"


def run_of(s, suite):
    """'2026-12-24, commit abc123, 2 cores (CPU)': where a suite's figures come from."""
    r = s.bench(suite)["run"]
    m = r["machine"]
    load = r.get("load_at_start")
    load = f", load {load:.2f} at the start" if isinstance(load, (int, float)) else ""
    return f"{r['date']}, commit `{r['commit']}`, {m['cores']} cores ({m['cpu']}, {m['memory_gib']} GiB){load}"


def study_step(s, name):
    for st in s.bench("study")["steps"]:
        if st["step"] == name:
            return st
    raise FigureError(f"bench/results/study.json has no step `{name}`")


STUDY_STEPS = [
    ("cold", "cold"),
    ("noop", "no-op"),
    ("threshold", "`track.threshold` 40 → 45"),
    ("views", "then `params.views` 2000 → 1000"),
]


@figure("bench.study_table", "the study's cold run and reruns (bench/study/run.sh)")
def _(s):
    rows = []
    for key, label in STUDY_STEPS:
        st = study_step(s, key)
        share = 100 * st["ran"] / st["instances"]
        rows.append([label, duration(st["seconds"]), f"{st['ran']} of {st['instances']} ({share:.0f} %)"])
    return md_table(["run", "wall time", "instances run"], rows) + f"\nRun: {run_of(s, 'study')}.\n"


@figure("bench.study_cold", "the study's cold run, dev profile")
def _(s):
    return duration(study_step(s, "cold")["seconds"])


@figure("bench.study_instances", "the study's instances")
def _(s):
    return str(study_step(s, "cold")["instances"])


@figure("bench.study_rerun", "a rerun after the tracking threshold changes")
def _(s):
    return duration(study_step(s, "threshold")["seconds"])


@figure("bench.study_rerun_share", "the share of instances that rerun then")
def _(s):
    st = study_step(s, "threshold")
    return f"{100 * st['ran'] / st['instances']:.0f} %"


@figure("bench.study_noop", "a no-op rerun of the study")
def _(s):
    return duration(study_step(s, "noop")["seconds"])


@figure("bench.study_run", "the study benchmark's run")
def _(s):
    return run_of(s, "study")


@figure("bench.aggregate_table", "statistics of 1 M rows, dragflow against pandas")
def _(s):
    a = s.bench("aggregate")
    return md_table(
        ["rows", "dragflow (Polars)", f"pandas {a['pandas_version']}", "pandas / dragflow", "statistics agree to"],
        [[
            thousands(a["rows"]),
            f"{a['dragflow_s']:.2f} s",
            f"{a['pandas_s']:.2f} s",
            f"{a['pandas_over_dragflow']:.2f}×",
            "identical" if a["worst_relative_difference"] == 0 else f"{a['worst_relative_difference']:.1e} relative",
        ]],
    ) + f"\nMedians of {a['repetitions']} repetitions each, alternating. Run: {run_of(s, 'aggregate')}.\n"


@figure("bench.aggregate_s", "dragflow's time for the statistics of 1 M rows")
def _(s):
    return f"{s.bench('aggregate')['dragflow_s']:.2f} s"


@figure("bench.aggregate_ratio", "pandas' time over dragflow's for the same statistics")
def _(s):
    return f"{s.bench('aggregate')['pandas_over_dragflow']:.1f}×"


@figure("bench.aggregate_run", "the aggregation benchmark's run")
def _(s):
    return run_of(s, "aggregate")


@figure("bench.sweep_table", "a 3 × 3 sweep against nine cold runs; trivial steps against peers")
def _(s):
    w = s.bench("sweep")
    t, notes = w["times_s"], w["notes"]
    rows = []
    if "study_sweep" in t:
        sweep, cold = t["study_sweep"], w["study_nine_cold_s"]
        rows.append(["study, 3 × 3 sweep, cold", f"{sweep:.1f} s", f"{sweep / 9:.1f} s", notes["study_sweep"]])
        rows.append(["study, nine independent cold runs", f"{cold:.1f} s", f"{cold / 9:.1f} s",
                     f"{w['study_independent_instances']} instances ran"])
        rows.append(["ratio", f"{100 * w['study_sweep_over_nine_cold']:.0f} % (goal ≤ 40 %)", "", ""])
    base = t.get("trivial_dragflow")
    for tool, label in [("dragflow", "dragflow"), ("snakemake", "Snakemake `Paramspace`"), ("dvc", "DVC experiments")]:
        k = f"trivial_{tool}"
        if k in t:
            ratio = f" ({t[k] / base:.0f}×)" if base and tool != "dragflow" else ""
            rows.append([f"trivial 3 × 3, {label}", f"{t[k]:.2f} s", f"{1000 * t[k] / 9:.0f} ms{ratio}", notes[k]])
    return md_table(["measurement", "wall time", "per point", "note"], rows) + f"\nRun: {run_of(s, 'sweep')}.\n"


@figure("bench.sweep_study_share", "a 3 × 3 study sweep's time over its nine points run one by one")
def _(s):
    return f"{100 * s.bench('sweep')['study_sweep_over_nine_cold']:.0f} %"


def readme_sweep_row(s, metric, fraction, measure, parameter=""):
    """A row of the README sweep's sensitivity summary (bench/sweep/readme.sh)."""
    for r in s.bench("sweep_readme")["sensitivity"]:
        if (r["metric"], r["fraction"], r["measure"], r["parameter"] or "") == (metric, fraction, measure, parameter):
            return r
    raise FigureError(f"bench/results/sweep_readme.json: no {measure} row of {metric} for {fraction} ({parameter})")


@figure("sweep.readme_seconds", "the README's sweep of the study, cold: wall time")
def _(s):
    return f"{s.bench('sweep_readme')['seconds']:.0f} s"


@figure("sweep.readme_sensitivity", "how far the README's sweep moves each fraction's mean c_D and c_L")
def _(s):
    data = s.bench("sweep_readme")
    rows = []
    fractions = sorted({r["fraction"] for r in data["sensitivity"]})
    for f in fractions:
        cells = [FRACTION_NAMES.get(f, f)]
        for metric in ["distributions.fractions.cd_mean", "distributions.fractions.cl_mean"]:
            ref = readme_sweep_row(s, metric, f, "range")
            t = readme_sweep_row(s, metric, f, "alone", "track.threshold")
            n = readme_sweep_row(s, metric, f, "alone", "views.views")
            c = readme_sweep_row(s, metric, f, "finest", "views.views")
            flag = "" if c["converged"] == "true" else f" (over {pct(100 * c['rtol'], 0)})"
            cells += [fixed(ref["reference"], 3), pct(t["change_pct"]), pct(n["change_pct"]), pct(c["change_pct"]) + flag]
        rows.append(cells)
    header = ["fraction", "c_D at the reference", "threshold 30–50", "N 500–10 000", "N 2000 → 10 000",
              "c_L at the reference", "threshold 30–50", "N 500–10 000", "N 2000 → 10 000"]
    point = data["reference"].removeprefix("sensitivity (reference point ").removesuffix("):")
    note = (f"\nThe reference point is `{point}`; each change is the largest with the other parameter held, "
            f"in % of the value at the reference point (the N 2000 → 10 000 columns: in % of the value at N = 10 000, "
            f"the convergence check of `--converged-rtol`). "
            f"`bench/sweep/readme.sh`, {run_of(s, 'sweep_readme')}.\n")
    return md_table(header, rows) + note


def ms(seconds):
    return f"{seconds * 1000:.1f} ms" if seconds < 1 else f"{seconds:.2f} s"


def engine_median(s, workload, tool, measure):
    for r in s.bench("engine")["summary"]:
        if (r["workload"], r["tool"], r["measure"]) == (workload, tool, measure):
            return r["median_s"]
    raise FigureError(f"bench/results/engine.json has no {workload}/{tool}/{measure}")


def engine_line(s):
    e = lambda w, t, m: engine_median(s, w, t, m)  # noqa: E731
    version = e("startup", "dragflow", "version")
    noop, sm_noop, dvc_noop = e("chain", "dragflow", "noop"), e("chain", "snakemake", "noop"), e("chain", "dvc", "noop")
    dry = e("chain", "dragflow", "dry")
    cold, shell, sm_cold = e("chain", "dragflow", "cold"), e("chain", "shell", "cold"), e("chain", "snakemake", "cold")
    goals = s.bench("engine")["goals"]
    passed = sum(1 for g in goals if g["pass"])
    return (
        f"**Engine** (`bench/run.sh`, release build): `dragflow --version` takes {ms(version)} (Snakemake "
        f"{ms(e('startup', 'snakemake', 'version'))}, DVC {ms(e('startup', 'dvc', 'version'))}); on a 200-step chain "
        f"the no-op rerun takes {ms(noop)} (Snakemake {sm_noop / noop:.0f}× and DVC {dvc_noop / noop:.0f}× slower) and "
        f"the dry run {ms(dry)}; a cold run of the chain is {cold / shell:.2f}× a plain shell script running the same "
        f"commands (goal 1.5×) and Snakemake takes {sm_cold / cold:.1f}× dragflow's time there; {passed} of "
        f"{len(goals)} goals met."
    )


def calib_line(s):
    c = s.bench("calib")
    j1, j2, n = c["dragflow_j1"], c["dragflow_j2"], c["noisy"]
    return (
        f"**Calibration** (`bench/calib/run.sh`): 20 pairs at 1920×1080 calibrate in {j2['node_s']:.2f} s on "
        f"{c['cores']} cores; corner detection takes {j2['detect_s']:.2f} s of it and runs "
        f"{j1['detect_s'] / j2['detect_s']:.2f}× faster on 2 threads than on 1. On noisy frames a plain Python + "
        f"OpenCV loop spends {n['python_detect_s']:.0f} s in corner detection where `calibrate.stereo` spends "
        f"{n['dragflow_detect_s']:.1f} s."
    )


def track_line(s):
    t = s.bench("track")
    return (
        f"**Tracking** (`bench/track/run.sh`): a 1 s drop ({t['pairs']} pairs at 1920×1080) is simulated and written "
        f"in {t['synth_drop_s']:.1f} s and tracked from disk in {t['track_s']:.2f} s ({t['track_pairs_per_s']:.0f} "
        f"pairs/s), {t['track_over_floor']:.2f}× the time of decoding its PNGs alone and {t['python_over_track']:.1f}× "
        f"faster than the same per-frame work in Python + OpenCV."
    )


def frames_line(s):
    f = s.bench("frames")
    w = f["drop_decode_work"]
    return (
        f"**Frames** (`bench/frames/run.sh`, dev profile): `frames` takes in a 1 s drop's 8-bit PNG sequences "
        f"({f['pairs']} pairs at 1920×1080) at {100 * f['frames_png_share_of_floor']:.0f} % of the rate of decoding "
        f"them alone, its 16-bit TIFF copies at {100 * f['frames_tif_share_of_floor']:.0f} % of theirs (goal 90 %); "
        f"a drop read by two kinds costs {100 * w['tif']['with_frames_s'] / w['tif']['without_frames_s']:.0f} % of "
        f"the decode work through it of each kind decoding the TIFFs itself, and "
        f"{100 * w['png']['with_frames_s'] / w['png']['without_frames_s']:.0f} % with the PNGs (kept as they are: "
        f"`frames` adds its check and copy)."
    )


def geometry_line(s):
    g = s.bench("geometry")
    d, o = g["mesh"]["dragflow"], g["mesh"]["open3d"]
    return (
        f"**Geometry** (`bench/geometry/run.sh`, Open3D {g['open3d_version']} in the same run): cleaning a "
        f"{g['points_in'] / 1e6:.2f} M-point COLMAP dense cloud is {g['read_and_cleanup_s']['open3d_over_dragflow']:.1f}× "
        f"faster than the same steps in Open3D; screened Poisson at depth 8 takes "
        f"{g['poisson_s']['dragflow_over_open3d']:.2f}× Open3D's time and {g['poisson_peak_rss_mb']['depth_8']:.0f} MB, "
        f"{ktext(d['faces'])} faces (Open3D {ktext(o['faces'])}), the cube's area {d['area_dev_pct']:+.2f} % "
        f"(Open3D {o['area_dev_pct']:+.2f} %) and volume {d['volume_dev_pct']:+.3f} % ({o['volume_dev_pct']:+.3f} %); "
        f"depth 10 in {g['depth_10']['seconds']:.0f} s and {g['poisson_peak_rss_mb']['depth_10'] / 1024:.1f} GB; the "
        f"geometry chain of one particle {g['chain_s']['total']:.1f} s."
    )


def render_line(s):
    c = s.bench("render")["cases"]
    parts = []
    for key, label in [("sphere", "a 20 k-face sphere"), ("torus", "a 20 k-face torus"), ("cube", None)]:
        if key in c:
            label = label or f"the {ktext(c[key]['faces'])}-face reconstructed cube"
            parts.append(f"{c[key]['ratio']:.0f}× ({label})")
    return (
        "**View rendering** (`bench/render/run.sh`): `render.views` renders " + ", ".join(parts)
        + " as many views per second as Open3D's `RaycastingScene`."
    )


def match_line(s):
    cases = s.bench("match")["cases"]
    at2000 = [c for c in cases.values() if c["views"] == 2000]
    per = [c["match_ms_per_frame"] for c in at2000]
    rat = [c["match_over_track"] for c in at2000]
    return (
        f"**Matching** (`bench/match/run.sh`): `match.orientation` takes {min(per):.0f}–{max(per):.0f} ms per frame at "
        f"N = 2000, {min(rat):.1f}–{max(rat):.1f}× the time of tracking the same drop (goal: less than tracking, "
        f"{'met' if s.bench('match')['goal']['met'] else 'not met'})."
    )


def slurm_line(s):
    r = s.bench("slurm")
    runs, n, sm_n = r["runs"], r["n"], r["sm_n"]
    line = (f"**Slurm** (`bench/slurm/run.sh`, a single-host Slurm): a fan-out of {n} instances runs cold in "
            f"{runs['slurm-cold']['seconds']:.1f} s ({runs['local']['seconds']:.1f} s with the local executor)")
    sm, df = runs.get(f"snakemake-slurm-{sm_n}"), runs.get(f"slurm-cold-{sm_n}")
    if sm and df and sm["seconds"] == sm["seconds"]:
        line += f"; on {sm_n} items Snakemake's Slurm executor takes {sm['seconds'] / df['seconds']:.0f}× dragflow's time"
    return line + "."


# One line per suite for the README: the figures users compare, from each suite's file.
HEADLINES = {
    "engine": engine_line,
    "calib": calib_line,
    "track": track_line,
    "frames": frames_line,
    "geometry": geometry_line,
    "render": render_line,
    "match": match_line,
    "slurm": slurm_line,
    "study": lambda s: (
        f"**Study** (`bench/study/run.sh`, dev profile): cold {make('bench.study_cold', s)} for "
        f"{make('bench.study_instances', s)} instances, a rerun after the tracking threshold changes "
        f"{make('bench.study_rerun', s)} ({make('bench.study_rerun_share', s)} of the instances), "
        f"a no-op rerun {make('bench.study_noop', s)}."
    ),
    "sweep": lambda s: (
        f"**Sweep** (`bench/sweep/run.sh`): a 3 × 3 sweep of the study takes "
        f"{make('bench.sweep_study_share', s)} of the time of its nine points run one by one."
    ),
    "aggregate": lambda s: (
        f"**Aggregation** (`bench/aggregate/run.sh`): the per-fraction statistics of 1 M coefficient rows "
        f"take {make('bench.aggregate_s', s)}, {make('bench.aggregate_ratio', s)} faster than the same "
        f"statistics in pandas, identical to the last digit."
        if s.bench("aggregate")["worst_relative_difference"] == 0
        else f"**Aggregation** (`bench/aggregate/run.sh`): {make('bench.aggregate_s', s)}, "
        f"{make('bench.aggregate_ratio', s)} faster than pandas."
    ),
}
# The suites, in the order bench/README.md describes them: (results file, script).
SUITES = [
    ("engine", "bench/run.sh"),
    ("calib", "bench/calib/run.sh"),
    ("track", "bench/track/run.sh"),
    ("frames", "bench/frames/run.sh"),
    ("geometry", "bench/geometry/run.sh"),
    ("render", "bench/render/run.sh"),
    ("match", "bench/match/run.sh"),
    ("study", "bench/study/run.sh"),
    ("sweep", "bench/sweep/run.sh"),
    ("slurm", "bench/slurm/run.sh"),
    ("aggregate", "bench/aggregate/run.sh"),
]


for _suite in ["engine", "calib", "track", "frames", "geometry", "render", "match", "study", "sweep", "slurm", "aggregate"]:
    FIGURES[f"bench.line.{_suite}"] = (
        f"the README's line for the {_suite} benchmark",
        (lambda su: lambda s: HEADLINES[su](s))(_suite),
    )


@figure("bench.headline", "the README's benchmark figures, one line per suite")
def _(s):
    lines = []
    missing = []
    for suite, script in SUITES:
        path = os.path.join(s.root, "bench", "results", f"{suite}.json")
        if not os.path.isfile(path):
            missing.append(f"`{script}`")
            continue
        if suite in HEADLINES:
            lines.append(f"- {HEADLINES[suite](s)} ({s.bench(suite)['run']['date']}, commit "
                         f"`{s.bench(suite)['run']['commit']}`)")
        else:
            lines.append(f"- `{script}`: see bench/README.md ({run_of(s, suite)}).")
    if missing:
        lines.append(
            "- No committed results yet (their runs predate `bench/results/`; bench/README.md keeps "
            "the earlier figures as a dated record): " + ", ".join(missing) + "."
        )
    return "\n".join(lines) + "\n"


def demote(md):
    """A suite's own Markdown with its headings one level down, to sit inside its section."""
    return "\n".join("#" + line if line.startswith("#") else line for line in md.split("\n"))


for _suite, _script in [("engine", "bench/run.sh"), ("calib", "bench/calib/run.sh"), ("track", "bench/track/run.sh"),
                       ("frames", "bench/frames/run.sh"),
                       ("geometry", "bench/geometry/run.sh"), ("render", "bench/render/run.sh"),
                       ("match", "bench/match/run.sh"), ("slurm", "bench/slurm/run.sh")]:
    FIGURES[f"bench.table.{_suite}"] = (
        f"the table `{_script}` made of its run, and the run",
        (lambda su: lambda s: demote(s.bench(su)["table_md"]).rstrip("\n") + f"\n\nRun: {run_of(s, su)}.\n")(_suite),
    )


@figure("bench.render_cube_mask_diff", "the bank of the reconstructed cube against Open3D's masks of the full mesh")
def _(s):
    return pct(100 * s.bench("render")["cases"]["cube"]["masks"]["mean_abs_count_diff_rel"], 3)


@figure("bench.index", "every committed benchmark result and its run")
def _(s):
    rows = []
    d = os.path.join(s.root, "bench", "results")
    for f in sorted(os.listdir(d)) if os.path.isdir(d) else []:
        if not f.endswith(".json"):
            continue
        suite = f[: -len(".json")]
        try:
            rows.append([suite, f"`bench/results/{f}`", run_of(s, suite)])
        except (KeyError, TypeError):
            raise FigureError(f"bench/results/{f} lacks the run's description (bench/meta.py)")
    return md_table(["suite", "results", "run"], rows)


# ---- writing ---------------------------------------------------------------------------------


def make(name, sources):
    if name not in FIGURES:
        raise FigureError(f"no figure `{name}` is defined in scripts/figures.py")
    return FIGURES[name][1](sources)


def fill(text, sources, where):
    """`text` with every marker's content made anew; errors name `where` and the line."""
    errors = []

    def line_of(pos):
        return text.count("\n", 0, pos) + 1

    def inline(m):
        try:
            value = make(m.group(1), sources)
        except FigureError as e:
            errors.append(f"{where}:{line_of(m.start())}: {e}")
            return m.group(0)
        if "\n" in value:
            errors.append(f"{where}:{line_of(m.start())}: `{m.group(1)}` is a block, use <!--figures:...-->")
            return m.group(0)
        return f"<!--fig:{m.group(1)}-->{value}<!--/fig-->"

    def block(m):
        indent, name = m.group(1), m.group(2)
        try:
            value = make(name, sources)
        except FigureError as e:
            errors.append(f"{where}:{line_of(m.start())}: {e}")
            return m.group(0)
        lines = "".join(f"{indent}{line}\n" if line else "\n" for line in value.splitlines())
        return f"{indent}<!--figures:{name}-->\n{lines}{indent}<!--/figures-->"

    out = BLOCK.sub(block, text)
    out = INLINE.sub(inline, out)
    return out, errors


def figures_page(sources):
    """docs/figures.md: every figure defined here, with its source."""
    b = sources.json(BASELINE_JSON)
    parts = [
        "# Figures\n",
        "Generated by `scripts/figures.py` from the committed outputs of the runs that produced "
        "them; do not edit. The study's figures come from `tests/baselines/study/` (the golden "
        "outputs of `pipelines/validation.toml`, saved by dragflow "
        f"{b['program']['version']} at revision `{b['program']['revision']}`), which CI "
        "recomputes from nothing and compares value by value (`scripts/regression.sh`); "
        "simulated drops and photogrammetry against the simulator's truth, never real "
        "recordings. The benchmark figures come from `bench/results/`, one file per "
        "suite with the date, commit and machine of its run.\n",
        "## The study's fractions against the truth\n",
        "Full force balance, N = 2000, centre-of-volume track; the frames are the ones "
        "`coeffs.distributions` keeps, the truth is the simulator's over the same frames.\n",
        make("study.fraction_table", sources),
        f"\nWorst fraction: c_D {make('study.cd_dev_max', sources)}, c_L "
        f"{make('study.cl_dev_max', sources)} (the paper's balance: "
        f"{make('study.cd_dev_max_paper', sources)}, {make('study.cl_dev_max_paper', sources)}).\n",
        "## The model particles\n",
        make("study.model_table", sources),
        "## Paper vs dragflow\n",
        make("validation.paper_vs_dragflow", sources),
        "\n## Table 1 through the photogrammetry chain\n",
        make("geometry.table", sources),
        "## Orientation against the bank size\n",
        make("matching.views_sweep", sources),
        "## Every figure and its key\n",
        "The name each marker in the docs uses, what it is, and its value now.\n",
    ]
    rows = []
    for name, (what, _f) in FIGURES.items():
        try:
            value = make(name, sources)
        except FigureError:
            continue
        if "\n" in value:
            value = "(table above)"
        rows.append([f"`{name}`", what, value])
    parts.append(md_table(["figure", "what", "value"], rows))
    return "\n".join(parts)


def marked_files(root):
    files = [f for f in MARKED if os.path.isfile(os.path.join(root, f))]
    for d in MARKED_GLOB_DIRS:
        for f in sorted(os.listdir(os.path.join(root, d))):
            rel = f"{d}/{f}"
            if f.endswith(".md") and rel != FIGURES_MD:
                files.append(rel)
    return files


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 on a difference")
    ap.add_argument("--root", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    a = ap.parse_args(argv)
    root = os.path.abspath(a.root)
    sources = Sources(root)
    errors, stale = [], []
    outputs = {}
    for rel in marked_files(root):
        with open(os.path.join(root, rel), encoding="utf-8") as f:
            text = f.read()
        new, errs = fill(text, sources, rel)
        errors += errs
        if new != text:
            outputs[rel] = (text, new)
    try:
        page = figures_page(sources)
        path = os.path.join(root, FIGURES_MD)
        old = open(path, encoding="utf-8").read() if os.path.isfile(path) else ""
        if page != old:
            outputs[FIGURES_MD] = (old, page)
    except FigureError as e:
        errors.append(f"{FIGURES_MD}: {e}")
    for e in errors:
        print(f"figures: {e}", file=sys.stderr)
    if errors:
        return 2
    for rel, (old, new) in sorted(outputs.items()):
        if a.check:
            old_lines, new_lines = old.splitlines(), new.splitlines()
            for i, (x, y) in enumerate(zip(old_lines, new_lines)):
                if x != y:
                    print(f"figures: {rel}:{i + 1}: differs from what scripts/figures.py generates", file=sys.stderr)
                    print(f"  committed: {x.strip()[:200]}", file=sys.stderr)
                    print(f"  generated: {y.strip()[:200]}", file=sys.stderr)
                    break
            else:
                print(f"figures: {rel}: {len(old_lines)} lines committed, {len(new_lines)} generated", file=sys.stderr)
            stale.append(rel)
        else:
            with open(os.path.join(root, rel), "w", encoding="utf-8") as f:
                f.write(new)
            print(f"figures: wrote {rel}")
    if a.check and stale:
        print("figures: run `python3 scripts/figures.py` and commit the result "
              "(after `bash scripts/regression.sh --save` where the study's outputs moved)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
