#!/usr/bin/python3
"""psmnet-cl against OpenVINO, ONNX Runtime and PyTorch, each engine in its own process, in interleaved rounds.

    /usr/bin/python3 benchmarks/peers.py --weights ckpt.tar [--height 256 --width 512 --max-disparity 192]
        [--rounds 5] [--repeat 3] [--engines psmnet-cl,ov-f32,ov-default,ort,torch]

benchmarks/peers.sh makes the venv and runs this. Each round runs every engine once, in the same order
(A B C ... A B C ...): a fresh process that loads the model, runs `--warmup` untimed inferences and
`--repeat` timed ones, and reports their median. The table gives per engine the median of its round
medians (and their range), the ratio to psmnet-cl's (of the medians, and the median of the per-round
ratios, which the host's drift between rounds affects less) and the peak RSS.

- psmnet-cl: `psmnet-cl bench --no-layers --json` (end to end: preprocessing, upload, network, download);
  peak RSS from wait4's ru_maxrss (at least this driver's own, which it prints).
- ov-f32, ov-default: OpenVINO's CPU plugin on the ONNX export (export_onnx.py), INFERENCE_PRECISION_HINT=f32,
  or left to the plugin (bf16 on a CPU with AMX or AVX512-BF16; the precision it chose is printed).
- ort: ONNX Runtime's CPU execution provider on the same export.
- torch: torch_psmnet's network in the system Python's torch (Debian's), no_grad.
The peers run the network alone on the normalised inputs (no preprocessing, no crop); their peak RSS is
VmHWM from their own /proc/self/status. 2 threads everywhere (POCL_MAX_PTHREAD_COUNT,
INFERENCE_NUM_THREADS, intra_op_num_threads, torch.set_num_threads).

Before its timed runs each peer's warm-up output is compared with torch's disparity for the same inputs
(saved by the export): ONNX Runtime (the check of the export itself) and torch must agree within the golden
tolerances (mean 1e-3 px, max 2e-2 px), OpenVINO f32 within mean 1e-3 px (its max is reported), or the engine
fails; the default-precision OpenVINO run reports its difference only.
`peers.py engine NAME ...` is the per-process part (run with the venv's python; torch: the system one).
Exit 0; 2 on bad input; 1 when an engine fails or disagrees with torch.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SYSTEM_PY = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else sys.executable
VENV_PY = os.path.join(os.environ.get("PEERS_VENV") or os.path.join(ROOT, "build-deps", "peers-venv"), "bin", "python")
ENGINES = ("psmnet-cl", "ov-f32", "ov-default", "ort", "torch")
TOL_MEAN, TOL_MAX = 1e-3, 2e-2  # px, the golden tests' tolerances


def vmhwm_bytes():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return None


# ---------------------------------------------------------------- one engine, in its own process

def make_runner(name, onnx_path, threads, weights, max_disparity):
    """-> (version, precision, run(left, right) -> disparity ndarray)."""
    if name in ("ov-f32", "ov-default"):
        import openvino as ov
        config = {"INFERENCE_NUM_THREADS": threads, "PERFORMANCE_HINT": "LATENCY"}
        if name == "ov-f32":
            config["INFERENCE_PRECISION_HINT"] = "f32"
        compiled = ov.Core().compile_model(onnx_path, "CPU", config)
        request = compiled.create_infer_request()

        def run(left, right):
            request.infer({"left": left, "right": right})
            return request.get_output_tensor(0).data.copy()
        precision = compiled.get_property("INFERENCE_PRECISION_HINT")  # an ov.Type: "f32", "bf16"
        return ov.__version__.split("-")[0], getattr(precision, "get_type_name", lambda: str(precision))(), run
    if name == "ort":
        import onnxruntime as ort
        so = ort.SessionOptions()
        so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        sess = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
        return ort.__version__, "f32", lambda l, r: sess.run(None, {"left": l, "right": r})[0]
    if name == "torch":
        import torch
        sys.path.insert(0, HERE)
        import torch_psmnet
        torch.set_num_threads(threads)
        model = torch_psmnet.load_model(weights, max_disparity)

        def run(left, right):
            with torch.no_grad():
                return model(torch.from_numpy(left), torch.from_numpy(right)).numpy()
        return torch.__version__, "f32", run
    raise ValueError(f"unknown engine {name!r}")


def engine_main(a):
    import numpy as np
    ref = np.load(a.ref)
    left, right, want = ref["left"], ref["right"], ref["disparity"]
    t0 = time.perf_counter()
    version, precision, run = make_runner(a.name, a.onnx, a.threads, a.weights, a.max_disparity)
    load_s = time.perf_counter() - t0
    got = None
    for _ in range(a.warmup):
        got = run(left, right)
    err = np.abs(got.astype(np.float64) - want.astype(np.float64))
    result = {"engine": a.name, "version": version, "precision": precision, "load_s": load_s,
              "max_abs_diff_px": float(err.max()), "mean_abs_diff_px": float(err.mean())}
    # ONNX Runtime (the check of the export) and torch: the golden tolerances. OpenVINO f32 fuses and
    # reorders more, and its max lands near the 2e-2 px bound: its mean is held to 1e-3 px (a wrong graph is
    # off by pixels), its max reported. bf16 is reported only.
    tol_mean, tol_max = {"ort": (TOL_MEAN, TOL_MAX), "torch": (TOL_MEAN, TOL_MAX),
                         "ov-f32": (TOL_MEAN, float("inf"))}.get(a.name, (float("inf"), float("inf")))
    if not (err.mean() <= tol_mean and err.max() <= tol_max):
        print(f"error: {a.name} disagrees with torch: mean {err.mean():.3g} px, max {err.max():.3g} px "
              f"(tolerance {tol_mean} / {tol_max})", file=sys.stderr)
        return 1
    times = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        run(left, right)
        times.append(time.perf_counter() - t0)
    result.update(times_s=times, median_s=statistics.median(times), peak_rss_bytes=vmhwm_bytes())
    print(json.dumps(result))
    return 0


# ---------------------------------------------------------------- the driver

def wait_child(cmd, env=None):
    """Runs cmd; -> (returncode, stdout text, stderr text, ru_maxrss bytes). Output goes through temporary
    files so that the child is reaped by wait4 here (Popen.communicate would reap it without its rusage)."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen(cmd, env=env, stdout=out, stderr=err, text=True)
        _, status, ru = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return p.returncode, out.read(), err.read(), ru.ru_maxrss * 1024


