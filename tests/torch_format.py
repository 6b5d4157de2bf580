"""Writers of PyTorch checkpoint files from an ordered ``{key: numpy array}``, without torch.

What each writer reproduces (official-models.md §1.1; rust-crates-and-performance.md, appendix on
PyTorch-format fixtures):

* ``write_pt_zip`` — ``torch.save`` of a state dict, torch >= 1.6 ZIP format: ``<prefix>/data.pkl``
  (pickle protocol 2 of a ``collections.OrderedDict`` carrying torch's ``_metadata`` attribute, so
  the pickle ends in a BUILD with a dict state; each value is
  ``torch._utils._rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad,
  backward_hooks)`` whose storage is the persistent id
  ``('storage', torch.FloatStorage | LongStorage | DoubleStorage, key, 'cpu', numel)``),
  ``<prefix>/byteorder`` = ``little``, ``<prefix>/data/<key>`` raw little-endian storages and
  ``<prefix>/version`` = ``3``; all members ZIP_STORED, the storages 64-byte aligned in the file as
  torch's writer does it. One tensor can be written as a transposed (non-contiguous) view.
* ``write_pt_legacy`` — the torch <= 1.5 non-zip stream: pickles of the magic number, the protocol
  version 1001 and the sys_info dict, then the state dict (persistent ids
  ``('storage', type, key, 'cpu', numel, None)``), then the list of storage keys (sorted as strings,
  as torch does), then per storage its element count (little-endian int64) and its raw bytes.
* ``write_pt_with_global`` — a ZIP-format checkpoint whose ``data.pkl`` calls an arbitrary global
  (``os.system`` …) through REDUCE. The pickle is assembled from opcodes, so writing it imports and
  runs nothing; only an unsafe *loader* would execute it.
* ``write_safetensors`` — the safetensors format by hand: 8-byte little-endian header length, the
  JSON header (``dtype`` F32/I64/F64, ``shape``, ``data_offsets`` relative to the data section,
  padded with spaces to a multiple of 8), then the data.

``write_pt_zip`` and ``write_pt_legacy`` also take ``non_contiguous_key``. ``read_pt_zip``,
``read_pt_legacy`` and ``read_safetensors`` read the fixtures back with the standard library (a
restricted unpickler that refuses every global but OrderedDict and the torch names), to check the
writers themselves.

Python's ``pickle`` emits the ``torch`` GLOBALs from stand-in modules that are put into
``sys.modules`` only while dumping, and removed again afterwards, so no other code sees a fake torch.
Only numpy and the standard library are used.
"""
from __future__ import annotations

import collections
import contextlib
import io
import json
import pickle
import struct
import sys
import types
import zipfile
from pathlib import Path

import numpy as np

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
LEGACY_PROTOCOL = 1001
LEGACY_SYS_INFO = {"protocol_version": LEGACY_PROTOCOL, "little_endian": True,
                   "type_sizes": {"short": 2, "int": 4, "long": 4}}
ALIGN = 64  # torch's zip writer aligns every record's data to 64 bytes

_STORAGE_OF = {np.dtype(np.float32): "FloatStorage", np.dtype(np.int64): "LongStorage",
               np.dtype(np.float64): "DoubleStorage"}
_SAFETENSORS_DTYPE = {np.dtype(np.float32): "F32", np.dtype(np.int64): "I64",
                      np.dtype(np.float64): "F64"}


# ------------------------------------------------------------------------- stand-in torch modules


class _Stand:
    """The stand-in ``torch`` / ``torch._utils`` modules and their objects (created per dump)."""

    def __init__(self):
        self.torch = types.ModuleType("torch")
        self.utils = types.ModuleType("torch._utils")
        self.torch._utils = self.utils
        self.storage_types = {}
        for name in sorted(set(_STORAGE_OF.values())):
            cls = type(name, (), {"__module__": "torch"})
            cls.__qualname__ = name
            setattr(self.torch, name, cls)
            self.storage_types[name] = cls

        def _rebuild_tensor_v2(*args):  # never called: only its name goes into the pickle
            raise RuntimeError("stand-in torch function")

        _rebuild_tensor_v2.__module__ = "torch._utils"
        _rebuild_tensor_v2.__qualname__ = "_rebuild_tensor_v2"
        self.utils._rebuild_tensor_v2 = _rebuild_tensor_v2
        self.rebuild = _rebuild_tensor_v2


