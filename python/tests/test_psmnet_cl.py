"""The psmnet_cl module as `pip install .` installs it, against the reference (tests/data, as
tests/test_golden.cpp): disparity within mean 1e-3 / max 2e-2 px; bad arrays and files raise."""
import os
import pathlib
import re
import subprocess
import sys
import threading

import numpy as np
import pytest

import psmnet_cl

ROOT = pathlib.Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
SH = str(DATA / "psmnet_stackhourglass_seed1.tar")
BASIC = str(DATA / "psmnet_basic_seed1.tar")


def crop_pair():
    return psmnet_cl.imread(DATA / "crop_left.png"), psmnet_cl.imread(DATA / "crop_right.png")


def assert_reference(disparity, name):
    want = np.load(DATA / f"{name}_disp.npy")
    assert disparity.dtype == np.float32
    assert disparity.shape == want.shape
    diff = np.abs(disparity.astype(np.float64) - want)
    assert diff.mean() <= 1e-3, f"{name}: mean |d| {diff.mean()}"
    assert diff.max() <= 2e-2, f"{name}: max |d| {diff.max()}"


@pytest.fixture(scope="module")
def sh_model():
    return psmnet_cl.Model(SH, max_disparity=64)


def test_version_is_the_cmake_project_version():
    cmake = (ROOT / "CMakeLists.txt").read_text()
    assert psmnet_cl.__version__ == re.search(r"project\(psmnet_cl VERSION ([0-9.]+)", cmake).group(1)


def test_devices_lists_the_opencl_devices():
    devices = psmnet_cl.devices()
    assert devices, "no OpenCL device"
    assert [d["index"] for d in devices] == list(range(len(devices)))
    assert all(d["name"] and d["global_mem_bytes"] > 0 for d in devices)


def test_imread_is_cv2_imread_bgr():
    left, _ = crop_pair()
    assert left.shape == (250, 300, 3) and left.dtype == np.uint8 and left.flags.c_contiguous


def test_stackhourglass_uint8_bgr_equals_reference(sh_model):
    assert sh_model.architecture == "stackhourglass"
    assert_reference(sh_model.infer(*crop_pair()), "sh_small")


def test_float32_rgb_equals_reference(sh_model):
    left, right = crop_pair()
    rgb = [np.ascontiguousarray(a[:, :, ::-1]).astype(np.float32) / np.float32(255) for a in (left, right)]
    assert_reference(sh_model.infer(*rgb), "sh_small")
    # A read-only float32 of another descriptor object ('<f4' from bytes) is the same dtype.
    right_view = np.frombuffer(rgb[1].tobytes(), dtype=np.dtype("<f4")).reshape(rgb[1].shape)
    assert not right_view.flags.writeable
    assert_reference(sh_model.infer(rgb[0], right_view), "sh_small")


def test_align_corners_and_max_disparity_per_call():
    model = psmnet_cl.Model(SH, align_corners=True)  # max_disparity 192 by default, 64 for this call
    assert model.max_disparity == 192 and model.align_corners
    assert_reference(model.infer(*crop_pair(), max_disparity=64), "sh_small_ac")


def test_basic_model_equals_reference():
    model = psmnet_cl.Model(pathlib.Path(BASIC), max_disparity=64, architecture="basic", tile_cache="none")
    assert model.architecture == "basic"
    assert_reference(model.infer(*crop_pair()), "basic_small")


def test_fp16_storage_stays_within_its_bounds_and_halves_the_arena():
    fp32 = psmnet_cl.Model(SH, max_disparity=64, tile_cache="none")
    half = psmnet_cl.Model(SH, max_disparity=64, tile_cache="none", precision="fp16-storage")
    want = np.load(DATA / "sh_small_disp.npy")
    err = np.abs(half.infer(*crop_pair()) - want)
    assert err.mean() <= 2e-2 and err.max() <= 0.5  # the bounds for fp16 storage
    # At D = 192 the peak is in the 3D part, mostly half (and without the classifiers' Winograd workspace).
    ratio = half.memory(256, 320, max_disparity=192)["arena_bytes"] / fp32.memory(256, 320, max_disparity=192)["arena_bytes"]
    assert 0.4 < ratio < 0.55
    with pytest.raises(psmnet_cl.InvalidArgumentError, match="precision"):
        psmnet_cl.Model(SH, precision="fp8")


def test_infer_full_gives_disparity_and_confidence(sh_model):
    disparity, confidence = sh_model.infer_full(*crop_pair())
    assert_reference(disparity, "sh_small")
    assert confidence.shape == disparity.shape and confidence.dtype == np.float32
    # Peak softmax probability over 64 disparities: in [1/64, 1].
    assert confidence.min() >= 1 / 64 - 1e-6 and confidence.max() <= 1 + 1e-6


