#!/usr/bin/env python3
"""Generates the small checkpoint test files used by tests/test_checkpoint.cpp.

Standard library only (no torch, no numpy); the output is deterministic. Run from anywhere:

    python3 tests/data/make_hostile.py

It writes
  tests/data/tiny/     small *valid* checkpoints in every layout the reader supports (zip with protocol 2
                       and 4, legacy, a bare state_dict), exercising every storage type, shared storages,
                       storage offsets, non-contiguous strides, 0-d/empty tensors and a legacy storage view;
  tests/data/hostile/  malicious or malformed inputs, each of which must be refused with BadCheckpoint.

The generated files are committed so that the tests run without Python. Pickles that should be refused
are written byte by byte (pickletools opcode names in the comments); valid ones are produced by the real
pickle module against a stand-in 'torch' module, exactly the way torch.save drives pickle.

The payloads that would run a command if loaded with Python's pickle are checked here with a recording
unpickler whose find_class never returns the real callable: nothing is executed by this script either.
"""
import collections
import io
import os
import pickle
import pickletools
import random
import struct
import sys
import types
import zipfile
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
TINY = os.path.join(HERE, "tiny")
HOSTILE = os.path.join(HERE, "hostile")

# The marker a successful attack would create. tests/test_checkpoint.cpp checks that it never appears.
PWNED = "/tmp/psmnet_pwned_5f1c9e0a7b3d"
PAYLOAD = "touch " + PWNED

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
LEGACY_PROTOCOL = 1001
ZIP_DATE = (2020, 1, 1, 0, 0, 0)

# ---- a stand-in 'torch' module so that the real pickle module writes torch.save's globals ----------

torch = types.ModuleType("torch")
torch_utils = types.ModuleType("torch._utils")
torch._utils = torch_utils
sys.modules["torch"] = torch
sys.modules["torch._utils"] = torch_utils


def _never_called(*args):
    raise RuntimeError("stand-in for a torch function; never called")


for fn in ("_rebuild_tensor_v2", "_rebuild_tensor", "_rebuild_parameter"):
    f = types.FunctionType(_never_called.__code__, {}, fn)
    f.__module__ = "torch._utils"
    f.__qualname__ = fn
    setattr(torch_utils, fn, f)

# storage type name -> (struct format, element size)
STORAGE_FORMATS = {
    "FloatStorage": ("f", 4),
    "DoubleStorage": ("d", 8),
    "HalfStorage": ("e", 2),
    "LongStorage": ("q", 8),
    "IntStorage": ("i", 4),
    "ShortStorage": ("h", 2),
    "CharStorage": ("b", 1),
    "ByteStorage": ("B", 1),
    "BoolStorage": ("?", 1),
}
for name in STORAGE_FORMATS:
    setattr(torch, name, type(name, (), {"__module__": "torch"}))

# GPU-trained checkpoints (the published PSMNet releases) name torch.cuda.*Storage, location 'cuda:0'.
torch_cuda = types.ModuleType("torch.cuda")
torch.cuda = torch_cuda
sys.modules["torch.cuda"] = torch_cuda
for name in STORAGE_FORMATS:
    setattr(torch_cuda, name, type(name, (), {"__module__": "torch.cuda"}))


class Storage:
    def __init__(self, kind, key, values, declared_numel=None, cuda=False):
        self.kind, self.key, self.values, self.cuda = kind, key, list(values), cuda
        self.numel = len(self.values) if declared_numel is None else declared_numel

    def raw(self):
        fmt, _ = STORAGE_FORMATS[self.kind]
        return struct.pack("<%d%s" % (len(self.values), fmt), *self.values)


class View:
    """A legacy storage view: elements [offset, offset + size) of root."""

    def __init__(self, root, view_key, offset, size):
        self.root, self.view_key, self.offset, self.size = root, view_key, offset, size


