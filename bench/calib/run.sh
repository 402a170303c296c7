#!/usr/bin/env bash
# Calibration benchmark: calibrate.stereo on 20 synthetic 1920×1080 pairs, with corner
# detection on 1 and on 2 threads (-j), next to the same steps in Python + OpenCV.
#
#   bash bench/calib/run.sh        (from the repository root; ~2 minutes plus the build)
#
# Knobs: BENCH_REPS=5 (repetitions, medians reported), DRAGFLOW=/path/to/bin.
# Results: bench/results/calib.json (committed; bench/README.md's table is made from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
REPS=${BENCH_REPS:-5}
WORK=$ROOT/bench/work/calib
RESULTS=$ROOT/bench/results
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }

if [[ -n "${DRAGFLOW:-}" ]]; then
  DF=$DRAGFLOW
else
  source scripts/setup.sh
  log "building dragflow (release)"
  cargo build --release --bin dragflow
  DF=$CARGO_TARGET_DIR/release/dragflow
fi

source "$ROOT/bench/python-cv2.sh"

rm -rf "$WORK"
mkdir -p "$WORK"
cat >"$WORK/calib.toml" <<'TOML'
[nodes.boards]
kind = "synth.checkerboard"
views = 20

[nodes.calib]
kind = "calibrate.stereo"
inputs = { left = "boards.left", right = "boards.right" }
board_cols = 9
board_rows = 6
square_mm = 60
TOML

log "rendering 20 pairs"
"$DF" run "$WORK/calib.toml" -q --json >"$WORK/first.json"
"$DF" show "$WORK/calib.toml" boards.left --out "$WORK/left" >/dev/null
"$DF" show "$WORK/calib.toml" boards.right --out "$WORK/right" >/dev/null
"$DF" show "$WORK/calib.toml" boards.rig --out "$WORK/rig" >/dev/null

: >"$WORK/samples.txt"
for rep in $(seq "$REPS"); do
  for j in 1 2; do
    # -j says how many nodes run at once; the node detects on rayon's pool, whose size
    # RAYON_NUM_THREADS sets.
    line=$(RAYON_NUM_THREADS=$j "$DF" run "$WORK/calib.toml" --force calib -j "$j" -v 2>&1 | grep "corner detection")
    total=$(RAYON_NUM_THREADS=$j "$DF" run "$WORK/calib.toml" --force calib -j "$j" --json -q | "$PY" -c \
      "import json,sys; print([n for n in json.load(sys.stdin)['nodes'] if n['id']=='calib'][0]['seconds'])")
    detect=$(sed -E 's/.*corner detection ([0-9.]+) s.*/\1/' <<<"$line")
    echo "dragflow j$j $detect $total" >>"$WORK/samples.txt"
  done
  "$PY" bench/calib/opencv_stereo.py "$WORK/left" "$WORK/right" 9 6 60 >"$WORK/py.json"
  "$PY" -c "import json; d=json.load(open('$WORK/py.json')); print('python', d['detect_s'], d['total_s'])" >>"$WORK/samples.txt"
done
"$DF" show "$WORK/calib.toml" calib --out "$WORK/calib" >/dev/null

# The same with a defocused, noisy sensor (the 0.2 px-equivalent noise of the accuracy
# test): OpenCV's quad linking can take tens of seconds on such images unless the search
# image is smoothed, as calibrate.stereo does. One run each.
log "noisy images"
NOISY="--set boards.blur_px=1.5 --set boards.read_noise_dn=10 --set boards.gain_dn_per_e=0.5"
"$DF" run "$WORK/calib.toml" $NOISY -q --json >/dev/null
"$DF" show "$WORK/calib.toml" boards.left $NOISY --out "$WORK/noisy-left" >/dev/null
"$DF" show "$WORK/calib.toml" boards.right $NOISY --out "$WORK/noisy-right" >/dev/null
line=$("$DF" run "$WORK/calib.toml" $NOISY --force calib -j 2 -v 2>&1 | grep "corner detection")
echo "noisy-dragflow $(sed -E 's/.*corner detection ([0-9.]+) s.*/\1/' <<<"$line")" >"$WORK/noisy.txt"
"$DF" show "$WORK/calib.toml" calib $NOISY --out "$WORK/noisy-calib" >/dev/null
"$PY" bench/calib/opencv_stereo.py "$WORK/noisy-left" "$WORK/noisy-right" 9 6 60 >"$WORK/noisy-py.json"

"$PY" - "$WORK" "$RESULTS" "$CV_VERSION" "$REPS" <<'PYEOF'
import json, statistics, sys, os
work, results, cv_version, reps = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
samples = {}
for line in open(os.path.join(work, "samples.txt")):
    f = line.split()
    key = f[0] if f[0] == "python" else f"{f[0]} {f[1]}"
    vals = f[1:] if f[0] == "python" else f[2:]
    samples.setdefault(key, []).append([float(v) for v in vals])
