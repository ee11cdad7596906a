#!/usr/bin/env python3
"""Convert a PyTorch checkpoint (.pt / .pth) into safetensors without PyTorch.

  python3 tools/convert_torch_pt.py IN.pt OUT.safetensors [--keep-int]

Standard library only (no torch, no numpy). Reads both formats torch.save
writes:
- the legacy format (torch < 1.6, or `_use_new_zipfile_serialization=False`):
  five pickles in a row (magic number, protocol 1001, system info, the object
  with persistent ids for its storages, the sorted storage keys), then each
  storage as an 8-byte little-endian element count and its raw bytes;
- the zip format (torch >= 1.6): `*/data.pkl` plus one entry per storage in
  `*/data/`.

Only tensors, dicts (OrderedDict), lists, tuples, numbers and strings are
unpickled; any other global (a pickled module, a custom class) is refused
with an error naming it. Every tensor honours its size, stride and storage
offset (tensors stored with transposed strides come out right), and is
written contiguous, in row-major order, as float32 under its original name
(nested dicts join their keys with "."; a top-level {"state_dict": ...} is
unwrapped). Integer tensors (e.g. batch norm's `num_batches_tracked`) are
dropped unless --keep-int, which writes them as int64.

The output is written to a temporary file beside OUT and renamed, so a
failed conversion never leaves a partial OUT. Errors name the file and
exit with status 2.
"""
import collections
import io
import json
import os
import pickle
import struct
import sys
import tempfile
import zipfile
from array import array

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
LEGACY_PROTOCOL = 1001

# Storage class name -> (dtype name, element size, array typecode or None).
STORAGE_TYPES = {
    "FloatStorage": ("float32", 4, "f"),
    "DoubleStorage": ("float64", 8, "d"),
    "HalfStorage": ("float16", 2, None),
    "BFloat16Storage": ("bfloat16", 2, None),
    "LongStorage": ("int64", 8, "q"),
    "IntStorage": ("int32", 4, "i"),
    "ShortStorage": ("int16", 2, "h"),
    "CharStorage": ("int8", 1, "b"),
    "ByteStorage": ("uint8", 1, "B"),
    "BoolStorage": ("bool", 1, "B"),
}
DTYPE_NAMES = {v[0]: k for k, v in STORAGE_TYPES.items()}  # torch.float32 -> FloatStorage


class ConvertError(Exception):
    """A problem with the input file; the message says what and where."""


class StorageType:
    def __init__(self, name):
        self.name = name
        self.dtype, self.elem, self.code = STORAGE_TYPES[name]


class StorageRef:
    """A storage named by a persistent id; its bytes are attached later."""

    def __init__(self, key, stype, numel):
        self.key, self.stype, self.numel = key, stype, numel
        self.data = None  # bytes once read
        self.base, self.offset = None, 0  # legacy views share a root storage


class TensorRef:
    def __init__(self, storage, offset, size, stride):
        self.storage, self.offset = storage, int(offset)
        self.size, self.stride = tuple(int(s) for s in size), tuple(int(s) for s in stride)


def _rebuild_tensor(storage, storage_offset, size, stride, *rest):
    if not isinstance(storage, StorageRef):
        raise ConvertError(f"a tensor's storage is {type(storage).__name__}, not a storage")
    return TensorRef(storage, storage_offset, size, stride)


def _rebuild_parameter(data, *rest):
    return data


class _DtypeMarker:
    def __init__(self, name):
        self.name = name


ALLOWED = {
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("torch._utils", "_rebuild_tensor"): _rebuild_tensor,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
    ("builtins", "set"): set,
}


class _Unpickler(pickle.Unpickler):
    def __init__(self, f, storages):
        super().__init__(f)
        self.storages = storages  # key -> StorageRef, shared by the whole file

    def find_class(self, module, name):
        if (module, name) in ALLOWED:
            return ALLOWED[(module, name)]
        if module == "torch" and name in STORAGE_TYPES:
            return StorageType(name)
        if module == "torch" and name in ("float32", "float64", "float16", "int64", "int32", "uint8", "bool"):
            return _DtypeMarker(name)
        raise ConvertError(
            f"refusing the pickled global {module}.{name}: only tensors and plain containers are converted "
            "(a whole pickled module or a custom class needs PyTorch: save its state_dict() instead)"
        )

    def persistent_load(self, pid):
        if not isinstance(pid, tuple) or not pid or pid[0] != "storage":
            raise ConvertError(f"unknown persistent id {pid!r:.80}")
        stype = pid[1]
        if isinstance(stype, _DtypeMarker):  # newer zip files: ('storage', UntypedStorage-ish, key, loc, numel)
            stype = StorageType(DTYPE_NAMES.get(stype.name, "FloatStorage"))
        if not isinstance(stype, StorageType):
            raise ConvertError(f"storage of unknown type {stype!r:.80}")
        key, numel = str(pid[2]), int(pid[4])
        view = pid[5] if len(pid) > 5 else None
        root = self.storages.get(key)
        if root is None:
            root = StorageRef(key, stype, numel)
            self.storages[key] = root
        if view is None:
            return root
        view_key, offset, view_size = view  # legacy storage views (torch < 0.4)
        v = self.storages.get(str(view_key))
        if v is None:
            v = StorageRef(str(view_key), stype, int(view_size))
            v.base, v.offset = root, int(offset)
            self.storages[str(view_key)] = v
        return v


