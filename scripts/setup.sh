#!/usr/bin/env bash
# Installs what dragflow needs to build and test, if it is missing. Idempotent; called by
# scripts/run-study.sh, scripts/test.sh and CI.
set -euo pipefail

need_apt=()
# python3-opencv: the interoperability test reads our FileStorage YAML with cv2.
# colmap: the geometry tests convert and analyse our COLMAP models with the real one.
# ffmpeg: the `video` kind decodes videos with ffprobe/ffmpeg child processes.
# libblas3, liblapack3: the reference BLAS and LAPACK, which the binary prefers (build.rs).
for pkg in libopencv-dev clang libclang-dev python3-opencv colmap ffmpeg libblas3 liblapack3; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ "${#need_apt[@]}" -gt 0 ]; then
  echo "setup: installing ${need_apt[*]}" >&2
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install Rust (https://rustup.rs) and rerun" >&2
  exit 1
fi

# Reuse compiled dependencies across clones (CI clones afresh each time).
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dragflow-target}"
