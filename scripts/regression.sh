#!/usr/bin/env bash
# Regression of pipeline outputs, as a research group's CI would run it: compute each
# pipeline from nothing in an empty cache and compare its outputs with the golden files
# committed beside the tests (exit 1 and one line per drifting column):
#   - pipelines/example.toml, a closed formula over a manifest: tests/baselines/example;
#   - the study itself, through pipelines/validation.toml (which includes
#     pipelines/study.toml): tests/baselines/study holds the per-frame, per-particle and
#     per-fraction tables, the correlations per particle, the reconstructed cube's bank
#     and the validation report (every headline key, the model particles, "paper vs
#     dragflow"). The figures that README.md and docs/ print are generated from these
#     files (scripts/figures.py), so this check also proves that they are current.
#
# After a change that is meant to move the numbers:
#   bash scripts/regression.sh --save     # recompute both, save them as the new golden files
#   python3 scripts/figures.py            # regenerate the figures in the docs
#   git diff tests/baselines docs README.md   # review, then commit together
set -euo pipefail
cd "$(dirname "$0")/.."
mode=check
[ "${1:-}" = "--save" ] && mode=save
source scripts/setup.sh
cargo build --locked -q --bin dragflow
dragflow="$CARGO_TARGET_DIR/debug/dragflow"
cache="$(mktemp -d)"
trap 'rm -rf "$cache"' EXIT

# PIPELINE GOLDEN_DIR NODE...: run the pipeline in an empty cache of its own, then check
# its outputs against GOLDEN_DIR (or, with --save, save the NODEs' outputs there).
run() {
  local pipeline=$1 dir=$2
  shift 2
  local t0=$SECONDS
  local df=("$dragflow" --cache "$cache/$(basename "$dir")")
  "${df[@]}" run "$pipeline" -q
  if [ "$mode" = save ]; then
    local nodes=()
    for n in "$@"; do nodes+=(--node "$n"); done
    "${df[@]}" baseline save "$pipeline" "$dir" --max-file-kb 256 "${nodes[@]}"
  else
    "${df[@]}" baseline check "$pipeline" "$dir"
  fi
  echo "regression: $pipeline against $dir in $((SECONDS - t0)) s" >&2
}

run pipelines/example.toml tests/baselines/example summary means
run pipelines/validation.toml tests/baselines/study \
  distributions correlations validation cube_views_reconstructed
