#!/usr/bin/env bash
# Matching benchmark: how long match.orientation takes per frame against how long
# track.stereo takes for the same drop (the issue's goal: matching a whole track takes
# less time than tracking it), for banks of N = 2000 and 10000 views, on the simulated
# cube and cylinder and on the cube reconstructed by the photogrammetry chain (matched
# through its bank's simplified copy).
#
#   bash bench/match/run.sh          (from the repository root; ~5 minutes on 2 cores)
#
# Every figure is a node's "seconds" from `dragflow run --json --force NODE` with -j 1
# (the nodes use rayon's pool, all cores, whatever -j): track.stereo decodes the frames
# and tracks them; match.orientation decodes them again, cuts both silhouettes and
# matches them. Medians of BENCH_REPS=3 runs. DRAGFLOW=/path/to/bin skips the build.
# Results: bench/results/match.json (committed; bench/README.md's table is made from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
REPS=${BENCH_REPS:-3}
WORK=$ROOT/bench/work/match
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
if awk '{ exit !($1 > 0.5) }' /proc/loadavg; then
  log "warning: load average is $(cut -d' ' -f1-3 /proc/loadavg): timings will be noisy"
fi
LOAD_START=$(cut -d' ' -f1-3 /proc/loadavg)

rm -rf "$WORK"
mkdir -p "$WORK"
# The validation pipeline's drops and reconstructed cube (pipelines/validation.toml), and
# the calibration of the study it includes (pipelines/study.toml).
python3 - "$ROOT/pipelines/validation.toml" "$WORK/p.toml" "$ROOT/pipelines/study.toml" <<'PY'
import re, sys
text = open(sys.argv[1]).read() + "\n" + open(sys.argv[3]).read()
keep = {"boards", "calib", "cube", "cube_photos", "cube_sfm", "cube_cloud", "cube_surface", "cube_metric",
        "cube_tumble", "track_cube_tumble", "cylinder", "cylinder_tumble", "track_cylinder_tumble"}
blocks = re.split(r"\n(?=\[nodes\.)", text)
out = [b.strip() + "\n" for b in blocks
       if (m := re.match(r"\[nodes\.([a-z_]+)\]", b)) and m.group(1) in keep]
for mesh, track, frames, tag in [("cube.mesh", "track_cube_tumble", "cube_tumble.frames", "cube"),
                                 ("cylinder.mesh", "track_cylinder_tumble", "cylinder_tumble.frames", "cylinder"),
                                 ("cube_metric.mesh", "track_cube_tumble", "cube_tumble.frames", "recon")]:
    for n in (2000, 10000):
        out.append(f'[nodes.views_{tag}_{n}]\nkind = "render.views"\ninputs = {{ mesh = "{mesh}" }}\nviews = {n}\n')
        out.append(f'[nodes.match_{tag}_{n}]\nkind = "match.orientation"\ninputs = {{ track = "{track}", '
                   f'frames = "{frames}", calibration = "calib", mesh = "{mesh}", views = "views_{tag}_{n}" }}\n')
open(sys.argv[2], "w").write("\n".join(out))
PY
log "computing the pipeline"
"$DF" run "$WORK/p.toml" -q

seconds_of() { # NODE: its seconds in a `run --json` report on stdin
  python3 -c 'import json, sys
r = json.load(sys.stdin)
n = next(n for n in r["nodes"] if n["id"] == sys.argv[1])
assert n["status"] == "ran", n
print(n["seconds"])' "$1"
}

: >"$WORK/times.txt"
nodes="track_cube_tumble track_cylinder_tumble match_cube_2000 match_cube_10000 match_cylinder_2000 match_cylinder_10000 match_recon_2000 match_recon_10000"
for ((r = 0; r < REPS; r++)); do
  for node in $nodes; do
    log "$node, repetition $((r + 1))/$REPS"
    s=$("$DF" run "$WORK/p.toml" --json -j 1 --force "$node" 2>/dev/null | seconds_of "$node")
    echo "$node $s" >>"$WORK/times.txt"
  done
done
for t in track_cube_tumble track_cylinder_tumble views_recon_2000; do
  "$DF" show "$WORK/p.toml" "$t" --out "$WORK/$t" >/dev/null
done

python3 - "$WORK" "$ROOT" "$(python3 -c "print($EPOCHREALTIME - $T_START)")" "$LOAD_START" <<'PY'
import csv, json, os, statistics, sys
work, root, total_s, load = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]
sys.path.insert(0, f"{root}/bench")
from meta import write_results
times = {}
for line in open(f"{work}/times.txt"):
    k, s = line.split()
    times.setdefault(k, []).append(float(s))
med = {k: statistics.median(v) for k, v in times.items()}
frames = {t: sum(1 for r in csv.DictReader(open(f"{work}/{t}/table.csv")) if r["valid"] == "true")
          for t in ("track_cube_tumble", "track_cylinder_tumble")}
track_of = {"cube": "track_cube_tumble", "cylinder": "track_cylinder_tumble", "recon": "track_cube_tumble"}
faces = json.load(open(f"{work}/views_recon_2000/bank.json"))["simplification"]
names = {"cube": "cube (12 faces)", "cylinder": "cylinder",
         "recon": "reconstructed cube ({} faces, drawn from {})".format(
             *(f"{n:,}".replace(",", " ") for n in (faces["faces_full"], faces["faces"])))}
rows, cases = [], {}
for tag in ("cube", "cylinder", "recon"):
    t = track_of[tag]
    for n in (2000, 10000):
        m = med[f"match_{tag}_{n}"]
        cases[f"{tag}_{n}"] = {"mesh": names[tag], "views": n, "valid_frames": frames[t],
                               "match_s": m, "track_s": med[t], "match_ms_per_frame": 1e3 * m / frames[t],
                               "match_over_track": m / med[t]}
out = {"cpus": os.cpu_count(), "cases": cases,
       "seconds": times, "script_seconds": total_s, "load_average_start": load,
       "goal": {"what": "match.orientation takes less time than track.stereo for the same drop",
                "met": all(c["match_over_track"] < 1.0 for c in cases.values())}}
md = [f"| {os.cpu_count()} cores, -j 1, medians of {len(next(iter(times.values())))} | bank N | valid frames | "
      "match.orientation | per frame | track.stereo (same drop) | match / track |", "|---|---|---|---|---|---|---|"]
for c in cases.values():
    md.append(f"| {c['mesh']} | {c['views']} | {c['valid_frames']} | {c['match_s']:.2f} s | "
              f"{c['match_ms_per_frame']:.0f} ms | {c['track_s']:.2f} s | **{c['match_over_track']:.1f}×** |")
g = out["goal"]
text = "\n".join(md) + f"\n\nGoal (matching a track takes less time than tracking it): **{'met' if g['met'] else 'not met'}**.\n"
text += f"\nThe script took {total_s:.0f} s; load {load} at the start.\n"
out["table_md"] = text
print(text)
print("wrote", write_results(root, "match", out, float(load.split()[0])))
PY
