#!/usr/bin/env bash
# View rendering benchmark: render.views' bank of N binary silhouettes (orthographic,
# directions on a Fibonacci sphere, RES × RES) against Open3D's RaycastingScene casting
# one ray per pixel centre for the same views, side by side, with the masks compared
# pixel by pixel. Three meshes:
#   sphere  synth.shape sphere, resolution 5 (icosphere, 20480 triangles; convex)
#   torus   a bent torus from Open3D (20000 triangles; not convex, holes in most views),
#           through mesh.import
#   cube    the validation pipeline's reconstructed 20 mm cube (synth.photogrammetry →
#           sfm.colmap → pointcloud.clean → mesh.reconstruct → mesh.scale, ~800k faces)
#
#   bash bench/render/run.sh        (from the repository root; ~6 minutes on 2 cores plus
#                                    the build and, once, pip's Open3D download)
#
# dragflow: `dragflow run P --json --force views` with -j 1 and -j 2 (render.views runs
# its views on rayon's pool, all cores, whatever -j), and -j 1 with RAYON_NUM_THREADS=1;
# the figure is the views node's "seconds" (reading the mesh, rendering, the descriptors
# of every view, writing and storing the bank); `--set views.views=20` gives its fixed
# cost. Open3D (open3d_views.py): building the scene and its BVH plus the loop over the
# N views (rays, test_occlusions, masks), nthreads 0 (all cores) and 1; not reading the
# mesh. Where perf works, one more dragflow run under perf says where the time goes.
#
# Knobs: BENCH_REPS=3 (repetitions of the headline figures, medians reported),
# BENCH_VIEWS=2000, BENCH_RES=256, BENCH_CUBE_VIEWS=2000, BENCH_CUBE_REPS=1 (the cube takes
# ~17 s a run on each side), BENCH_ONLY="sphere torus cube", BENCH_PERF=0 (no perf profile),
# BENCH_WAIT_IDLE=SECONDS (first wait until the 1-minute load average drops below 0.5),
# DRAGFLOW=/path/to/bin, O3D_PY=/path/to/python-with-open3d.
# Results: bench/results/render.json (committed; bench/README.md's table is made from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
REPS=${BENCH_REPS:-3}
VIEWS=${BENCH_VIEWS:-2000}
RES=${BENCH_RES:-256}
CUBE_VIEWS=${BENCH_CUBE_VIEWS:-2000}
CUBE_REPS=${BENCH_CUBE_REPS:-1}
ONLY=${BENCH_ONLY:-sphere torus cube}
WORK=$ROOT/bench/work/render
RESULTS=$ROOT/bench/results
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }
T_START=$EPOCHREALTIME

source scripts/setup.sh
if [[ -z "${DRAGFLOW:-}" ]]; then
  log "building dragflow (release)"
  cargo build --release --bin dragflow
fi
DF=${DRAGFLOW:-$CARGO_TARGET_DIR/release/dragflow}

source "$ROOT/bench/open3d.sh"

# BENCH_WAIT_IDLE=SECONDS: first wait (at most that long) for the 1-minute load to drop below 0.5.
if [[ -n "${BENCH_WAIT_IDLE:-}" ]]; then
  waited=0
  while awk '{ exit !($1 > 0.5) }' /proc/loadavg && ((waited < BENCH_WAIT_IDLE)); do
    ((waited % 60 == 0)) && log "waiting for an idle machine (load $(cut -d' ' -f1 /proc/loadavg))"
    sleep 10
    waited=$((waited + 10))
  done
fi
if awk '{ exit !($1 > 0.5) }' /proc/loadavg; then
  log "warning: load average is $(cut -d' ' -f1-3 /proc/loadavg): timings will be noisy"
fi
LOAD_START=$(cut -d' ' -f1-3 /proc/loadavg)

rm -rf "$WORK"
mkdir -p "$WORK"

views_node() { # N: the render.views node on mesh input $1
  cat <<TOML

[nodes.views]
kind = "render.views"
inputs = { mesh = "$1" }
views = $2
resolution_px = $RES
TOML
}

mkdir -p "$WORK/sphere" "$WORK/torus" "$WORK/cube"
{
  cat <<'TOML'
[nodes.shape]
kind = "synth.shape"
shape = "sphere"
resolution = 5
TOML
  views_node shape.mesh "$VIEWS"
} >"$WORK/sphere/p.toml"

# A torus (major radius 15 mm, tube 6 mm, 100 × 100 segments) bent along z and tilted,
# so that no view is symmetric: closed, consistently oriented, not convex.
"$O3D_PY" - "$WORK/torus/torus.ply" <<'PY'
import sys
import numpy as np
import open3d as o3d
m = o3d.geometry.TriangleMesh.create_torus(torus_radius=0.015, tube_radius=0.006,
                                          radial_resolution=100, tubular_resolution=100)