class Tensor:
    def __init__(self, storage, offset, size, stride, v2=True, parameter=False):
        self.storage, self.offset, self.size, self.stride = storage, offset, tuple(size), tuple(stride)
        self.v2, self.parameter = v2, parameter

    def __reduce_ex__(self, protocol):
        if self.parameter:
            inner = Tensor(self.storage, self.offset, self.size, self.stride, self.v2)
            return (torch_utils._rebuild_parameter, (inner, False, collections.OrderedDict()))
        if self.v2:
            return (torch_utils._rebuild_tensor_v2,
                    (self.storage, self.offset, self.size, self.stride, False, collections.OrderedDict()))
        return (torch_utils._rebuild_tensor, (self.storage, self.offset, self.size, self.stride))


def contiguous(size):
    stride, acc = [], 1
    for s in reversed(size):
        stride.insert(0, acc)
        acc *= s
    return tuple(stride)


class TorchPickler(pickle.Pickler):
    def __init__(self, f, protocol, legacy):
        super().__init__(f, protocol=protocol)
        self.legacy = legacy
        self.storages = collections.OrderedDict()  # root key -> Storage, in first-reference order

    def persistent_id(self, obj):
        if isinstance(obj, View):
            self.storages.setdefault(obj.root.key, obj.root)
            return ("storage", getattr(torch, obj.root.kind), obj.root.key, "cpu", obj.root.numel,
                    (obj.view_key, obj.offset, obj.size))
        if isinstance(obj, Storage):
            self.storages.setdefault(obj.key, obj)
            module, location = (torch_cuda, "cuda:0") if obj.cuda else (torch, "cpu")
            pid = ("storage", getattr(module, obj.kind), obj.key, location, obj.numel)
            return pid + (None,) if self.legacy else pid
        return None


def dump_main(obj, protocol=2, legacy=False):
    buf = io.BytesIO()
    p = TorchPickler(buf, protocol, legacy)
    p.dump(obj)
    return buf.getvalue(), p.storages


def write_zip(path, archive, pkl, storages, entry_bytes=None, compression=zipfile.ZIP_STORED):
    """storages: key -> Storage; entry_bytes optionally overrides an entry's bytes."""
    entry_bytes = entry_bytes or {}
    with zipfile.ZipFile(path, "w", compression) as z:
        def put(name, data):
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = compression
            z.writestr(info, data)

        put(archive + "/data.pkl", pkl)
        for key, s in storages.items():
            put(archive + "/data/" + key, entry_bytes.get(key, s.raw()))
        put(archive + "/version", b"3\n")


def legacy_header():
    sys_info = {"protocol_version": LEGACY_PROTOCOL, "little_endian": True,
                "type_sizes": {"short": 2, "int": 4, "long": 8}}
    return (pickle.dumps(LEGACY_MAGIC, protocol=2) + pickle.dumps(LEGACY_PROTOCOL, protocol=2) +
            pickle.dumps(sys_info, protocol=2))


def write_legacy(path, obj, omit_keys=(), count_override=None):
    pkl, storages = dump_main(obj, protocol=2, legacy=True)
    keys = [k for k in storages if k not in omit_keys]
    out = legacy_header() + pkl + pickle.dumps(keys, protocol=2)
    for k in keys:
        s = storages[k]
        n = (count_override or {}).get(k, s.numel)
        out += struct.pack("<q", n) + s.raw()
    with open(path, "wb") as f:
        f.write(out)


def write(path, data):
    with open(path, "wb") as f:
        f.write(data)


# ---- valid tiny checkpoints -------------------------------------------------------------------------

