"""The per-frame work of track.stereo as a user writes it in Python + OpenCV: read both
images, threshold, outer contours, keep frames with exactly one contour per image,
centroid from moments, rectify the centroid and triangulate (eqs. 4-6).

    python3 opencv_track.py LEFT_DIR RIGHT_DIR calibration.yml THRESHOLD

Prints `pairs seconds valid mean_depth_m` on stdout.
"""
import glob
import os
import sys
import time

import cv2
import numpy as np


def main():
    left_dir, right_dir, calib, threshold = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    fs = cv2.FileStorage(calib, cv2.FILE_STORAGE_READ)
    m = {k: fs.getNode(k).mat() for k in ("K1", "D1", "K2", "D2", "R1", "R2", "P1", "P2")}
    left = sorted(glob.glob(os.path.join(left_dir, "*.png")))
    right = sorted(glob.glob(os.path.join(right_dir, "*.png")))
    f, cx, cy = m["P1"][0, 0], m["P1"][0, 2], m["P1"][1, 2]
    b = -m["P2"][0, 3] / m["P2"][0, 0]
    depths = []
    start = time.perf_counter()
    for lp, rp in zip(left, right):
        cents = []
        for path, k, d, r, p in ((lp, "K1", "D1", "R1", "P1"), (rp, "K2", "D2", "R2", "P2")):
            img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
            _, binary = cv2.threshold(img, threshold, 255, cv2.THRESH_BINARY)
            contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            if len(contours) != 1:
                break
            mo = cv2.moments(contours[0])
            if mo["m00"] == 0:
                break
            pt = np.array([[[mo["m10"] / mo["m00"], mo["m01"] / mo["m00"]]]])
            cents.append(cv2.undistortPoints(pt, m[k], m[d], R=m[r], P=m[p])[0, 0])
        if len(cents) != 2:
            continue
        disparity = (cents[0][0] - cx) - (cents[1][0] - m["P2"][0, 2])
        if disparity > 0:
            depths.append(b * f / disparity)
    elapsed = time.perf_counter() - start
    mean = sum(depths) / len(depths) if depths else float("nan")
    print(len(left), f"{elapsed:.6f}", len(depths), f"{mean:.6f}")


if __name__ == "__main__":
    main()
