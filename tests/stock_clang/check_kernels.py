#!/usr/bin/env python3
"""Every kernel program variant psmnet-cl builds, compiled again by Debian's stock clang for the targets a
portable OpenCL C source must survive, as drivers other than PoCL and Oclgrind compile it (strict C99
inline rules, no -Dinline=, no -fgnu89-inline):

  spir64 at -O0 and -O2 (every variant), nvptx64 and amdgcn (-nogpulib) at -O2 (the GPU-class variants: a
  GPU driver gets no other): no warning, no undefined non-builtin function
  x86_64 -march=haswell and -march=skylake-avx512 at -O2 (PoCL's targets on AVX2 and AVX-512 CPUs, so
  -Wpsabi shows on any host; the CPU-class variants): no warning, no undefined non-builtin function
Without --gpu-variants, every variant is compiled for every target.

Builtins are declared by clang's default OpenCL header and stay undefined until the driver's library is
linked: they are the mangled (_Z...) names. Any other undefined symbol (a helper that was neither inlined
nor emitted, e.g. a plain C99 `inline` definition) fails the check, as does any compiler output at all.

For each GPU-class variant the private memory per work-item is printed: the .local depot of the nvptx
-O2 build (what a CUDA-class GPU spills to off-chip memory), per kernel; --private-budget B fails a
kernel above B bytes. Only the kernels the GPU class makes count: a program may hold others (the CPU-class
form Conv3dWinograd's wino3d_fused shares conv2d_winograd.cl with the 2D GEMM).

  check_kernels.py --kernels DIR --variants FILE [--gpu-variants FILE] [--clang clang-14]
                   [--jobs N] [--private-budget BYTES]

FILE: one "program<TAB>options<TAB>kernel" line per kernel made (PSMNET_PROGRAM_LOG); duplicates are ignored.
Exit 0 when every compile passes, 1 when any fails (each failure printed with its command and output),
2 on bad arguments.
"""
import argparse
import concurrent.futures
import os
import re
import shlex
import subprocess
import sys
import tempfile

# An IR function declaration (no body): a symbol the program leaves for the driver to provide.
DECLARE = re.compile(r'declare\b[^@]*@"?([\w.$]+)"?\(')
NVPTX = ["-target", "nvptx64-nvidia-cuda", "-Xclang", "-cl-ext=+cl_khr_fp16"]
TARGETS = [
    # name, clang target arguments, opt levels. Each compiles to LLVM IR, as PoCL's front end does (-Wpsabi
    # and the C99 inline rules are the front end's); the declarations left in it are the undefined symbols.
    ("spir64", ["-target", "spir64"], ["-O0", "-O2"], "any"),
    # clang 14 gives nvptx no cl_khr_fp16, and then declares no vload_half/vstore_half (core OpenCL C,
    # fp16 storage's loads and stores); NVIDIA's driver has both, so the extension is turned on here.
    # -O0 only for spir64: what -O0 shows (a helper left undefined because -O2 inlined it away elsewhere)
    # is the front end's C99 inline rule, the same for every target, so spir64 -O0 alone catches it; the
    # GPU targets' -O0 builds were 2 of every variant's 8 compiles, with CI near its time limit.
    # The last field: the class whose variants a target's drivers build ("any": both). A device's class
    # follows its type (a GPU gets the GPU class), so a CPU-class variant never meets nvptx or amdgcn, nor
    # a GPU-class one PoCL's x86 back end outside this test's own PSMNET_DEVICE_CLASS runs.
    ("nvptx64", NVPTX, ["-O2"], "gpu"),
    ("amdgcn", ["-target", "amdgcn-amd-amdhsa", "-mcpu=gfx906", "-nogpulib"], ["-O2"], "gpu"),
    ("x86_64-haswell", ["-target", "x86_64-unknown-linux-gnu", "-march=haswell"], ["-O2"], "cpu"),
    ("x86_64-skylake-avx512", ["-target", "x86_64-unknown-linux-gnu", "-march=skylake-avx512"], ["-O2"], "cpu"),
]


def read_variants(path):
    """[(program, options)] in first-seen order, and {(program, options): {kernels made from it}}."""
    out, kernels = [], {}
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.rstrip("\n")
            if not line:
                continue
            program, options, kernel = line.split("\t")
            if (program, options) not in kernels:
                out.append((program, options))
                kernels[(program, options)] = set()
            kernels[(program, options)].add(kernel)
    return out, kernels


