#!/usr/bin/env bash
# `frames` benchmark: a lab's image sequences through the `frames` kind (ordered, paired;
# 8-bit grey PNGs checked and kept, other files decoded once and stored as zstd-packed raw
# frames), on a simulated 1 s drop (500 pairs at 1920×1080) written as 8-bit PNG and as
# 16-bit TIFF copies, against the decode floor of each format (nodes/examples/decode_floor:
# the same decoder and parallelism, nothing else); what a reader of the stored frames
# spends on reading them (the same floor over `frames`' output), and from both the decode
# work of a drop read by its two readers (track.stereo, match.silhouettes) with and
# without `frames`; then track.stereo reading `frames`' output against track.stereo
# decoding the PNGs itself, with the tables compared (they must be equal).
#
#   bash bench/frames/run.sh        (from the repository root; ~3 minutes plus the build)
#
# The binaries are the dev profile's (the README's, dependencies at opt-level 3, the node
# kinds at 2), decode floor included, so the ratios compare like with like. Knobs:
# BENCH_REPS=5 (repetitions, medians reported), DRAGFLOW=/path/to/bin,
# DECODE_FLOOR=/path/to/decode_floor. Results: bench/results/frames.json (committed;
# bench/README.md's table is made from it by scripts/figures.py).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
REPS=${BENCH_REPS:-5}
WORK=$ROOT/bench/work/frames
RESULTS=$ROOT/bench/results
mkdir -p "$RESULTS"
log() { printf '\033[1m==> %s\033[0m\n' "$*" >&2; }

source scripts/setup.sh
if [[ -z "${DRAGFLOW:-}" || -z "${DECODE_FLOOR:-}" ]]; then
  log "building dragflow and the decode floor (dev profile)"
  cargo build --bin dragflow
  cargo build -p dragflow-nodes --example decode_floor
fi
DF=${DRAGFLOW:-$CARGO_TARGET_DIR/debug/dragflow}
FLOOR=${DECODE_FLOOR:-$CARGO_TARGET_DIR/debug/examples/decode_floor}

source "$ROOT/bench/python-cv2.sh"

rm -rf "$WORK"
mkdir -p "$WORK"
COMMON='[nodes.boards]
kind = "synth.checkerboard"
views = 20

[nodes.calib]
kind = "calibrate.stereo"
inputs = { left = "boards.left", right = "boards.right" }
board_cols = 9
board_rows = 6
square_mm = 60
'
cat >"$WORK/sim.toml" <<TOML
$COMMON
[nodes.sphere]
kind = "synth.shape"
shape = "sphere"

[nodes.drop]
kind = "synth.drop"
inputs = { particle = "sphere.mesh" }
duration_s = 1.0
TOML
log "simulating the drop"
"$DF" run "$WORK/sim.toml" -q
"$DF" show "$WORK/sim.toml" drop.frames --out "$WORK/png" >/dev/null
PNG_BYTES=$(du -sb "$WORK/png" | cut -f1)

