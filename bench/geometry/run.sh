#!/usr/bin/env bash
# Geometry benchmark: cleanup and screened Poisson reconstruction of a 1 M-point dense
# cloud (synth.photogrammetry's fused.ply of the 20 mm cube: 1 M particle points plus
# the rod, the black rim, the scale bar and outliers, 1.37 M in all), by dragflow
# (sfm.colmap → pointcloud.clean → mesh.reconstruct, depth 8) and by Open3D (the same
# steps: colour threshold, largest cluster, statistical outliers, voxel grid, normals,
# Poisson depth 8), side by side, with the mesh errors of both against the true cube.
#
#   bash bench/geometry/run.sh        (from the repository root; ~5 minutes plus the
#                                      build and, once, pip's Open3D download)
#
# Then, once: the peak memory (max RSS) of the Poisson step alone at depth 8 and at depth
# 10 (a forced rerun of the surface node, everything upstream cached), and the whole
# geometry chain of one study particle (the validation's cube station: sfm.colmap →
# pointcloud.clean → mesh.reconstruct → mesh.scale → mesh.properties, defaults).
#
# Knobs: BENCH_REPS=3 (repetitions, medians reported), DRAGFLOW=/path/to/bin,
# O3D_PY=/path/to/python-with-open3d. Results: bench/results/geometry.json (committed; bench/README.md's table is made from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
REPS=${BENCH_REPS:-3}
WORK=$ROOT/bench/work/geometry
RESULTS=$ROOT/bench/results
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }

source scripts/setup.sh
if [[ -z "${DRAGFLOW:-}" ]]; then
  log "building dragflow (release)"
  cargo build --release --bin dragflow
fi
DF=${DRAGFLOW:-$CARGO_TARGET_DIR/release/dragflow}

source "$ROOT/bench/open3d.sh"

rm -rf "$WORK"
mkdir -p "$WORK"
cat >"$WORK/cloud.toml" <<'TOML'
[nodes.cube]
kind = "synth.shape"
shape = "cube"
edge_mm = 20
mass_g = 0.245

[nodes.photos]
kind = "synth.photogrammetry"
inputs = { mesh = "cube.mesh" }
dense_points = 1000000
sparse_points = 2000
seed = 41
TOML
log "simulating the 1 M-point reconstruction"
"$DF" run "$WORK/cloud.toml" -q
"$DF" show "$WORK/cloud.toml" photos.model --out "$WORK/model" >/dev/null
"$DF" show "$WORK/cloud.toml" photos.truth --out "$WORK/truth" >/dev/null

# dragflow reads the fused.ply from disk, like Open3D (a files node, not the cache).
cat >"$WORK/mesh.toml" <<'TOML'
[nodes.fused]
kind = "files"
paths = ["model/dense/fused.ply"]

[nodes.sfm]
kind = "sfm.colmap"
inputs = { model = "fused" }

[nodes.clean]
kind = "pointcloud.clean"
inputs = { cloud = "sfm.cloud" }
# The same fixed threshold as the Open3D script (the default reads it from the histogram).
dark_method = "fixed"
dark_threshold = 40

[nodes.surface]
kind = "mesh.reconstruct"
inputs = { cloud = "clean.cloud" }
depth = 8
TOML

times_of() { # the "ran NODE SECONDS s" lines of a run
  grep -E '^\s*ran ' | awk '{print $2, $3}'
}
: >"$WORK/dragflow_times.txt"
: >"$WORK/open3d.jsonl"
for ((r = 0; r < REPS; r++)); do
  log "dragflow, repetition $((r + 1))/$REPS"
  rm -rf "$WORK/.dragflow"
  "$DF" run "$WORK/mesh.toml" 2>&1 | times_of | tr '\n' ' ' >>"$WORK/dragflow_times.txt"
  echo >>"$WORK/dragflow_times.txt"
  log "Open3D, repetition $((r + 1))/$REPS"
  scale=$(python3 -c "import json; print(json.load(open('$WORK/truth/scene.json'))['scale'])")
  "$O3D_PY" "$ROOT/bench/geometry/open3d_geometry.py" "$WORK/model/dense/fused.ply" "$scale" 8 >>"$WORK/open3d.jsonl"
