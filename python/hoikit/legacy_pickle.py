"""Writes model dicts in the legacy SMPL/MANO ``.pkl`` form (official-models.md §7.1), for tests:
a Python 2 protocol-2 pickle whose strings are Python 2 ``str`` (latin-1 bytes), whose model
arrays are chumpy objects (a ``chumpy.ch.Ch`` leaf holding ``x``; ``shapedirs`` a
``chumpy.reordering.Select`` of one) and whose ``J_regressor`` is a ``scipy.sparse.csc_matrix``.
chumpy and scipy are not needed: stand-in classes pickle under the real names with the state
those classes store."""
from __future__ import annotations

import io
import pickle
import struct
from pathlib import Path

import numpy as np


class _Stand:
    """An object that pickles as an instance of `module.name` with `state` (NEWOBJ + BUILD)."""

    def __init__(self, module, name, state):
        self.module, self.name, self.state = module, name, state


def _chumpy_state(extra):
    return {**extra, "_dirty_vars": set(), "_itr": None, "_depends_on_deps": {}}


def chumpy_leaf(x) -> _Stand:
    return _Stand("chumpy.ch", "Ch", _chumpy_state({"x": np.asarray(x, np.float64)}))


def chumpy_select(x) -> _Stand:
    """`x` as chumpy stores a reshaped view: a Select of a flat leaf."""
    x = np.asarray(x, np.float64)
    idxs = np.arange(x.size, dtype=np.int64)
    return _Stand("chumpy.reordering", "Select",
                  _chumpy_state({"a": chumpy_leaf(x.ravel()), "idxs": idxs, "preferred_shape": x.shape}))


def csc_matrix(dense) -> _Stand:
    dense = np.asarray(dense, np.float64)
    cols = [np.nonzero(dense[:, c])[0] for c in range(dense.shape[1])]
    indptr = np.concatenate([[0], np.cumsum([len(c) for c in cols])]).astype(np.int32)
    indices = np.concatenate(cols).astype(np.int32) if cols else np.zeros(0, np.int32)
    data = np.concatenate([dense[c, i] for i, c in enumerate(cols)]) if cols else np.zeros(0)
    return _Stand("scipy.sparse.csc", "csc_matrix",
                  {"_shape": dense.shape, "data": data, "indices": indices, "indptr": indptr, "maxprint": 50})


class _Py2Pickler(pickle._Pickler):
    """Protocol 2 as Python 2 wrote it: text and raw bytes both as `str` (SHORT_BINSTRING/BINSTRING)."""

    dispatch = pickle._Pickler.dispatch.copy()

    def _save_py2_str(self, data: bytes, obj):
        n = len(data)
        self.write(pickle.SHORT_BINSTRING + bytes([n]) + data if n < 256 else pickle.BINSTRING + struct.pack("<i", n) + data)
        self.memoize(obj)

    def save_str(self, obj):
        self._save_py2_str(obj.encode("latin-1"), obj)

    def save_bytes(self, obj):
        self._save_py2_str(bytes(obj), obj)

    def save_stand(self, obj):
        self.write(pickle.GLOBAL + f"{obj.module}\n{obj.name}\n".encode() + pickle.EMPTY_TUPLE + pickle.NEWOBJ)
        self.memoize(obj)
        self.save(obj.state)
        self.write(pickle.BUILD)

    dispatch[str] = save_str
    dispatch[bytes] = save_bytes
    dispatch[_Stand] = save_stand


def dumps(obj) -> bytes:
    buf = io.BytesIO()
    _Py2Pickler(buf, protocol=2).dump(obj)
    return buf.getvalue()


def write_mano_pkl(path, arrays: dict) -> Path:
    """A MANO model dict (as `testbody.build_test_mano` makes) in the official ``.pkl`` form."""
    as_chumpy = {"v_template", "posedirs", "weights", "J"}
    out = {}
    for key, value in arrays.items():
        if key == "shapedirs":
            out[key] = chumpy_select(value)
        elif key == "J_regressor":
            out[key] = csc_matrix(value)
        elif key in as_chumpy:
            out[key] = chumpy_leaf(value)
        elif np.asarray(value).dtype.kind in "US":
            out[key] = str(np.asarray(value))  # bs_style, bs_type are plain strings
        else:
            out[key] = np.asarray(value)
    path = Path(path)
    path.write_bytes(dumps(out))
    return path