def test_memory_reports_the_plan(sh_model):
    m = sh_model.memory(256, 320)
    assert m["lower_bound_bytes"] > 0
    assert m["lower_bound_bytes"] <= m["arena_bytes"] <= m["unshared_bytes"]
    assert m["weights_bytes"] > 0 and m["fits_device"] and m["fit_problem"] == ""
    assert m["fits_whole"] and m["execution"] == "runs whole" and m["bands"] == 0
    # Twice the disparities: a larger cost volume.
    assert sh_model.memory(256, 320, max_disparity=128)["arena_bytes"] > m["arena_bytes"]


def test_memory_and_infer_of_an_input_beyond_the_kernels_say_what_fits(sh_model):
    # Inside the 32768-pixel limit, more than the kernels' int offsets reach: a verdict, not an op's message.
    m = sh_model.memory(20000, 20000)
    assert not m["fits_device"]
    assert "is more than the kernels can address with 32-bit offsets" in m["fit_problem"]
    assert "the largest input of this aspect ratio that fits" in m["fit_problem"]
    assert "workspace" not in m["fit_problem"]
    big = np.zeros((20000, 20000, 3), np.uint8)
    with pytest.raises(psmnet_cl.DeviceError, match="more than the kernels can address"):
        sh_model.infer(big, big)


def test_two_models_in_two_threads_give_the_reference():
    pair = crop_pair()
    results, errors = {}, []

    def run(name, path):
        try:
            results[name] = psmnet_cl.Model(path, max_disparity=64).infer(*pair)
        except Exception as e:  # reported below: an exception in a thread does not fail the test
            errors.append(e)

    threads = [threading.Thread(target=run, args=("sh_small", SH)),
               threading.Thread(target=run, args=("basic_small", BASIC))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for name, disparity in results.items():
        assert_reference(disparity, name)
    assert sorted(results) == ["basic_small", "sh_small"]


def test_the_gil_is_released_while_the_device_works(sh_model):
    pair = crop_pair()
    box = {}
    t = threading.Thread(target=lambda: box.update(d=sh_model.infer(*pair)))
    # With a switch interval this long, the worker keeps the GIL until it blocks or lets go of it. So
    # the main thread runs again after start() while the worker is alive only if infer released the GIL;
    # holding it, the worker would run to its end first.
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1000)
    try:
        t.start()
        inside_infer = t.is_alive()
        t.join()
    finally:
        sys.setswitchinterval(interval)
    assert inside_infer, "the main thread did not run while infer worked"
    assert_reference(box["d"], "sh_small")