v = np.asarray(m.vertices).copy()
v[:, 2] += 25.0 * v[:, 0] ** 2  # bend: 5.6 mm at the rim
a, b = 0.4, 0.7
rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
m.vertices = o3d.utility.Vector3dVector(v @ (ry @ rx).T)
m.compute_vertex_normals()
o3d.io.write_triangle_mesh(sys.argv[1], m, write_ascii=False, write_vertex_normals=False)
PY
{
  cat <<'TOML'
[nodes.file]
kind = "files"
paths = ["torus.ply"]

[nodes.shape]
kind = "mesh.import"
inputs = { file = "file" }
units = "m"
TOML
  views_node shape.mesh "$VIEWS"
} >"$WORK/torus/p.toml"

# The validation pipeline's cube (pipelines/validation.toml), up to the metric mesh.
{
  cat <<'TOML'
[nodes.cube]
kind = "synth.shape"
shape = "cube"
edge_mm = 20
mass_g = 0.245

[nodes.cube_photos]
kind = "synth.photogrammetry"
inputs = { mesh = "cube.mesh" }
seed = 21

[nodes.cube_sfm]
kind = "sfm.colmap"
inputs = { model = "cube_photos.model" }

[nodes.cube_cloud]
kind = "pointcloud.clean"
inputs = { cloud = "cube_sfm.cloud" }

[nodes.cube_surface]
kind = "mesh.reconstruct"
inputs = { cloud = "cube_cloud.cloud" }

[nodes.cube_metric]
kind = "mesh.scale"
inputs = { mesh = "cube_surface.mesh", reference = "cube_sfm.cloud" }
reference_mm = 50
TOML
  views_node cube_metric.mesh "$CUBE_VIEWS"
} >"$WORK/cube/p.toml"

seconds_of() { # the views node's seconds in a `run --json` report on stdin
  python3 -c 'import json, sys
r = json.load(sys.stdin)
n = next(n for n in r["nodes"] if n["id"] == "views")
assert n["status"] == "ran", n
print(n["seconds"])'
}

perf_ok=0
if [[ ${BENCH_PERF:-1} == 1 ]] && command -v perf >/dev/null 2>&1 &&
  perf record -q -o "$WORK/perf.test" -- true >/dev/null 2>&1; then
  perf_ok=1
fi

for case in $ONLY; do
  dir=$WORK/$case
  mesh_node=shape
  n=$VIEWS
  reps=$REPS
  if [[ $case == cube ]]; then
    mesh_node=cube_metric
    n=$CUBE_VIEWS
    reps=$CUBE_REPS
  fi
  log "$case: computing the pipeline"
  t0=$EPOCHREALTIME
  "$DF" run "$dir/p.toml" -q
  python3 -c "print($EPOCHREALTIME - $t0)" >"$dir/pipeline_s.txt"
  "$DF" show "$dir/p.toml" "$mesh_node.mesh" --out "$dir/mesh" >/dev/null
  "$DF" show "$dir/p.toml" views --out "$dir/bank" >/dev/null
  : >"$dir/dragflow.txt"
  for ((r = 0; r < reps; r++)); do
    log "$case: dragflow, repetition $((r + 1))/$reps"
    for j in 1 2; do
      s=$("$DF" run "$dir/p.toml" --json -j "$j" --force views 2>/dev/null | seconds_of)
      echo "j$j $s" >>"$dir/dragflow.txt"
    done
  done
  log "$case: dragflow, one rayon thread; and 20 views (the fixed cost)"
  s=$(RAYON_NUM_THREADS=1 "$DF" run "$dir/p.toml" --json -j 1 --force views 2>/dev/null | seconds_of)
  echo "t1 $s" >>"$dir/dragflow.txt"
  s=$("$DF" run "$dir/p.toml" --json -j 1 --force views --set views.views=20 2>/dev/null | seconds_of)
  echo "n20 $s" >>"$dir/dragflow.txt"
  # Every run must give the same bank (the masks compared are the first run's).
  "$DF" show "$dir/p.toml" views --out "$dir/bank_again" >/dev/null
  diff -rq "$dir/bank" "$dir/bank_again" >/dev/null || { echo "FAIL: $case: the bank changed between runs" >&2; exit 1; }
  rm -rf "$dir/bank_again"
  if ((perf_ok)); then
    log "$case: dragflow under perf (where the node's time goes)"
    perf record -q -F 499 -o "$dir/perf.data" -- "$DF" run "$dir/p.toml" -q -j 1 --force views >/dev/null 2>&1 || :
    perf report -q -i "$dir/perf.data" --no-children --sort symbol -g none --stdio 2>/dev/null >"$dir/perf.txt" || :
  fi
  log "$case: Open3D ($n views)"
  extra=()
  [[ $case == sphere ]] && extra=(--cast-rays-check)
  "$O3D_PY" "$ROOT/bench/render/open3d_views.py" "$dir/mesh/mesh.ply" "$dir/bank" "$n" "$RES" \
    --reps "$reps" --threads 0 1 "${extra[@]}" >"$dir/open3d.json"