def tiny_state_dict(with_view):
    s0 = Storage("FloatStorage", "0", [i * 0.5 - 3.0 for i in range(24)])
    s1 = Storage("FloatStorage", "1", [float(i * i) - 10.0 for i in range(12)])
    sd = collections.OrderedDict()
    sd["module.conv.weight"] = Tensor(s0, 0, (2, 3, 2, 2), contiguous((2, 3, 2, 2)))
    sd["module.conv.bias"] = Tensor(s0, 20, (2,), (1,))                          # shares storage '0'
    sd["module.fc.weight"] = Tensor(s1, 0, (3, 4), (1, 3))                       # transposed view
    sd["module.fc.bias"] = Tensor(s1, 1, (2,), (0,))                             # stride 0, offset 1
    sd["module.fc.row"] = Tensor(s1, 3, (1, 3), (99, 1))                         # size-1 dim, odd stride
    sd["module.bn.running_mean"] = Tensor(Storage("DoubleStorage", "2", [1.0 / 3.0, -2.5, 1e-300, 3.0]), 0, (4,), (1,))
    sd["module.bn.running_var"] = Tensor(Storage("FloatStorage", "3", [0.25, 4.0]), 0, (2,), (1,), v2=False)
    sd["module.bn.num_batches_tracked"] = Tensor(Storage("LongStorage", "4", [7]), 0, (), ())
    sd["module.half.weight"] = Tensor(
        Storage("HalfStorage", "5", [0.5, -2.0, 65504.0, 2.0 ** -24, float("inf"), -0.0, 1.0 / 3.0]), 0, (7,), (1,))
    sd["module.int.buf"] = Tensor(Storage("IntStorage", "6", [-5, 7, 123456]), 0, (3,), (1,))
    sd["module.long.buf"] = Tensor(Storage("LongStorage", "7", [-(2 ** 40), 3]), 0, (2,), (1,))
    sd["module.short.buf"] = Tensor(Storage("ShortStorage", "8", [-32768, 1234]), 0, (2,), (1,))
    sd["module.char.buf"] = Tensor(Storage("CharStorage", "9", [-128, 127]), 0, (2,), (1,))
    sd["module.byte.buf"] = Tensor(Storage("ByteStorage", "10", [255, 0, 7]), 0, (3,), (1,))
    sd["module.bool.mask"] = Tensor(Storage("BoolStorage", "11", [True, False, True]), 0, (3,), (1,))
    sd["module.empty"] = Tensor(Storage("FloatStorage", "12", []), 0, (0, 3), (3, 1))
    sd["module.scalar"] = Tensor(Storage("FloatStorage", "13", [42.5]), 0, (), ())
    sd["module.param"] = Tensor(Storage("FloatStorage", "14", [1.0, 2.0]), 0, (2,), (1,), parameter=True)
    if with_view:
        # Legacy storage view: elements [4, 12) of storage '0', tensor starting at element 1 of the view.
        sd["module.view.weight"] = Tensor(View(s0, "15", 4, 8), 1, (2, 3), (3, 1))
    sd._metadata = collections.OrderedDict([("", {"version": 1}), ("conv", {"version": 1})])  # -> BUILD
    return sd


def tiny_checkpoint(with_view=False):
    momentum = Tensor(Storage("FloatStorage", "opt0", [0.1, 0.2]), 0, (2,), (1,))
    return {
        "epoch": 3,
        "arch": "tiny",
        "state_dict": tiny_state_dict(with_view),
        "train_loss": 0.25,
        "big": 2 ** 100,
        "neg": -7,
        "nested": {"a": [1, 2.5, None, True, False, "x", (1, 2), (3,), (4, 5, 6), 70000, -2 ** 31], "b": {}},
        "optimizer": {"state": {0: {"momentum_buffer": momentum}},
                      "param_groups": [{"lr": 0.001, "params": [0, 1]}]},
    }