@contextlib.contextmanager
def _fake_torch():
    stand = _Stand()
    saved = {name: sys.modules.get(name) for name in ("torch", "torch._utils")}
    sys.modules["torch"] = stand.torch
    sys.modules["torch._utils"] = stand.utils
    try:
        yield stand
    finally:
        for name, mod in saved.items():
            if mod is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = mod


class _Storage:
    """One storage: its persistent-id fields and its little-endian bytes."""

    def __init__(self, key, storage_type, data: np.ndarray):
        self.key = key
        self.storage_type = storage_type
        self.data = np.ascontiguousarray(data).reshape(-1)
        self.data = self.data.astype(self.data.dtype.newbyteorder("<"), copy=False)

    @property
    def numel(self):
        return int(self.data.size)

    def raw(self) -> bytes:
        return self.data.tobytes()


class _Tensor:
    """Pickles as ``torch._utils._rebuild_tensor_v2(storage, offset, size, stride, False, {})``."""

    def __init__(self, rebuild, storage, offset, size, stride):
        self.rebuild, self.storage = rebuild, storage
        self.offset, self.size, self.stride = offset, tuple(size), tuple(stride)

    def __reduce__(self):
        return (self.rebuild, (self.storage, self.offset, self.size, self.stride, False,
                               collections.OrderedDict()))


def _contiguous_stride(shape):
    stride, acc = [], 1
    for n in reversed(shape):
        stride.append(acc)
        acc *= n
    return tuple(reversed(stride))


def _metadata(keys):
    """torch's ``state_dict._metadata``: '' and every sub-module prefix → {'version': v}
    (BatchNorm modules are version 2, the others 1)."""
    meta = collections.OrderedDict([("", {"version": 1})])
    batchnorms = {k.rsplit(".", 1)[0] for k in keys if k.endswith(".running_mean")}
    for key in keys:
        parts = key.split(".")[:-1]
        for i in range(1, len(parts) + 1):
            prefix = ".".join(parts[:i])
            if prefix not in meta:
                meta[prefix] = {"version": 2 if prefix in batchnorms else 1}
    return meta


def _tensors(stand, state, non_contiguous_key=None, key_of=str):
    """The OrderedDict of _Tensor objects (with ``_metadata``) and the storages in tensor order."""
    if non_contiguous_key is not None and non_contiguous_key not in state:
        raise KeyError(non_contiguous_key)
    out = collections.OrderedDict()
    storages = []
    for i, (name, value) in enumerate(state.items()):
        arr = np.asarray(value)
        if arr.dtype not in _STORAGE_OF:
            raise TypeError(f"{name}: unsupported dtype {arr.dtype}")
        stype = stand.storage_types[_STORAGE_OF[arr.dtype]]
        if name == non_contiguous_key:
            if arr.ndim != 2:
                raise ValueError(f"{name}: a transposed view needs a 2-D tensor, got {arr.shape}")
            rows, cols = arr.shape
            storage = _Storage(key_of(i), stype, arr.T)  # storage holds the transpose (cols, rows)
            tensor = _Tensor(stand.rebuild, storage, 0, arr.shape, (1, rows))
        else:
            storage = _Storage(key_of(i), stype, arr)
            tensor = _Tensor(stand.rebuild, storage, 0, arr.shape, _contiguous_stride(arr.shape))
        out[name] = tensor
        storages.append(storage)
    out._metadata = _metadata(list(state))
    return out, storages


class _Pickler(pickle.Pickler):
    def __init__(self, fh, legacy):
        super().__init__(fh, protocol=2)
        self.legacy = legacy

    def persistent_id(self, obj):
        if isinstance(obj, _Storage):
            pid = ("storage", obj.storage_type, obj.key, "cpu", obj.numel)
            return pid + (None,) if self.legacy else pid
        return None


# ------------------------------------------------------------------------------------ ZIP format


def _aligned_writestr(zf: zipfile.ZipFile, name: str, data: bytes, align: int = ALIGN):
    """Write one ZIP_STORED member whose data starts at a multiple of ``align`` in the file,
    padding the local header's extra field (id 'FB', as torch's writer does)."""
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_STORED
    info.external_attr = 0o600 << 16
    offset = zf.fp.tell()
    fixed = 30 + len(name.encode("utf-8")) + 4  # local header + name + extra field header
    pad = (-(offset + fixed)) % align
    info.extra = b"FB" + struct.pack("<H", pad) + b"Z" * pad
    zf.writestr(info, data)


