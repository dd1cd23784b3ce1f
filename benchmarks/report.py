#!/usr/bin/python3
"""Markdown report (and per-device PNG chart) from `psmnet-cl bench --json`, optionally against PyTorch.

    /usr/bin/python3 benchmarks/report.py --json bench.json [--torch --weights ckpt.tar]
    /usr/bin/python3 benchmarks/report.py --run --weights ckpt.tar --height 256 --width 512 --max-disparity 192

--run invokes `build/psmnet-cl bench ... --json` itself and, when torch is importable, times the same
network in PyTorch (torch_psmnet.time_inference) at the same size, D and repeat count (--no-torch: don't).
Rates are recomputed from the raw fields: GFLOP/s = gflop / median_s, % of peak = GFLOP/s / peak_gflops,
per layer GFLOP/s = gflop / (ms / 1000); "performed % of peak" counts what a form multiplies and adds
(a Winograd form's GEMM, a quarter of the direct FLOPs) against the peak. MB are 10^6 bytes. Exit 0; 2 on
bad input (one line on stderr); 1 when psmnet-cl bench itself fails.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DASH = "–"


class InputError(Exception):
    pass


# ---------------------------------------------------------------- input

def _num(obj, key, where, required=True):
    v = obj.get(key)
    if v is None:
        if required:
            raise InputError(f"{where}: missing key '{key}'")
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{where}.{key}: expected a number, got {json.dumps(v)[:40]}")
    return float(v)


def _str(obj, key, where):
    v = obj.get(key)
    if not isinstance(v, str):
        raise InputError(f"{where}: missing or non-string key '{key}'")
    return v


def load_bench(path):
    """Reads and validates the bench JSON; extra keys are ignored."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}")
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not valid JSON ({e})")
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object at the top level")
    for k in ("height", "width", "max_disparity", "repeat"):
        _num(doc, k, "bench")
    _str(doc, "network", "bench")
    devices = doc.get("devices")
    if not isinstance(devices, list) or not devices:
        raise InputError("bench: missing or empty 'devices' list")
    for i, d in enumerate(devices):
        where = f"devices[{i}]"
        if not isinstance(d, dict):
            raise InputError(f"{where}: expected an object")
        _str(d, "name", where)
        for k in ("median_s", "gflop", "peak_gflops"):
            _num(d, k, where)
        if d["median_s"] <= 0:
            raise InputError(f"{where}.median_s: must be > 0")
        for k in ("min_s", "arena_bytes", "lower_bound_bytes", "weights_bytes", "load_s", "build_s",
                  "first_infer_s", "kernel_seconds", "bytes", "index"):
            _num(d, k, where, required=False)
        layers = d.get("layers")
        if not isinstance(layers, list):
            raise InputError(f"{where}: missing 'layers' list")
        for j, layer in enumerate(layers):
            lw = f"{where}.layers[{j}]"
            if not isinstance(layer, dict):
                raise InputError(f"{lw}: expected an object")
            _str(layer, "label", lw)
            _str(layer, "op", lw)
            _num(layer, "ms", lw)
            _num(layer, "gflop", lw)
            _num(layer, "bytes", lw, required=False)
    return doc


# ---------------------------------------------------------------- numbers

def ratio(a, b):
    return None if a is None or b is None or b <= 0 else a / b


def fmt(v, digits):
    return DASH if v is None else f"{v:.{digits}f}"


def mb(v):
    return fmt(None if v is None else v / 1e6, 1)


def device_totals(d):
    g = d["gflop"]
    rate = g / d["median_s"]
    return {
        "median_s": d["median_s"], "min_s": d.get("min_s"), "gflop": g, "gflops": rate,
        "peak": d["peak_gflops"], "pct": ratio(100.0 * rate, d["peak_gflops"]),
        "arena": d.get("arena_bytes"), "lower": d.get("lower_bound_bytes"),
        "arena_ratio": ratio(d.get("arena_bytes"), d.get("lower_bound_bytes")),
        "weights": d.get("weights_bytes"), "load_s": d.get("load_s"), "build_s": d.get("build_s"),
        "first_s": d.get("first_infer_s"), "kernel_s": d.get("kernel_seconds"),
        "bytes": d.get("bytes") if d.get("bytes") is not None else
        (sum(l["bytes"] for l in d["layers"]) if all(l.get("bytes") is not None for l in d["layers"]) else None),
    }


