"""Independent numpy forward kinematics for BVH files: the test oracle for hoikit's Rust reader.

Written from the BVH description and sharing no code with hoikit: whitespace tokens, one
`{ … }` block per ROOT / JOINT / End Site, OFFSET and CHANNELS belonging to the innermost open
block, then `MOTION`, `Frames: N`, `Frame Time: dt` and N × C numbers. A joint's transform in
its parent is the translation followed by the rotations in channel order (column vectors,
degrees); the translation is the OFFSET whose axes the position channels replace or add to.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Skeleton:
    names: list
    parents: list
    offsets: np.ndarray  # (J, 3)
    channels: list  # per joint, e.g. ['Xposition', ..., 'Zrotation']
    frame_time: float
    values: np.ndarray  # (F, C)


def parse(path) -> Skeleton:
    tokens = open(path).read().split()
    names, parents, offsets, channels = [], [], [], []
    owners = []  # innermost open block: a joint index, or None for an End Site
    pending = None
    i = 0
    while tokens[i] != "MOTION":
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            pending = len(names)
            names.append(tokens[i + 1])
            parents.append(owners[-1] if owners else -1)
            offsets.append(None)
            channels.append([])
            i += 2
        elif t == "End":
            pending, i = None, i + 2
        elif t == "{":
            owners.append(pending)
            i += 1
        elif t == "}":
            owners.pop()
            i += 1
        elif t == "OFFSET":
            if owners[-1] is not None:
                offsets[owners[-1]] = [float(x) for x in tokens[i + 1 : i + 4]]
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            channels[owners[-1]] = tokens[i + 2 : i + 2 + n]
            i += 2 + n
        else:  # HIERARCHY
            i += 1
    assert tokens[i + 1] == "Frames:" and tokens[i + 3] == "Frame" and tokens[i + 4] == "Time:"
    frames, frame_time = int(tokens[i + 2]), float(tokens[i + 5])
    values = np.array(tokens[i + 6 :], dtype=np.float64).reshape(frames, sum(map(len, channels)))
    return Skeleton(names, parents, np.array(offsets, dtype=np.float64), channels, frame_time, values)


def axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """(F, 3, 3) right-handed rotations about X, Y or Z."""
    a = np.radians(degrees)
    c, s, one, zero = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    rows = {
        "X": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        "Y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        "Z": [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.moveaxis(np.array(rows), -1, 0)


def local_transforms(sk: Skeleton, positions: str):
    """Per joint, (F, 3, 3) rotations and (F, 3) translations; positions is 'replace' or 'add'."""
    frames = len(sk.values)
    rots, trans, col = [], [], 0
    for j, chans in enumerate(sk.channels):
        r = np.broadcast_to(np.eye(3), (frames, 3, 3))
        t = np.tile(sk.offsets[j], (frames, 1))
        for name in chans:
            v, axis = sk.values[:, col], name[0]
            col += 1
            if name.endswith("rotation"):
                r = r @ axis_rotation(axis, v)
            elif positions == "replace":
                t[:, "XYZ".index(axis)] = v
            else:
                t[:, "XYZ".index(axis)] += v
        rots.append(r)
        trans.append(t)
    return rots, trans


def world_positions(sk: Skeleton, positions: str) -> np.ndarray:
    """(F, J, 3) world joint positions."""
    rots, trans = local_transforms(sk, positions)
    world_r, world_p = [], []
    for j, p in enumerate(sk.parents):
        if p < 0:
            world_r.append(rots[j])
            world_p.append(trans[j])
        else:
            world_r.append(world_r[p] @ rots[j])
            world_p.append(world_p[p] + np.einsum("fij,fj->fi", world_r[p], trans[j]))
    return np.stack(world_p, axis=1)