log "16-bit TIFF copies of the frames"
"$PY" - "$WORK/png" "$WORK/tif" <<'PY'
import os, sys
import cv2, numpy as np
src, dst = sys.argv[1:3]
for side in ("left", "right"):
    os.makedirs(os.path.join(dst, side), exist_ok=True)
    for name in sorted(os.listdir(os.path.join(src, side))):
        if name.endswith(".png"):
            img = cv2.imread(os.path.join(src, side, name), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(os.path.join(dst, side, name[:-4] + ".tif"), img.astype(np.uint16) * 257)
PY
TIFF_BYTES=$(du -sb "$WORK/tif" | cut -f1)

node_s() { "$PY" -c "import json,sys; d=json.load(open(sys.argv[1])); print([n['seconds'] for n in d['nodes'] if n['id']==sys.argv[2]][0])" "$1" "$2"; }
log "frames on PNG and on TIFF, track.stereo on raw frames and on PNGs, the floors ($REPS times)"
frames_png=(); frames_tif=(); track_raw=(); track_png=(); floor_png=(); floor_tif=()
for ((r = 0; r < REPS; r++)); do
  for fmt in png tif; do
    # A new exposure and threshold per repetition: every run is a cold one.
    cat >"$WORK/${fmt}_$r.toml" <<TOML
$COMMON
[nodes.left]
kind = "files"
glob = ["$fmt/left/*.$fmt"]

[nodes.right]
kind = "files"
glob = ["$fmt/right/*.$fmt"]

[nodes.frames]
kind = "frames"
inputs = { left = "left", right = "right" }
fps = 500
exposure_ms = 0.$r

[nodes.track_raw]
kind = "track.stereo"
inputs = { frames = "frames", calibration = "calib" }
threshold = 40.$r

[nodes.track_files]
kind = "track.stereo"
inputs = { left = "left", right = "right", calibration = "calib" }
fps = 500
threshold = 40.$r
TOML
    "$DF" run "$WORK/${fmt}_$r.toml" -q --json >"$WORK/${fmt}_$r.json"
  done
  frames_png+=("$(node_s "$WORK/png_$r.json" frames)")
  frames_tif+=("$(node_s "$WORK/tif_$r.json" frames)")
  track_raw+=("$(node_s "$WORK/png_$r.json" track_raw)")
  track_png+=("$(node_s "$WORK/png_$r.json" track_files)")
  floor_png+=("$("$FLOOR" "$WORK/png/left" "$WORK/png/right" | cut -d' ' -f2)")
  floor_tif+=("$("$FLOOR" "$WORK/tif/left" "$WORK/tif/right" | cut -d' ' -f2)")
done
# What a reader of the stored frames spends reading them: the floor over `frames`' output
# (kept PNGs, or packed raw frames), exported from repetition 0.
"$DF" show "$WORK/png_0.toml" frames --out "$WORK/stored_png" >/dev/null
"$DF" show "$WORK/tif_0.toml" frames --out "$WORK/stored_tif" >/dev/null
read_png=(); read_tif=()
for ((r = 0; r < REPS; r++)); do
  read_png+=("$("$FLOOR" "$WORK/stored_png/left" "$WORK/stored_png/right" | cut -d' ' -f2)")
  read_tif+=("$("$FLOOR" "$WORK/stored_tif/left" "$WORK/stored_tif/right" | cut -d' ' -f2)")
done
STORED_PNG_FORMAT=$("$PY" -c "import json,sys; print(json.load(open(sys.argv[1]))['format'])" "$WORK/stored_png/frames.json")
STORED_TIF_FORMAT=$("$PY" -c "import json,sys; print(json.load(open(sys.argv[1]))['format'])" "$WORK/stored_tif/frames.json")
STORED_PNG_BYTES=$(du -sb "$WORK/stored_png" | cut -f1)
STORED_TIF_BYTES=$(du -sb "$WORK/stored_tif" | cut -f1)

# Same pixels, same threshold, no exposure in either (repetition 0): equal tables.
"$DF" show "$WORK/png_0.toml" track_raw --out "$WORK/out_raw" >/dev/null
"$DF" show "$WORK/png_0.toml" track_files --out "$WORK/out_files" >/dev/null
"$DF" show "$WORK/tif_0.toml" track_raw --out "$WORK/out_tif" >/dev/null
for t in out_files out_tif; do
  if ! cmp -s "$WORK/out_raw/table.csv" "$WORK/$t/table.csv"; then
    echo "track.stereo on the raw frames differs from $t" >&2
    exit 1
  fi
done

"$PY" - "$RESULTS" "$PNG_BYTES" "$TIFF_BYTES" "$STORED_PNG_FORMAT" "$STORED_TIF_FORMAT" "$STORED_PNG_BYTES" \
  "$STORED_TIF_BYTES" "${frames_png[*]}" "${frames_tif[*]}" "${track_raw[*]}" "${track_png[*]}" \
  "${floor_png[*]}" "${floor_tif[*]}" "${read_png[*]}" "${read_tif[*]}" <<'PY'
import json, os, statistics, sys
res, png_bytes, tif_bytes = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
stored = {"png": (sys.argv[4], int(sys.argv[6])), "tif": (sys.argv[5], int(sys.argv[7]))}
names = ["frames_png", "frames_tif", "track_raw", "track_png", "floor_png", "floor_tif", "read_png", "read_tif"]
samples = {n: [float(x) for x in a.split()] for n, a in zip(names, sys.argv[8:16])}
m = {n: statistics.median(v) for n, v in samples.items()}
pairs = 500
# The decode work of a drop whose frames two kinds read (track.stereo and
# match.silhouettes): each decoding the files itself, or `frames` once and each reading
# what it stored.
work = {f: {"without_frames_s": 2 * m[f"floor_{f}"], "with_frames_s": m[f"frames_{f}"] + 2 * m[f"read_{f}"]}
        for f in ("png", "tif")}
out = {
    "pairs": pairs, "size": "1920x1080", "profile": "dev", "png_bytes": png_bytes, "tiff_bytes": tif_bytes,
    **{f"{n}_s": m[n] for n in names},
    "stored": {f: {"format": fmt, "bytes": b} for f, (fmt, b) in stored.items()},
    "frames_png_share_of_floor": m["floor_png"] / m["frames_png"],
    "frames_tif_share_of_floor": m["floor_tif"] / m["frames_tif"],
    "track_raw_over_track_png": m["track_raw"] / m["track_png"],
    "drop_decode_work": work,
    "samples": {f"{n}_s": v for n, v in samples.items()},
}
kind = {"images": "kept PNGs", "raw": "packed raw frames"}
md = f"""| what (500 pairs, 1920×1080; PNG {png_bytes/1e6:.0f} MB, 16-bit TIFF {tif_bytes/1e6:.0f} MB) | time | pairs/s | against the floor |
|---|---|---|---|
| decode floor, 8-bit PNG (2 threads) | {m['floor_png']:.2f} s | {pairs/m['floor_png']:.0f} | |
| `frames` on the PNG sequences ({kind[stored['png'][0]]}, {stored['png'][1]/1e6:.0f} MB) | {m['frames_png']:.2f} s | {pairs/m['frames_png']:.0f} | {100*m['floor_png']/m['frames_png']:.0f} % of the floor's rate |
| a reader reading them | {m['read_png']:.2f} s | {pairs/m['read_png']:.0f} | {m['read_png']/m['floor_png']:.2f}× the floor's time |
| decode floor, 16-bit TIFF | {m['floor_tif']:.2f} s | {pairs/m['floor_tif']:.0f} | |
| `frames` on the TIFF sequences ({kind[stored['tif'][0]]}, {stored['tif'][1]/1e6:.0f} MB) | {m['frames_tif']:.2f} s | {pairs/m['frames_tif']:.0f} | {100*m['floor_tif']/m['frames_tif']:.0f} % of the floor's rate |
| a reader reading them | {m['read_tif']:.2f} s | {pairs/m['read_tif']:.0f} | {m['read_tif']/m['floor_tif']:.2f}× the floor's time |
| track.stereo decoding the PNGs itself | {m['track_png']:.2f} s | {pairs/m['track_png']:.0f} | |
| track.stereo on `frames`' output | {m['track_raw']:.2f} s | {pairs/m['track_raw']:.0f} | {m['track_raw']/m['track_png']:.2f}× the time, same table |

| decode work of a drop read by two kinds (track.stereo, match.silhouettes) | PNG | 16-bit TIFF |
|---|---|---|
| each kind decoding the files (2 × floor) | {work['png']['without_frames_s']:.2f} s | {work['tif']['without_frames_s']:.2f} s |
| `frames` once, each kind reading its output | {work['png']['with_frames_s']:.2f} s | {work['tif']['with_frames_s']:.2f} s |
| with `frames`, of without | {100*work['png']['with_frames_s']/work['png']['without_frames_s']:.0f} % | {100*work['tif']['with_frames_s']/work['tif']['without_frames_s']:.0f} % |

Dev-profile binaries (the README's), medians of {len(samples['frames_png'])} cold runs each. `frames` checks the structure of 8-bit grey PNGs and keeps them (their readers decode them about as fast as they would unpack stored samples); it decodes every other file once and packs its samples, which each later reader unpacks instead of decoding.
"""
out["table_md"] = md
print(md)
root = os.path.dirname(os.path.dirname(os.path.abspath(res)))
sys.path.insert(0, os.path.join(root, "bench"))
from meta import write_results  # noqa: E402
print("wrote", write_results(root, "frames", out))
PY
