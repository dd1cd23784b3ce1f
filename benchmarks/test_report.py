#!/usr/bin/python3
"""report.py on the hand-written bench JSON in testdata/: the Markdown must hold the numbers computed here.

Checks the totals (GFLOP/s = gflop / median_s, % of peak, arena / lower bound, MB moved), every layer row,
the op summary, the PNG charts (only when matplotlib is importable), exit 2 with one stderr line on bad
input, and (only when torch is importable) the PyTorch timing and the speedup line on a tiny size.
Exit 0 pass, 1 fail.   /usr/bin/python3 benchmarks/test_report.py
"""
import copy
import json
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPORT = os.path.join(HERE, "report.py")
SAMPLE = os.path.join(HERE, "testdata", "bench_sample.json")
CKPT = os.path.join(HERE, "..", "tests", "data", "psmnet_basic_seed1.tar")
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print(f"FAIL: {what}")


def importable(mod):
    return subprocess.run([sys.executable, "-c", f"import {mod}"], capture_output=True).returncode == 0


def run(*args):
    return subprocess.run([sys.executable, REPORT, *args], capture_output=True, text=True)


def tables(md):
    """{section heading: [rows as {column: cell}]}: the first table after each heading."""
    out, heading, header = {}, None, None
    for line in md.splitlines():
        if line.startswith("#"):
            heading, header = line.lstrip("#").strip(), None
        elif line.startswith("|") and heading is not None:
            cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if header is None:
                header = cells
            elif not set(line) <= set("|- "):
                out.setdefault(heading, []).append(dict(zip(header, cells)))
    return out


def same(cell, value, digits):
    """The cell shows `value` rounded to `digits` decimals."""
    try:
        return abs(float(cell) - value) <= 0.5 * 10 ** -digits + 1e-9
    except (TypeError, ValueError):
        return False


def check_report(doc, md):
    t = tables(md)
    check(f"{doc['height']}x{doc['width']}" in md and f"D={doc['max_disparity']}" in md, "header: size and D")
    check(f"repeats: {doc['repeat']}" in md, "header: repeats")
    totals = {r["device"]: r for r in t.get("Totals", [])}
    for d in doc["devices"]:
        name = d["name"]
        check(name in md.split("## Totals")[0], f"header names device {name}")
        row = totals.get(name)
        check(row is not None, f"totals row for {name}")
        if row is None:
            continue
        rate = d["gflop"] / d["median_s"]
        for col, want, digits in [("median s", d["median_s"], 3), ("min s", d["min_s"], 3), ("GFLOP", d["gflop"], 2),
                                  ("GFLOP/s", rate, 1), ("peak GFLOP/s", d["peak_gflops"], 1),
                                  ("% of peak", 100 * rate / d["peak_gflops"], 1),
                                  ("kernel s", d["kernel_seconds"], 3),
                                  ("arena MB", d["arena_bytes"] / 1e6, 1),
                                  ("lower bound MB", d["lower_bound_bytes"] / 1e6, 1),
                                  ("arena / lower bound", d["arena_bytes"] / d["lower_bound_bytes"], 3),
                                  ("weights MB", d["weights_bytes"] / 1e6, 1), ("MB moved", d["bytes"] / 1e6, 1),
                                  ("load s", d["load_s"], 3), ("kernel build s", d["build_s"], 3),
                                  ("first infer s", d["first_infer_s"], 3)]:
            check(same(row.get(col), want, digits), f"{name} totals {col}: {row.get(col)} vs {want:.6g}")
    # per-device layer and op tables, in document order
    blocks = md.split("\n## ")[2:]  # after the Totals section
    check(len(blocks) == len(doc["devices"]), f"one section per device ({len(blocks)})")
    for d, block in zip(doc["devices"], blocks):
        bt = tables("## " + block)
        rows = bt.get("Layers (execution order)", [])
        check([r["label"] for r in rows] == [l["label"] for l in d["layers"]], f"{d['name']}: layer rows in order")
        for r, l in zip(rows, d["layers"]):
            rate = l["gflop"] / (l["ms"] / 1000)
            for col, want, digits in [("ms", l["ms"], 3), ("GFLOP", l["gflop"], 3), ("GFLOP/s", rate, 1),
                                      ("% of peak", 100 * rate / d["peak_gflops"], 1), ("MB moved", l["bytes"] / 1e6, 1)]:
                check(same(r.get(col), want, digits), f"{d['name']} {l['label']} {col}: {r.get(col)} vs {want:.6g}")
            check(r.get("op") == l["op"], f"{l['label']} op")
        ops = {r["op"]: r for r in bt.get("Time by op type", [])}
        total = sum(l["ms"] for l in d["layers"])
        check(set(ops) == {l["op"] for l in d["layers"]}, f"{d['name']}: one op row per op type")
        for op, r in ops.items():
            ms = sum(l["ms"] for l in d["layers"] if l["op"] == op)
            g = sum(l["gflop"] for l in d["layers"] if l["op"] == op)
            check(same(r["ms"], ms, 3) and same(r["% of time"], 100 * ms / total, 1) and same(r["GFLOP"], g, 2)
                  and same(r["GFLOP/s"], g / (ms / 1000), 1), f"{d['name']} op row {op}: {r}")
        shares = [float(r["ms"]) for r in bt.get("Time by op type", [])]
        check(shares == sorted(shares, reverse=True), f"{d['name']}: op rows by decreasing time")