def test_one_model_shared_by_two_threads_is_serialised(sh_model):
    pair = crop_pair()
    out = []
    threads = [threading.Thread(target=lambda: out.append(sh_model.infer(*pair))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(out) == 2
    for d in out:
        assert_reference(d, "sh_small")


# --- refused, never a crash -------------------------------------------------------------------------

def test_errors_are_one_class_per_code_under_error():
    names = ["InvalidArgumentError", "IoError", "BadImageError", "BadCheckpointError", "DeviceError", "OpenCLError"]
    classes = [getattr(psmnet_cl, n) for n in names]
    assert all(issubclass(c, psmnet_cl.Error) for c in classes)
    assert len(set(classes)) == len(names)
    assert issubclass(psmnet_cl.Error, RuntimeError)


@pytest.mark.parametrize("make, message", [
    (lambda a: a.astype(np.float64), "dtype float64"),
    (lambda a: a.astype(np.int16), "dtype int16"),
    (lambda a: (a / 255).astype(">f4"), "dtype >f4"),
    (lambda a: np.ascontiguousarray(a[:, :, 0]), r"shape \(250, 300\)"),
    (lambda a: np.concatenate([a, a[:, :, :1]], axis=2), r"shape \(250, 300, 4\)"),
    (lambda a: np.asfortranarray(a), "not C-contiguous"),
    (lambda a: np.tile(a, (1, 2, 1))[:, ::2], "not C-contiguous"),
])
def test_bad_arrays_are_refused_by_name(sh_model, make, message):
    left, right = crop_pair()
    with pytest.raises(psmnet_cl.InvalidArgumentError, match=message):
        sh_model.infer(make(left), right)
    with pytest.raises(psmnet_cl.InvalidArgumentError, match="right image"):
        sh_model.infer(left, make(right))


def test_nan_and_inf_are_refused_by_name(sh_model):
    left, right = (a.astype(np.float32) / np.float32(255) for a in crop_pair())
    left[3, 12, 0] = np.nan
    with pytest.raises(psmnet_cl.InvalidArgumentError, match=r"left image holds NaN at \(x, y\) = \(12, 3\)"):
        sh_model.infer(left, right)
    left[3, 12, 0] = 0
    right[7, 5, 2] = np.inf
    with pytest.raises(psmnet_cl.InvalidArgumentError, match="right image holds"):
        sh_model.infer_full(left, right)


def test_mismatched_pairs_and_options_are_refused(sh_model):
    left, right = crop_pair()
    with pytest.raises(psmnet_cl.InvalidArgumentError, match="differ in type"):
        sh_model.infer(left, right.astype(np.float32))
    with pytest.raises(psmnet_cl.InvalidArgumentError, match="differ in size: 300x250 vs 300x249"):
        sh_model.infer(left, np.ascontiguousarray(right[:249]))
    with pytest.raises(psmnet_cl.InvalidArgumentError, match="multiple of"):
        sh_model.infer(left, right, max_disparity=30)
    with pytest.raises(psmnet_cl.InvalidArgumentError):
        sh_model.infer(np.zeros((0, 0, 3), np.uint8), np.zeros((0, 0, 3), np.uint8))
    with pytest.raises(TypeError):  # arrays only: a list or None is pybind11's argument error
        sh_model.infer([[[1, 2, 3]]], [[[1, 2, 3]]])
    with pytest.raises(TypeError):
        sh_model.infer(None, right)
    # The model still works after every refusal.
    assert_reference(sh_model.infer(left, right), "sh_small")


def test_bad_files_and_options_raise_their_class(tmp_path):
    with pytest.raises(psmnet_cl.IoError, match="cannot open"):
        psmnet_cl.Model(tmp_path / "missing.tar")
    junk = tmp_path / "junk.tar"
    junk.write_bytes(b"not a checkpoint at all" * 10)
    with pytest.raises(psmnet_cl.BadCheckpointError):
        psmnet_cl.Model(junk)
    with pytest.raises(psmnet_cl.InvalidArgumentError, match="architecture"):
        psmnet_cl.Model(SH, architecture="resnet")
    with pytest.raises(psmnet_cl.DeviceError):
        psmnet_cl.Model(SH, device="no such device anywhere")
    cache = tmp_path / "tiles.json"
    cache.write_text("not json")
    with pytest.raises(psmnet_cl.InvalidArgumentError, match="tiles.json"):
        psmnet_cl.Model(SH, tile_cache=cache)
    with pytest.raises(psmnet_cl.BadImageError, match="cannot read an image"):
        psmnet_cl.imread(junk)


@pytest.mark.parametrize("kwargs, message", [
    (dict(max_disparity=0), "max disparity must be a positive multiple of 4, got 0"),
    (dict(max_disparity=-4), "positive multiple of 4, got -4"),
    (dict(max_disparity=40), "multiple of 16 for the stackhourglass model, got 40"),
    (dict(max_disparity=40, architecture="stackhourglass"), "multiple of 16 for the stackhourglass model, got 40"),
    (dict(max_disparity=2048), "above the supported 1024"),
])
def test_max_disparity_is_checked_by_the_constructor(kwargs, message):
    # Refused when the Model is made, not reported back (0, -4) and failing only at the first infer.
    with pytest.raises(psmnet_cl.InvalidArgumentError, match=re.escape(message)):
        psmnet_cl.Model(SH, **kwargs)
    assert psmnet_cl.Model(BASIC, max_disparity=40).max_disparity == 40  # basic takes multiples of 4


def test_weights_may_be_str_bytes_or_pathlike(tmp_path):
    for weights in (SH, SH.encode(), pathlib.Path(SH)):
        assert psmnet_cl.Model(weights, max_disparity=64).architecture == "stackhourglass"
    # A bytes path is the file's name, not "b'...'": a missing one is named as given.
    with pytest.raises(psmnet_cl.IoError, match="missing.tar"):
        psmnet_cl.Model(os.fsencode(tmp_path / "missing.tar"))
    with pytest.raises(psmnet_cl.InvalidArgumentError, match=r"weights must be a path \(str, bytes or os.PathLike\), got int"):
        psmnet_cl.Model(42)


def test_unknown_keywords_and_wrong_types_are_named(sh_model):
    with pytest.raises(TypeError, match=r"Model\(\) got an unexpected keyword argument 'max_disparty'"):
        psmnet_cl.Model(SH, max_disparty=64)
    with pytest.raises(TypeError, match=r"Model\(\): max_disparity must be an int, got str"):
        psmnet_cl.Model(SH, max_disparity="64")
    with pytest.raises(TypeError, match=r"Model\(\) got multiple values for argument 'weights'"):
        psmnet_cl.Model(SH, weights=SH)
    with pytest.raises(TypeError, match=r"Model\(\) missing required argument 'weights'"):
        psmnet_cl.Model()
    left, right = crop_pair()
    with pytest.raises(TypeError, match=r"infer\(\) got an unexpected keyword argument 'maxdisp'"):
        sh_model.infer(left, right, maxdisp=64)
    with pytest.raises(TypeError, match=r"infer_full\(\) got an unexpected keyword argument 'max_disp'"):
        sh_model.infer_full(left, right, max_disp=64)
    with pytest.raises(TypeError, match=r"memory\(\) got an unexpected keyword argument 'heigth'"):
        sh_model.memory(heigth=256, width=256)
    with pytest.raises(TypeError, match=r"infer\(\): left must be a numpy.ndarray, got list"):
        sh_model.infer([[[1, 2, 3]]], right)
    # Keywords still work, and a NumPy integer is an int.
    assert_reference(sh_model.infer(left=left, right=right, max_disparity=np.int64(64)), "sh_small")


# --- image helpers and the example ------------------------------------------------------------------

def test_colorize_ends_of_the_turbo_scale():
    c = psmnet_cl.colorize(np.array([[0, 64, -5, 1000]], np.float32), 64)
    assert c.shape == (1, 4, 3) and c.dtype == np.uint8
    # OpenCV's turbo table, BGR: entry 0 is RGB (48, 18, 59), entry 255 is RGB (122, 4, 3); out of range clamps.
    assert c[0, 0].tolist() == [59, 18, 48] and c[0, 2].tolist() == [59, 18, 48]
    assert c[0, 1].tolist() == [3, 4, 122] and c[0, 3].tolist() == [3, 4, 122]


def test_imwrite_round_trips_and_leaves_nothing_on_failure(tmp_path):
    image = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    psmnet_cl.imwrite(tmp_path / "a.png", image)
    assert np.array_equal(psmnet_cl.imread(tmp_path / "a.png"), image)
    with pytest.raises(psmnet_cl.InvalidArgumentError):
        psmnet_cl.imwrite(tmp_path / "a.unknown", image)
    with pytest.raises(psmnet_cl.IoError):
        psmnet_cl.imwrite(tmp_path / "no" / "dir" / "b.png", image)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]


def test_example_writes_the_colour_disparity(tmp_path):
    out = tmp_path / "disparity.png"
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "python" / "disparity_png.py"), SH,
                          str(DATA / "crop_left.png"), str(DATA / "crop_right.png"), str(out),
                          "--max-disparity", "64"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    written = psmnet_cl.imread(out)
    assert written.shape == (250, 300, 3)
    # The reference's disparity on the same scale: colours differ only where a value sits on a step.
    want = psmnet_cl.colorize(np.load(DATA / "sh_small_disp.npy").astype(np.float32), 64)
    assert np.mean(np.all(written == want, axis=2)) >= 0.99