done

python3 - "$WORK" "$RESULTS" "$ONLY" "$(python3 -c "print($EPOCHREALTIME - $T_START)")" \
  "$LOAD_START" "$(cut -d' ' -f1-3 /proc/loadavg)" <<'PY'
import datetime, json, os, platform, re, statistics, subprocess, sys
work, results, only, total_s = sys.argv[1], sys.argv[2], sys.argv[3].split(), float(sys.argv[4])
load = {"start": sys.argv[5], "end": sys.argv[6]}
med = statistics.median
names = {"sphere": "sphere, synth.shape resolution 5 (convex)",
         "torus": "bent torus, Open3D → mesh.import (not convex)",
         "cube": "reconstructed 20 mm cube (validation: mesh.reconstruct → mesh.scale)"}


def perf_shares(path):
    """Shares of the node's CPU samples: drawing the silhouettes (projection and contour
    fill), the descriptors of every view, the kernel (page faults of the masks, I/O),
    and the rest (starting up, reading the mesh, the edge table, writing and storing)."""
    if not os.path.exists(path):
        return None
    cats = {"silhouettes": 0.0, "descriptors": 0.0, "kernel": 0.0, "other": 0.0}
    for line in open(path):
        m = re.match(r"\s*([\d.]+)%\s+\[(.)\]\s+(.*)", line)
        if not m:
            continue
        pct, where, sym = float(m.group(1)), m.group(2), m.group(3)
        if where == "k":
            cats["kernel"] += pct
        elif re.search(r"render::(raster|body|bank::render_view|sphere)", sym):
            cats["silhouettes"] += pct
        elif "render::descriptors" in sym:
            cats["descriptors"] += pct
        else:
            cats["other"] += pct
    return {k: round(v, 1) for k, v in cats.items()}


cases = {}
for case in only:
    d = f"{work}/{case}"
    runs = {}
    for line in open(f"{d}/dragflow.txt"):
        k, s = line.split()
        runs.setdefault(k, []).append(float(s))
    o3 = json.load(open(f"{d}/open3d.json"))
    bank = json.load(open(f"{d}/bank/bank.json"))
    n = o3["views"]
    assert bank["views"] == n and bank["resolution_px"] == o3["resolution_px"]
    assert bank["mesh_faces"] == o3["mesh_faces"], (bank["mesh_faces"], o3["mesh_faces"])
    fixed = runs.pop("n20")[0]
    df = {k: {"seconds": v, "median_s": med(v), "views_per_s": n / med(v)} for k, v in runs.items()}
    o = {k: {"seconds": o3["seconds"][k], "median_s": o3["median_s"][k], "views_per_s": o3["views_per_s"][k],
             "scene_s": med(o3["scene_s"][k]), "loop_views_per_s": n / med(o3["loop_s"][k])}
         for k in o3["seconds"]}
    marginal = (df["j1"]["median_s"] - fixed) / (n - 20)
    cases[case] = {
        "mesh": names[case],
        "faces": bank["mesh_faces"],
        "vertices": bank["mesh_vertices"],
        "closed": bank["mesh_closed"],
        "views": n,
        "resolution_px": bank["resolution_px"],
        "pipeline_first_run_s": float(open(f"{d}/pipeline_s.txt").read()),
        "dragflow": df,
        "dragflow_20_views_s": fixed,
        "dragflow_marginal_views_per_s": 1.0 / marginal if marginal > 0 else None,
        "dragflow_perf_shares_pct": perf_shares(f"{d}/perf.txt"),
        "open3d": o,
        # All cores on both sides (-j 1 and -j 2 alike: render.views renders its views
        # on rayon's pool, all cores, whatever -j says).
        "ratio": df["j1"]["views_per_s"] / o["0"]["views_per_s"],
        "ratio_j2": df["j2"]["views_per_s"] / o["0"]["views_per_s"],
        "ratio_one_thread": df["t1"]["views_per_s"] / o["1"]["views_per_s"],
        "masks": o3["masks"],
        "open3d_detail": {k: o3[k] for k in o3 if k not in ("seconds", "median_s", "views_per_s", "masks")},
    }
