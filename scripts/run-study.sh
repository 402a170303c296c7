#!/usr/bin/env bash
# Runs the study (pipelines/study.toml) on the embedded default data and prints where its
# tables, plots and report are. The binary is built in the same profile as the tests
# (scripts/test.sh), so the two commands share one build of the dependencies.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --locked --bin dragflow
DRAGFLOW="$CARGO_TARGET_DIR/debug/dragflow"
pipeline="${1:-pipelines/study.toml}"
shift $(( $# > 0 ? 1 : 0 ))
"$DRAGFLOW" run "$pipeline" "$@"
out="${DRAGFLOW_RESULTS:-results}"
if [ "$pipeline" = "pipelines/study.toml" ]; then
  "$DRAGFLOW" show "$pipeline" distributions --out "$out/distributions" "$@" >/dev/null
  "$DRAGFLOW" show "$pipeline" plots --out "$out/plots" "$@" >/dev/null
  "$DRAGFLOW" show "$pipeline" report --out "$out/report" "$@" >/dev/null
  "$DRAGFLOW" show "$pipeline" distributions "$@"
  echo
  echo "tables:  $out/distributions/ (rows, particles, fractions, histograms; .parquet and .csv)"
  echo "plots:   $out/plots/ (SVG and PNG)"
  echo "report:  $out/report/report.html"
fi
