#!/usr/bin/python3
"""torch_psmnet against the golden fixtures in tests/data (the upstream model's own outputs).

Exit 0: every case within the project's tolerances (mean |dd| <= 1e-3 px, max |dd| <= 2e-2 px);
1: a case is off; 77: torch (or numpy/PIL) is not importable, so the test is skipped.
    /usr/bin/python3 benchmarks/test_torch_psmnet.py [DATA_DIR]
"""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
MEAN_TOL, MAX_TOL = 1e-3, 2e-2

try:
    import numpy as np
    import torch
    import PIL  # noqa: F401  (torch_psmnet.read_rgb)
except ImportError as e:
    print(f"SKIPPED: {e}")
    sys.exit(77)

sys.path.insert(0, HERE)
import torch_psmnet as tp  # noqa: E402


def main():
    data = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "..", "tests", "data")
    with open(os.path.join(data, "fixtures_manifest.json")) as f:
        cases = [c for c in json.load(f)["cases"] if os.path.exists(os.path.join(data, c["disp"]))]
    if not cases:
        print(f"FAIL: no golden case found in {data}")
        return 1
    torch.set_num_threads(2)
    failed = 0
    for case in cases:
        left = tp.read_rgb(os.path.join(data, case["left"]))
        right = tp.read_rgb(os.path.join(data, case["right"]))
        golden = {k: np.load(os.path.join(data, case[k])) for k in ("disp", "feat_left", "cost_final")
                  if os.path.exists(os.path.join(data, case[k]))}
        ckpts = case["checkpoints"] + [c.replace(".tar", "_legacy.tar") for c in case["checkpoints"]]
        for ckpt in [c for c in dict.fromkeys(ckpts) if os.path.exists(os.path.join(data, c))]:
            model = tp.load_model(os.path.join(data, ckpt), case["maxdisp"], case["align_corners"])
            l, top, rpad = tp.preprocess(left)
            r, _, _ = tp.preprocess(right)
            assert (top, rpad) == (case["top_pad"], case["right_pad"]), (top, rpad)
            with torch.no_grad():
                disp, mid = model(l, r, intermediates=True)
            h, w = left.shape[:2]
            got = {"disp": disp[0, top:top + h, :w].numpy(), "feat_left": mid["feat_left"][0].numpy(),
                   "cost_final": mid["cost_final"][0, 0].numpy()}
            line = []
            for k, ref in golden.items():
                if got[k].shape != ref.shape:
                    print(f"FAIL {case['name']} {ckpt}: {k} shape {got[k].shape}, expected {ref.shape}")
                    failed += 1
                    continue
                err = np.abs(got[k].astype(np.float64) - ref)
                line.append(f"{k} mean {err.mean():.2e} max {err.max():.2e}")
                if k == "disp" and not (err.mean() <= MEAN_TOL and err.max() <= MAX_TOL):
                    failed += 1
                    line[-1] += " <- over tolerance"
            print(f"{case['name']} ({ckpt}, D={case['maxdisp']}, align_corners={case['align_corners']}): "
                  + "; ".join(line), flush=True)
    print("FAIL" if failed else f"PASS (disparity mean |dd| <= {MEAN_TOL}, max <= {MAX_TOL} px)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
