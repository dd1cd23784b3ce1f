#!/usr/bin/python3
"""PSMNet (stackhourglass and basic) in PyTorch, eval mode only: the reference psmnet-cl is timed against.

Written from docs/ARCHITECTURE.md / DESIGN.md's description of the upstream model (JiaRenChang/PSMNet):
module names follow upstream so its checkpoints load strictly. `align_corners` applies to every
interpolation (the SPP's bilinear upsampling and the final trilinear one): True for checkpoints trained
under PyTorch 0.4.0, False for later ones.

    /usr/bin/python3 benchmarks/torch_psmnet.py --weights ckpt.tar --left L.png --right R.png --out-npy d.npy
    /usr/bin/python3 benchmarks/torch_psmnet.py --weights ckpt.tar --height 256 --width 512 --repeat 3
"""
import argparse
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


def convbn(cin, cout, k, stride, pad, dilation=1):
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, dilation if dilation > 1 else pad, dilation, bias=False),
                         nn.BatchNorm2d(cout))


def convbn_3d(cin, cout, k, stride, pad):
    return nn.Sequential(nn.Conv3d(cin, cout, k, stride, pad, bias=False), nn.BatchNorm3d(cout))


def deconvbn_3d(cin, cout):
    return nn.Sequential(nn.ConvTranspose3d(cin, cout, 3, stride=2, padding=1, output_padding=1, bias=False),
                         nn.BatchNorm3d(cout))


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride, pad, dilation):
        super().__init__()
        self.conv1 = nn.Sequential(convbn(cin, cout, 3, stride, pad, dilation), nn.ReLU(inplace=True))
        self.conv2 = convbn(cout, cout, 3, 1, pad, dilation)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        shortcut = x if self.downsample is None else self.downsample(x)
        return self.conv2(self.conv1(x)) + shortcut  # no ReLU after the sum


def make_layer(cin, cout, blocks, stride, pad, dilation):
    layers = [BasicBlock(cin, cout, stride, pad, dilation)]
    layers += [BasicBlock(cout, cout, 1, pad, dilation) for _ in range(blocks - 1)]
    return nn.Sequential(*layers)


class FeatureExtraction(nn.Module):
    def __init__(self, align_corners):
        super().__init__()
        self.align_corners = align_corners
        relu = lambda: nn.ReLU(inplace=True)
        self.firstconv = nn.Sequential(convbn(3, 32, 3, 2, 1), relu(), convbn(32, 32, 3, 1, 1), relu(),
                                       convbn(32, 32, 3, 1, 1), relu())
        self.layer1 = make_layer(32, 32, 3, 1, 1, 1)
        self.layer2 = make_layer(32, 64, 16, 2, 1, 1)
        self.layer3 = make_layer(64, 128, 3, 1, 1, 1)
        self.layer4 = make_layer(128, 128, 3, 1, 1, 2)
        # branch1..4 pool 64, 32, 16, 8 cells (floor: edge cells dropped)
        for i, k in enumerate((64, 32, 16, 8), 1):
            setattr(self, f"branch{i}", nn.Sequential(nn.AvgPool2d(k, k), convbn(128, 32, 1, 1, 0), relu()))
        self.lastconv = nn.Sequential(convbn(320, 128, 3, 1, 1), relu(), nn.Conv2d(128, 32, 1, bias=False))

    def forward(self, x):
        raw = self.layer2(self.layer1(self.firstconv(x)))
        skip = self.layer4(self.layer3(raw))
        size = skip.shape[2:]
        up = lambda b: F.interpolate(b(skip), size, mode="bilinear", align_corners=self.align_corners)
        return self.lastconv(torch.cat([raw, skip] + [up(getattr(self, f"branch{i}")) for i in (4, 3, 2, 1)], 1))


class Hourglass(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv1 = nn.Sequential(convbn_3d(c, 2 * c, 3, 2, 1), nn.ReLU(inplace=True))
        self.conv2 = convbn_3d(2 * c, 2 * c, 3, 1, 1)
        self.conv3 = nn.Sequential(convbn_3d(2 * c, 2 * c, 3, 2, 1), nn.ReLU(inplace=True))
        self.conv4 = nn.Sequential(convbn_3d(2 * c, 2 * c, 3, 1, 1), nn.ReLU(inplace=True))
        self.conv5 = deconvbn_3d(2 * c, 2 * c)
        self.conv6 = deconvbn_3d(2 * c, c)

    def forward(self, x, presqu, postsqu):
        pre = self.conv2(self.conv1(x))
        pre = F.relu(pre + postsqu if postsqu is not None else pre)
        out = self.conv4(self.conv3(pre))
        post = F.relu(self.conv5(out) + (presqu if presqu is not None else pre))
        return self.conv6(post), pre, post


def classifier():
    return nn.Sequential(convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True), nn.Conv3d(32, 1, 3, 1, 1, bias=False))