def test_max_memory_runs_in_bands_as_the_whole_image():
    # 378x256 D=96, basic: the 3D part's arena is above the feature net's, so a budget below the whole image's
    # needs bands; the bands' disparity equals the whole image's.
    left, right = (np.ascontiguousarray(np.resize(a, (378, 256, 3))) for a in crop_pair())
    whole_model = psmnet_cl.Model(BASIC, max_disparity=96, tile_cache="none")
    whole = whole_model.memory(378, 256)
    budget = whole["total_bytes"] - whole["arena_bytes"] // 8
    banded_model = psmnet_cl.Model(BASIC, max_disparity=96, tile_cache="none", max_memory=budget)
    plan = banded_model.memory(378, 256)
    assert plan["fits_device"] and plan["bands"] >= 2 and plan["total_bytes"] <= budget
    assert plan["execution"].startswith("runs in ")
    err = np.abs(banded_model.infer(left, right) - whole_model.infer(left, right))
    assert err.mean() <= 1e-4 and err.max() <= 1e-3
    assert psmnet_cl.Model(BASIC, max_disparity=96, tile_cache="none", max_memory="4G").memory(378, 256)["bands"] == 0
    for bad in ("2X", "0", "1.5"):
        with pytest.raises(psmnet_cl.InvalidArgumentError, match="memory size"):
            psmnet_cl.Model(BASIC, max_memory=bad)
    with pytest.raises(TypeError):
        psmnet_cl.Model(BASIC, max_memory=1.5)