def _write_zip(path, prefix, members):
    path = Path(path)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, data in members:
            _aligned_writestr(zf, f"{prefix}/{name}", data)
    return path


def write_pt_zip(path, state, prefix="archive", non_contiguous_key=None) -> Path:
    """``torch.save(state_dict, path)`` in the ZIP format (torch >= 1.6).

    ``state`` maps keys to numpy arrays (float32 → FloatStorage, int64 → LongStorage, float64 →
    DoubleStorage). ``non_contiguous_key`` names one 2-D tensor to store as a transposed view
    (stride ``(1, rows)``) of a storage holding its transpose."""
    with _fake_torch() as stand:
        tensors, storages = _tensors(stand, state, non_contiguous_key)
        buf = io.BytesIO()
        _Pickler(buf, legacy=False).dump(tensors)
    members = [("data.pkl", buf.getvalue()), ("byteorder", b"little")]
    members += [(f"data/{s.key}", s.raw()) for s in storages]
    members.append(("version", b"3\n"))
    return _write_zip(path, prefix, members)


# --------------------------------------------------------------------------------- legacy format


def write_pt_legacy(path, state, non_contiguous_key=None) -> Path:
    """``torch.save(state_dict, path, _use_new_zipfile_serialization=False)`` (torch <= 1.5)."""
    with _fake_torch() as stand:
        tensors, storages = _tensors(stand, state, non_contiguous_key)
        buf = io.BytesIO()
        pickle.dump(LEGACY_MAGIC, buf, protocol=2)
        pickle.dump(LEGACY_PROTOCOL, buf, protocol=2)
        pickle.dump(LEGACY_SYS_INFO, buf, protocol=2)
        _Pickler(buf, legacy=True).dump(tensors)
    by_key = {s.key: s for s in storages}
    keys = sorted(by_key)  # torch sorts the keys as strings: '0', '1', '10', '11', …, '2', …
    pickle.dump(keys, buf, protocol=2)
    for key in keys:
        storage = by_key[key]
        buf.write(struct.pack("<q", storage.numel))
        buf.write(storage.raw())
    path = Path(path)
    path.write_bytes(buf.getvalue())
    return path


# ------------------------------------------------------------------------ a pickle with a global


def _binunicode(text: str) -> bytes:
    raw = text.encode("utf-8")
    return b"X" + struct.pack("<I", len(raw)) + raw


def global_call_pickle(module: str, name: str, args=(), key="dec_bn1.weight") -> bytes:
    """Protocol-2 pickle bytes of ``{key: module.name(*args)}`` (string args), built from opcodes:
    PROTO 2, EMPTY_DICT, key, GLOBAL 'module name', MARK args TUPLE, REDUCE, SETITEM, STOP."""
    if "\n" in module or "\n" in name:
        raise ValueError("module and name must be single-line")
    out = bytearray(b"\x80\x02}")
    out += _binunicode(key)
    out += b"c" + module.encode() + b"\n" + name.encode() + b"\n"
    out += b"("
    for arg in args:
        if not isinstance(arg, str):
            raise TypeError("only string arguments are supported")
        out += _binunicode(arg)
    out += b"tRs."
    return bytes(out)


def write_pt_with_global(path, module, name, args=(), prefix="archive") -> Path:
    """A ZIP-format checkpoint whose ``data.pkl`` is ``{'dec_bn1.weight': module.name(*args)}``
    (REDUCE of an arbitrary global such as ``os.system``). Writing it executes nothing."""
    members = [("data.pkl", global_call_pickle(module, name, args)), ("byteorder", b"little"),
               ("data/0", np.zeros(4, "<f4").tobytes()), ("version", b"3\n")]
    return _write_zip(path, prefix, members)


# ----------------------------------------------------------------------------------- safetensors


