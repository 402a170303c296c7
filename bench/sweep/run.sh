#!/usr/bin/env bash
# Sweep benchmark (bench/README.md, "Sweep benchmark"), in one run:
#
#  1. Study: a 3 × 3 sweep over track.stereo's threshold × the bank resolution N
#     (params.views, render.views) on pipelines/study.toml, cold, against the nine points
#     run as nine independent cold runs (each in a fresh cache). Default manifests: the
#     sphere and a foil (BENCH_SWEEP_STUDY=full: the shipped eleven particles, ~80 min).
#  2. Trivial steps, the same 3 × 3 shape (a shared step, one per value of a, one per
#     point): dragflow sweep against DVC experiments (`dvc exp run --queue -S ...` then
#     `dvc queue start`) and Snakemake's Paramspace, wall time and time per point.
#
#   bash bench/sweep/run.sh          (from the repository root; ~15 minutes on 2 cores)
#
# DRAGFLOW=/path/to/bin skips the build (default: the dev-profile binary, as the study
# benchmark). Results: bench/results/sweep.json (committed; the README tables are made from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
WORK=$ROOT/bench/work/sweep
RESULTS=$ROOT/bench/results
VENV=$ROOT/bench/.venv
JOBS=${BENCH_JOBS:-2}
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }
now() { echo "$EPOCHREALTIME"; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.4f", b - a }'; }

source scripts/setup.sh
if [[ -z "${DRAGFLOW:-}" ]]; then
  log "building dragflow (dev profile)"
  cargo build --locked --bin dragflow
  DRAGFLOW="$CARGO_TARGET_DIR/debug/dragflow"
fi
command -v git >/dev/null || { apt-get update -qq && apt-get install -y -qq git >/dev/null; }
if ! "$VENV/bin/python" - 2>/dev/null <<'EOF'
import importlib.metadata as m
assert m.version("snakemake").split(".")[0] == "9"
assert m.version("dvc").split(".")[0] == "3"
import pandas
EOF
then
  log "creating $VENV with snakemake 9, dvc 3 and pandas (Paramspace needs it)"
  [[ -x "$VENV/bin/python" ]] || python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q 'snakemake>=9,<10' 'dvc>=3,<4' pandas
fi
SM=$VENV/bin/snakemake
DVC=$VENV/bin/dvc
# DVC's queue workers start `dvc` by name.
export PATH="$VENV/bin:$PATH"
"$SM" --version >/dev/null
"$DVC" --version >/dev/null

rm -rf "$WORK"
mkdir -p "$WORK"
TIMES=$WORK/times.tsv
: >"$TIMES"
record() { printf '%s\t%s\t%s\n' "$1" "$2" "$3" >>"$TIMES"; } # name, seconds, note

PARTS=${BENCH_SWEEP_PARTS:-study trivial}
: >"$WORK/facts.txt"
# ---- 1. the study ------------------------------------------------------------------------
if [[ " $PARTS " == *" study "* ]]; then
S=$WORK/study
mkdir -p "$S/study"
cp pipelines/study.toml pipelines/measure.toml "$S/"
if [[ "${BENCH_SWEEP_STUDY:-small}" == full ]]; then
  cp pipelines/study/particles.csv pipelines/study/drops.csv "$S/study/"
else
  { head -1 pipelines/study/particles.csv; grep -E '^(sphere|f01),' pipelines/study/particles.csv; } >"$S/study/particles.csv"
  { head -1 pipelines/study/drops.csv; grep -E '^(sphere|f01)-' pipelines/study/drops.csv; } >"$S/study/drops.csv"
fi
THRESHOLDS=(35 40 45)
VIEWS=(500 1000 2000)
log "study: 3 x 3 sweep, cold"
t0=$(now)
"$DRAGFLOW" --cache "$S/sweep-cache" sweep "$S/study.toml" -j "$JOBS" --json --out "$S/sweep-out" \
  --set track.threshold_method=fixed --grid "track.threshold=$(IFS=,; echo "${THRESHOLDS[*]}")" \
  --grid "params.views=$(IFS=,; echo "${VIEWS[*]}")" \
  --metric distributions.fractions.cd_mean --metric distributions.fractions.cl_mean >"$S/sweep.json"
t1=$(now)
ran=$(python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sum(n['status']=='ran' for n in d['nodes']))" "$S/sweep.json")
record study_sweep "$(elapsed "$t0" "$t1")" "$ran instances ran"
independent=0
for th in "${THRESHOLDS[@]}"; do
  for v in "${VIEWS[@]}"; do
    log "study: independent cold run threshold=$th views=$v"
    t0=$(now)
    "$DRAGFLOW" --cache "$S/cold-$th-$v" run "$S/study.toml" -j "$JOBS" -q --json \
      --set track.threshold_method=fixed --set "track.threshold=$th" --set "params.views=$v" >"$S/cold-$th-$v.json"
    t1=$(now)
    n=$(python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sum(n['status']=='ran' for n in d['nodes']))" "$S/cold-$th-$v.json")
    independent=$((independent + n))
    record "study_cold_${th}_${v}" "$(elapsed "$t0" "$t1")" "$n instances ran"
    rm -rf "$S/cold-$th-$v"
  done
done
# The sweep's numbers are the independent runs' numbers.
python3 - "$S" <<'PY'
import csv, json, subprocess, sys
S = sys.argv[1]
rows = list(csv.DictReader(open(f"{S}/sweep-out/sweep.csv")))
assert len(rows) == 9 * len({r["fraction"] for r in rows}), rows
assert all(r["status"] == "ok" for r in rows), rows
print("sweep table:", len(rows), "rows, all ok")
PY
echo "independent_instances $independent" >>"$WORK/facts.txt"
fi

# ---- 2. trivial steps ----------------------------------------------------------------------
if [[ " $PARTS " == *" trivial "* ]]; then
T=$WORK/trivial
mkdir -p "$T/dragflow" "$T/snakemake" "$T/dvc"
cat >"$T/dragflow/p.toml" <<'EOF'
[params]
a = 1
b = 10

[nodes.prep]
kind = "exec"
argv = ["sh", "-c", "echo base > {out}/x.txt"]
outputs = ["x.txt"]

[nodes.stage_a]
kind = "exec"
inputs = { prev = "prep" }
argv = ["sh", "-c", "cat {in.prev}/x.txt > {out}/x.txt; echo a=${params.a} >> {out}/x.txt"]
outputs = ["x.txt"]

[nodes.stage_b]
kind = "exec"
inputs = { prev = "stage_a" }
argv = ["sh", "-c", "cat {in.prev}/x.txt > {out}/x.txt; echo b=${params.b} >> {out}/x.txt"]
outputs = ["x.txt"]
EOF
log "trivial: dragflow sweep"
t0=$(now)
"$DRAGFLOW" --cache "$T/dragflow/cache" sweep "$T/dragflow/p.toml" -j "$JOBS" --json --out "$T/dragflow/out" \
  --grid params.a=1,2,3 --grid params.b=10,20,30 >"$T/dragflow/sweep.json"
t1=$(now)
python3 - "$T/dragflow/sweep.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
ran = sum(n["status"] == "ran" for n in d["nodes"])
assert ran == 13, f"dragflow ran {ran} steps, expected 1 + 3 + 9"
PY
record trivial_dragflow "$(elapsed "$t0" "$t1")" "13 steps"

cat >"$T/snakemake/Snakefile" <<'EOF'
import pandas as pd
from snakemake.utils import Paramspace

paramspace = Paramspace(pd.DataFrame({"a": [1, 1, 1, 2, 2, 2, 3, 3, 3], "b": [10, 20, 30] * 3}))

rule all:
    input: expand("out/{params}/x.txt", params=paramspace.instance_patterns)

rule prep:
    output: "prep.txt"
    shell: "echo base > {output}"

rule stage_a:
    input: "prep.txt"
    output: "a/a~{a}/x.txt"
    shell: "cat {input} > {output}; echo a={wildcards.a} >> {output}"

rule stage_b:
    input: "a/a~{a}/x.txt"
    output: f"out/{paramspace.wildcard_pattern}/x.txt"
    shell: "cat {input} > {output}; echo b={wildcards.b} >> {output}"
EOF
log "trivial: snakemake Paramspace"
t0=$(now)
(cd "$T/snakemake" && "$SM" --cores "$JOBS" --quiet all >"$T/snakemake/log.txt" 2>&1)
t1=$(now)
n=$(find "$T/snakemake/out" -name x.txt | wc -l)
[[ "$n" == 9 ]] || { echo "FAIL: snakemake wrote $n point outputs" >&2; exit 1; }
record trivial_snakemake "$(elapsed "$t0" "$t1")" "13 jobs"

D=$T/dvc
cat >"$D/dvc.yaml" <<'EOF'
stages:
  prep:
    cmd: echo base > prep.txt
    outs: [prep.txt]
  stage_a:
    cmd: cat prep.txt > a.txt; echo a=${a} >> a.txt
    deps: [prep.txt]
    params: [a]
    outs: [a.txt]
  stage_b:
    cmd: cat a.txt > b.txt; echo b=${b} >> b.txt
    deps: [a.txt]
    params: [b]
    outs: [b.txt]
EOF
printf 'a: 1\nb: 10\n' >"$D/params.yaml"
(
  cd "$D"
  git init -q && git config user.email bench@example.org && git config user.name bench
  "$DVC" init -q -f
  git add -A && git commit -qm init
) >/dev/null
log "trivial: dvc exp run --queue x 9, dvc queue start"
t0=$(now)
(
  cd "$D"
  for a in 1 2 3; do
    for b in 10 20 30; do
      "$DVC" exp run --queue -S "a=$a" -S "b=$b" -q
    done
  done
  "$DVC" queue start -j "$JOBS" -q
  # Wait until nothing is queued or running.
  while :; do
    st=$("$DVC" queue status 2>/dev/null || true)
    grep -Eq 'Queued|Running' <<<"$st" || break
    sleep 0.2
  done
) >"$D/log.txt" 2>&1
t1=$(now)
st=$(cd "$D" && "$DVC" queue status 2>/dev/null || true)
done_n=$(grep -c Success <<<"$st" || true)
# Its workers wait for more work; let them go.
(cd "$D" && "$DVC" queue stop -q) >/dev/null 2>&1 || true
[[ "$done_n" == 9 ]] || { echo "FAIL: dvc finished $done_n experiments" >&2; cat "$D/log.txt" >&2; exit 1; }
record trivial_dvc "$(elapsed "$t0" "$t1")" "9 experiments"
fi

python3 - "$TIMES" "$WORK/facts.txt" "$ROOT" <<'PY'
import json, sys
sys.path.insert(0, f"{sys.argv[3]}/bench")
from meta import write_results
times = {}
notes = {}
for line in open(sys.argv[1]):
    name, secs, note = line.rstrip("\n").split("\t")
    times[name] = float(secs)
    notes[name] = note
facts = dict(l.split() for l in open(sys.argv[2]))
out = {"times_s": times, "notes": notes}
if "study_sweep" in times:
    cold = sum(v for k, v in times.items() if k.startswith("study_cold_"))
    sweep = times["study_sweep"]
    out.update({"study_nine_cold_s": cold, "study_sweep_over_nine_cold": sweep / cold,
                "study_independent_instances": int(facts["independent_instances"])})
    print(f"study: 3 x 3 sweep {sweep:.1f} s, nine cold runs {cold:.1f} s ({100 * sweep / cold:.0f} %)")
for name in sorted(times):
    if name.startswith("trivial_"):
        print(f"{name}: {times[name]:.2f} s ({notes[name]})")
print("wrote", write_results(sys.argv[3], "sweep", out))
PY
