#!/usr/bin/env python3
"""Writes small torch checkpoints in the legacy (non-zip) and zip formats,
without PyTorch, for tests/convert_torch_pt.rs.

  python3 tests/tools/make_torch_fixture.py legacy OUT.pt
  python3 tests/tools/make_torch_fixture.py zip OUT.pt

The files hold an OrderedDict, as torch.save(state_dict) writes it:
- "a.weight" [2, 3]: a transposed view (stride (1, 2)) of a contiguous
  [3, 2] storage, the layout of `w.t()`;
- "b.bias" [4]: a slice that starts 3 elements into a shared storage of 8;
- "c.weight" [2, 2, 1, 1]: contiguous, in the same shared storage at 0;
- "d.num_batches_tracked" []: an int64 scalar.
Value of element i of storage s: s * 100 + i + 0.25 (exact in float32).
`torch.load` reads them (checked once with torch 2.15); the expected
row-major values are printed as JSON on stdout.

The pickles name torch's globals (`torch._utils._rebuild_tensor_v2`,
`torch.FloatStorage`, ...) through stand-in modules registered in
sys.modules, so pickle writes the same opcodes torch.save does.
"""
import collections
import io
import json
import pickle
import struct
import sys
import types
import zipfile
from array import array

torch = types.ModuleType("torch")
utils = types.ModuleType("torch._utils")
torch._utils = utils
sys.modules["torch"], sys.modules["torch._utils"] = torch, utils


def _rebuild_tensor_v2(*args):
    raise AssertionError("never called when writing")


_rebuild_tensor_v2.__module__ = "torch._utils"
utils._rebuild_tensor_v2 = _rebuild_tensor_v2


class FloatStorage:
    pass


class LongStorage:
    pass


for cls in (FloatStorage, LongStorage):
    cls.__module__ = "torch"
    setattr(torch, cls.__name__, cls)


class Storage:
    def __init__(self, key, cls, values, elem_code):
        self.key, self.cls, self.values, self.code = key, cls, values, elem_code


class Tensor:
    def __init__(self, storage, offset, size, stride):
        self.storage, self.offset, self.size, self.stride = storage, offset, size, stride

    def __reduce__(self):
        return (_rebuild_tensor_v2, (self.storage, self.offset, self.size, self.stride, False,
                                     collections.OrderedDict()))


S0 = Storage("0", FloatStorage, [0 * 100 + i + 0.25 for i in range(6)], "f")
S1 = Storage("1", FloatStorage, [1 * 100 + i + 0.25 for i in range(8)], "f")
S2 = Storage("2", LongStorage, [7], "q")
STATE = collections.OrderedDict([
    ("a.weight", Tensor(S0, 0, (2, 3), (1, 2))),
    ("b.bias", Tensor(S1, 3, (4,), (1,))),
    ("c.weight", Tensor(S1, 0, (2, 2, 1, 1), (2, 1, 1, 1))),
    ("d.num_batches_tracked", Tensor(S2, 0, (), ())),
])
EXPECTED = {
    "a.weight": [[S0.values[r + 2 * c] for c in range(3)] for r in range(2)],
    "b.bias": S1.values[3:7],
    "c.weight": S1.values[0:4],
}


class Pickler(pickle.Pickler):
    def __init__(self, f, legacy):
        super().__init__(f, protocol=2)
        self.legacy = legacy

    def persistent_id(self, obj):
        if isinstance(obj, Storage):
            n = len(obj.values)
            if self.legacy:
                return ("storage", obj.cls, obj.key, "cpu", n, None)
            return ("storage", obj.cls, obj.key, "cpu", n)
        return None


def storage_bytes(s):
    return array(s.code, s.values).tobytes()


def legacy(path):
    f = io.BytesIO()
    for v in (0x1950A86A20F9469CFC6C, 1001,
              {"protocol_version": 1001, "little_endian": True,
               "type_sizes": {"short": 2, "int": 4, "long": 4}}):
        pickle.dump(v, f, protocol=2)
    Pickler(f, True).dump(STATE)
    pickle.dump(["0", "1", "2"], f, protocol=2)
    for s in (S0, S1, S2):
        f.write(struct.pack("<q", len(s.values)))
        f.write(storage_bytes(s))
    open(path, "wb").write(f.getvalue())


def zipped(path):
    f = io.BytesIO()
    Pickler(f, False).dump(STATE)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
        z.writestr("fixture/data.pkl", f.getvalue())
        for s in (S0, S1, S2):
            z.writestr(f"fixture/data/{s.key}", storage_bytes(s))
        z.writestr("fixture/version", "3\n")


if __name__ == "__main__":
    kind, out = sys.argv[1], sys.argv[2]
    {"legacy": legacy, "zip": zipped}[kind](out)
    print(json.dumps(EXPECTED))
