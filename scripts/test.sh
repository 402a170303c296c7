#!/usr/bin/env bash
# Runs the whole test suite (unit and integration tests of every crate).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
# The report test opens the study's report.html in headless Chromium (tests only).
if ! command -v chromium >/dev/null 2>&1; then
  echo "test: installing chromium" >&2
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
# tests/slurm.rs runs pipelines through a real Slurm: start one on this machine where we
# can (root), and stop it afterwards. Elsewhere those tests say they skip.
if [ "$(id -u)" -eq 0 ] && [ -z "${SLURM_CONF:-}" ]; then
  if source scripts/slurm-local.sh; then
    trap 'bash scripts/slurm-local.sh stop' EXIT
  else
    echo "test: no local Slurm; tests/slurm.rs will skip" >&2
  fi
fi
# tests/cotenant.rs plays a hostile colleague with two real users of one group: add them
# where we can (root). Elsewhere those tests say they skip.
if [ "$(id -u)" -eq 0 ]; then
  bash scripts/cotenant-users.sh || echo "test: no co-tenant users; tests/cotenant.rs will skip" >&2
fi
# bindfs: tests/slurm.rs puts a cache on a FUSE mount (a network-like file system).
if [ "$(id -u)" -eq 0 ] && ! command -v bindfs >/dev/null 2>&1; then
  apt-get install -y -qq --no-install-recommends bindfs >/dev/null 2>&1 \
    || { apt-get update -qq && apt-get install -y -qq --no-install-recommends bindfs >/dev/null 2>&1; } \
    || echo "test: could not install bindfs" >&2
fi
cargo test --workspace --locked "$@"
