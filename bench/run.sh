#!/usr/bin/env bash
# Benchmark suite: dragflow vs Snakemake 9, DVC 3, a plain shell script and b3sum.
#
#   bash bench/run.sh            (from the repository root; ~8 minutes on 2 cores, plus the build)
#
# Workloads (see bench/README.md): S start-up (`--version` of each tool), A chain (200
# dependent steps), B fan-in (200 independent steps + 1 gathering step), C hashing (1 GiB
# through blake3), D planning 10,000 items.
# Results: bench/results/engine.json (committed; bench/README.md's tables are made from it)
# and bench/results/engine.md (the same tables, not committed).
#
# Environment knobs (defaults are what the README reports):
#   BENCH_N=200              steps per chain / fan-in
#   BENCH_REPS=5             repetitions of the fast measurements (no-op, dry run)
#   BENCH_DVC_REPS=3         ... for DVC (each DVC call takes seconds)
#   BENCH_COLD_REPS=7        cold runs of dragflow, Snakemake and the shell script
#   BENCH_DVC_COLD_REPS=1    cold runs of DVC (a minute or more each)
#   BENCH_CHANGE_REPS=3      parameter-change reruns (each with a different new value)
#   BENCH_HASH_FILES=16 BENCH_HASH_MIB=64   workload C: 16 x 64 MiB = 1 GiB
#   BENCH_PLAN_ROWS=10000    workload D
#   BENCH_STARTUP_REPS=20    workload S: `dragflow --version` runs (peers: BENCH_REPS, BENCH_DVC_REPS)
#   BENCH_ONLY="S A B C D"   run a subset of the workloads
#   DRAGFLOW=/path/to/bin    use this binary instead of building one
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
BENCH=$ROOT/bench
WORK=$BENCH/work
RESULTS=$BENCH/results
VENV=$BENCH/.venv

N=${BENCH_N:-200}
REPS=${BENCH_REPS:-5}
DVC_REPS=${BENCH_DVC_REPS:-3}
COLD_REPS=${BENCH_COLD_REPS:-7}
DVC_COLD_REPS=${BENCH_DVC_COLD_REPS:-1}
CHANGE_REPS=${BENCH_CHANGE_REPS:-3}
HASH_FILES=${BENCH_HASH_FILES:-16}
HASH_MIB=${BENCH_HASH_MIB:-64}
PLAN_ROWS=${BENCH_PLAN_ROWS:-10000}
STARTUP_REPS=${BENCH_STARTUP_REPS:-20}
ONLY=${BENCH_ONLY:-S A B C D}
CHANGED=195 # the step that the parameter change edits (see gen.py)
if ((N <= CHANGED + 1)); then CHANGED=$((N - 5)); fi
export DVC_NO_ANALYTICS=1 # no network calls from DVC
export LC_ALL=C

log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }
die() { printf '\033[31mFAIL: %s\033[0m\n' "$*" >&2; exit 1; }
want() { [[ " $ONLY " == *" $1 "* ]]; }

# ------------------------------------------------------------------ tools
GIT_HEAD=$(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo unknown)
GIT_DIRTY=$(git -C "$ROOT" status --porcelain 2>/dev/null | grep -vc ' bench/' || true)
if [[ -n "${DRAGFLOW:-}" ]]; then
  DF=$DRAGFLOW
  DF_BUILD="given binary $DF (DRAGFLOW=...; repository HEAD $GIT_HEAD)"
