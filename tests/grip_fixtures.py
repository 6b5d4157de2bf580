"""A GRIP checkpoints folder for tests and benchmarks: the three networks with random weights in
the official checkpoint format, and vertex lists for the SMPL-X-format test body (which has
SMPL-X's vertex count but not its topology, so the lists name its own hand vertices)."""
from pathlib import Path

import numpy as np

import grip_reference as ref
import torch_format as tf
from hoikit import grasp

NETWORKS = (("grip_cnet", "cnet"), ("grip_rnet", "rnet"), ("grip_anet", "anet"))


def hand_ids(model, side, n):
    """n SMPL-X vertex ids on the test body's ``side`` hand."""
    return np.sort(grasp.hand_vertices(model, side))[:n]


def write_assets_folder(root: Path, model, writer=tf.write_pt_zip) -> Path:
    """``root``/snapshots/{cnet,rnet,anet}.pt and ``root``/consts/ as a user lays them out."""
    for sub in ("snapshots", "consts"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    for seed, (kind, name) in enumerate(NETWORKS):
        writer(root / "snapshots" / f"{name}.pt", ref.random_state(kind, seed=seed))
    mano = {s: hand_ids(model, s, 778) for s in ("right", "left")}
    others = np.setdiff1d(np.arange(model.num_vertices), np.concatenate(list(mano.values())))[::40][:202]
    ids400 = np.sort(np.concatenate([mano["right"][::7][:99], mano["left"][::7][:99], others]))
    assert len(ids400) == 400
    np.save(root / "consts" / "verts_ids_0512.npy", ids400)
    np.save(root / "consts" / "rhand_smplx_ids.npy", mano["right"])
    np.save(root / "consts" / "lhand_smplx_ids.npy", mano["left"])
    return root