goal = cases.get("sphere")
try:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
except OSError:
    commit = ""
out = {
    "date": datetime.date.today().isoformat(),
    "commit": commit,
    "machine": {"cpus": os.cpu_count(), "cpu": next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo")
                                                    if l.startswith("model name")), platform.processor()),
                "system": platform.platform()},
    "open3d_version": next(iter(cases.values()))["open3d_detail"]["open3d"] if cases else None,
    "goal": {"what": "dragflow views/s >= 20 x Open3D's for the 20k-triangle mesh (sphere), all cores",
             "ratio": goal["ratio"] if goal else None,
             "met": bool(goal and goal["ratio"] >= 20.0)},
    "cases": cases,
    "script_seconds": total_s,
    "load_average": load,
}

cores = out["machine"]["cpus"]
v = lambda x: f"{x:,.0f}"
res = next(iter(cases.values()))["resolution_px"] if cases else 0
rows = [f"| {res}² masks, {cores} cores | faces | views | dragflow render.views | Open3D {out['open3d_version']} "
        "| ratio | 1 thread each | masks: mean \\|Δn\\| / n | pixels differing |",
        "|---|---|---|---|---|---|---|---|---|"]
for case, c in cases.items():
    m = c["masks"]
    rows.append(
        f"| {c['mesh']} | {c['faces']:,} | {c['views']} | {v(c['dragflow']['j1']['views_per_s'])} views/s | "
        f"{v(c['open3d']['0']['views_per_s'])} views/s | **{c['ratio']:.1f}×** | "
        f"{v(c['dragflow']['t1']['views_per_s'])} / {v(c['open3d']['1']['views_per_s'])} = {c['ratio_one_thread']:.1f}× | "
        f"{m['mean_abs_count_diff_rel']:.1e} | {m['differing_pixels']} of {m['pixels_dragflow']:,} "
        f"({m['differing_fraction_of_all']:.1e} of all) |")
rows += ["", "| detail | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
detail = [
    ("dragflow -j 2, views/s", lambda c: v(c["dragflow"]["j2"]["views_per_s"])),
    ("dragflow, node with 20 views (fixed cost)", lambda c: f"{c['dragflow_20_views_s']:.2f} s"),
    ("dragflow, views/s beyond the fixed cost", lambda c: v(c["dragflow_marginal_views_per_s"] or 0)),
    ("dragflow CPU: silhouettes / descriptors / kernel / other",
     lambda c: " / ".join(f"{x:.0f} %" for x in c["dragflow_perf_shares_pct"].values()) if c["dragflow_perf_shares_pct"] else "–"),
    ("Open3D scene + BVH build", lambda c: f"{c['open3d']['0']['scene_s']:.2f} s"),
    ("Open3D loop alone, views/s", lambda c: v(c["open3d"]["0"]["loop_views_per_s"])),
    ("views identical / largest difference in one view",
     lambda c: f"{c['masks']['views_identical']} / {c['masks']['max_differing_in_one_view']} px"),
    ("differing pixels: centre's distance from the nearest projected edge, at most",
     lambda c: "–" if c["masks"]["differing_max_edge_distance_px"] is None
     else f"{c['masks']['differing_max_edge_distance_px']:.1e} px"),
]
for label, f in detail:
    rows.append(f"| {label} | " + " | ".join(f(c) for c in cases.values()) + " |")
g = out["goal"]
md = "\n".join(rows) + "\n"
if g["ratio"] is not None:
    md += (f"\nGoal (≥ 20× Open3D's views/s on the 20k-triangle mesh, all cores): "
           f"**{g['ratio']:.1f}×, {'met' if g['met'] else 'not met'}**.\n")
if goal and "cast_rays_views_per_s" in goal["open3d_detail"]:
    od = goal["open3d_detail"]
    md += (f"Open3D cast_rays instead of test_occlusions (sphere): {v(od['cast_rays_views_per_s'])} views/s, "
           f"masks identical to test_occlusions' but for {od['cast_rays_vs_occlusions_pixels']} pixels.\n")
md += f"\nThe script took {total_s:.0f} s; load {load['start']} at the start.\n"
out["table_md"] = md
print(md)
root = os.path.dirname(os.path.dirname(os.path.abspath(results)))
sys.path.insert(0, os.path.join(root, "bench"))
from meta import write_results  # noqa: E402
print("wrote", write_results(root, "render", out, float(load["start"].split()[0])))
PY