def _load_pickle(f, storages, what):
    try:
        return _Unpickler(f, storages).load()
    except ConvertError:
        raise
    except EOFError:
        raise ConvertError(f"truncated: the file ends inside {what}")
    except Exception as e:  # pickle.UnpicklingError, struct errors, ...
        if "truncated" in str(e):
            raise ConvertError(f"truncated: the file ends inside {what}")
        raise ConvertError(f"not a readable torch checkpoint ({what}: {type(e).__name__}: {e})")


def _read_legacy(f, size):
    storages = {}
    magic = _load_pickle(f, storages, "the magic number")
    if magic != LEGACY_MAGIC:
        raise ConvertError("not a torch checkpoint: wrong magic number")
    proto = _load_pickle(f, storages, "the protocol version")
    if proto != LEGACY_PROTOCOL:
        raise ConvertError(f"unsupported legacy protocol {proto!r} (expected {LEGACY_PROTOCOL})")
    sys_info = _load_pickle(f, storages, "the system info")
    little = not isinstance(sys_info, dict) or sys_info.get("little_endian", True)
    obj = _load_pickle(f, storages, "the pickled object")
    keys = _load_pickle(f, storages, "the storage keys")
    if not isinstance(keys, list):
        raise ConvertError("not a torch checkpoint: the storage key list is missing")
    for key in keys:
        s = storages.get(str(key))
        if s is None:
            raise ConvertError(f"storage {key!r} is listed but no tensor uses it")
        head = f.read(8)
        if len(head) < 8:
            raise ConvertError(f"truncated: the file ends before storage {key!r}")
        (numel,) = struct.unpack("<q" if little else ">q", head)
        nbytes = numel * s.stype.elem
        if numel < 0 or nbytes > size - f.tell():
            raise ConvertError(
                f"truncated: storage {key!r} needs {max(nbytes, 0)} bytes, {size - f.tell()} are left"
            )
        s.numel = numel
        s.data = f.read(nbytes)
    return obj, storages, little


def _read_zip(path):
    try:
        z = zipfile.ZipFile(path)
    except zipfile.BadZipFile as e:
        raise ConvertError(f"a broken zip-format torch checkpoint: {e}")
    with z:
        pkls = [n for n in z.namelist() if n.endswith("/data.pkl") or n == "data.pkl"]
        if not pkls:
            raise ConvertError("a zip file without data.pkl: not a torch checkpoint")
        prefix = pkls[0][: -len("data.pkl")]
        storages = {}
        try:
            raw = z.read(pkls[0])
        except Exception as e:
            raise ConvertError(f"cannot read {pkls[0]}: {e}")
        obj = _load_pickle(io.BytesIO(raw), storages, pkls[0])
        for key, s in storages.items():
            if s.base is not None:
                continue
            name = f"{prefix}data/{key}"
            try:
                s.data = z.read(name)
            except KeyError:
                raise ConvertError(f"storage {key!r} is missing from the archive ({name})")
            except Exception as e:
                raise ConvertError(f"cannot read {name}: {e}")
            s.numel = len(s.data) // s.stype.elem
    return obj, storages, True