def layer_rows(d):
    rows = []
    for l in d["layers"]:
        rate = ratio(l["gflop"], l["ms"] / 1000.0)
        rows.append({"label": l["label"], "op": l["op"], "ms": l["ms"], "gflop": l["gflop"], "gflops": rate,
                     "pct": ratio(None if rate is None else 100.0 * rate, d["peak_gflops"]),
                     # what the form multiplies and adds (a Winograd form's GEMM); older files: the FLOPs
                     "performed_gflop": l.get("performed_gflop", l["gflop"]),
                     "bytes": l.get("bytes")})
    return rows


def op_summary(rows, peak):
    ops = {}
    for r in rows:
        o = ops.setdefault(r["op"], {"op": r["op"], "n": 0, "ms": 0.0, "gflop": 0.0, "performed_gflop": 0.0,
                                     "bytes": 0.0})
        o["n"] += 1
        o["ms"] += r["ms"]
        o["gflop"] += r["gflop"]
        o["performed_gflop"] += r["performed_gflop"]
        o["bytes"] += r["bytes"] or 0.0
    total = sum(o["ms"] for o in ops.values())
    for o in ops.values():
        o["share"] = ratio(100.0 * o["ms"], total)
        o["gflops"] = ratio(o["gflop"], o["ms"] / 1000.0)
        o["pct"] = ratio(None if o["gflops"] is None else 100.0 * o["gflops"], peak)
        performed = ratio(o["performed_gflop"], o["ms"] / 1000.0)
        o["performed_pct"] = ratio(None if performed is None else 100.0 * performed, peak)
    return sorted(ops.values(), key=lambda o: -o["ms"])


def kernel_summary(d):
    """Time by (op, kernel function), with the performed FLOPs against the peak in the kernel that performs
    them (a layer's `performed_kernel`, or its only kernel). Empty for files without per-layer kernels."""
    out = {}
    for l in d["layers"]:
        kernels = l.get("kernels") or []
        performer = l.get("performed_kernel", "")
        for k in kernels:
            e = out.setdefault((l["op"], k["name"]), {"op": l["op"], "kernel": k["name"], "ms": 0.0, "performed_gflop": 0.0})
            e["ms"] += k["ms"]
            if k["name"] == performer or (not performer and len(kernels) == 1):
                e["performed_gflop"] += l.get("performed_gflop", l["gflop"])
    total = sum(e["ms"] for e in out.values())
    for e in out.values():
        e["share"] = ratio(100.0 * e["ms"], total)
        rate = ratio(e["performed_gflop"], e["ms"] / 1000.0) if e["performed_gflop"] > 0 else None
        e["performed_pct"] = ratio(None if rate is None else 100.0 * rate, d["peak_gflops"])
    return sorted(out.values(), key=lambda e: -e["ms"])


# ---------------------------------------------------------------- markdown

def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return out