def residual_3d():
    return nn.Sequential(convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True), convbn_3d(32, 32, 3, 1, 1))


class PSMNet(nn.Module):
    """arch: 'stackhourglass' or 'basic'. forward(left, right) takes normalised, padded 1x3xHxW tensors."""

    def __init__(self, arch, max_disparity, align_corners=False):
        super().__init__()
        if arch not in ("stackhourglass", "basic"):
            raise ValueError(f"unknown architecture {arch!r}")
        if max_disparity <= 0 or max_disparity % 4:
            raise ValueError(f"max_disparity must be a positive multiple of 4, got {max_disparity}")
        self.arch, self.maxdisp, self.align_corners = arch, max_disparity, align_corners
        self.feature_extraction = FeatureExtraction(align_corners)
        self.dres0 = nn.Sequential(convbn_3d(64, 32, 3, 1, 1), nn.ReLU(inplace=True),
                                   convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True))
        self.dres1 = residual_3d()
        if arch == "stackhourglass":
            self.dres2, self.dres3, self.dres4 = Hourglass(32), Hourglass(32), Hourglass(32)
            self.classif1, self.classif2, self.classif3 = classifier(), classifier(), classifier()
        else:
            self.dres2, self.dres3, self.dres4 = residual_3d(), residual_3d(), residual_3d()
            self.classify = classifier()

    def cost_volume(self, fl, fr):
        n, c, h, w = fl.shape
        cost = fl.new_zeros(n, 2 * c, self.maxdisp // 4, h, w)
        for i in range(self.maxdisp // 4):
            cost[:, :c, i, :, i:] = fl[:, :, :, i:]
            cost[:, c:, i, :, i:] = fr[:, :, :, :w - i]
        return cost

    def forward(self, left, right, intermediates=False):
        fl, fr = self.feature_extraction(left), self.feature_extraction(right)
        cost0 = self.dres0(self.cost_volume(fl, fr))
        cost0 = self.dres1(cost0) + cost0
        if self.arch == "stackhourglass":
            out1, pre1, post1 = self.dres2(cost0, None, None)
            out1 = out1 + cost0
            out2, _, post2 = self.dres3(out1, pre1, post1)
            out2 = out2 + cost0
            out3, _, _ = self.dres4(out2, pre1, post2)  # pre1, not pre2: as upstream
            out3 = out3 + cost0
            cost1 = self.classif1(out1)
            cost2 = self.classif2(out2) + cost1
            cost = self.classif3(out3) + cost2
        else:
            for dres in (self.dres2, self.dres3, self.dres4):
                cost0 = dres(cost0) + cost0
            cost = self.classify(cost0)
        up = F.interpolate(cost, (self.maxdisp,) + tuple(left.shape[2:]), mode="trilinear",
                           align_corners=self.align_corners)
        prob = F.softmax(up.squeeze(1), dim=1)
        disp_values = torch.arange(self.maxdisp, dtype=prob.dtype).view(1, -1, 1, 1)
        disp = (prob * disp_values).sum(1)
        if intermediates:
            return disp, {"feat_left": fl, "feat_right": fr, "cost_final": cost}
        return disp


def load_state_dict(path):
    ckpt = torch.load(path, map_location="cpu")
    sd = ckpt["state_dict"] if isinstance(ckpt, dict) and "state_dict" in ckpt else ckpt
    return {(k[len("module."):] if k.startswith("module.") else k): v for k, v in sd.items()}


def load_model(path, max_disparity, align_corners=False):
    """Builds the architecture the checkpoint holds (classif1..3: stackhourglass, classify: basic)."""
    sd = load_state_dict(path)
    arch = "stackhourglass" if "classif3.2.weight" in sd else "basic"
    model = PSMNet(arch, max_disparity, align_corners)
    # PyTorch 0.4.0 checkpoints lack num_batches_tracked: eval mode never reads it.
    for k, v in model.state_dict().items():
        if k.endswith("num_batches_tracked") and k not in sd:
            sd[k] = v
    model.load_state_dict(sd, strict=True)
    return model.eval()


def pad_amounts(h, w):
    """Top and right padding to the next multiple of 16 (as the reference's single-pair script)."""
    top, right = (-h) % 16, (-w) % 16
    if h + top < 256 or w + right < 256:
        raise ValueError(f"input {h}x{w} too small: the padded size must be at least 256x256")
    return top, right


def preprocess(rgb):
    """HxWx3 uint8 RGB -> normalised 1x3xHpxWp tensor, zero-padded top and right; returns (tensor, top, right)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an HxWx3 RGB image, got shape {rgb.shape}")
    x = torch.from_numpy(np.ascontiguousarray(rgb, dtype=np.float32) / 255.0).permute(2, 0, 1)
    x = (x - torch.tensor(MEAN).view(3, 1, 1)) / torch.tensor(STD).view(3, 1, 1)
    top, right = pad_amounts(*x.shape[1:])
    return F.pad(x, (0, right, top, 0)).unsqueeze(0), top, right


def infer(model, left_rgb, right_rgb):
    """Two HxWx3 uint8 RGB arrays -> HxW float32 disparity (numpy), cropped back to the input size."""
    if np.shape(left_rgb) != np.shape(right_rgb):
        raise ValueError(f"left {np.shape(left_rgb)} and right {np.shape(right_rgb)} differ in size")
    left, top, right_pad = preprocess(left_rgb)
    right, _, _ = preprocess(right_rgb)
    with torch.no_grad():
        disp = model(left, right)[0]
    h, w = np.shape(left_rgb)[:2]
    return disp[top:top + h, :w].numpy()


def synthetic_pair(height, width, shift=8, seed=0):
    """A deterministic textured pair: the right image is the left one shifted by `shift` pixels."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, size=(height, width + shift, 3), dtype=np.uint8)
    return base[:, shift:], base[:, :width]


def time_inference(ckpt, height, width, max_disparity, repeat, threads=2, align_corners=False):
    """Seconds of `repeat` timed inferences (preprocess + network + crop) after one warm-up run."""
    torch.set_num_threads(threads)
    model = load_model(ckpt, max_disparity, align_corners)
    left, right = synthetic_pair(height, width)
    times = []
    with torch.no_grad():
        infer(model, left, right)
        for _ in range(repeat):
            t0 = time.perf_counter()
            infer(model, left, right)
            times.append(time.perf_counter() - t0)
    return times


def read_rgb(path):
    from PIL import Image
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--weights", required=True, help="checkpoint .tar (state_dict, 'module.' prefix optional)")
    p.add_argument("--max-disparity", type=int, default=192)
    p.add_argument("--align-corners", action="store_true", help="PyTorch 0.4.0 interpolation (old releases)")
    p.add_argument("--left", help="left image: run on the pair instead of timing")
    p.add_argument("--right")
    p.add_argument("--out-npy", help="with --left/--right: write the disparity here (float32 .npy)")
    p.add_argument("--height", type=int, default=256, help="timing: synthetic pair size")
    p.add_argument("--width", type=int, default=512)
    p.add_argument("--repeat", type=int, default=3, help="timing: runs after one warm-up")
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args(argv)
    try:
        if a.left or a.right:
            if not (a.left and a.right):
                p.error("--left and --right go together")
            torch.set_num_threads(a.threads)
            model = load_model(a.weights, a.max_disparity, a.align_corners)
            disp = infer(model, read_rgb(a.left), read_rgb(a.right))
            print(f"disparity {disp.shape[0]}x{disp.shape[1]}: min {disp.min():.4f} mean {disp.mean():.4f} "
                  f"max {disp.max():.4f}")
            if a.out_npy:
                np.save(a.out_npy, disp.astype(np.float32))
        else:
            t = time_inference(a.weights, a.height, a.width, a.max_disparity, a.repeat, a.threads,
                               a.align_corners)
            print(f"PyTorch {torch.__version__} CPU, {a.threads} threads, {a.height}x{a.width} D={a.max_disparity}: "
                  f"median {statistics.median(t):.3f} s, min {min(t):.3f} s over {len(t)} runs")
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        print(f"error: {e}".splitlines()[0], file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
