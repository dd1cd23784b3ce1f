#!/usr/bin/env python3
"""Writes the committed seed inputs under fuzz/seeds/ (run from the repository root; numpy needed).

The checkpoint targets also get tests/data/tiny and tests/data/hostile at run time (scripts/fuzz.sh
copies them in), so only what is not already a fixture is written here:
  unpickler/  the data.pkl of the zip fixtures (the real stackhourglass/basic ones are ~60 KB each) and
              the pickle part of the legacy tiny fixture
  npy/, pfm/  small arrays in the layouts the readers accept, and near-misses of them
  calib/      Middlebury calib.txt files as published (2014, CRLF, minimal) and broken ones
The 14-21 MB real checkpoints are not seeds: too big for a fuzzer to mutate usefully.
"""
import os
import zipfile

import numpy as np

OUT = "fuzz/seeds"


def put(target, name, data):
    os.makedirs(os.path.join(OUT, target), exist_ok=True)
    with open(os.path.join(OUT, target, name), "wb") as f:
        f.write(data)


for src, name in [("tests/data/psmnet_stackhourglass_seed1.tar", "stackhourglass_data.pkl"),
                  ("tests/data/psmnet_basic_seed1.tar", "basic_data.pkl"),
                  ("tests/data/tiny/tiny_zip.tar", "tiny_zip_data.pkl"),
                  ("tests/data/tiny/tiny_proto4.tar", "tiny_proto4_data.pkl"),
                  ("tests/data/tiny/tiny_bare_state_dict.tar", "tiny_bare_data.pkl")]:
    with zipfile.ZipFile(src) as z:
        pkl = [i for i in z.namelist() if i.endswith("/data.pkl")][0]
        put("unpickler", name, z.read(pkl))
with open("tests/data/tiny/tiny_legacy.tar", "rb") as f:
    put("unpickler", "tiny_legacy_pickles.pkl", f.read())


def npy(a, version=(1, 0)):
    import io
    b = io.BytesIO()
    np.lib.format.write_array(b, a, version=version)
    return b.getvalue()


rng = np.random.default_rng(1)
put("npy", "f4_2d.npy", npy(rng.standard_normal((3, 5)).astype("<f4")))
put("npy", "f4_3d.npy", npy(rng.standard_normal((2, 3, 4)).astype("<f4")))
put("npy", "f4_1d.npy", npy(np.arange(7, dtype="<f4")))
put("npy", "f4_scalar.npy", npy(np.float32(1.5)))
put("npy", "f4_empty.npy", npy(np.zeros((0, 4), dtype="<f4")))
put("npy", "f4_v2.npy", npy(np.ones((2, 2), dtype="<f4"), version=(2, 0)))
put("npy", "f8_refused.npy", npy(np.ones((2, 2), dtype="<f8")))
put("npy", "fortran_refused.npy", npy(np.asfortranarray(np.ones((2, 3), dtype="<f4"))))


def pfm(a, scale=-1.0):
    h, w = a.shape
    dt = "<f4" if scale < 0 else ">f4"
    return f"Pf\n{w} {h}\n{scale}\n".encode() + np.flipud(a).astype(dt).tobytes()


put("pfm", "le_3x4.pfm", pfm(rng.standard_normal((3, 4)).astype("f4")))
put("pfm", "be_2x2.pfm", pfm(rng.standard_normal((2, 2)).astype("f4"), scale=1.0))
put("pfm", "le_1x1.pfm", pfm(np.ones((1, 1), dtype="f4")))
put("pfm", "color_refused.pfm", b"PF\n1 1\n-1\n" + np.ones(3, dtype="<f4").tobytes())


MB2014 = ("cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]\n"
          "cam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]\n"
          "doffs=124.343\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=270\nisint=0\n"
          "vmin=23\nvmax=245\ndyavg=0\ndymax=0\n")
put("calib", "mb2014.txt", MB2014.encode())
put("calib", "mb2014_crlf.txt", MB2014.replace("\n", "\r\n").encode())
put("calib", "minimal.txt", b"cam0=[700 0 150; 0 700 125; 0 0 1]\nbaseline=160\n")
put("calib", "spaced.txt", b"  cam0 = [ 7e2 0 1.5e2 ;0 700 125;0 0 1 ]\n\n baseline = +160.0 \ndoffs=-2.5\n")
put("calib", "no_baseline_refused.txt", b"cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]\ndoffs=124.343\n")
put("calib", "cam0_2x3_refused.txt", b"cam0=[3979.911 0 1244.772; 0 3979.911 1019.507]\nbaseline=193.001\n")
put("calib", "bad_numbers_refused.txt", b"cam0=[700 0 150; 0 700 125; 0 0 1]\nbaseline=inf\nndisp=2.5\nwidth=0x10\n")
put("calib", "not_key_value_refused.txt", b"# Middlebury\ncam0=[700 0 150; 0 700 125; 0 0 1]\nbaseline=160\n")
put("calib", "duplicate_refused.txt", b"cam0=[700 0 150; 0 700 125; 0 0 1]\nbaseline=160\nbaseline=161\n")