def is_png(path):
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89PNG\r\n\x1a\n" and os.path.getsize(path) > 5000
    except OSError:
        return False


def main():
    mpl = importable("matplotlib")
    with open(SAMPLE) as f:
        doc = json.load(f)
    with tempfile.TemporaryDirectory() as tmp:
        # two devices: one chart each
        out = os.path.join(tmp, "two")
        p = run("--json", SAMPLE, "--out-dir", out)
        check(p.returncode == 0, f"report.py exit {p.returncode}: {p.stderr.strip()}")
        md = open(os.path.join(out, "report.md")).read() if p.returncode == 0 else ""
        pngs = {d["name"]: os.path.join(out, f"layers_dev{d['index']}.png") for d in doc["devices"]} if mpl else {}
        check_report(doc, md)
        for name, path in pngs.items():
            check(is_png(path), f"PNG for {name} at {path}")
            check(f"]({os.path.basename(path)})" in md, f"Markdown links {os.path.basename(path)}")
        if not mpl:
            check("matplotlib" in p.stdout and not any(n.endswith(".png") for n in os.listdir(out)),
                  "without matplotlib: a note and no PNG")
        for d in doc["devices"]:
            rate = d["gflop"] / d["median_s"]
            check(f"{d['name']}: median {d['median_s']:.3f} s, {rate:.1f} GFLOP/s" in p.stdout, "summary on stdout")

        # one device, --markdown elsewhere: layers.png, linked relative to the Markdown
        one = copy.deepcopy(doc)
        one["devices"] = one["devices"][:1]
        path1 = os.path.join(tmp, "one.json")
        json.dump(one, open(path1, "w"))
        out1 = os.path.join(tmp, "one")
        p = run("--json", path1, "--out-dir", out1, "--markdown", os.path.join(tmp, "r1.md"), "--top", "4")
        check(p.returncode == 0, f"one device: exit {p.returncode}: {p.stderr.strip()}")
        md1 = open(os.path.join(tmp, "r1.md")).read() if p.returncode == 0 else ""
        check_report(one, md1)
        if mpl:
            check(is_png(os.path.join(out1, "layers.png")) and "](one/layers.png)" in md1, "one device: layers.png")

        # per-layer kernels (bench since the by-kernel profile): a Winograd-like layer with three kernels, the
        # second performing its 0.5 GFLOP; a one-kernel layer performing its own
        kdoc = copy.deepcopy(one)
        layers = kdoc["devices"][0]["layers"]
        layers[0].update(kernels=[{"name": "conv2d", "ms": layers[0]["ms"]}], performed_kernel="")
        layers[2].update(op="conv2d_winograd", performed_gflop=0.5, performed_kernel="wino_gemm",
                         kernels=[{"name": "wino_input", "ms": 2.5}, {"name": "wino_gemm", "ms": 8.0},
                                  {"name": "wino_output", "ms": 2.0}])
        pathk = os.path.join(tmp, "kernels.json")
        json.dump(kdoc, open(pathk, "w"))
        p = run("--json", pathk, "--out-dir", os.path.join(tmp, "k"), "--markdown", os.path.join(tmp, "rk.md"))
        check(p.returncode == 0, f"kernels: exit {p.returncode}: {p.stderr.strip()}")
        rows = tables(open(os.path.join(tmp, "rk.md")).read() if p.returncode == 0 else "").get("Time by kernel", [])
        peak = kdoc["devices"][0]["peak_gflops"]
        total = layers[0]["ms"] + 12.5
        want = {("conv2d_winograd", "wino_gemm"): (8.0, 100 * 0.5 / 0.008 / peak),
                ("conv2d", "conv2d"): (layers[0]["ms"], 100 * layers[0]["gflop"] / (layers[0]["ms"] / 1000) / peak),
                ("conv2d_winograd", "wino_input"): (2.5, None), ("conv2d_winograd", "wino_output"): (2.0, None)}
        got = {(r["op"], r["kernel"]): r for r in rows}
        check(set(got) == set(want), f"kernel rows: {sorted(got)}")
        for key, (ms, pct) in want.items():
            r = got.get(key, {})
            check(same(r.get("ms"), ms, 3) and same(r.get("% of time"), 100 * ms / total, 1), f"kernel row {key}: {r}")
            check(same(r.get("performed % of peak"), pct, 1) if pct is not None else r.get("performed % of peak") == "–",
                  f"kernel row {key} performed: {r}")
        check("Time by kernel" not in md1, "no kernel table for files without kernels")

        # bad input: exit 2, one line on stderr
        bad = {"missing file": os.path.join(tmp, "nope.json")}
        with open(os.path.join(tmp, "bad.json"), "w") as f:
            f.write('{"network": "stackhourglass", "devices": [')
        bad["bad JSON"] = os.path.join(tmp, "bad.json")
        for what, edit in [("no median_s", lambda x: x["devices"][0].pop("median_s")),
                           ("no devices", lambda x: x.pop("devices")),
                           ("string gflop", lambda x: x["devices"][1].__setitem__("gflop", "many")),
                           ("layer without ms", lambda x: x["devices"][0]["layers"][3].pop("ms")),
                           ("no height", lambda x: x.pop("height")),
                           ("top level list", None)]:
            broken = copy.deepcopy(doc) if edit else [doc]
            if edit:
                edit(broken)
            path = os.path.join(tmp, what.replace(" ", "_") + ".json")
            json.dump(broken, open(path, "w"))
            bad[what] = path
        for what, path in bad.items():
            p = run("--json", path, "--out-dir", os.path.join(tmp, "bad"))
            lines = p.stderr.strip().splitlines()
            check(p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:"),
                  f"{what}: exit {p.returncode}, stderr {p.stderr.strip()!r}")
            print(f"{what}: {lines[0] if lines else ''}")
        p = run("--run", "--out-dir", os.path.join(tmp, "bad"))
        check(p.returncode == 2 and p.stderr.startswith("error:"), f"--run without --weights: {p.returncode}")

        # --run: a stand-in psmnet-cl records its arguments and writes the sample; then one that fails
        stub = os.path.join(tmp, "psmnet-cl")
        with open(stub, "w") as f:
            f.write(f"#!{sys.executable}\nimport shutil, sys\nopen({os.path.join(tmp, 'argv')!r}, 'w').write("
                    f"' '.join(sys.argv[1:]))\nshutil.copy({SAMPLE!r}, sys.argv[sys.argv.index('--json') + 1])\n")
        os.chmod(stub, 0o755)
        out_run = os.path.join(tmp, "run")
        p = run("--run", "--psmnet-cl", stub, "--weights", "w.tar", "--height", "256", "--width", "512",
                "--max-disparity", "192", "--repeat", "3", "--device", "1", "--no-torch", "--out-dir", out_run)
        argv = open(os.path.join(tmp, "argv")).read() if os.path.exists(os.path.join(tmp, "argv")) else ""
        check(p.returncode == 0 and argv.startswith("bench --weights w.tar --height 256 --width 512 --max-disparity "
                                                    "192 --repeat 3 --json ") and argv.endswith(" --device 1"),
              f"--run: exit {p.returncode}, psmnet-cl got {argv!r}; {p.stderr.strip()}")
        if p.returncode == 0:
            check_report(doc, open(os.path.join(out_run, "report.md")).read())
        with open(stub, "w") as f:
            f.write("#!/bin/sh\necho 'error: no such device' >&2\nexit 5\n")
        p = run("--run", "--psmnet-cl", stub, "--weights", "w.tar", "--no-torch", "--out-dir", out_run)
        check(p.returncode == 1 and p.stderr.strip().splitlines() == [
            "error: psmnet-cl bench failed (exit 5): error: no such device"], f"--run, bench fails: {p.stderr!r}")

        # PyTorch on a tiny size: the speedup line agrees with the two medians
        if importable("torch") and os.path.exists(CKPT):
            tiny = copy.deepcopy(one)
            tiny.update(network="basic", height=256, width=256, max_disparity=16, repeat=1)
            path = os.path.join(tmp, "tiny.json")
            json.dump(tiny, open(path, "w"))
            p = run("--json", path, "--out-dir", os.path.join(tmp, "tiny"), "--torch", "--weights", CKPT)
            check(p.returncode == 0, f"--torch: exit {p.returncode}: {p.stderr.strip()}")
            m = re.search(r"speedup vs PyTorch CPU: (\d+\.\d\d)x \(psmnet-cl median (\d+\.\d{3}) s, "
                          r"PyTorch median (\d+\.\d{3}) s\)", p.stdout)
            check(m is not None, f"speedup line in {p.stdout!r}")
            if m:
                x, a, b = map(float, m.groups())
                check(same(a, tiny["devices"][0]["median_s"], 3), "speedup line: psmnet-cl median")
                check(abs(x - b / tiny["devices"][0]["median_s"]) <= 0.005 + 0.001 * x, "speedup = PyTorch / psmnet-cl")
                mdt = open(os.path.join(tmp, "tiny", "report.md")).read()
                row = [r for r in tables(mdt)["Totals"] if r["device"].startswith("PyTorch")]
                check(len(row) == 1 and same(row[0]["median s"], b, 3), "PyTorch row in the totals")
                check(m.group(0) in mdt, "speedup line in the Markdown")
                print(m.group(0))
        else:
            print("note: torch not importable, PyTorch timing not checked")

    print("FAIL" if failures else "PASS")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
