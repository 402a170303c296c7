#!/usr/bin/env bash
# Slurm benchmark (bench/README.md, "Slurm benchmark"), in one run, on a single-host Slurm
# that scripts/slurm-local.sh starts (root): a 500-instance fan-out of trivial nodes
# (one `echo` each) plus the step that gathers them, run
#
#  1. by dragflow with the local executor (-j 2), cold;
#  2. by dragflow with --executor slurm, cold: sbatch calls, tasks, wall time; then again
#     with everything cached (sbatch calls must be 0);
#  3. by Snakemake 9 with its Slurm executor plugin (2.x) on the same fan-out, with job
#     arrays and squeue for job states (its default, sacct, needs Slurm's accounting
#     database, which this single-host Slurm does not run).
#
#   sudo bash bench/slurm/run.sh            (from the repository root; a few minutes)
#
# N=500 sets the fan-out width; DRAGFLOW_SLURM_CPUS=16 the node's job slots. DRAGFLOW=/path/to/bin skips the build. Results:
# bench/results/slurm.json (committed; bench/README.md's table is made from it).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
N=${N:-500}
WORK=$ROOT/bench/work/slurm
RESULTS=$ROOT/bench/results
VENV=$ROOT/bench/.venv-slurm
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }
now() { echo "$EPOCHREALTIME"; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", b - a }'; }

source scripts/setup.sh
if [[ -z "${DRAGFLOW:-}" ]]; then
  log "building dragflow (dev profile)"
  cargo build --locked --bin dragflow
  DRAGFLOW="$CARGO_TARGET_DIR/debug/dragflow"
fi
# A node with 16 job slots on this 2-core machine: slurmctld starts jobs at most once a
# second, so with 2 slots 500 trivial tasks would take 250 s whatever submits them.
log "starting a single-host Slurm with ${DRAGFLOW_SLURM_CPUS:=16} slots"
export DRAGFLOW_SLURM_CPUS
source scripts/slurm-local.sh
# Slurm state of this run only: the array job ids that appear.
jobs_now() { squeue -h --states=all -o %F | sort -u; }

rm -rf "$WORK"
mkdir -p "$WORK/dragflow" "$WORK/snakemake"
{
  echo "key"
  for i in $(seq 0 $((N - 1))); do echo "i$i"; done
} >"$WORK/dragflow/items.csv"
cat >"$WORK/dragflow/fan.toml" <<TOML
[items.item]
csv = "items.csv"

[nodes.per]
kind = "exec"
foreach = "item"
argv = ["sh", "-c", "echo \${item.key} > {out}/x.txt"]
outputs = ["x.txt"]

[nodes.all]
kind = "exec"
inputs = { xs = "per" }
argv = ["sh", "-c", "cat {in.xs}/*/x.txt | wc -l > {out}/n.txt"]
outputs = ["n.txt"]

[executor]
poll_seconds = 0.5

[executor.resources]
cpus = 1
mem = "100M"
TOML
TIMES=$WORK/times.tsv
: >"$TIMES"
record() { printf '%s\t%s\t%s\n' "$1" "$2" "$3" >>"$TIMES"; } # name, seconds, note

cd "$WORK/dragflow"
log "dragflow, local executor, cold ($N + 1 instances)"
t0=$(now)
"$DRAGFLOW" --cache cache-local run fan.toml -j 2 -q
t1=$(now)
record local "$(elapsed "$t0" "$t1")" "-j 2"

log "dragflow --executor slurm, cold"
before=$(jobs_now)
t0=$(now)
"$DRAGFLOW" --cache cache-slurm run fan.toml --executor slurm 2>slurm-cold.err
t1=$(now)
cold_line=$(grep '^slurm:' slurm-cold.err)
arrays=$(comm -13 <(echo "$before") <(jobs_now) | grep -c . || true)
record slurm-cold "$(elapsed "$t0" "$t1")" "$cold_line; Slurm saw $arrays job arrays"
"$DRAGFLOW" --cache cache-slurm show fan.toml all.out --out out-slurm -q
[[ "$(tr -d ' ' <out-slurm/n.txt)" == "$N" ]] || { echo "gather saw $(cat out-slurm/n.txt) of $N" >&2; exit 1; }

log "dragflow --executor slurm, everything cached"
before=$(jobs_now)
t0=$(now)
"$DRAGFLOW" --cache cache-slurm run fan.toml --executor slurm 2>slurm-warm.err
t1=$(now)
warm_line=$(grep '^slurm:' slurm-warm.err)
arrays=$(comm -13 <(echo "$before") <(jobs_now) | grep -c . || true)
record slurm-cached "$(elapsed "$t0" "$t1")" "$warm_line; Slurm saw $arrays job arrays"

# Snakemake with its Slurm executor plugin, against dragflow on the same smaller fan-out:
# every Snakemake task starts a Python interpreter with Snakemake in it (~17 s each with
# 16 at once on these 2 cores), so SM_N (default 100) items, not N.
SM_N=${SM_N:-100}
sm_note="not run"
if [[ ! -x "$VENV/bin/snakemake" ]]; then
  log "creating $VENV with snakemake 9 and snakemake-executor-plugin-slurm"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q 'snakemake>=9,<10' 'snakemake-executor-plugin-slurm>=2,<3' \
    || sm_note="the plugin did not install"
fi
if [[ -x "$VENV/bin/snakemake" ]]; then
  mkdir -p "$WORK/small"
  cd "$WORK/small"
  head -n $((SM_N + 1)) "$WORK/dragflow/items.csv" >items.csv
  cp "$WORK/dragflow/fan.toml" fan.toml
  log "dragflow --executor slurm, cold, $SM_N items"
  before=$(jobs_now)
  t0=$(now)
  "$DRAGFLOW" --cache cache run fan.toml --executor slurm 2>slurm.err
  t1=$(now)
  arrays=$(comm -13 <(echo "$before") <(jobs_now) | grep -c . || true)
  record "slurm-cold-$SM_N" "$(elapsed "$t0" "$t1")" "$(grep '^slurm:' slurm.err); Slurm saw $arrays job arrays"

  cd "$WORK/snakemake"
  cat >Snakefile <<SMK
N = $SM_N
rule all:
    input: "n.txt"
rule per:
    output: "x/{i}.txt"
    shell: "echo i{wildcards.i} > {output}"
rule gather:
    input: expand("x/{i}.txt", i=range(N))
    output: "n.txt"
    localrule: True
    shell: "cat {input} | wc -l > {output}"
SMK
  # One job per task (the plugin's job arrays, --slurm-array-jobs, wrote a batch script
  # that the shell could not run in plugin 2.8), squeue for job states (its default, sacct,
  # needs Slurm's accounting database, which this single-host Slurm does not run).
  log "snakemake --executor slurm, cold, $SM_N items"
  before=$(jobs_now)
  t0=$(now)
  if timeout 1200 "$VENV/bin/snakemake" --executor slurm -j "$SM_N" \
      --slurm-status-command squeue \
      --default-resources mem_mb=100 runtime=10 --latency-wait 5 --quiet all >sm.log 2>&1; then
    t1=$(now)
    subs=$(comm -13 <(echo "$before") <(jobs_now) | grep -c . || true)
    [[ "$(tr -d ' ' <n.txt)" == "$SM_N" ]] || { echo "snakemake's gather saw $(cat n.txt) of $SM_N" >&2; exit 1; }
    record "snakemake-slurm-$SM_N" "$(elapsed "$t0" "$t1")" "$subs Slurm jobs (sbatch calls), squeue status"
  else
    t1=$(now)
    record "snakemake-slurm-$SM_N" "nan" "failed after $(elapsed "$t0" "$t1") s: $(grep -m1 -iE 'error' sm.log | cut -c1-200)"
  fi
else
  record "snakemake-slurm-$SM_N" "nan" "$sm_note"
fi

python3 - "$TIMES" "$ROOT" "$N" "$SM_N" <<'PY'
import json, sys
times, root, n, sm_n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
sys.path.insert(0, f"{root}/bench")
from meta import write_results
rows = [l.rstrip("\n").split("\t") for l in open(times) if l.strip()]
t = {r[0]: (float(r[1]), r[2]) for r in rows}
md = "| run | seconds | note |\n|---|---|---|\n"
for k, (s, note) in t.items():
    md += f"| {k} | {s:.2f} | {note} |\n"
if "local" in t and "slurm-cold" in t:
    md += f"\nslurm cold / local cold ({n} items) = {t['slurm-cold'][0] / t['local'][0]:.1f}x\n"
a, b = t.get(f"snakemake-slurm-{sm_n}"), t.get(f"slurm-cold-{sm_n}")
if a and b and a[0] == a[0]:
    md += f"snakemake slurm / dragflow slurm ({sm_n} items) = {a[0] / b[0]:.1f}x\n"
print(md)
out = {"n": n, "sm_n": sm_n, "runs": {k: {"seconds": v[0], "note": v[1]} for k, v in t.items()}, "table_md": md}
print("wrote", write_results(root, "slurm", out))
PY
