#!/usr/bin/env bash
# Mesh accuracy of the geometry benchmark over several simulated clouds: for each seed,
# synth.photogrammetry's 1 M-point cloud of the 20 mm cube (as bench/geometry/run.sh,
# another seed), dragflow's chain (sfm.colmap → pointcloud.clean → mesh.reconstruct,
# depth 8), Open3D's Poisson (depth 8, scale 1.2) on dragflow's cleaned cloud, and
# Open3D's own chain (bench/geometry/open3d_geometry.py) on the same fused.ply. Area,
# volume and faces of all three against the true cube; no timings (run.sh has them).
# One seed's volume differences are a few thousandths of a percent, so they are read
# over several.
#
#   bash bench/geometry/seeds.sh      (from the repository root; ~1.5 minutes a seed
#                                      with a release binary)
#
# Knobs: BENCH_SEEDS="41 42 43 44 45 46", BENCH_ROD_MM=30 (the mounting rod's length;
# 0: no rod, so no hole where it meets the particle), DRAGFLOW=/path/to/bin,
# O3D_PY=/path/to/python-with-open3d. Results: bench/results/geometry_seeds.json, .md.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
SEEDS=${BENCH_SEEDS:-41 42 43 44 45 46}
ROD=${BENCH_ROD_MM:-30}
WORK=$ROOT/bench/work/geometry-seeds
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
: >"$WORK/rows.jsonl"
for seed in $SEEDS; do
  log "seed $seed (rod $ROD mm)"
  d=$WORK/seed-$seed
  mkdir -p "$d"
  cat >"$d/cloud.toml" <<TOML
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
rod_length_mm = $ROD
seed = $seed
TOML
  "$DF" run "$d/cloud.toml" -q
  "$DF" show "$d/cloud.toml" photos.model --out "$d/model" >/dev/null
  "$DF" show "$d/cloud.toml" photos.truth --out "$d/truth" >/dev/null
  # The benchmark's own pipeline, on this seed's fused.ply.
  sed -n '/^cat >"\$WORK\/mesh.toml" <<.TOML.$/,/^TOML$/p' "$ROOT/bench/geometry/run.sh" |
    sed '1d;$d' >"$d/mesh.toml"
  [[ -s "$d/mesh.toml" ]] || { echo "no mesh.toml found in bench/geometry/run.sh" >&2; exit 1; }
  "$DF" run "$d/mesh.toml" -q
  "$DF" show "$d/mesh.toml" surface --out "$d/mesh" >/dev/null
  "$DF" show "$d/mesh.toml" clean --out "$d/clean" >/dev/null
  scale=$("$O3D_PY" -c "import json; print(json.load(open('$d/truth/scene.json'))['scale'])")
  "$O3D_PY" "$ROOT/bench/geometry/open3d_geometry.py" "$d/model/dense/fused.ply" "$scale" 8 >"$d/open3d.json"
  "$O3D_PY" - "$d" "$seed" >>"$WORK/rows.jsonl" <<'PY'
import json, sys
import numpy as np
import open3d as o3d

d, seed = sys.argv[1], int(sys.argv[2])
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
scale = json.load(open(f"{d}/truth/scene.json"))["scale"]

def errors(v, f):
    """Area and divergence-theorem volume against the 20 mm cube, percent."""
    v = np.asarray(v, dtype=float) / scale
    f = np.asarray(f)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    return {"area_dev_pct": (area / 2.4e-3 - 1) * 100, "volume_dev_pct": (vol / 8e-6 - 1) * 100, "faces": int(len(f))}

ours = o3d.io.read_triangle_mesh(f"{d}/mesh/mesh.ply")
pcd = o3d.io.read_point_cloud(f"{d}/clean/points.ply")
theirs, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=8, scale=1.2)
own = json.load(open(f"{d}/open3d.json"))
print(json.dumps({
    "seed": seed,
    "dragflow": errors(ours.vertices, ours.triangles),
    "open3d_poisson_on_dragflow_cloud": errors(theirs.vertices, theirs.triangles),
    "open3d_own_chain": {"area_dev_pct": (own["area_m2"] / 2.4e-3 - 1) * 100,
                         "volume_dev_pct": (own["volume_m3"] / 8e-6 - 1) * 100,
                         "faces": own["mesh_faces"]},
}))
PY
done

"$O3D_PY" - "$WORK/rows.jsonl" "$RESULTS" "$ROD" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
results, rod = sys.argv[2], sys.argv[3]
keys = ["dragflow", "open3d_poisson_on_dragflow_cloud", "open3d_own_chain"]
mean = {k: {m: sum(r[k][m] for r in rows) / len(rows) for m in ("area_dev_pct", "volume_dev_pct", "faces")} for k in keys}
json.dump({"rod_length_mm": float(rod), "rows": rows, "mean": mean}, open(f"{results}/geometry_seeds.json", "w"), indent=2)
md = ["| seed (rod %s mm) | dragflow: area, volume, faces | Open3D Poisson on dragflow's cloud | Open3D's own chain |" % rod,
      "|---|---|---|---|"]
cell = lambda x: f"{x['area_dev_pct']:+.3f} %, {x['volume_dev_pct']:+.4f} %, {x['faces']:.0f}"
for r in rows:
    md.append(f"| {r['seed']} | " + " | ".join(cell(r[k]) for k in keys) + " |")
md.append("| mean | " + " | ".join(cell(mean[k]) for k in keys) + " |")
text = "\n".join(md) + "\n"
open(f"{results}/geometry_seeds.md", "w").write(text)
print(text)
PY
