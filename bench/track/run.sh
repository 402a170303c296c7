#!/usr/bin/env bash
# Tracking benchmark: track.stereo on a simulated 1 s drop (500 pairs of 1920×1080 PNG),
# next to the PNG decode alone (the floor: the same decoder, the same parallelism) and a
# Python + OpenCV script doing the same per-frame work (imread, threshold, findContours,
# moments, point rectification, triangulation). Also times synth.drop itself.
#
#   bash bench/track/run.sh        (from the repository root; ~3 minutes plus the build)
#
# Knobs: BENCH_REPS=5 (repetitions, medians reported), DRAGFLOW=/path/to/bin,
# DECODE_FLOOR=/path/to/decode_floor. Results: bench/results/track.json (committed; bench/README.md's table is made from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
REPS=${BENCH_REPS:-5}
WORK=$ROOT/bench/work/track
RESULTS=$ROOT/bench/results
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }

source scripts/setup.sh
if [[ -z "${DRAGFLOW:-}" || -z "${DECODE_FLOOR:-}" ]]; then
  log "building dragflow and the decode floor (release)"
  cargo build --release --bin dragflow
  cargo build --release -p dragflow-nodes --example decode_floor
fi
DF=${DRAGFLOW:-$CARGO_TARGET_DIR/release/dragflow}
FLOOR=${DECODE_FLOOR:-$CARGO_TARGET_DIR/release/examples/decode_floor}

source "$ROOT/bench/python-cv2.sh"

rm -rf "$WORK"
mkdir -p "$WORK"
COMMON='[nodes.boards]
kind = "synth.checkerboard"
views = 20

[nodes.calib]
kind = "calibrate.stereo"
inputs = { left = "boards.left", right = "boards.right" }
board_cols = 9
board_rows = 6
square_mm = 60
'
cat >"$WORK/sim.toml" <<TOML
$COMMON
[nodes.sphere]
kind = "synth.shape"
shape = "sphere"

[nodes.drop]
kind = "synth.drop"
inputs = { particle = "sphere.mesh" }
duration_s = 1.0
TOML

log "simulating the drop ($REPS times)"
sim=()
for ((r = 0; r < REPS; r++)); do
  sed "s/^duration_s = 1.0/duration_s = 1.0\nseed = $((r + 1))/" "$WORK/sim.toml" >"$WORK/sim_$r.toml"
  "$DF" run "$WORK/sim_$r.toml" -q --json >"$WORK/sim_$r.json"
  sim+=("$("$PY" -c "import json,sys; d=json.load(open(sys.argv[1])); print([n['seconds'] for n in d['nodes'] if n['id']=='drop'][0])" "$WORK/sim_$r.json")")
done
"$DF" show "$WORK/sim_0.toml" drop.frames --out "$WORK/frames" >/dev/null
"$DF" show "$WORK/sim_0.toml" calib --out "$WORK/calib" >/dev/null
FRAME_BYTES=$(du -sb "$WORK/frames" | cut -f1)

log "tracking from disk ($REPS times)"
track=()
for ((r = 0; r < REPS; r++)); do
  cat >"$WORK/track_$r.toml" <<TOML
$COMMON
[nodes.left]
kind = "files"
glob = ["frames/left/*.png"]

[nodes.right]
kind = "files"
glob = ["frames/right/*.png"]

[nodes.track]
kind = "track.stereo"
inputs = { left = "left", right = "right", calibration = "calib" }
threshold = 40.$r
TOML
  "$DF" run "$WORK/track_$r.toml" -q --json >"$WORK/track_$r.json"
  track+=("$("$PY" -c "import json,sys; d=json.load(open(sys.argv[1])); print([n['seconds'] for n in d['nodes'] if n['id']=='track'][0])" "$WORK/track_$r.json")")
done

log "decode floor and Python + OpenCV $CV_VERSION ($REPS times each)"
floor=()
python=()
for ((r = 0; r < REPS; r++)); do
  floor+=("$("$FLOOR" "$WORK/frames/left" "$WORK/frames/right" | cut -d' ' -f2)")
  out=$("$PY" "$ROOT/bench/track/opencv_track.py" "$WORK/frames/left" "$WORK/frames/right" "$WORK/calib/calibration.yml" 40)
  python+=("$(echo "$out" | cut -d' ' -f2)")
done
PY_VALID=$(echo "$out" | cut -d' ' -f3)
"$DF" show "$WORK/track_0.toml" track --out "$WORK/track_out" >/dev/null
DF_VALID=$("$PY" -c "
import csv, math, sys
def num(s):
    try:
        return float(s)
    except ValueError:
        return math.nan
print(sum(1 for r in csv.DictReader(open(sys.argv[1])) if math.isfinite(num(r['y_m']))))" "$WORK/track_out/table.csv")

"$PY" - "$RESULTS" "$FRAME_BYTES" "$PY_VALID" "$DF_VALID" "$CV_VERSION" "${sim[*]}" "${track[*]}" "${floor[*]}" "${python[*]}" <<'PY'
import json, statistics, sys
res, frame_bytes, py_valid, df_valid, cv = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
sim, track, floor, python = ([float(x) for x in a.split()] for a in sys.argv[6:10])
pairs = 500
m = {k: statistics.median(v) for k, v in dict(sim=sim, track=track, floor=floor, python=python).items()}
out = {
    "pairs": pairs, "frame_bytes": frame_bytes, "opencv_python": cv,
    "synth_drop_s": m["sim"], "track_s": m["track"], "decode_floor_s": m["floor"], "python_s": m["python"],
    "track_pairs_per_s": pairs / m["track"], "floor_pairs_per_s": pairs / m["floor"], "python_pairs_per_s": pairs / m["python"],
    "track_over_floor": m["track"] / m["floor"], "python_over_track": m["python"] / m["track"],
    "frames_with_a_position": {"dragflow": df_valid, "python": py_valid},
    "samples": {"synth_drop_s": sim, "track_s": track, "decode_floor_s": floor, "python_s": python},
}
md = f"""| what (500 pairs, 1920×1080 PNG, {frame_bytes/1e6:.0f} MB) | time | pairs/s |
|---|---|---|
| synth.drop (render + write) | {m['sim']:.2f} s | {pairs/m['sim']:.0f} |
| PNG decode alone (the floor, 2 threads) | {m['floor']:.2f} s | {pairs/m['floor']:.0f} |
| track.stereo (2 threads) | {m['track']:.2f} s | {pairs/m['track']:.0f} |
| Python + OpenCV {cv} (imread, threshold, findContours, moments) | {m['python']:.2f} s | {pairs/m['python']:.0f} |

track.stereo is {m['track']/m['floor']:.2f}× the decode floor and {m['python']/m['track']:.2f}× faster than the Python script.
"""
out["table_md"] = md
print(md)
import os  # noqa: E402
root = os.path.dirname(os.path.dirname(os.path.abspath(res)))
sys.path.insert(0, os.path.join(root, "bench"))
from meta import write_results  # noqa: E402
print("wrote", write_results(root, "track", out))
PY
