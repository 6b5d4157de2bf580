"""Triangle meshes from OBJ and glTF/GLB files, and their statistics (``hoikit-core``'s ``mesh``).

Coordinates are returned as stored (metres; glTF is Y-up), glTF nodes in world coordinates.
Statistics are taken after welding vertices at bitwise-identical positions (exporters split them
along UV seams); their definitions are in ``native/hoikit-core/src/mesh.rs``.
"""
from __future__ import annotations

import json
import os

import numpy as np

from . import _native


def load_mesh(path, node: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float32, triangles (F, 3) int32)`` of an ``.obj``, ``.gltf`` or ``.glb``.

    ``node`` (glTF only) keeps that node and its children: the node with that exact name, or else
    the one node whose name ends in ``_<node>``. Raises ``hoikit.ModelError`` naming the file.
    """
    return _native.load_mesh(os.fspath(path), node)


def inspect(path, node: str | None = None) -> dict:
    """Statistics of a mesh file, JSON-ready::

        {"kind": "mesh", "format": "obj" | "gltf", "vertices", "triangles",
         "bbox": [[min x, y, z], [max x, y, z]] | None, "watertight", "volume_cm3" | None,
         "area_m2", "euler" | None, "genus" | None, "components", "warnings": [str],
         "nodes": [{"name", <the same statistics>}]}   # glTF only: each mesh node on its own
    """
    return {"kind": "mesh", **json.loads(_native.inspect_mesh(os.fspath(path), node))}
