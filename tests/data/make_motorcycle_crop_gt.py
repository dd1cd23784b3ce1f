#!/usr/bin/env python3
"""Writes middlebury/motorcycle_crop_disp0GT.pfm: the ground truth of crop_left.png / crop_right.png.

The crop is rows 100..349, cols 200..499 of the 741x500 Motorcycle pair in ../shared/fixtures, so its
ground truth is the same window of motorcycle_gt_disp.npy (float32, inf = unknown), kept as inf.
Run from tests/data: python3 make_motorcycle_crop_gt.py [path/to/motorcycle_gt_disp.npy]
"""
import sys
import numpy as np

src = sys.argv[1] if len(sys.argv) > 1 else "../../../shared/fixtures/motorcycle_gt_disp.npy"
gt = np.load(src).astype("<f4")
assert gt.shape == (500, 741), gt.shape
crop = np.ascontiguousarray(gt[100:350, 200:500])
with open("middlebury/motorcycle_crop_disp0GT.pfm", "wb") as f:
    f.write(b"Pf\n%d %d\n-1\n" % (crop.shape[1], crop.shape[0]))
    f.write(crop[::-1].tobytes())  # PFM: bottom row first, little endian (negative scale)
print("finite", np.isfinite(crop).sum(), "of", crop.size, "min", crop[np.isfinite(crop)].min(),
      "max", crop[np.isfinite(crop)].max())
