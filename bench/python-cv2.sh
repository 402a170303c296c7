# Sourced by the benchmark scripts: sets PY to a Python with cv2 and numpy (Debian's
# python3-opencv, which scripts/setup.sh installs; else pip's opencv-python-headless in
# the virtualenv bench/.venv-cv2) and CV_VERSION to its OpenCV version. Needs ROOT.
PY=""
for cand in python3 /usr/bin/python3; do
  if "$cand" -c "import cv2, numpy" 2>/dev/null; then PY=$cand; break; fi
done
if [[ -z "$PY" ]]; then
  printf '\033[1m==> %s\033[0m\n' "installing opencv-python-headless into bench/.venv-cv2" >&2
  python3 -m venv "$ROOT/bench/.venv-cv2"
  "$ROOT/bench/.venv-cv2/bin/pip" install -q opencv-python-headless numpy
  PY=$ROOT/bench/.venv-cv2/bin/python
fi
CV_VERSION=$("$PY" -c "import cv2; print(cv2.__version__)")