def write_safetensors(path, state, metadata=None) -> Path:
    """The safetensors format: u64 LE header length, JSON header, then the tensors' bytes."""
    header = {"__metadata__": dict(metadata if metadata is not None else {"format": "pt"})}
    blobs, offset = [], 0
    for name, value in state.items():
        arr = np.asarray(value)
        if arr.dtype not in _SAFETENSORS_DTYPE:
            raise TypeError(f"{name}: unsupported dtype {arr.dtype}")
        raw = np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
        header[name] = {"dtype": _SAFETENSORS_DTYPE[arr.dtype], "shape": list(arr.shape),
                        "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * ((-len(text)) % 8)
    path = Path(path)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<Q", len(text)))
        fh.write(text)
        for raw in blobs:
            fh.write(raw)
    return path


# ------------------------------------------------------------------------------ reading them back


class _ReadTensor:
    """What the stand-in ``_rebuild_tensor_v2`` returns when reading a fixture back (tests only)."""

    def __init__(self, storage, offset, size, stride):
        self.storage, self.offset, self.size, self.stride = storage, offset, tuple(size), tuple(stride)


def _reader_modules():
    torch = types.ModuleType("torch")
    utils = types.ModuleType("torch._utils")
    for name in sorted(set(_STORAGE_OF.values())):
        setattr(torch, name, name)
    utils._rebuild_tensor_v2 = lambda storage, offset, size, stride, grad, hooks: _ReadTensor(
        storage, offset, size, stride)
    return {"torch": torch, "torch._utils": utils}


class _SafeUnpickler(pickle.Unpickler):
    """Resolves only collections.OrderedDict and the torch names; everything else is refused."""

    def __init__(self, fh, storages):
        super().__init__(fh)
        self.storages = storages
        self.modules = _reader_modules()

    def find_class(self, module, name):
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        if module in self.modules and hasattr(self.modules[module], name):
            return getattr(self.modules[module], name)
        raise pickle.UnpicklingError(f"refused global {module}.{name}")

    def persistent_load(self, pid):
        return self.storages(pid)


_NP_OF = {"FloatStorage": np.dtype("<f4"), "LongStorage": np.dtype("<i8"),
          "DoubleStorage": np.dtype("<f8")}


def _materialise(tensors, raw_of):
    out = collections.OrderedDict()
    for name, t in tensors.items():
        _, stype, key, _, numel = t.storage[:5]
        flat = np.frombuffer(raw_of(key), _NP_OF[stype])
        assert flat.size == numel, (name, flat.size, numel)
        item = flat.itemsize
        out[name] = np.lib.stride_tricks.as_strided(
            flat[t.offset:], shape=t.size, strides=[s * item for s in t.stride]).copy()
    return out


def read_pt_zip(path):
    """Read a ``write_pt_zip`` file back with the standard library (a check of the writer)."""
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        prefix = names[0].split("/", 1)[0]
        pkl = zf.read(f"{prefix}/data.pkl")
        tensors = _SafeUnpickler(io.BytesIO(pkl), lambda pid: pid).load()
        raw = {n.split("/data/", 1)[1]: zf.read(n) for n in names if "/data/" in n}
    return _materialise(tensors, raw.__getitem__), tensors


def read_pt_legacy(path):
    """Read a ``write_pt_legacy`` file back with the standard library (a check of the writer)."""
    fh = io.BytesIO(Path(path).read_bytes())
    assert pickle.load(fh) == LEGACY_MAGIC
    assert pickle.load(fh) == LEGACY_PROTOCOL
    assert pickle.load(fh) == LEGACY_SYS_INFO
    tensors = _SafeUnpickler(fh, lambda pid: pid).load()
    keys = pickle.load(fh)
    raw = {}
    itemsize = {t.storage[2]: _NP_OF[t.storage[1]].itemsize for t in tensors.values()}
    for key in keys:
        (numel,) = struct.unpack("<q", fh.read(8))
        raw[key] = fh.read(numel * itemsize[key])
    return _materialise(tensors, raw.__getitem__), tensors


def read_safetensors(path):
    """Read a ``write_safetensors`` file back (a check of the writer)."""
    data = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n])
    body = data[8 + n:]
    np_of = {"F32": "<f4", "I64": "<i8", "F64": "<f8"}
    out = collections.OrderedDict()
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        lo, hi = entry["data_offsets"]
        out[name] = np.frombuffer(body[lo:hi], np_of[entry["dtype"]]).reshape(entry["shape"])
    return out