def run_psmnet_cl(a, json_path):
    cmd = [a.psmnet_cl, "bench", "--weights", a.weights, "--height", str(a.height), "--width", str(a.width),
           "--max-disparity", str(a.max_disparity), "--repeat", str(a.repeat), "--warmup", str(a.warmup),
           "--no-layers", "--json", json_path]
    if a.device is not None:
        cmd += ["--device", a.device]
    env = dict(os.environ, POCL_MAX_PTHREAD_COUNT=str(a.threads))
    rc, _, err, rss = wait_child(cmd, env)
    if rc != 0:
        raise RuntimeError(f"psmnet-cl bench failed (exit {rc}): {(err.strip().splitlines() or ['?'])[-1]}")
    with open(json_path) as f:
        doc = json.load(f)
    d = doc["devices"][0]
    return {"engine": "psmnet-cl", "version": d.get("platform", "?"), "precision": "f32", "median_s": d["median_s"],
            "min_s": d.get("min_s"), "peak_rss_bytes": rss, "peak_gflops": d.get("peak_gflops"),
            "gflop": d.get("gflop")}


def run_peer(a, name, onnx_path, ref_path):
    py = SYSTEM_PY if name == "torch" else a.venv_python
    repeat = a.repeat_torch if name == "torch" and a.repeat_torch else a.repeat
    cmd = [py, os.path.abspath(__file__), "engine", name, "--onnx", onnx_path, "--ref", ref_path,
           "--weights", a.weights, "--max-disparity", str(a.max_disparity), "--repeat", str(repeat),
           "--warmup", str(a.warmup), "--threads", str(a.threads)]
    rc, out, err, rss = wait_child(cmd, dict(os.environ, OMP_NUM_THREADS=str(a.threads)))
    if rc != 0:
        raise RuntimeError(f"{name} failed (exit {rc}): {(err.strip().splitlines() or ['?'])[-1]}")
    r = json.loads(out.strip().splitlines()[-1])
    r["wait4_rss_bytes"] = rss
    return r


def export(a, onnx_path, ref_path):
    stamp = f"{os.path.abspath(a.weights)} {os.path.getmtime(a.weights)} {a.height}x{a.width} D={a.max_disparity}"
    stamp_path = onnx_path + ".stamp"
    if not a.reexport and os.path.exists(onnx_path) and os.path.exists(ref_path) and os.path.exists(stamp_path):
        with open(stamp_path) as f:
            if f.read() == stamp:
                print(f"using the export in {onnx_path} ({stamp})", flush=True)
                return
    print("exporting ONNX with the system torch (benchmarks/export_onnx.py)", flush=True)
    cmd = [SYSTEM_PY, os.path.join(HERE, "export_onnx.py"), "--weights", a.weights, "--height", str(a.height),
           "--width", str(a.width), "--max-disparity", str(a.max_disparity), "--out", onnx_path, "--ref", ref_path]
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"export failed (exit {p.returncode}): {(p.stderr.strip().splitlines() or ['?'])[-1]}")
    print(p.stdout.strip(), flush=True)
    with open(stamp_path, "w") as f:
        f.write(stamp)


