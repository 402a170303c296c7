#!/usr/bin/env python3
"""The same calibration as dragflow's calibrate.stereo, written the way a user would write
it with Python + OpenCV (sequential loop over the pairs, full-size detection with the
usual flags, cornerSubPix with the customary 11x11 window). Prints JSON with the times
and the estimates.

    python3 opencv_stereo.py LEFT_DIR RIGHT_DIR COLS ROWS SQUARE_MM
"""
import glob
import json
import os
import sys
import time

import cv2
import numpy as np

left_dir, right_dir, cols, rows, square_mm = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
pattern = (cols, rows)
flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)

objp = np.zeros((rows * cols, 3), np.float32)
objp[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_mm / 1000.0

t0 = time.perf_counter()
lefts = sorted(glob.glob(os.path.join(left_dir, "*.png")))
rights = sorted(glob.glob(os.path.join(right_dir, "*.png")))
obj, img_l, img_r = [], [], []
size = None
for lf, rf in zip(lefts, rights):
    found = []
    for f in (lf, rf):
        img = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
        size = img.shape[::-1]
        ok, corners = cv2.findChessboardCorners(img, pattern, flags)
        if ok:
            corners = cv2.cornerSubPix(img, corners, (11, 11), (-1, -1), criteria)
        found.append(corners if ok else None)
    if found[0] is not None and found[1] is not None:
        obj.append(objp)
        img_l.append(found[0])
        img_r.append(found[1])
t_detect = time.perf_counter() - t0

rms_l, k1, d1, _, _ = cv2.calibrateCamera(obj, img_l, size, None, None)
rms_r, k2, d2, _, _ = cv2.calibrateCamera(obj, img_r, size, None, None)
rms, k1, d1, k2, d2, r, t, e, f = cv2.stereoCalibrate(
    obj, img_l, img_r, k1, d1, k2, d2, size, flags=cv2.CALIB_USE_INTRINSIC_GUESS,
    criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-12))
r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(k1, d1, k2, d2, size, r, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
t_total = time.perf_counter() - t0

print(json.dumps({
    "pairs": len(lefts), "used": len(obj), "detect_s": t_detect, "total_s": t_total,
    "fx_left": float(k1[0, 0]), "fx_right": float(k2[0, 0]), "baseline_m": float(np.linalg.norm(t)),
    "rms_stereo_px": float(rms),
}))