else
  DF_BUILD="built from the working tree: HEAD $GIT_HEAD, $GIT_DIRTY changed/untracked paths outside bench/"
  log "building dragflow (release)"
  cargo build --release --bin dragflow
  TD=${CARGO_TARGET_DIR:-target}
  [[ "$TD" = /* ]] || TD=$ROOT/$TD
  DF=$TD/release/dragflow
fi
[[ -x "$DF" ]] || die "no dragflow binary at $DF"

apt_install() {
  log "installing $* (apt)"
  if [[ $(id -u) -eq 0 ]]; then SUDO=(); else SUDO=(sudo); fi
  "${SUDO[@]}" apt-get update -qq
  "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}
command -v b3sum >/dev/null || apt_install b3sum
command -v git >/dev/null || apt_install git

if ! "$VENV/bin/python" - 2>/dev/null <<'EOF'
import importlib.metadata as m
assert m.version("snakemake").split(".")[0] == "9"
assert m.version("dvc").split(".")[0] == "3"
EOF
then
  log "creating $VENV with snakemake 9 and dvc 3"
  [[ -x "$VENV/bin/python" ]] || python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q 'snakemake>=9,<10' 'dvc>=3,<4'
fi
SM=$VENV/bin/snakemake
DVC=$VENV/bin/dvc
PY=$VENV/bin/python
# Warm up the interpreters (first start after install compiles/caches things).
"$SM" --version >/dev/null
"$DVC" --version >/dev/null

rm -rf "$WORK"
mkdir -p "$WORK" "$RESULTS"
TIMES=$WORK/times.tsv
: >"$TIMES"
EXTRA=$WORK/extra.tsv # key \t value: facts that are not timings
: >"$EXTRA"
extra() { printf '%s\t%s\n' "$1" "$2" >>"$EXTRA"; }

# BENCH_WAIT_IDLE=SECONDS: first wait (at most that long) for the 1-minute load to drop below 0.5.
if [[ -n "${BENCH_WAIT_IDLE:-}" ]]; then
  waited=0
  while awk '{ exit !($1 > 0.5) }' /proc/loadavg && ((waited < BENCH_WAIT_IDLE)); do
    ((waited % 60 == 0)) && log "waiting for an idle machine (load $(cut -d' ' -f1 /proc/loadavg))"
    sleep 10
    waited=$((waited + 10))
  done
fi
if awk '{ exit !($1 > 0.5) }' /proc/loadavg; then
  log "warning: load average is $(cut -d' ' -f1-3 /proc/loadavg): timings will be noisy"
fi
extra load_start "$(cut -d' ' -f1-3 /proc/loadavg)"

# ------------------------------------------------------------------ timing
# t WORKLOAD TOOL MEASURE REP DIR LOG -- CMD...: runs CMD in DIR, stdout to LOG.out and
# stderr to LOG.err, and records the wall time (bash's $EPOCHREALTIME: no fork for the clock).
t() {
  local w=$1 tool=$2 m=$3 rep=$4 dir=$5 lg=$6
  shift 7
  local t0 t1 rc=0
  pushd "$dir" >/dev/null
  t0=$EPOCHREALTIME
  "$@" >"$lg.out" 2>"$lg.err" || rc=$?
  t1=$EPOCHREALTIME
  popd >/dev/null
  if ((rc != 0)); then
    tail -n 40 "$lg.out" "$lg.err" >&2
    die "$tool $m (rep $rep) exited with $rc: $*"
  fi
  local s
  s=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.6f", b - a }')
  printf '%s\t%s\t%s\t%s\t%s\n' "$w" "$tool" "$m" "$rep" "$s" >>"$TIMES"
  printf '    %-8s %-10s %-16s #%s %9.3f s\n' "$w" "$tool" "$m" "$rep" "$s" >&2
}

# dragflow --json checks
df_count() { # JSON STATUS -> number of nodes with that status
  "$PY" -c 'import json,sys; print(sum(n["status"] == sys.argv[2] for n in json.load(open(sys.argv[1]))["nodes"]))' "$1" "$2"
}
df_ran_ids() { # JSON -> ids of the nodes that ran, space separated
  "$PY" -c 'import json,sys; print(" ".join(n["id"] for n in json.load(open(sys.argv[1]))["nodes"] if n["status"] == "ran"))' "$1"
}
assert_eq() { [[ "$1" == "$2" ]] || die "$3: expected '$2', got '$1'"; }
# snapshot DIR: path, mtime and size of every output file of a peer tool (chain/, fan/, fan_all.txt)
snapshot() { (cd "$1" && find chain fan fan_all.txt -name '*.txt' -printf '%p %T@ %s\n' 2>/dev/null || true) | sort; }
# jobs_run LOG: jobs Snakemake started (its `rule NAME:` / `localrule NAME:` lines)
sm_jobs() { cat "$1.out" "$1.err" | grep -cE '^(local)?rule (step_[0-9]+|fan_[0-9]+|gather):$' || true; }
# dvc_stages LOG: stages DVC ran
dvc_stages() { cat "$1.out" "$1.err" | grep -c '^Running stage' || true; }
changed_files() { diff <(echo "$1") <(echo "$2") | grep -c '^>' || true; }

# Expected final outputs (variant K changes step/item CHANGED).
expect_chain() { seq 0 $((N - 1)) | awk -v c=$CHANGED -v k="$1" '{ print ($1 == c && k > 0) ? $1 "-v" k : $1 }'; }
expect_fanin() { seq 0 $((N - 1)) | awk -v c=$CHANGED -v k="$1" '{ print $1, ($1 == c && k > 0) ? "v" k : "w" }'; }

# ------------------------------------------------------------------ workload S
# What every invocation pays before it does anything: process start, the dynamic loader
# resolving the shared libraries, argument parsing.
bench_startup() {
  local W=$WORK/startup L=$WORK/logs/startup
  mkdir -p "$W" "$L"
  extra dragflow_shared_libraries "$(ldd "$DF" | wc -l)"
  extra dragflow_needed "$(readelf -d -W "$DF" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p' | xargs)"
  log "startup: --version"
  "$DF" --version >/dev/null # page cache
  for r in $(seq "$STARTUP_REPS"); do
    t startup dragflow version "$r" "$W" "$L/df-$r" -- "$DF" --version
  done
  for r in $(seq "$REPS"); do
    t startup snakemake version "$r" "$W" "$L/sm-$r" -- "$SM" --version
  done
  for r in $(seq "$DVC_REPS"); do
    t startup dvc version "$r" "$W" "$L/dvc-$r" -- "$DVC" --version
  done
}

# ------------------------------------------------------------------ workloads A and B
# bench_flow WORKLOAD(chain|fanin) JOBS
bench_flow() {
  local wl=$1 jobs=$2 W=$WORK/$1 L=$WORK/logs/$1
  local pipe final_node final_file outdir expect nodes nchanged
  mkdir -p "$L"
  if [[ $wl == chain ]]; then
    pipe=chain.toml final_node=step_$((N - 1)).out final_file=x.txt outdir=chain
    expect=expect_chain nodes=$N nchanged=$((N - CHANGED))
  else
    pipe=fanin.toml final_node=gather.out final_file=all.txt outdir=fan
    expect=expect_fanin nodes=$((N + 1)) nchanged=2
  fi
  local peer_final
  if [[ $wl == chain ]]; then peer_final=chain/step_$((N - 1)).txt; else peer_final=fan_all.txt; fi
  gen() { "$PY" "$BENCH/gen.py" "$wl" "$W" --n "$N" --changed "$CHANGED" "$@"; }
  gen
  extra "${wl}_jobs" "$jobs"

  # ---------------- plain shell (the floor) and dragflow's cold runs, taken in turns: the
  # goal is their ratio, and this machine's speed drifts within a minute.
  log "$wl: shell and dragflow (-j $jobs), cold runs in turns"
  local C=$W/dragflow/cache
  gen --only dragflow
  for r in $(seq "$COLD_REPS"); do
    rm -rf "$W/shell/$outdir" "$W/shell/fan_all.txt"
    t "$wl" shell cold "$r" "$W/shell" "$L/shell-cold-$r" -- sh run.sh
    rm -rf "$C"
    t "$wl" dragflow cold "$r" "$W/dragflow" "$L/df-cold-$r" -- "$DF" run "$pipe" --cache "$C" -j "$jobs" --json
    assert_eq "$(df_count "$L/df-cold-$r.out" ran)" "$nodes" "dragflow $wl cold run: nodes that ran"
  done
  diff <($expect 0) "$W/shell/$peer_final" >/dev/null || die "$wl: shell output differs from the expected one"
  if [[ $wl == fanin ]]; then
    for r in $(seq "$COLD_REPS"); do
      rm -rf "$W/shell/$outdir" "$W/shell/fan_all.txt"
      t "$wl" shell_p2 cold "$r" "$W/shell" "$L/shell_p2-cold-$r" -- sh run_p2.sh
    done
    diff <($expect 0) "$W/shell/$peer_final" >/dev/null || die "$wl: shell (xargs -P 2) output differs"
  fi

  # ---------------- dragflow (its cold runs are above)
  log "$wl: dragflow (-j $jobs)"
  rm -rf "$W/dragflow/show"
  "$DF" show "$W/dragflow/$pipe" "$final_node" --cache "$C" --out "$W/dragflow/show" -q
  diff <($expect 0) "$W/dragflow/show/$final_file" >/dev/null || die "dragflow $wl: wrong final output"
  for r in $(seq "$REPS"); do
    t "$wl" dragflow noop "$r" "$W/dragflow" "$L/df-noop-$r" -- "$DF" run "$pipe" --cache "$C" -j "$jobs" --json
    assert_eq "$(df_count "$L/df-noop-$r.out" ran)" 0 "dragflow $wl no-op rerun: nodes that ran"
    assert_eq "$(df_count "$L/df-noop-$r.out" cached)" "$nodes" "dragflow $wl no-op rerun: nodes cached"
  done
  for r in $(seq "$REPS"); do
    t "$wl" dragflow dry "$r" "$W/dragflow" "$L/df-dry-$r" -- "$DF" plan "$pipe" --cache "$C"
    grep -q "^0 of $nodes instances would run" "$L/df-dry-$r.out" || die "dragflow $wl plan: $(tail -1 "$L/df-dry-$r.out")"
  done
  if [[ $wl == chain ]]; then
    # The same change through --set (not timed): exactly the last steps would run.
    local c=$CHANGED
    "$DF" plan "$W/dragflow/$pipe" --cache "$C" --json \
      --set "step_$c.argv=[\"sh\", \"-c\", \"cat {in.prev}/x.txt > {out}/x.txt; echo $c-set >> {out}/x.txt\"]" \
      >"$L/df-plan-set.json"
    assert_eq "$(df_count "$L/df-plan-set.json" would-run)" "$nchanged" "dragflow plan --set step_$c.argv: instances that would run"
  fi
  for k in $(seq "$CHANGE_REPS"); do
    gen --only dragflow --variant "$k"
    t "$wl" dragflow change "$k" "$W/dragflow" "$L/df-change-$k" -- "$DF" run "$pipe" --cache "$C" -j "$jobs" --json
    local ids
    ids=$(df_ran_ids "$L/df-change-$k.out")
    if [[ $wl == chain ]]; then
      assert_eq "$ids" "$(seq -f 'step_%g' "$CHANGED" $((N - 1)) | xargs)" "dragflow $wl change $k: nodes that ran"
    else
      assert_eq "$ids" "step[i=$CHANGED] gather" "dragflow $wl change $k: nodes that ran"
    fi
    rm -rf "$W/dragflow/show"
    "$DF" show "$W/dragflow/$pipe" "$final_node" --cache "$C" --out "$W/dragflow/show" -q
    diff <($expect "$k") "$W/dragflow/show/$final_file" >/dev/null || die "dragflow $wl change $k: wrong final output"
  done

  # ---------------- Snakemake
  log "$wl: snakemake (--cores $jobs)"
  local S=$W/snakemake before after
  for r in $(seq "$COLD_REPS"); do
    rm -rf "$S/.snakemake" "${S:?}/${outdir:?}" "$S/fan_all.txt"
    gen --only snakemake
    t "$wl" snakemake cold "$r" "$S" "$L/sm-cold-$r" -- "$SM" --cores "$jobs"
    assert_eq "$(sm_jobs "$L/sm-cold-$r")" "$nodes" "snakemake $wl cold: jobs run"
    diff <($expect 0) "$S/$peer_final" >/dev/null || die "snakemake $wl: wrong final output"
  done
  for r in $(seq "$REPS"); do
    before=$(snapshot "$S")
    t "$wl" snakemake noop "$r" "$S" "$L/sm-noop-$r" -- "$SM" --cores "$jobs"
    after=$(snapshot "$S")
    grep -q "Nothing to be done" "$L/sm-noop-$r.err" "$L/sm-noop-$r.out" || die "snakemake $wl no-op: did something (see $L/sm-noop-$r.err)"
    assert_eq "$(changed_files "$before" "$after")" 0 "snakemake $wl no-op: files rewritten"
  done
  for r in $(seq "$REPS"); do
    t "$wl" snakemake dry "$r" "$S" "$L/sm-dry-$r" -- "$SM" -n --cores "$jobs"
    grep -q "Nothing to be done" "$L/sm-dry-$r.err" "$L/sm-dry-$r.out" || die "snakemake $wl -n: not up to date"
  done
  for k in $(seq "$CHANGE_REPS"); do
    gen --only snakemake --variant "$k"
    before=$(snapshot "$S")
    t "$wl" snakemake change "$k" "$S" "$L/sm-change-$k" -- "$SM" --cores "$jobs"
    after=$(snapshot "$S")
    assert_eq "$(sm_jobs "$L/sm-change-$k")" "$nchanged" "snakemake $wl change $k: jobs run"
    assert_eq "$(changed_files "$before" "$after")" "$nchanged" "snakemake $wl change $k: files rewritten"
    diff <($expect "$k") "$S/$peer_final" >/dev/null || die "snakemake $wl change $k: wrong final output"
  done

  # ---------------- DVC
  log "$wl: dvc (dvc repro runs stages one at a time)"
  local V=$W/dvc
  dvc_fresh() {
    rm -rf "$V"
    gen --only dvc
    (
      cd "$V"
      git init -q
      "$DVC" init -q
      # DVC keeps its hash database in a site cache dir (/var/tmp/dvc/...): keep it inside
      # the repository so that a cold run starts from nothing.
      "$DVC" config --local core.site_cache_dir "$V/.dvc-site-cache"
      mkdir -p "$outdir"
    )
  }
  for r in $(seq "$DVC_COLD_REPS"); do
    dvc_fresh
    t "$wl" dvc cold "$r" "$V" "$L/dvc-cold-$r" -- "$DVC" repro
    assert_eq "$(dvc_stages "$L/dvc-cold-$r")" "$nodes" "dvc $wl cold: stages run"
    diff <($expect 0) "$V/$peer_final" >/dev/null || die "dvc $wl: wrong final output"
  done
  for r in $(seq "$DVC_REPS"); do
    before=$(snapshot "$V")
    t "$wl" dvc noop "$r" "$V" "$L/dvc-noop-$r" -- "$DVC" repro
    after=$(snapshot "$V")
    ! cat "$L/dvc-noop-$r".{out,err} | grep -q "Running stage\|checking out" || die "dvc $wl no-op: ran something"
    cat "$L/dvc-noop-$r".{out,err} | grep -q "Data and pipelines are up to date" || die "dvc $wl no-op: not up to date"
    assert_eq "$(changed_files "$before" "$after")" 0 "dvc $wl no-op: files rewritten"
  done
  for r in $(seq "$DVC_REPS"); do
    t "$wl" dvc dry "$r" "$V" "$L/dvc-dry-$r" -- "$DVC" repro --dry
    ! cat "$L/dvc-dry-$r".{out,err} | grep -q "Running stage" || die "dvc $wl --dry: would run something"
  done
  for r in $(seq "$DVC_REPS"); do
    t "$wl" dvc status "$r" "$V" "$L/dvc-status-$r" -- "$DVC" status
    cat "$L/dvc-status-$r".{out,err} | grep -q "up to date" || die "dvc $wl status: not up to date"
  done
  for k in $(seq "$CHANGE_REPS"); do
    gen --only dvc --variant "$k"
    before=$(snapshot "$V")
    t "$wl" dvc change "$k" "$V" "$L/dvc-change-$k" -- "$DVC" repro
    after=$(snapshot "$V")
    assert_eq "$(dvc_stages "$L/dvc-change-$k")" "$nchanged" "dvc $wl change $k: stages run"
    assert_eq "$(changed_files "$before" "$after")" "$nchanged" "dvc $wl change $k: files rewritten"
    diff <($expect "$k") "$V/$peer_final" >/dev/null || die "dvc $wl change $k: wrong final output"
  done
  extra "load_after_$wl" "$(cut -d' ' -f1-3 /proc/loadavg)"
}

# ------------------------------------------------------------------ workload C
bench_hash() {
  local W=$WORK/hash L=$WORK/logs/hash
  mkdir -p "$W/data" "$L"
  log "hash: writing $HASH_FILES x $HASH_MIB MiB of random data"
  for f in $(seq -w 0 $((HASH_FILES - 1))); do
    head -c "${HASH_MIB}M" /dev/urandom >"$W/data/f$f.bin"
  done
  "$PY" "$BENCH/gen.py" hashes "$W"
  local bytes=$((HASH_FILES * HASH_MIB * 1024 * 1024))
  extra hash_bytes "$bytes"
  extra hash_files "$HASH_FILES"
  # Warm the page cache (the same data is read by both; cache dropping needs privileges
  # and would mostly measure the disk).
  cat "$W"/data/*.bin >/dev/null
  b3sum "$W"/data/*.bin >"$W/b3sum.txt"
  rm -rf "$W/cache"
  "$DF" run "$W/hash.toml" --cache "$W/cache" -q
  # dragflow must report the same blake3 hashes as b3sum.
  "$DF" show "$W/hash.toml" data.files --cache "$W/cache" >"$W/show.txt"
  while read -r h p; do
    grep -q "$(basename "$p").* ${h:0:12}" "$W/show.txt" || die "hash: dragflow's hash of $p differs from b3sum's"
  done <"$W/b3sum.txt"
  log "hash: measuring (warm page cache; fresh dragflow cache each time)"
  local files
  files=$(cd "$W" && echo data/*.bin)
  for r in $(seq "$REPS"); do
    # shellcheck disable=SC2086 # $files: the file names, split on purpose
    t hash b3sum hash "$r" "$W" "$L/b3sum-$r" -- b3sum $files
    rm -rf "$W/cache"
    t hash dragflow run "$r" "$W" "$L/df-run-$r" -- "$DF" run hash.toml --cache "$W/cache" --json
    assert_eq "$(df_count "$L/df-run-$r.out" ran)" 1 "hash: dragflow run did not scan the files"
    rm -rf "$W/cache"
    t hash dragflow plan "$r" "$W" "$L/df-plan-$r" -- "$DF" plan hash.toml --cache "$W/cache"
    # shellcheck disable=SC2086
    t hash b3sum_1t hash "$r" "$W" "$L/b3sum1-$r" -- b3sum --num-threads 1 $files
  done
  rm -rf "$W/data" "$W/cache" # 1 GiB
}

# ------------------------------------------------------------------ workload D
bench_plan() {
  local W=$WORK/plan L=$WORK/logs/plan rows sizes=()
  mkdir -p "$W" "$L"
  # Smaller manifests, one run each, to show how planning time grows with the item count.
  for rows in 1000 2000 4000 $((PLAN_ROWS / 2)); do
    if ((rows < PLAN_ROWS)) && [[ " ${sizes[*]} " != *" $rows "* ]]; then sizes+=("$rows"); fi
  done
  for rows in "${sizes[@]}" "$PLAN_ROWS"; do
    "$PY" "$BENCH/gen.py" plan "$W" --rows "$rows"
  done
  log "plan: $PLAN_ROWS items x 2 nodes (nothing cached)"
  for r in $(seq "$REPS"); do
    rm -rf "$W/cache"
    t plan dragflow "plan_$PLAN_ROWS" "$r" "$W" "$L/df-$r" -- "$DF" plan "plan_$PLAN_ROWS.toml" --cache "$W/cache"
    grep -q "^$((2 * PLAN_ROWS)) of $((2 * PLAN_ROWS)) instances would run" "$L/df-$r.out" ||
      die "plan: unexpected summary: $(tail -1 "$L/df-$r.out")"
  done
  log "plan: scaling (one run per size)"
  for rows in "${sizes[@]}"; do
    rm -rf "$W/cache"
    t plan dragflow "plan_$rows" 1 "$W" "$L/df-$rows" -- "$DF" plan "plan_$rows.toml" --cache "$W/cache"
  done
  rm -rf "$W/cache"
}

# ------------------------------------------------------------------ run
T_START=$EPOCHREALTIME
want S && bench_startup
want A && bench_flow chain 1
want B && bench_flow fanin 2
want C && bench_hash
want D && bench_plan
extra total_seconds "$(awk -v a="$T_START" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }')"
extra load_end "$(cut -d' ' -f1-3 /proc/loadavg)"

# ------------------------------------------------------------------ metadata + report
extra n_steps "$N"
extra changed_step "$CHANGED"
extra reps "$REPS"
extra dvc_reps "$DVC_REPS"
extra cold_reps "$COLD_REPS"
extra dvc_cold_reps "$DVC_COLD_REPS"
extra change_reps "$CHANGE_REPS"
extra plan_rows "$PLAN_ROWS"
extra dragflow_version "$("$DF" --version)"
extra dragflow_build "$DF_BUILD"
extra snakemake_version "$("$SM" --version)"
extra dvc_version "$("$DVC" --version)"
extra b3sum_version "$(b3sum --version)"
extra git_version "$(git --version)"
extra python_version "$("$PY" --version)"
extra nproc "$(nproc)"
extra cpu_model "$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
extra mem_total "$(grep -m1 MemTotal /proc/meminfo | awk '{ printf "%.1f GiB", $2 / 1048576 }')"
extra kernel "$(uname -sr)"
extra filesystem "$(df -T "$WORK" | awk 'NR == 2 { print $2 }')"
extra date "$(date -u +%Y-%m-%dT%H:%M:%SZ)"

"$PY" "$BENCH/report.py" "$TIMES" "$EXTRA" "$RESULTS/engine.json" "$RESULTS/engine.md"
cat "$RESULTS/engine.md"