def label(r):
    names = {"psmnet-cl": f"psmnet-cl (OpenCL: {r['version']}, fp32)",
             "ov-f32": f"OpenVINO {r['version']} CPU, INFERENCE_PRECISION_HINT=f32",
             "ov-default": f"OpenVINO {r['version']} CPU, default precision ({r['precision']})",
             "ort": f"ONNX Runtime {r['version']} CPU (fp32)",
             "torch": f"PyTorch {r['version']} CPU (fp32, no_grad)"}
    return names[r["engine"]]


def summarise(rounds, engines):
    base = [r["psmnet-cl"]["median_s"] for r in rounds] if "psmnet-cl" in engines else None
    rows = []
    for e in engines:
        meds = [r[e]["median_s"] for r in rounds]
        m = statistics.median(meds)
        row = {"engine": e, "label": label(rounds[-1][e]), "median_s": m, "min_s": min(meds), "max_s": max(meds),
               "rounds_s": meds, "peak_rss_bytes": max(r[e]["peak_rss_bytes"] or 0 for r in rounds),
               "max_abs_diff_px": rounds[-1][e].get("max_abs_diff_px"),
               "mean_abs_diff_px": rounds[-1][e].get("mean_abs_diff_px")}
        if base and e != "psmnet-cl":
            row["ratio_of_medians"] = m / statistics.median(base)
            row["median_of_round_ratios"] = statistics.median(x / b for x, b in zip(meds, base))
        rows.append(row)
    return rows


def ratio_text(x):
    return f"{x:.2f}x faster" if x >= 1 else f"{1 / x:.2f}x slower"