def make_tiny():
    os.makedirs(TINY, exist_ok=True)
    pkl, storages = dump_main(tiny_checkpoint(), protocol=2)
    write_zip(os.path.join(TINY, "tiny_zip.tar"), "tiny_zip", pkl, storages)
    pkl4, storages4 = dump_main(tiny_checkpoint(), protocol=4)
    write_zip(os.path.join(TINY, "tiny_proto4.tar"), "archive", pkl4, storages4)
    write_legacy(os.path.join(TINY, "tiny_legacy.tar"), tiny_checkpoint(with_view=True))
    # Saved from a GPU: every storage is torch.cuda.*, at 'cuda:0' (like pretrained_model_KITTI2015.tar).
    cuda_sd = collections.OrderedDict()
    cuda_sd["module.conv.weight"] = Tensor(Storage("FloatStorage", "0", [0.5, -1.5, 2.0, 4.0], cuda=True), 0, (2, 2), (2, 1))
    cuda_sd["module.bn.num_batches_tracked"] = Tensor(Storage("LongStorage", "1", [9], cuda=True), 0, (), ())
    write_legacy(os.path.join(TINY, "tiny_cuda_legacy.tar"),
                 {"state_dict": cuda_sd, "train_loss": Tensor(Storage("FloatStorage", "2", [0.75], cuda=True), 0, (), ())})
    pkl, storages = dump_main({"state_dict": cuda_sd}, protocol=2)
    write_zip(os.path.join(TINY, "tiny_cuda_zip.tar"), "cuda", pkl, storages)
    # No 'state_dict' key: the top-level object is the state_dict itself (torch.save(model.state_dict())).
    plain = tiny_state_dict(False)
    pkl, storages = dump_main(plain, protocol=2)
    write_zip(os.path.join(TINY, "tiny_bare_state_dict.tar"), "bare", pkl, storages)


# ---- hostile inputs ---------------------------------------------------------------------------------

def binunicode(s):
    b = s.encode()
    return b"X" + struct.pack("<I", len(b)) + b


def short_binunicode(s):
    b = s.encode()
    return b"\x8c" + bytes([len(b)]) + b


PROTO2 = b"\x80\x02"


def os_system_pickle():
    # PROTO 2; GLOBAL 'os system'; BINUNICODE cmd; TUPLE1; REDUCE; STOP
    return PROTO2 + b"cos\nsystem\n" + binunicode(PAYLOAD) + b"\x85R."


def builtins_eval_pickle():
    # Protocol 4 with STACK_GLOBAL: builtins.eval("__import__('os').system('touch ...')")
    body = (short_binunicode("builtins") + b"\x94" + short_binunicode("eval") + b"\x94" + b"\x93\x94" +
            binunicode("__import__('os').system(%r)" % PAYLOAD) + b"\x94" + b"\x85\x94R\x94.")
    return b"\x80\x04\x95" + struct.pack("<Q", len(body)) + body


def subprocess_popen_pickle():
    # GLOBAL 'subprocess Popen'; MARK EMPTY_LIST MARK 'touch' path APPENDS TUPLE? -> Popen(['touch', path])
    return (PROTO2 + b"csubprocess\nPopen\n" + b"]" + b"(" + binunicode("touch") + binunicode(PWNED) + b"e" +
            b"\x85R.")


def posix_system_pickle():
    # A checkpoint-shaped dict whose state_dict value is posix.system(cmd).
    return (PROTO2 + b"}(" + binunicode("epoch") + b"K\x01" + binunicode("state_dict") + b"}" +
            binunicode("w") + b"cposix\nsystem\n" + binunicode(PAYLOAD) + b"\x85Rs" + b"u.")


def hostile_tensor_zip(path, size, stride, offset=0, numel=16, entry_numel=None):
    s = Storage("FloatStorage", "0", [float(i) for i in range(numel)])
    sd = collections.OrderedDict([("module.w", Tensor(s, offset, size, stride))])
    pkl, storages = dump_main({"epoch": 1, "state_dict": sd}, protocol=2)
    entry = {}
    if entry_numel is not None:
        entry["0"] = struct.pack("<%df" % entry_numel, *[0.0] * entry_numel)
    write_zip(path, "hostile", pkl, storages, entry)


