# Sourced by the benchmark scripts that run Open3D beside dragflow: sets O3D_PY to a
# Python with open3d and numpy, the given O3D_PY if there is one, else the virtualenv
# bench/.venv-open3d (pip's open3d, installed on first use). Needs ROOT.
if [[ -z "${O3D_PY:-}" ]]; then
  if ! "$ROOT/bench/.venv-open3d/bin/python" -c "import open3d" 2>/dev/null; then
    printf '\033[1m==> %s\033[0m\n' "installing open3d into bench/.venv-open3d" >&2
    python3 -m venv "$ROOT/bench/.venv-open3d"
    "$ROOT/bench/.venv-open3d/bin/pip" install -q open3d numpy
  fi
  O3D_PY=$ROOT/bench/.venv-open3d/bin/python
fi