def _values(t, little):
    """The tensor's elements in row-major order: (list or array, dtype)."""
    s = t.storage
    base_off = 0
    while s.base is not None:
        base_off += s.offset
        s = s.base
    if s.data is None:
        raise ConvertError(f"storage {s.key!r} has no data in the file")
    st = s.stype
    if st.code is None:
        raise ConvertError(f"dtype {st.dtype} is not supported by this converter (float32/64, integers)")
    flat = array(st.code)
    flat.frombytes(s.data[: (len(s.data) // st.elem) * st.elem])
    if little != (sys.byteorder == "little"):
        flat.byteswap()
    n = 1
    for d in t.size:
        n *= d
    start = base_off + t.offset
    if n == 0:
        return array(st.code), st.dtype
    if any(d < 0 for d in t.size) or any(x < 0 for x in t.stride) or len(t.size) != len(t.stride):
        raise ConvertError(f"bad size {t.size} / stride {t.stride}")
    last = start + sum((d - 1) * x for d, x in zip(t.size, t.stride))
    if start < 0 or last >= len(flat):
        raise ConvertError(
            f"size {t.size}, stride {t.stride} and offset {start} reach element {last} "
            f"of a storage of {len(flat)}"
        )
    contiguous, acc = True, 1
    for d, x in zip(reversed(t.size), reversed(t.stride)):
        if d != 1 and x != acc:
            contiguous = False
        acc *= d
    if contiguous:
        return flat[start : start + n], st.dtype
    out = array(st.code, bytes(n * st.elem))
    # Row-major walk over the index space with a running storage offset.
    idx = [0] * len(t.size)
    pos = start
    for i in range(n):
        out[i] = flat[pos]
        k = len(t.size) - 1
        while k >= 0:
            idx[k] += 1
            pos += t.stride[k]
            if idx[k] < t.size[k]:
                break
            pos -= t.stride[k] * t.size[k]
            idx[k] = 0
            k -= 1
    return out, st.dtype


def _flatten(obj, prefix, out):
    if isinstance(obj, TensorRef):
        out[prefix] = obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _flatten(v, f"{prefix}.{i}" if prefix else str(i), out)


def read_tensors(path):
    """{name: (shape, dtype, values)} of every tensor in a torch checkpoint."""
    try:
        size = os.path.getsize(path)
        f = open(path, "rb")
    except OSError as e:
        raise ConvertError(f"cannot read: {e.strerror}")
    with f:
        head = f.read(4)
        f.seek(0)
        if head[:2] == b"PK":
            obj, _, little = _read_zip(path)
        elif head[:1] == b"\x80":
            obj, _, little = _read_legacy(f, size)
        else:
            raise ConvertError("not a torch checkpoint (it starts with neither a pickle nor a zip header)")
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    refs = {}
    _flatten(obj, "", refs)
    if not refs:
        raise ConvertError("the checkpoint holds no tensors")
    out = {}
    for name, t in refs.items():
        try:
            vals, dtype = _values(t, little)
        except ConvertError as e:
            raise ConvertError(f"tensor {name}: {e}")
        out[name] = (list(t.size), dtype, vals)
    return out


def safetensors_bytes(tensors, metadata=None):
    """Serialises {name: (shape, "F32"|"I64", array)} in name order."""
    header, blobs, off = {}, [], 0
    for name in sorted(tensors):
        shape, dt, vals = tensors[name]
        b = vals.tobytes() if sys.byteorder == "little" else _swapped(vals)
        header[name] = {"dtype": dt, "shape": shape, "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + b"".join(blobs)


def _swapped(vals):
    c = array(vals.typecode, vals)
    c.byteswap()
    return c.tobytes()


def write_atomic(path, data):
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=".safetensors")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def convert(src, dst, keep_int=False, metadata=None):
    """Converts src to dst; returns (written names, dropped names)."""
    tensors = read_tensors(src)
    out, dropped = {}, []
    for name, (shape, dtype, vals) in tensors.items():
        if dtype in ("float32", "float64"):
            out[name] = (shape, "F32", vals if vals.typecode == "f" else array("f", vals))
        elif keep_int and dtype in ("int64", "int32", "int16", "int8", "uint8", "bool"):
            out[name] = (shape, "I64", array("q", vals))
        else:
            dropped.append(name)
    if not out:
        raise ConvertError("no floating-point tensors to write")
    meta = {"source": os.path.basename(src)}
    meta.update(metadata or {})
    write_atomic(dst, safetensors_bytes(out, meta))
    return sorted(out), sorted(dropped)


def main(argv):
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", help="torch checkpoint (.pt/.pth), legacy or zip format")
    ap.add_argument("dst", help="safetensors file to write")
    ap.add_argument("--keep-int", action="store_true", help="also write integer tensors (as int64)")
    a = ap.parse_args(argv)
    try:
        written, dropped = convert(a.src, a.dst, a.keep_int)
    except ConvertError as e:
        print(f"error: {a.src}: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {a.dst}: cannot write: {e.strerror or e}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} tensors to {a.dst}" + (f" (dropped {len(dropped)} integer tensors)" if dropped else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
