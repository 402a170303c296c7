#!/usr/bin/env bash
# The README's sweep ("Sweeping parameters"), run as the README prints it: the study's
# 3 × 3 sweep of track.stereo's threshold × the bank size N, cold (a fresh cache), with its
# wall time and its sensitivity summary recorded in bench/results/sweep_readme.json, from
# which scripts/figures.py makes the README's table of how far c_D and c_L move.
#
#   bash bench/sweep/readme.sh      (from the repository root; ~6 minutes on 2 cores)
#
# DRAGFLOW=/path/to/bin skips the build (default: the dev-profile binary, the README's).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
WORK=$ROOT/bench/work/sweep-readme
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }

source scripts/setup.sh
if [[ -z "${DRAGFLOW:-}" ]]; then
  log "building dragflow (dev profile)"
  cargo build --locked --bin dragflow
  DRAGFLOW="$CARGO_TARGET_DIR/debug/dragflow"
fi

rm -rf "$WORK"
mkdir -p "$WORK"
cp -r pipelines/study pipelines/study.toml pipelines/measure.toml "$WORK/"
LOAD=$(cut -d' ' -f1 /proc/loadavg)
log "the README's sweep, cold"
START=$EPOCHREALTIME
# The command of README.md, "Sweeping parameters" (tests/sweep.rs checks that the README
# prints this one).
(cd "$WORK" && DRAGFLOW_CACHE="$WORK/cache" "$DRAGFLOW" sweep study.toml --set track.threshold_method=fixed --grid track.threshold=30,40,50 --grid views.views=500,2000,10000 \
    --metric distributions.fractions.cd_mean --metric distributions.fractions.cl_mean \
    >"$WORK/stdout.txt" 2>"$WORK/stderr.txt")
END=$EPOCHREALTIME

python3 - "$ROOT" "$WORK" "$START" "$END" "$LOAD" <<'EOF'
import csv, sys
sys.path.insert(0, sys.argv[1] + "/bench")
from meta import write_results
root, work, start, end, load = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])

def num(v):
    return float(v) if v not in ("", None) else None

with open(f"{work}/study.toml.sweep/sensitivity.csv", encoding="utf-8") as f:
    rows = [
        {k: (num(v) if k in ("reference", "low", "high", "change", "change_pct", "rtol") else v) for k, v in r.items()}
        for r in csv.DictReader(f)
    ]
with open(f"{work}/study.toml.sweep/sweep.csv", encoding="utf-8") as f:
    points = list(csv.DictReader(f))
summary = open(f"{work}/stdout.txt", encoding="utf-8").read()
reference = [l for l in summary.splitlines() if l.startswith("sensitivity (reference point ")]
write_results(root, "sweep_readme", {
    "command": "dragflow sweep pipelines/study.toml --set track.threshold_method=fixed --grid track.threshold=30,40,50 --grid views.views=500,2000,10000 --metric distributions.fractions.cd_mean --metric distributions.fractions.cl_mean",
    "seconds": round(end - start, 1),
    "points": len({p["point"] for p in points}),
    "failed_points": len({p["point"] for p in points if p["status"] != "ok"}),
    "reference": reference[0] if reference else "",
    "sensitivity": rows,
}, load)
EOF
log "wrote bench/results/sweep_readme.json"
