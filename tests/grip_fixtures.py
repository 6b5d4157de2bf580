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



IDENTITY_6D = np.array([1, 0, 0, 0, 1, 0], np.float32)  # row 6D of the identity


def _constant_heads(state, heads: dict):
    """The output heads' weights zeroed and their biases set: the network then outputs exactly
    those biases, whatever its input (a scripted network with the official layout)."""
    for name, bias in heads.items():
        state[f"{name}.weight"][:] = 0.0
        state[f"{name}.bias"][:] = np.asarray(bias, np.float32).ravel()
    return state


def scripted_goal_states(goal_transl, walk_m_per_frame=0.02, gaze=(0.0, 0.0, 1.0)):
    """GNet that always decodes the rest pose at ``goal_transl`` (GNet's frame), hand offsets 0 and
    ``gaze``; MNet that keeps the current pose and walks forward (+z of its frame) by
    ``walk_m_per_frame``, its sampled vertices carried along."""
    import grabnet_goal_reference as goal_ref

    k = np.arange(1, 11, dtype=np.float32)
    walk = np.zeros((10, 3), np.float32)
    walk[:, 2] = walk_m_per_frame * k
    gnet = _constant_heads(goal_ref.random_state("goal_gnet", seed=40), {
        "dec_pose": np.tile(IDENTITY_6D, 55), "dec_trans": goal_transl, "dec_dist": np.zeros(297), "dec_gaze": gaze})
    mnet = _constant_heads(goal_ref.random_state("goal_mnet", seed=41), {
        "dec_pose": np.tile(IDENTITY_6D, 550), "dec_trans": walk,
        "dec_xyz": np.repeat(walk[:, None] * 100.0, 400, axis=1), "dec_dist": np.zeros(2970)})
    return gnet, mnet


def goal_vertex_lists(model) -> tuple[np.ndarray, np.ndarray]:
    """The 400 sampled vertices (99 on each hand) and the right hand's 778, on the test body."""
    mano = {s: hand_ids(model, s, 778) for s in ("right", "left")}
    others = np.setdiff1d(np.arange(model.num_vertices), np.concatenate(list(mano.values())))[::40][:202]
    return np.sort(np.concatenate([mano["right"][::7][:99], mano["left"][::7][:99], others])), mano["right"]


def rest_right_hand(model) -> np.ndarray:
    """The centre of the rest pose's 99 sampled right-hand vertices."""
    ids400, right = goal_vertex_lists(model)
    v, _ = model.forward(np.zeros((model.num_joints, 3), np.float32))
    return v[ids400[np.isin(ids400, right)]].mean(axis=0).astype(np.float64)


def write_goal_folder(root: Path, model, writer=tf.write_pt_zip, states=None) -> Path:
    """``root``/snapshots/{gnet,mnet}.pt (random weights, or ``states`` = (gnet, mnet)) and the
    vertex lists GOAL reads."""
    import grabnet_goal_reference as goal_ref

    (root / "snapshots").mkdir(parents=True, exist_ok=True)
    if states is None:
        states = goal_ref.random_state("goal_gnet", seed=30), goal_ref.random_state("goal_mnet", seed=31)
    for name, state in zip(("gnet", "mnet"), states):
        writer(root / "snapshots" / f"{name}.pt", state)
    (root / "consts").mkdir(parents=True, exist_ok=True)
    ids400, right = goal_vertex_lists(model)
    np.save(root / "consts" / "verts_ids_0512.npy", ids400)
    np.save(root / "consts" / "rhand_smplx_ids.npy", right)
    return root


def scripted_grabnet_states(transl):
    """CoarseNet that always decodes the flat MANO hand at ``transl`` (GrabNet's column 6D of the
    identity is 1, 0, 0, 1, 0, 0) and RefineNet that keeps it (its steps are residuals): a hand where
    a real grasp would be, for timing the distance queries as they run on real grasps."""
    import grabnet_goal_reference as goal_ref

    coarse = _constant_heads(goal_ref.random_state("grabnet_coarsenet", seed=1), {
        "dec_pose": np.tile(np.array([1, 0, 0, 1, 0, 0], np.float32), 16), "dec_trans": transl})
    refine = _constant_heads(goal_ref.random_state("grabnet_refinenet", seed=2),
                             {"out_p": np.zeros(96), "out_t": np.zeros(3)})
    return coarse, refine
