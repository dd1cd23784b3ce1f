#!/usr/bin/env python3
"""Writes the disparity of a stereo pair as a colour PNG (turbo scale, 0..max disparity).

    python examples/python/disparity_png.py CHECKPOINT LEFT RIGHT OUT.png [--max-disparity 192]

Needs only the psmnet_cl module (`pip install .` in the repository) and NumPy. The images are read as
cv2.imread reads them (8-bit BGR); with OpenCV's Python package, cv2.imread arrays work the same.
"""
import argparse
import sys

import psmnet_cl


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("left")
    parser.add_argument("right")
    parser.add_argument("out", help="the colour disparity, a .png")
    parser.add_argument("--max-disparity", type=int, default=192)
    parser.add_argument("--align-corners", action="store_true", help="for PyTorch 0.4.0 checkpoints")
    parser.add_argument("--device", default=None, help="an index or part of a name (psmnet_cl.devices())")
    args = parser.parse_args()
    try:
        model = psmnet_cl.Model(args.checkpoint, device=args.device, max_disparity=args.max_disparity,
                                align_corners=args.align_corners)
        left, right = psmnet_cl.imread(args.left), psmnet_cl.imread(args.right)
        disparity = model.infer(left, right)  # float32 HxW, pixels
        psmnet_cl.imwrite(args.out, psmnet_cl.colorize(disparity, args.max_disparity))
    except psmnet_cl.Error as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"{args.out}: {disparity.shape[1]}x{disparity.shape[0]}, disparity {disparity.min():.2f}..{disparity.max():.2f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