med = {k: [statistics.median(c) for c in zip(*v)] for k, v in samples.items()}
rig = json.load(open(os.path.join(work, "rig", "rig.json")))
cal = json.load(open(os.path.join(work, "calib", "calibration.json")))
py = json.load(open(os.path.join(work, "py.json")))
fx_true = rig["left"]["fx"]
out = {
    "reps": reps, "opencv_python": cv_version, "cores": os.cpu_count(),
    "dragflow_j1": {"detect_s": med["dragflow j1"][0], "node_s": med["dragflow j1"][1]},
    "dragflow_j2": {"detect_s": med["dragflow j2"][0], "node_s": med["dragflow j2"][1]},
    "python_opencv": {"detect_s": med["python"][0], "total_s": med["python"][1]},
    "accuracy": {
        "dragflow_fx_left_err_pct": abs(cal["K1"][0][0] - fx_true) / fx_true * 100,
        "python_fx_left_err_pct": abs(py["fx_left"] - fx_true) / fx_true * 100,
        "dragflow_rms_stereo_px": cal["rms_stereo_px"], "python_rms_stereo_px": py["rms_stereo_px"],
        "dragflow_views_used": len(cal["views"]), "python_views_used": py["used"],
    },
}
noisy_df = float(open(os.path.join(work, "noisy.txt")).read().split()[1])
noisy_py = json.load(open(os.path.join(work, "noisy-py.json")))
noisy_cal = json.load(open(os.path.join(work, "noisy-calib", "calibration.json")))
out["noisy"] = {
    "dragflow_detect_s": noisy_df, "python_detect_s": noisy_py["detect_s"],
    "dragflow_views_used": len(noisy_cal["views"]), "python_views_used": noisy_py["used"],
    "dragflow_rms_stereo_px": noisy_cal["rms_stereo_px"], "python_rms_stereo_px": noisy_py["rms_stereo_px"],
    "dragflow_fx_left_err_pct": abs(noisy_cal["K1"][0][0] - fx_true) / fx_true * 100,
    "python_fx_left_err_pct": abs(noisy_py["fx_left"] - fx_true) / fx_true * 100,
}
d1, d2, p = out["dragflow_j1"], out["dragflow_j2"], out["python_opencv"]
a = out["accuracy"]
md = f"""| 20 pairs, 1920×1080 | corner detection (40 images) | whole calibration |
|---|---|---|
| dragflow `calibrate.stereo`, 1 thread | {d1['detect_s']:.2f} s | {d1['node_s']:.2f} s |
| dragflow `calibrate.stereo`, 2 threads | {d2['detect_s']:.2f} s (**{d1['detect_s']/d2['detect_s']:.2f}×** from parallel detection) | {d2['node_s']:.2f} s |
| Python + OpenCV {cv_version}, the usual loop | {p['detect_s']:.2f} s | {p['total_s']:.2f} s |
| ratio Python / dragflow (2 threads) | {p['detect_s']/d2['detect_s']:.2f}× | {p['total_s']/d2['node_s']:.2f}× |

Accuracy on the same images: fx (left) off by {a['dragflow_fx_left_err_pct']:.4f} % (dragflow) and
{a['python_fx_left_err_pct']:.4f} % (Python); stereo RMS {a['dragflow_rms_stereo_px']:.4f} px and
{a['python_rms_stereo_px']:.4f} px; views used {a['dragflow_views_used']} and {a['python_views_used']} of 20.
Medians of {reps} runs.

Noisy images (blur 1.5 px, read noise 10 DN, gain 0.5 DN/e⁻; one run): corner detection
{out['noisy']['dragflow_detect_s']:.2f} s (dragflow, 2 threads) vs {out['noisy']['python_detect_s']:.2f} s (Python,
**{out['noisy']['python_detect_s']/out['noisy']['dragflow_detect_s']:.0f}×**); views used {out['noisy']['dragflow_views_used']} and {out['noisy']['python_views_used']};
stereo RMS {out['noisy']['dragflow_rms_stereo_px']:.3f} and {out['noisy']['python_rms_stereo_px']:.3f} px;
fx off by {out['noisy']['dragflow_fx_left_err_pct']:.3f} % and {out['noisy']['python_fx_left_err_pct']:.3f} %.
"""
out["table_md"] = md
print(md)
root = os.path.dirname(os.path.dirname(os.path.abspath(results)))
sys.path.insert(0, os.path.join(root, "bench"))
from meta import write_results  # noqa: E402
print("wrote", write_results(root, "calib", out))
PYEOF