def markdown(doc, source, charts, torch_result, build_note):
    devs = doc["devices"]
    lines = [f"# psmnet-cl benchmark: {doc['network']} {int(doc['height'])}x{int(doc['width'])}, "
             f"D={int(doc['max_disparity'])}", ""]
    lines.append(f"- devices: " + "; ".join(
        f"{d['name']}" + (f" ({d.get('type')}, {d.get('platform')})" if d.get("platform") else "") for d in devs))
    lines.append(f"- size: {int(doc['height'])}x{int(doc['width'])}, max disparity D={int(doc['max_disparity'])}, "
                 f"repeats: {int(doc['repeat'])} timed runs")
    lines.append(f"- source: {source}")
    lines.append(f"- kernel build: {build_note}")
    lines += ["", "## Totals", ""]
    header = ["device", "median s", "min s", "GFLOP", "GFLOP/s", "peak GFLOP/s", "% of peak", "kernel s",
              "arena MB", "lower bound MB", "arena / lower bound", "weights MB", "MB moved", "load s",
              "kernel build s", "first infer s"]
    rows = []
    for d in devs:
        t = device_totals(d)
        rows.append([d["name"], fmt(t["median_s"], 3), fmt(t["min_s"], 3), fmt(t["gflop"], 2), fmt(t["gflops"], 1),
                     fmt(t["peak"], 1), fmt(t["pct"], 1), fmt(t["kernel_s"], 3), mb(t["arena"]), mb(t["lower"]),
                     fmt(t["arena_ratio"], 3), mb(t["weights"]), mb(t["bytes"]), fmt(t["load_s"], 3),
                     fmt(t["build_s"], 3), fmt(t["first_s"], 3)])
    if torch_result:
        tr = torch_result
        g = devs[0]["gflop"]
        rows.append([f"PyTorch {tr['version']} CPU, {tr['threads']} threads", fmt(tr["median_s"], 3),
                     fmt(tr["min_s"], 3), fmt(g, 2), fmt(g / tr["median_s"], 1)] + [DASH] * 11)
    lines += table(header, rows)
    if torch_result:
        lines += ["", f"PyTorch median {torch_result['median_s']:.3f} s (runs: "
                  + ", ".join(f"{t:.3f}" for t in torch_result["times_s"]) + f"); {speedup_line(doc, torch_result)}"]
    for i, d in enumerate(devs):
        rows_ = layer_rows(d)
        lines += ["", f"## {d['name']}", ""]
        if i in charts:
            lines += [f"![time per layer, {d['name']}]({charts[i]})", ""]
        lines += ["### Time by op type", ""]
        lines += table(["op", "layers", "ms", "% of time", "GFLOP", "GFLOP/s", "% of peak",
                        "performed % of peak", "MB moved"],
                       [[o["op"], o["n"], fmt(o["ms"], 3), fmt(o["share"], 1), fmt(o["gflop"], 2),
                         fmt(o["gflops"], 1), fmt(o["pct"], 1), fmt(o["performed_pct"], 1), mb(o["bytes"])]
                        for o in op_summary(rows_, d["peak_gflops"])])
        kernels = kernel_summary(d)
        if kernels:  # a Winograd form's transforms apart from its GEMM
            lines += ["", "### Time by kernel", ""]
            lines += table(["op", "kernel", "ms", "% of time", "performed % of peak"],
                           [[e["op"], e["kernel"], fmt(e["ms"], 3), fmt(e["share"], 1), fmt(e["performed_pct"], 1)]
                            for e in kernels])
        lines += ["", "### Layers (execution order)", ""]
        lines += table(["label", "op", "ms", "GFLOP", "GFLOP/s", "% of peak", "MB moved"],
                       [[r["label"], r["op"], fmt(r["ms"], 3), fmt(r["gflop"], 3), fmt(r["gflops"], 1),
                         fmt(r["pct"], 1), mb(r["bytes"])] for r in rows_])
    return "\n".join(lines) + "\n"


def speedup_line(doc, torch_result):
    a, b = doc["devices"][0]["median_s"], torch_result["median_s"]
    return f"speedup vs PyTorch CPU: {b / a:.2f}x (psmnet-cl median {a:.3f} s, PyTorch median {b:.3f} s)"


# ---------------------------------------------------------------- chart

