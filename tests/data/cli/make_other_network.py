#!/usr/bin/env python3
"""Writes other_network.tar: a well-formed torch.save zip checkpoint of a network that is not PSMNet
(a tiny two-layer CNN), for the CLI test that a foreign checkpoint is refused by name.

Only the standard library: stand-in 'torch' modules make pickle emit exactly the globals
torch.save writes (torch._utils._rebuild_tensor_v2, torch.FloatStorage, collections.OrderedDict)."""
import collections, io, pickle, struct, sys, types, zipfile

torch = types.ModuleType("torch")
utils = types.ModuleType("torch._utils")
class FloatStorage: pass
FloatStorage.__module__ = "torch"
torch.FloatStorage = FloatStorage
def _rebuild_tensor_v2(*args): pass
_rebuild_tensor_v2.__module__ = "torch._utils"
utils._rebuild_tensor_v2 = _rebuild_tensor_v2
torch._utils = utils
sys.modules["torch"], sys.modules["torch._utils"] = torch, utils

class Storage:
    def __init__(self, key, values): self.key, self.values = key, values
class Tensor:
    def __init__(self, storage, shape):
        self.storage, self.shape = storage, shape
    def __reduce__(self):
        stride, acc = [], 1
        for d in reversed(self.shape): stride.insert(0, acc); acc *= d
        return (_rebuild_tensor_v2, (self.storage, 0, tuple(self.shape), tuple(stride), False, collections.OrderedDict()))

class Pickler(pickle.Pickler):
    def persistent_id(self, obj):
        if isinstance(obj, Storage):
            return ("storage", FloatStorage, obj.key, "cpu", len(obj.values))
        return None

def main(path):
    shapes = {"module.conv1.weight": (8, 3, 3, 3), "module.conv1.bias": (8,), "module.fc.weight": (10, 8)}
    state, storages = collections.OrderedDict(), {}
    for i, (name, shape) in enumerate(shapes.items()):
        n = 1
        for d in shape: n *= d
        s = Storage(str(i), [0.01 * (k % 7) for k in range(n)])
        storages[s.key] = s
        state[name] = Tensor(s, shape)
    buf = io.BytesIO()
    Pickler(buf, protocol=2).dump({"epoch": 1, "state_dict": state})
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
        z.writestr("other_network/data.pkl", buf.getvalue())
        for key, s in storages.items():
            z.writestr("other_network/data/" + key, struct.pack("<%df" % len(s.values), *s.values))
        z.writestr("other_network/version", "3\n")

if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "other_network.tar")