def tiny_png():
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = b"".join(b"\x00" + bytes([255, 0, 0, 0, 255, 0]) for _ in range(2))  # 2x2 RGB, filter 0
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 2, 8, 2, 0, 0, 0)) +
            chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def ordered_dict_work_pickle():
    # A list of 50k pairs (all the same memoised pair), then OrderedDict(list) called 1000 times with
    # memoised arguments: cheap to write, ~50M steps to run.
    pair = b"(" + b"K\x01" + b"K\x02" + b"tq\x01"
    items = b"]q\x02" + pair + b"a" + b"h\x01a" * 49999
    args = b"\x85q\x03"
    calls = b"0" + (b"h\x00h\x03R0" * 1000)
    return PROTO2 + b"ccollections\nOrderedDict\nq\x00" + items + args + calls + b"N."


class Recorder(pickle.Unpickler):
    """Shows what a payload would call, without ever resolving a real global."""

    def __init__(self, data):
        super().__init__(io.BytesIO(data))
        self.calls = []

    def find_class(self, module, name):
        def record(*args):
            self.calls.append((module + "." + name, args))
            return None
        return record


def check_payload(data, expected_global):
    pickletools.dis(data, out=io.StringIO())  # well-formed
    r = Recorder(data)
    r.load()
    assert r.calls and r.calls[0][0] == expected_global, r.calls
    assert PWNED in repr(r.calls[0][1]), r.calls


