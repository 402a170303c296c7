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
  # The per-fraction statistics, a few columns of results/distributions/fractions.csv.
  awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i
                     printf "%-12s %6s  %-14s %-14s %-14s %9s\n", "fraction", "frames", "c_D mean±std", "c_L mean±std", "v_y m/s", "Re median"; next }
           { printf "%-12s %6d %7.3f±%-6.3f %7.3f±%-6.3f %7.2f±%-6.2f %10.0f\n", $c["fraction"], $c["n"],
               $c["cd_mean"], $c["cd_std"], $c["cl_mean"], $c["cl_std"], $c["vy_mps_mean"], $c["vy_mps_std"], $c["re_median"] }' \
    "$out/distributions/fractions.csv"
  echo
  echo "tables:  $out/distributions/ (rows, particles, fractions, histograms; .parquet and .csv)"
  echo "plots:   $out/plots/ (SVG and PNG)"
  echo "report:  $out/report/report.html"
fi