done
# Peak memory of the Poisson step alone: rerun only the surface node (its inputs come
# from the cache) under /usr/bin/time; depth 10 the same way.
rss_of() { # KB of the max resident set of a command
  /usr/bin/time -f '%M' -o "$WORK/rss.txt" "$@" >/dev/null 2>&1
  cat "$WORK/rss.txt"
}
log "peak memory of the Poisson step (depth 8, then depth 10)"
rss8=$(rss_of "$DF" run "$WORK/mesh.toml" --force surface -q)
sed 's/^depth = 8$/depth = 10/' "$WORK/mesh.toml" >"$WORK/mesh10.toml"
"$DF" run "$WORK/mesh10.toml" -q --cache "$WORK/.dragflow" 2>/dev/null || true
t0=$(date +%s.%N)
rss10=$(rss_of "$DF" run "$WORK/mesh10.toml" --force surface -q)
t10=$(python3 -c "import time; print(time.time() - $t0)")
"$DF" show "$WORK/mesh10.toml" surface --out "$WORK/mesh10" >/dev/null

# The geometry chain of one particle, as the study runs it (the validation's cube).
cat >"$WORK/chain.toml" <<'TOML'
[nodes.cube]
kind = "synth.shape"
shape = "cube"
edge_mm = 20
mass_g = 0.245

[nodes.photos]
kind = "synth.photogrammetry"
inputs = { mesh = "cube.mesh" }
seed = 21

[nodes.sfm]
kind = "sfm.colmap"
inputs = { model = "photos.model" }

[nodes.clean]
kind = "pointcloud.clean"
inputs = { cloud = "sfm.cloud" }

[nodes.surface]
kind = "mesh.reconstruct"
inputs = { cloud = "clean.cloud" }

[nodes.metric]
kind = "mesh.scale"
inputs = { mesh = "surface.mesh", reference = "sfm.cloud" }
reference_mm = 50

[nodes.geometry]
kind = "mesh.properties"
inputs = { mesh = "metric.mesh" }
mass_g = 0.245
TOML
log "the geometry chain of one particle"
"$DF" run "$WORK/chain.toml" -q
"$DF" run "$WORK/chain.toml" --force sfm --force clean --force surface --force metric --force geometry 2>&1 | times_of >"$WORK/chain_times.txt"

# dragflow's mesh, scaled by the true scale like Open3D's (mesh.scale would use the
# scale bar; here both get the same exact factor, so only the surfaces differ).
"$DF" show "$WORK/mesh.toml" surface --out "$WORK/mesh" >/dev/null
"$DF" show "$WORK/mesh.toml" clean --out "$WORK/clean" >/dev/null

python3 - "$WORK" "$RESULTS" "$rss8" "$rss10" "$t10" <<'PY'
import json, statistics, struct, sys
work, results = sys.argv[1], sys.argv[2]
rss8_mb, rss10_mb, t10 = int(sys.argv[3]) / 1024, int(sys.argv[4]) / 1024, float(sys.argv[5])
scale = json.load(open(f"{work}/truth/scene.json"))["scale"]

def read_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode().split("\n")
    nv = int(next(l for l in head if l.startswith("element vertex")).split()[2])
    nf = int(next(l for l in head if l.startswith("element face")).split()[2])
    v = struct.unpack_from(f"<{3 * nv}d", data, end)
    o = end + 24 * nv
    faces = []
    for _ in range(nf):
        faces.append(struct.unpack_from("<3i", data, o + 1))
        o += 13
    return [v[3 * i:3 * i + 3] for i in range(nv)], faces

v, f = read_ply(f"{work}/mesh/mesh.ply")
area = vol = 0.0
for a, b, c in f:
    p, q, r = v[a], v[b], v[c]
    u = [q[k] - p[k] for k in range(3)]
    w = [r[k] - p[k] for k in range(3)]
    cr = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]]
    area += 0.5 * sum(x * x for x in cr) ** 0.5
    vol += (p[0] * (q[1] * r[2] - q[2] * r[1]) - p[1] * (q[0] * r[2] - q[2] * r[0]) + p[2] * (q[0] * r[1] - q[1] * r[0])) / 6.0
ours_area, ours_vol = area / scale**2, vol / scale**3

runs = []
for line in open(f"{work}/dragflow_times.txt"):
    tok = line.split()
    runs.append({tok[i]: float(tok[i + 1]) for i in range(0, len(tok), 2)})