def markdown(a, rows, cpu, driver_rss, peaks):
    torch_note = (f" (torch: {a.repeat_torch})" if a.repeat_torch and any(r["engine"] == "torch" for r in rows)
                  else "")
    lines = [f"{a.height}x{a.width}, D={a.max_disparity}, {a.threads} threads everywhere, each engine in its own "
             f"process, median of {a.repeat}{torch_note} after {a.warmup} warm-up, {a.rounds} interleaved rounds; "
             f"CPU: {cpu}",
             "", "| engine | median of rounds (range) | psmnet-cl is (ratio of medians; median of per-round ratios) "
             "| peak RSS | vs torch: max / mean abs px |", "|---|---|---|---|---|"]
    for r in rows:
        rr = (f"{ratio_text(r['ratio_of_medians'])}; {ratio_text(r['median_of_round_ratios'])}"
              if "ratio_of_medians" in r else "—")
        diff = (f"{r['max_abs_diff_px']:.2g} / {r['mean_abs_diff_px']:.2g}" if r["max_abs_diff_px"] is not None
                else "—")
        lines.append(f"| {r['label']} | {r['median_s']:.3f} s ({r['min_s']:.3f}-{r['max_s']:.3f}) | {rr} | "
                     f"{r['peak_rss_bytes'] / 1e6:.0f} MB | {diff} |")
    lines += ["", "rounds (s): " + "; ".join(f"{r['engine']} " + " ".join(f"{t:.3f}" for t in r["rounds_s"])
                                            for r in rows),
              f"psmnet-cl's peak RSS is wait4's ru_maxrss, at least the driver's own {driver_rss / 1e6:.0f} MB."]
    if peaks:
        lines.append("psmnet-cl's FMA peak as bench measured it in each round (GFLOP/s): "
                     + " ".join(f"{x:.0f}" for x in peaks))
    return "\n".join(lines) + "\n"


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def driver_main(a):
    engines = [e.strip() for e in a.engines.split(",") if e.strip()]
    bad = [e for e in engines if e not in ENGINES]
    if bad or not engines:
        print(f"error: unknown engine {bad[0] if bad else '(none)'}; choose from {','.join(ENGINES)}", file=sys.stderr)
        return 2
    if not os.path.isfile(a.weights):
        print(f"error: checkpoint not found: {a.weights}", file=sys.stderr)
        return 2
    if "psmnet-cl" in engines and not os.path.isfile(a.psmnet_cl):
        print(f"error: psmnet-cl not found at {a.psmnet_cl} (build it, or give --psmnet-cl)", file=sys.stderr)
        return 2
    if any(e in ("ov-f32", "ov-default", "ort") for e in engines) and not os.path.isfile(a.venv_python):
        print(f"error: no venv python at {a.venv_python} (run benchmarks/peers-setup.sh)", file=sys.stderr)
        return 2
    os.makedirs(a.out_dir, exist_ok=True)
    onnx_path = os.path.join(a.out_dir, f"psmnet_{a.height}x{a.width}_d{a.max_disparity}.onnx")
    ref_path = os.path.join(a.out_dir, f"psmnet_{a.height}x{a.width}_d{a.max_disparity}_torch.npz")
    rounds = []
    try:
        if engines != ["psmnet-cl"]:
            export(a, onnx_path, ref_path)
        for k in range(a.rounds):
            got = {}
            for e in engines:
                got[e] = (run_psmnet_cl(a, os.path.join(a.out_dir, "bench.json")) if e == "psmnet-cl"
                          else run_peer(a, e, onnx_path, ref_path))
                extra = (f", vs torch max {got[e]['max_abs_diff_px']:.2g} px" if "max_abs_diff_px" in got[e] else "")
                print(f"round {k + 1}/{a.rounds} {e}: median {got[e]['median_s']:.3f} s, "
                      f"peak RSS {got[e]['peak_rss_bytes'] / 1e6:.0f} MB{extra}", flush=True)
            rounds.append(got)
    except (RuntimeError, OSError, ValueError, KeyError) as ex:
        print(f"error: {ex}".splitlines()[0], file=sys.stderr)
        return 1
    rows = summarise(rounds, engines)
    peaks = [r["psmnet-cl"]["peak_gflops"] for r in rounds if r.get("psmnet-cl", {}).get("peak_gflops")]
    md = markdown(a, rows, cpu_name(), vmhwm_bytes(), peaks)
    with open(os.path.join(a.out_dir, "peers.md"), "w") as f:
        f.write(md)
    with open(os.path.join(a.out_dir, "peers.json"), "w") as f:
        json.dump({"rounds": rounds, "summary": rows}, f, indent=1)
    print()
    print(md, end="")
    for r in rows:
        if "ratio_of_medians" in r:
            print(f"psmnet-cl vs {r['engine']}: {r['ratio_of_medians']:.2f}x (median of round ratios "
                  f"{r['median_of_round_ratios']:.2f}x; >1: psmnet-cl faster)")
    print(f"wrote {os.path.join(a.out_dir, 'peers.md')} and peers.json")
    return 0


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["engine"]:
        p = argparse.ArgumentParser(prog="peers.py engine")
        p.add_argument("name", choices=[e for e in ENGINES if e != "psmnet-cl"])
        p.add_argument("--onnx", required=True)
        p.add_argument("--ref", required=True)
        p.add_argument("--weights", required=True)
        p.add_argument("--max-disparity", type=int, default=192)
        p.add_argument("--repeat", type=int, default=3)
        p.add_argument("--warmup", type=int, default=1)
        p.add_argument("--threads", type=int, default=2)
        a = p.parse_args(argv[1:])
        if a.warmup < 1 or a.repeat < 1:
            p.error("--warmup and --repeat must be at least 1 (the warm-up output is the one checked)")
        return engine_main(a)
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--weights", required=True, help="checkpoint .tar (random weights are fine for timing)")
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=512)
    p.add_argument("--max-disparity", type=int, default=192)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--repeat", type=int, default=3, help="timed runs per engine and round (median taken)")
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--repeat-torch", type=int, help="timed runs for torch (default --repeat): it is the slowest")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--engines", default=",".join(ENGINES), help="comma-separated, in round order")
    p.add_argument("--device", help="psmnet-cl's --device")
    p.add_argument("--psmnet-cl", default=os.path.join(ROOT, "build", "psmnet-cl"))
    p.add_argument("--venv-python", default=VENV_PY)
    p.add_argument("--out-dir", default=os.path.join(HERE, "results", "peers"))
    p.add_argument("--reexport", action="store_true", help="export again even if the cached export matches")
    a = p.parse_args(argv)
    if a.rounds < 1 or a.repeat < 1 or a.warmup < 1 or (a.repeat_torch is not None and a.repeat_torch < 1):
        p.error("--rounds, --repeat and --warmup must be at least 1")
    a.weights = os.path.abspath(a.weights)
    return driver_main(a)


if __name__ == "__main__":
    sys.exit(main())
