#!/usr/bin/python3
"""ONNX export of torch_psmnet's network for the peer engines (OpenVINO, ONNX Runtime), with Debian's torch.

    /usr/bin/python3 benchmarks/export_onnx.py --weights ckpt.tar --height 256 --width 512 --max-disparity 192 \
        --out model.onnx --ref ref.npz

The graph takes the two normalised, padded 1x3xHxW images (torch_psmnet.preprocess) and returns the 1xHxW
disparity; preprocessing and the crop are not in it. The cost volume is built as pad + stack here: the
reference's slice-assignment loop (PSMNet.cost_volume, kept as the checked path) exports as ScatterND, which
the engines run slowly or not at all. Before exporting, the stacked volume is compared with the loop's on
the real features (must be equal). `--ref` saves a synthetic pair's inputs and torch's disparity, which
peers.py checks each engine's output against before timing it.
"""
import argparse
import sys
import types

import numpy as np
import torch
import torch.nn.functional as F

import torch_psmnet


def cost_volume_stacked(self, fl, fr):
    """Same values as PSMNet.cost_volume: disparity i holds [left[x], right[x - i]] for x >= i, zero before."""
    w = fl.shape[3]
    slices = []
    for i in range(self.maxdisp // 4):
        if i == 0:
            slices.append(torch.cat([fl, fr], 1))
        else:
            slices.append(F.pad(torch.cat([fl[:, :, :, i:], fr[:, :, :, :w - i]], 1), (i, 0)))
    return torch.stack(slices, 2)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--weights", required=True)
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=512)
    p.add_argument("--max-disparity", type=int, default=192)
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument("--ref", required=True, help="the .npz to write: inputs left, right and torch's disparity")
    p.add_argument("--opset", type=int, default=17)
    a = p.parse_args(argv)
    torch.set_num_threads(2)
    model = torch_psmnet.load_model(a.weights, a.max_disparity)
    left_rgb, right_rgb = torch_psmnet.synthetic_pair(a.height, a.width)
    left, _, _ = torch_psmnet.preprocess(left_rgb)
    right, _, _ = torch_psmnet.preprocess(right_rgb)
    with torch.no_grad():
        fl, fr = model.feature_extraction(left), model.feature_extraction(right)
        diff = (model.cost_volume(fl, fr) - cost_volume_stacked(model, fl, fr)).abs().max().item()
        if diff != 0.0:
            print(f"error: the stacked cost volume differs from the reference's by {diff}", file=sys.stderr)
            return 1
        disp = model(left, right)  # the reference path, slice-assignment loop
        model.cost_volume = types.MethodType(cost_volume_stacked, model)
        torch.onnx.export(model, (left, right), a.out, input_names=["left", "right"], output_names=["disparity"],
                          opset_version=a.opset, do_constant_folding=True)
    np.savez(a.ref, left=left.numpy(), right=right.numpy(), disparity=disp.numpy())
    print(f"wrote {a.out} (opset {a.opset}) and {a.ref}; torch {torch.__version__}, "
          f"disparity mean {disp.mean().item():.4f} px; stacked cost volume == reference loop's")
    return 0


if __name__ == "__main__":
    sys.exit(main())