def compile_one(args, tmp, program, options, target, opt):
    name, targs = target[0], target[1]
    src = os.path.join(args.kernels, program + ".cl")
    out = os.path.join(tmp, "%s.%s%s.%d.ll" % (program, name, opt, abs(hash(options))))
    cmd = [args.clang, "-x", "cl", "-cl-std=CL1.2", "-Xclang", "-finclude-default-header", *targs, opt,
           "-I", args.kernels, "-S", "-emit-llvm", "-o", out, src, *shlex.split(options)]
    problems = []
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0 or r.stderr.strip():
        problems.append("compiler output:\n" + r.stderr.strip())
    if r.returncode == 0:
        with open(out, encoding="utf-8") as f:
            undefined = [m.group(1) for m in map(DECLARE.match, f) if m]
        bad = [u for u in undefined if not u.startswith("_Z") and not u.startswith("llvm.")]
        if bad:
            problems.append("undefined non-builtin function(s): " + ", ".join(bad))
        os.remove(out)
    return (program, options, name, opt, " ".join(shlex.quote(c) for c in cmd), problems)


def nvptx_private_bytes(args, tmp, program, options):
    """{kernel: bytes} of the .local depot per kernel in the nvptx -O2 PTX."""
    src = os.path.join(args.kernels, program + ".cl")
    out = os.path.join(tmp, "%s.%d.ptx" % (program, abs(hash(options))))
    cmd = [args.clang, "-x", "cl", "-cl-std=CL1.2", "-Xclang", "-finclude-default-header", *NVPTX,
           "-O2", "-I", args.kernels, "-S", "-o", out, src, *shlex.split(options)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        return None
    sizes, current = {}, None
    with open(out, encoding="utf-8") as f:
        for line in f:
            m = re.match(r"\s*\.(?:visible\s+)?\.entry\s+(\w+)", line)
            if m:
                current = m.group(1)
                sizes[current] = 0
            elif re.match(r"\s*\.(?:visible\s+|weak\s+)?\.func\b", line):
                current = None  # a (noinline) function's depot is its own, not the kernel's above it
            m = re.search(r"\.local\s+\.align\s+\d+\s+\.b8\s+__local_depot\d+\[(\d+)\]", line)
            if m and current:
                sizes[current] = int(m.group(1))
    os.remove(out)
    return sizes


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--kernels", required=True)
    p.add_argument("--variants", required=True)
    p.add_argument("--gpu-variants")
    p.add_argument("--clang", default="clang-14")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    p.add_argument("--private-budget", type=int, default=0)
    args = p.parse_args()
    for tool in (args.clang,):
        if subprocess.run(["sh", "-c", "command -v " + shlex.quote(tool)], capture_output=True).returncode != 0:
            print("SKIPPED: %s not found (scripts/install-deps.sh installs clang-14)" % tool)
            return 77
    variants, _ = read_variants(args.variants)
    gpu, gpu_kernels = read_variants(args.gpu_variants) if args.gpu_variants else ([], {})
    every = variants + [v for v in gpu if v not in variants]
    if not every:
        print("check_kernels: no variants in %s" % args.variants, file=sys.stderr)
        return 2
    failures = 0
    with tempfile.TemporaryDirectory() as tmp, concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        classes = {}  # (program, options) -> the classes that build it
        for v in variants:
            classes.setdefault(v, set()).add("cpu" if args.gpu_variants else "any")
        for v in gpu:
            classes.setdefault(v, set()).add("gpu")
        def builds(v, t):
            return t[3] == "any" or "any" in classes[v] or t[3] in classes[v]
        jobs = [pool.submit(compile_one, args, tmp, prog, opts, t, opt)
                for prog, opts in every for t in TARGETS if builds((prog, opts), t) for opt in t[2]]
        for j in jobs:
            program, options, name, opt, cmd, problems = j.result()
            if problems:
                failures += 1
                print("FAIL %s.cl '%s' %s %s\n  %s\n  %s" % (program, options, name, opt, cmd, "\n  ".join(problems)))
        print("%d variants (%d CPU class, %d GPU class), %d target builds: %d failed" %
              (len(every), len(variants), len(gpu), len(jobs), failures))
        over = 0
        sizes = list(pool.map(lambda v: nvptx_private_bytes(args, tmp, *v), gpu))
        for (program, options), s in zip(gpu, sizes):
            if s is None:
                continue  # the failure is reported above
            for kernel, b in sorted(s.items()):
                if kernel not in gpu_kernels[(program, options)]:
                    continue  # in the program but never made in the GPU class (e.g. a CPU-class form's kernel)
                flag = ""
                if args.private_budget and b > args.private_budget:
                    over += 1
                    flag = "  OVER the %d-byte budget" % args.private_budget
                print("gpu-class private memory: %s.cl %s '%s': %d bytes per work-item%s" %
                      (program, kernel, options, b, flag))
    return 1 if failures or over else 0


if __name__ == "__main__":
    sys.exit(main())
