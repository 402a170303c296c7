#!/usr/bin/env bash
# Runs the main pipeline on the embedded default data and prints where its results are.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release --locked --bin dragflow
DRAGFLOW="$CARGO_TARGET_DIR/release/dragflow"
pipeline="${1:-pipelines/example.toml}"
"$DRAGFLOW" run "$pipeline"
"$DRAGFLOW" show "$pipeline" summary
"$DRAGFLOW" show "$pipeline" means
