#!/usr/bin/env bash
# Aggregation benchmark: the statistics of coeffs.distributions (quartile outliers per
# fraction, count/mean/std/min/Q1/median/Q3/max of c_D, c_L, v_y, Re per fraction and per
# particle, c_D and c_L histograms) on 1 M seeded coefficient rows, by dragflow's Polars
# expressions (nodes/examples/aggregate.rs, the functions the kind runs) and by pandas
# (virtualenv) on the same Parquet file, side by side; the statistics are checked to agree.
#
#   bash bench/aggregate/run.sh       (from the repository root; a minute plus the build
#                                      and, once, pip's pandas download)
#
# Knobs: BENCH_ROWS=1000000, BENCH_REPS=5 (medians reported), PROFILE=dev|release (dev,
# the profile of the tests and the study script, optimises dependencies at level 3).
# Results: bench/results/aggregate.json (committed; the README tables are made from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ROWS=${BENCH_ROWS:-1000000}
REPS=${BENCH_REPS:-5}
PROFILE=${PROFILE:-dev}
WORK=$ROOT/bench/work/aggregate
RESULTS=$ROOT/bench/results
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }

source scripts/setup.sh
log "building the aggregation example ($PROFILE profile)"
if [[ "$PROFILE" == release ]]; then
  cargo build --locked --release --workspace --examples
  EXAMPLE=$CARGO_TARGET_DIR/release/examples/aggregate
else
  cargo build --locked --workspace --examples
  EXAMPLE=$CARGO_TARGET_DIR/debug/examples/aggregate
fi

VENV=$ROOT/bench/.venv-pandas
if ! "$VENV/bin/python" -c "import pandas, pyarrow" 2>/dev/null; then
  log "installing pandas and pyarrow into bench/.venv-pandas"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q pandas pyarrow
fi
PY=$VENV/bin/python

rm -rf "$WORK"
mkdir -p "$WORK"
: > "$WORK/times.jsonl"
for rep in $(seq "$REPS"); do
  for tool in dragflow pandas; do
    if [[ $tool == dragflow ]]; then
      line=$("$EXAMPLE" "$ROWS" "$WORK")
    else
      line=$("$PY" bench/aggregate/pandas_aggregate.py "$WORK")
    fi
    read -r n s <<<"$line"
    echo "{\"tool\": \"$tool\", \"rep\": $rep, \"rows\": $n, \"seconds\": $s}" >> "$WORK/times.jsonl"
    log "$tool rep $rep: $s s"
  done
done
"$PY" bench/aggregate/compare.py "$WORK" "$WORK/times.jsonl"