def chart(d, path, top):
    """Time by op type, then the `top` slowest layers as horizontal bars (slowest on top, coloured by op);
    the remaining layers are summed in the panel's title, not drawn (a bar for them would flatten the rest)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    rows = layer_rows(d)
    ops = op_summary(rows, d["peak_gflops"])
    palette = plt.get_cmap("tab10").colors
    colour = {o["op"]: palette[i % len(palette)] for i, o in enumerate(ops)}
    ranked = sorted(rows, key=lambda r: -r["ms"])
    shown, rest = ranked[:top][::-1], ranked[top:]
    total = sum(r["ms"] for r in rows)
    fig, (ax_op, ax) = plt.subplots(2, 1, figsize=(10, 2.5 + 0.3 * len(ops) + 0.22 * len(shown)),
                                    gridspec_kw={"height_ratios": [len(ops) + 1.5, len(shown) + 2]})
    ax_op.barh(range(len(ops)), [o["ms"] for o in ops[::-1]], color=[colour[o["op"]] for o in ops[::-1]])
    ax_op.set_yticks(range(len(ops)))
    ax_op.set_yticklabels([o["op"] for o in ops[::-1]])
    for i, o in enumerate(ops[::-1]):
        if o["share"] is not None:
            ax_op.text(o["ms"], i, f" {o['share']:.1f}%", va="center", fontsize=8)
    ax_op.set_xlim(0, 1.12 * max([o["ms"] for o in ops] + [1e-6]))
    ax_op.set_xlabel("ms (sum over layers)")
    ax_op.set_title(f"{d['name']}: time by op type ({total:.1f} ms of layers)")
    ax.barh(range(len(shown)), [r["ms"] for r in shown], color=[colour[r["op"]] for r in shown])
    ax.set_yticks(range(len(shown)))
    ax.set_yticklabels([r["label"] for r in shown], fontsize=7)
    ax.set_ylim(-0.6, len(shown) - 0.4)
    ax.set_xlabel("ms")
    title = f"slowest {len(shown)} of {len(rows)} layers" if rest else f"all {len(rows)} layers"
    if rest:
        rest_ms = sum(r["ms"] for r in rest)
        title += f"; the other {len(rest)}: {rest_ms:.1f} ms ({100 * rest_ms / total:.1f}%)" if total > 0 else ""
    ax.set_title(title)
    ax.legend(handles=[Patch(color=colour[o["op"]], label=o["op"]) for o in ops], loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------- running

def run_bench(a, json_path):
    exe = a.psmnet_cl
    if not os.path.isfile(exe):
        raise InputError(f"psmnet-cl not found at {exe} (build it, or give --psmnet-cl)")
    cmd = [exe, "bench", "--weights", a.weights, "--height", str(a.height), "--width", str(a.width),
           "--max-disparity", str(a.max_disparity), "--repeat", str(a.repeat), "--json", json_path]
    if a.device is not None:
        cmd += ["--device", a.device]
    env = dict(os.environ)
    if a.cold_build:
        env["POCL_CACHE_DIR"] = tempfile.mkdtemp(prefix="pocl-cold-")
    print("running: " + " ".join(cmd), flush=True)
    p = subprocess.run(cmd, env=env, stdout=sys.stdout, stderr=subprocess.PIPE, text=True)
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or ["(no message)"])[-1]
        print(f"error: psmnet-cl bench failed (exit {p.returncode}): {last}", file=sys.stderr)
        sys.exit(1)


def torch_available():
    try:
        import torch  # noqa: F401
        return True
    except ImportError:
        return False


def time_torch(weights, doc, threads):
    sys.path.insert(0, HERE)
    import torch
    import torch_psmnet
    h, w, dmax, rep = (int(doc[k]) for k in ("height", "width", "max_disparity", "repeat"))
    print(f"timing PyTorch {torch.__version__} CPU ({threads} threads) at {h}x{w} D={dmax}, "
          f"1 warm-up + {rep} runs", flush=True)
    arch = "stackhourglass" if "classif3.2.weight" in torch_psmnet.load_state_dict(weights) else "basic"
    if arch != doc["network"]:
        print(f"note: {weights} holds a {arch} network, the bench JSON says {doc['network']}", file=sys.stderr)
    times = torch_psmnet.time_inference(weights, h, w, dmax, rep, threads)
    return {"version": torch.__version__, "threads": threads, "times_s": times,
            "median_s": statistics.median(times), "min_s": min(times)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--json", help="a file written by `psmnet-cl bench --json`")
    src.add_argument("--run", action="store_true", help="run psmnet-cl bench now")
    p.add_argument("--weights", help="checkpoint (--run; and PyTorch's timing)")
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=512)
    p.add_argument("--max-disparity", type=int, default=192)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--device", help="--run: psmnet-cl's --device (index or name substring)")
    p.add_argument("--psmnet-cl", default=os.path.join(ROOT, "build", "psmnet-cl"), help="--run: the binary")
    p.add_argument("--cold-build", action="store_true", help="--run: empty PoCL cache, so build_s is a cold build")
    p.add_argument("--torch", dest="torch", action="store_true", default=None,
                   help="time PyTorch too (default with --run when torch is importable)")
    p.add_argument("--no-torch", dest="torch", action="store_false")
    p.add_argument("--threads", type=int, default=2, help="PyTorch threads")
    p.add_argument("--out-dir", default=os.path.join(HERE, "results"))
    p.add_argument("--markdown", help="default OUT_DIR/report.md")
    p.add_argument("--top", type=int, default=40, help="layers shown one by one in the chart")
    a = p.parse_args(argv)

    try:
        if a.run:
            if not a.weights:
                raise InputError("--run needs --weights")
            os.makedirs(a.out_dir, exist_ok=True)
            json_path = os.path.join(a.out_dir, "bench.json")
            run_bench(a, json_path)
            source = f"`psmnet-cl bench` run by report.py ({os.path.relpath(json_path, a.out_dir)})"
            build_note = "cold (empty PoCL cache)" if a.cold_build else "as found in the PoCL cache (warm if built before)"
        else:
            json_path = a.json
            source = json_path
            build_note = "as recorded (cold or warm depending on the PoCL cache)"
        doc = load_bench(json_path)
        if isinstance(doc.get("build_cache"), str):
            build_note = doc["build_cache"]

        want_torch = a.torch if a.torch is not None else a.run
        torch_result = None
        if want_torch:
            weights = a.weights or (doc.get("weights") if isinstance(doc.get("weights"), str) else None)
            if not torch_available():
                print("note: torch not importable, PyTorch not timed", file=sys.stderr)
            elif not weights:
                raise InputError("--torch needs --weights (the JSON names no checkpoint)")
            elif not os.path.isfile(weights):
                raise InputError(f"checkpoint not found: {weights}")
            else:
                try:
                    torch_result = time_torch(weights, doc, a.threads)
                except Exception as e:  # a bad checkpoint: torch.load / load_state_dict raise many kinds
                    raise InputError(f"PyTorch could not run {weights}: {type(e).__name__}: {e}")

        os.makedirs(a.out_dir, exist_ok=True)
        md_path = a.markdown or os.path.join(a.out_dir, "report.md")
        md_dir = os.path.dirname(os.path.abspath(md_path))
        charts = {}
        try:
            import matplotlib  # noqa: F401
            have_mpl = True
        except ImportError:
            have_mpl = False
            print("note: matplotlib not importable, no PNG chart")
        if have_mpl:
            devs = doc["devices"]
            for i, d in enumerate(devs):
                if not d["layers"]:
                    continue
                name = "layers.png" if len(devs) == 1 else f"layers_dev{int(d.get('index', i))}.png"
                path = os.path.join(a.out_dir, name)
                chart(d, path, a.top)
                charts[i] = os.path.relpath(path, md_dir)
                print(f"wrote {path}")
        with open(md_path, "w", encoding="utf-8") as f:
            f.write(markdown(doc, source, charts, torch_result, build_note))
        print(f"wrote {md_path}")
    except InputError as e:
        print(f"error: {e}".splitlines()[0], file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {e}".splitlines()[0], file=sys.stderr)
        return 2

    for d in doc["devices"]:
        t = device_totals(d)
        print(f"{d['name']}: median {t['median_s']:.3f} s, {t['gflops']:.1f} GFLOP/s"
              + (f" ({t['pct']:.1f}% of peak)" if t["pct"] is not None else ""))
    if torch_result:
        print(speedup_line(doc, torch_result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
