"""Writes sequences in the GRAB dataset format (official-models.md §6), as GRAB's own tools do:
``np.savez`` of a dict whose values become 0-d object arrays holding dicts of numpy arrays
(pickled, so readers need ``allow_pickle``), plus binary PLY subject templates and object/table
meshes in the GRAB folder layout::

    <root>/grab/s1/<obj>_<intent>_1.npz
    <root>/tools/subject_meshes/<gender>/s1.ply, s1_lhand.ply, s1_rhand.ply
    <root>/tools/object_meshes/contact_meshes/<obj>.ply, table.ply

Paths inside the file are relative to <root>. The parameters are random but deterministic; the
returned dict holds everything written (templates, meshes, params) for reference computations.
Only numpy is used here.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def write_ply(path, vertices, faces) -> Path:
    """A binary little-endian PLY (float x y z, uchar/int vertex_indices), as GRAB ships them."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    rows = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"], rows["i"] = 3, faces
    with open(path, "wb") as fh:
        fh.write(header.encode())
        fh.write(np.asarray(vertices, "<f4").tobytes())
        fh.write(rows.tobytes())
    return path


def sphere(radius, rings=8, segments=12):
    """A UV sphere: vertices (V,3) and triangles (F,3)."""
    verts = [(0.0, 0.0, radius)]
    for i in range(1, rings):
        th = np.pi * i / rings
        for j in range(segments):
            ph = 2 * np.pi * j / segments
            verts.append((radius * np.sin(th) * np.cos(ph), radius * np.sin(th) * np.sin(ph), radius * np.cos(th)))
    verts.append((0.0, 0.0, -radius))
    faces, last = [], len(verts) - 1
    ring = lambda i, j: 1 + (i - 1) * segments + j % segments  # noqa: E731
    for j in range(segments):
        faces.append((0, ring(1, j), ring(1, j + 1)))
        faces.append((last, ring(rings - 1, j + 1), ring(rings - 1, j)))
        for i in range(1, rings - 1):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            faces += [(a, c, b), (b, c, d)]
    return np.array(verts), np.array(faces)


def box(size):
    sx, sy, sz = size
    v = np.array([(x, y, z) for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)]) / 2
    f = np.array([(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
                  (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)])
    return v, f


def _hand_pose(rng, n_comps, frames):
    return rng.normal(0, 0.6, (frames, n_comps))


def write_grab_sequence(root, body_template, hand_templates, *, frames=6, n_comps=24, sbj="s1",
                        gender="male", obj="cube", intent="lift", float_dtype=np.float32,
                        scalars_as_objects=False, seed=0) -> dict:
    """Write one GRAB sequence under ``root`` and return what was written.

    ``body_template`` (V,3) and ``hand_templates`` {"left"/"right": (778,3)} are the personal
    templates (GRAB stores them instead of betas). ``scalars_as_objects`` stores the top-level
    strings and numbers as 0-d object arrays too (``np.array(x, dtype=object)``), the other form
    in which ``np.load(...)[k].item()`` recovers them.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    T = frames
    fl = lambda a: np.asarray(a, float_dtype)  # noqa: E731
    rel = {
        "body": f"tools/subject_meshes/{gender}/{sbj}.ply",
        "lhand": f"tools/subject_meshes/{gender}/{sbj}_lhand.ply",
        "rhand": f"tools/subject_meshes/{gender}/{sbj}_rhand.ply",
        "object": f"tools/object_meshes/contact_meshes/{obj}.ply",
        "table": "tools/object_meshes/contact_meshes/table.ply",
    }
    obj_v, obj_f = sphere(0.05)
    table_v, table_f = box((1.2, 0.8, 0.04))
    meshes = {"body": (body_template, None), "lhand": (hand_templates["left"], None),
              "rhand": (hand_templates["right"], None), "object": (obj_v, obj_f), "table": (table_v, table_f)}
    for key, (v, f) in meshes.items():
        write_ply(root / rel[key], v, f if f is not None else np.zeros((0, 3), int))

    body = {
        "transl": fl(rng.normal(0, 0.05, (T, 3)) + [0.0, 0.0, 0.9]),
        "global_orient": fl(rng.normal(0, 0.3, (T, 3))),
        "body_pose": fl(rng.normal(0, 0.25, (T, 63))),
        "jaw_pose": fl(rng.normal(0, 0.1, (T, 3))),
        "leye_pose": fl(rng.normal(0, 0.1, (T, 3))),
        "reye_pose": fl(rng.normal(0, 0.1, (T, 3))),
        "left_hand_pose": fl(_hand_pose(rng, n_comps, T)),
        "right_hand_pose": fl(_hand_pose(rng, n_comps, T)),
        "expression": fl(rng.normal(0, 0.5, (T, 10))),
        "fullpose": fl(rng.normal(0, 0.2, (T, 165))),
    }
    hands = {side: {
        "global_orient": fl(rng.normal(0, 0.5, (T, 3))),
        "hand_pose": fl(_hand_pose(rng, n_comps, T)),
        "transl": fl(rng.normal(0, 0.05, (T, 3)) + [0.3, 0.0, 1.0]),
        "fullpose": fl(rng.normal(0, 0.3, (T, 45))),
    } for side in ("lhand", "rhand")}
    rigid = {key: {
        "transl": fl(rng.normal(0, 0.1, (T, 3)) + [0.0, 0.0, 0.75]),
        "global_orient": fl(rng.normal(0, 0.8, (T, 3))),
    } for key in ("object", "table")}
    contact = {"body": rng.integers(0, 2, (T, len(body_template))).astype(np.int8),
               "object": rng.integers(0, 56, (T, len(obj_v))).astype(np.int32)}

    scalar = (lambda x: np.array(x, dtype=object)) if scalars_as_objects else (lambda x: x)
    data = {
        "gender": scalar(gender), "sbj_id": scalar(sbj), "obj_name": scalar(obj),
        "motion_intent": scalar(intent), "framerate": scalar(120.0), "n_frames": scalar(T),
        "n_comps": scalar(n_comps),
        "body": {"params": body, "vtemp": rel["body"]},
        "lhand": {"params": hands["lhand"], "vtemp": rel["lhand"]},
        "rhand": {"params": hands["rhand"], "vtemp": rel["rhand"]},
        "object": {"params": rigid["object"], "object_mesh": rel["object"]},
        "table": {"params": rigid["table"], "table_mesh": rel["table"]},
        "contact": contact,
    }
    path = root / "grab" / sbj / f"{obj}_{intent}_1.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **data)  # dict values become 0-d object arrays, pickled
    return {"path": path, "root": root, "rel": rel, "data": data, "object_mesh": (obj_v, obj_f),
            "table_mesh": (table_v, table_f)}
