#!/usr/bin/env bash
# Regression of pipeline outputs, as a research group's CI would run it: compute the
# example pipeline from nothing and compare its tables with the golden files committed
# in tests/baselines/example (exit 1 and a per-column report on drift). After a change
# that is meant to move the numbers:
#   dragflow run pipelines/example.toml && \
#   dragflow baseline save pipelines/example.toml tests/baselines/example --node summary --node means
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --locked -q
dragflow="$CARGO_TARGET_DIR/debug/dragflow"
cache="$(mktemp -d)"
trap 'rm -rf "$cache"' EXIT
"$dragflow" --cache "$cache" run pipelines/example.toml -q
"$dragflow" --cache "$cache" baseline check pipelines/example.toml tests/baselines/example
