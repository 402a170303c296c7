#!/usr/bin/env bash
# Runs the whole test suite (unit and integration tests of every crate).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo test --workspace --locked "$@"