def make_hostile():
    os.makedirs(HOSTILE, exist_ok=True)
    h = lambda name: os.path.join(HOSTILE, name)

    # Code execution attempts: each would run `touch PWNED` under Python's pickle.load.
    check_payload(os_system_pickle(), "os.system")
    write(h("os_system.pkl"), os_system_pickle())
    check_payload(builtins_eval_pickle(), "builtins.eval")
    write(h("builtins_eval.pkl"), builtins_eval_pickle())
    check_payload(subprocess_popen_pickle(), "subprocess.Popen")
    write(h("subprocess_popen.pkl"), subprocess_popen_pickle())
    check_payload(posix_system_pickle(), "posix.system")
    write_zip(h("posix_system.tar"), "evil", posix_system_pickle(), {})
    # The same payload after a valid legacy header (magic, protocol, sys_info), as the main object.
    legacy_main = posix_system_pickle().replace(b"cposix\n", b"cos\n")
    check_payload(legacy_main, "os.system")
    write(h("os_system_legacy.tar"), legacy_header() + legacy_main)
    # Globals that are PyTorch's own but not needed for a state_dict are refused as well.
    write(h("torch_load_from_bytes.pkl"), PROTO2 + b"ctorch.storage\n_load_from_bytes\n" + b"C\x01x\x85R.")
    # Opcodes that import and call by themselves (INST, OBJ) are not implemented at all.
    write(h("inst_opcode.pkl"), PROTO2 + b"(" + binunicode(PAYLOAD) + b"ios\nsystem\n.")
    # Calling an allow-listed storage type is not allowed either.
    write(h("reduce_storage_type.pkl"), PROTO2 + b"ctorch\nFloatStorage\n" + b"K\x10\x85R.")

    # Storages and tensors that do not fit.
    hostile_tensor_zip(h("numel_exceeds_entry.tar"), (1000,), (1,), numel=1000, entry_numel=4)
    hostile_tensor_zip(h("negative_size.tar"), (-1, 4), (4, 1))
    hostile_tensor_zip(h("negative_stride.tar"), (4, 4), (4, -1), offset=3)
    hostile_tensor_zip(h("negative_offset.tar"), (4,), (1,), offset=-2)
    hostile_tensor_zip(h("stride_past_storage.tar"), (4, 4), (4, 2))
    hostile_tensor_zip(h("size_overflow.tar"), (2 ** 32, 2 ** 32, 2 ** 32), (1, 1, 1))
    hostile_tensor_zip(h("broadcast_view.tar"), (1 << 20,), (0,))  # 1M elements out of a 16-element storage
    # A storage key that has no zip entry.
    s = Storage("FloatStorage", "0", [1.0])
    pkl, _ = dump_main({"state_dict": {"w": Tensor(s, 0, (1,), (1,))}})
    write_zip(h("missing_storage.tar"), "hostile", pkl, {})
    # Legacy: storage absent from the key list / element count disagreeing with the pickle.
    write_legacy(h("legacy_missing_storage.tar"), {"state_dict": {"w": Tensor(s, 0, (1,), (1,))}}, omit_keys=("0",))
    write_legacy(h("legacy_bad_count.tar"), {"state_dict": {"w": Tensor(s, 0, (1,), (1,))}}, count_override={"0": 5})
    # Legacy magic number missing (a plain pickle of a dict).
    write(h("no_magic.pkl"), pickle.dumps({"state_dict": {}}, protocol=2))

    # Not checkpoints.
    rng = random.Random(1234)
    noise = bytearray(rng.getrandbits(8) for _ in range(4096))
    noise[0] = 0x17  # neither 'P' nor PROTO
    write(h("random.bin"), bytes(noise))
    write(h("empty.tar"), b"")
    write(h("image.png"), tiny_png())
    pkl, storages = dump_main({"epoch": 1, "model": "resnet"})
    write_zip(h("no_state_dict.tar"), "hostile", pkl, storages)
    pkl, storages = dump_main([1, 2, 3])
    write_zip(h("not_a_dict.tar"), "hostile", pkl, storages)
    with zipfile.ZipFile(h("zip_no_folder.tar"), "w", zipfile.ZIP_STORED) as z:
        z.writestr(zipfile.ZipInfo("data.pkl", date_time=ZIP_DATE), pickle.dumps({}, protocol=2))

    # Malformed pickles.
    write(h("deep_nesting.pkl"), PROTO2 + b"(]" * 100000 + b".")
    write(h("memo_out_of_range.pkl"), PROTO2 + b"]q\x00h\x05.")
    write(h("huge_binunicode.pkl"), PROTO2 + b"X\xf0\xff\xff\xffabc")
    write(h("huge_binbytes8.pkl"), PROTO2 + b"\x8e" + struct.pack("<Q", 2 ** 63) + b"abc")
    write(h("unknown_opcode.pkl"), PROTO2 + b"\xff.")
    write(h("stack_underflow.pkl"), PROTO2 + b"R.")
    write(h("no_stop.pkl"), PROTO2 + b"]]]")
    # A list that contains itself, used as the state_dict: must be refused, not looped over.
    write(h("cycle.pkl"), legacy_header() + PROTO2 + b"}" + binunicode("state_dict") + b"]q\x01h\x01as." + PROTO2 + b"].")
    write(h("ordered_dict_work.pkl"), ordered_dict_work_pickle())

    # Compressed records (torch.save never compresses; a deflated record could claim ~1000x its size).
    s = Storage("FloatStorage", "0", [0.0] * 4096)
    pkl, storages = dump_main({"state_dict": {"w": Tensor(s, 0, (4096,), (1,))}})
    write_zip(h("zip_deflated.tar"), "hostile", pkl, storages, compression=zipfile.ZIP_DEFLATED)

    # A zip whose storage bytes fail their CRC (one flipped byte in data/0).
    s = Storage("FloatStorage", "0", [float(i) for i in range(16)])
    pkl, storages = dump_main({"state_dict": {"w": Tensor(s, 0, (16,), (1,))}})
    path = h("zip_bad_crc.tar")
    write_zip(path, "hostile", pkl, storages)
    data = bytearray(open(path, "rb").read())
    marker = b"hostile/data/0"
    pos = data.index(marker) + len(marker)  # local header name, then the (empty) extra field, then data
    data[pos + 5] ^= 0x40
    write(path, bytes(data))


if __name__ == "__main__":
    make_tiny()
    make_hostile()
    total = 0
    for d in (TINY, HOSTILE):
        for name in sorted(os.listdir(d)):
            total += os.path.getsize(os.path.join(d, name))
    print("wrote %s and %s (%d bytes in all)" % (TINY, HOSTILE, total))