o3d = [json.loads(l) for l in open(f"{work}/open3d.jsonl")]
med = statistics.median
df_clean = med(r["sfm"] + r["clean"] for r in runs)
df_poisson = med(r["surface"] for r in runs)
o3_clean = med(o["seconds"]["read"] + o["cleanup_s"] for o in o3d)
o3_poisson = med(o["poisson_s"] for o in o3d)
o3 = o3d[-1]
chain_tok = open(f"{work}/chain_times.txt").read().split()
chain = {chain_tok[i]: float(chain_tok[i + 1]) for i in range(0, len(chain_tok), 2)}
chain["total"] = sum(chain.values())
clean_manifest = json.load(open(f"{work}/clean/cloud.json"))
out = {
    "points_in": clean_manifest["steps"][0]["before"],
    "points_meshed": {"dragflow": clean_manifest["count"], "open3d": o3["points"]["voxel"]},
    "read_and_cleanup_s": {"dragflow": df_clean, "open3d": o3_clean, "open3d_over_dragflow": o3_clean / df_clean},
    "poisson_s": {"dragflow": df_poisson, "open3d": o3_poisson, "dragflow_over_open3d": df_poisson / o3_poisson},
    "open3d_steps_s": {k: med(o["seconds"][k] for o in o3d) for k in o3["seconds"]},
    "mesh": {
        "dragflow": {"area_dev_pct": (ours_area / 2.4e-3 - 1) * 100, "volume_dev_pct": (ours_vol / 8e-6 - 1) * 100, "faces": len(f)},
        "open3d": {"area_dev_pct": (o3["area_m2"] / 2.4e-3 - 1) * 100, "volume_dev_pct": (o3["volume_m3"] / 8e-6 - 1) * 100,
                   "faces": o3["mesh_faces"], "closed": o3["edge_manifold_closed"]},
    },
    "open3d_version": o3["open3d"],
    "poisson_peak_rss_mb": {"depth_8": rss8_mb, "depth_10": rss10_mb, "open3d_depth_8_process": o3.get("peak_rss_mb")},
    "depth_10": {"seconds": t10, "faces": json.load(open(f"{work}/mesh10/mesh.json"))["faces"],
                 "octree": json.load(open(f"{work}/mesh10/mesh.json"))["detail"]["octree"]["nodes"],
                 "grid_nodes": json.load(open(f"{work}/mesh10/mesh.json"))["detail"]["octree"]["grid_nodes"]},
    "octree_depth_8": {k: json.load(open(f"{work}/mesh/mesh.json"))["detail"]["octree"][k] for k in ("nodes", "grid_nodes")},
    "chain_s": chain,
    "repetitions": len(runs),
}
md = f"""| step (1 M-point cube cloud, 2 cores) | dragflow | Open3D {out['open3d_version']} | ratio |
|---|---|---|---|
| read + cleanup (dark, cluster, outliers, voxel, normals) | {df_clean:.2f} s | {o3_clean:.2f} s | Open3D / dragflow {o3_clean / df_clean:.2f}× |
| Poisson, depth 8 | {df_poisson:.2f} s | {o3_poisson:.2f} s | dragflow / Open3D {df_poisson / o3_poisson:.2f}× |
| mesh area vs 2400 mm² | {out['mesh']['dragflow']['area_dev_pct']:+.2f} % | {out['mesh']['open3d']['area_dev_pct']:+.2f} % | |
| mesh volume vs 8000 mm³ | {out['mesh']['dragflow']['volume_dev_pct']:+.3f} % | {out['mesh']['open3d']['volume_dev_pct']:+.3f} % | |
| faces | {len(f)} | {o3['mesh_faces']} | |
| Poisson depth 8: peak memory (max RSS) | {rss8_mb:.0f} MB (a process running only this step) | {o3['peak_rss_mb']:.0f} MB (whole script), of it {o3['poisson_rss_growth_mb']:.0f} MB added by the Poisson step | |
| Poisson depth 10 | {t10:.1f} s, {rss10_mb:.0f} MB, {out['depth_10']['faces']} faces | | |
| geometry chain of one particle (sfm → clean → Poisson → scale → properties) | {chain['total']:.2f} s | | |
"""
out["table_md"] = md
print(md)
import os  # noqa: E402
root = os.path.dirname(os.path.dirname(os.path.abspath(results)))
sys.path.insert(0, os.path.join(root, "bench"))
from meta import write_results  # noqa: E402
print("wrote", write_results(root, "geometry", out))
PY
