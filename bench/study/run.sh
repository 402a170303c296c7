#!/usr/bin/env bash
# Study benchmark: the cold run of pipelines/study.toml (its shipped manifests) in a fresh
# cache, then the reruns users make: after a tracking threshold changes (every drop from
# tracking on reruns) and after the view-bank resolution N changes (banks, matching and
# what follows), and a no-op rerun. Wall times and the share of instances rerun, from
# `dragflow run --json`.
#
#   bash bench/study/run.sh          (from the repository root; ~15 minutes on 2 cores)
#
# DRAGFLOW=/path/to/bin skips the build (default: the dev-profile binary the study script
# uses). Results: bench/results/study.json (committed; scripts/figures.py makes the
# README's table from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
WORK=$ROOT/bench/work/study
RESULTS=$ROOT/bench/results
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }

source scripts/setup.sh
if [[ -z "${DRAGFLOW:-}" ]]; then
  log "building dragflow (dev profile, as scripts/run-study.sh)"
  cargo build --locked --bin dragflow
  DRAGFLOW="$CARGO_TARGET_DIR/debug/dragflow"
fi
rm -rf "$WORK"
mkdir -p "$WORK/study"
cp pipelines/study.toml pipelines/measure.toml "$WORK/"
cp pipelines/study/particles.csv pipelines/study/drops.csv "$WORK/study/"

step() { # name, then dragflow run arguments
  local name=$1
  shift
  local t0=$EPOCHREALTIME
  "$DRAGFLOW" run "$WORK/study.toml" --json -q "$@" > "$WORK/$name.json"
  local t1=$EPOCHREALTIME
  python3 - "$WORK/$name.json" "$name" "$t0" "$t1" <<'PY' >> "$WORK/steps.jsonl"
import json, sys
d = json.load(open(sys.argv[1]))
ran = sum(n["status"] == "ran" for n in d["nodes"])
print(json.dumps({"step": sys.argv[2], "seconds": float(sys.argv[4]) - float(sys.argv[3]),
                  "ran": ran, "instances": len(d["nodes"])}))
PY
  log "$name: $(tail -1 "$WORK/steps.jsonl")"
}

LOAD0=$(cut -d" " -f1 /proc/loadavg)
: > "$WORK/steps.jsonl"
step cold
step noop
step threshold --set track.threshold=45
step views --set track.threshold=45 --set params.views=1000

python3 - "$WORK/steps.jsonl" "$ROOT" "$LOAD0" <<'PY'
import json, sys
sys.path.insert(0, f"{sys.argv[2]}/bench")
from meta import write_results
steps = [json.loads(l) for l in open(sys.argv[1])]
path = write_results(sys.argv[2], "study", {"steps": steps}, float(sys.argv[3]))
for s in steps:
    print(f"{s['step']:>10}: {s['seconds']:8.1f} s, {s['ran']} of {s['instances']} instances ran")
print(f"wrote {path}")
PY
