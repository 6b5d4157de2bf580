"""GrabNet's pipeline (issue 13): object preparation as the official inference does it, the BPS
encoding, CoarseNet's decoder on latent draws and RefineNet's three steps with the MANO hand
posed in between; random weights in the official format, the test MANO hand. The networks are
checked against numpy in test_grabnet_goal_nets.py; here: the plumbing, and the refinement loop
against the numpy reference step by step."""
import hashlib
from pathlib import Path

import numpy as np
import pytest

import grabnet_goal_reference as ref
import hoikit
import torch_format as tf
from hoikit import checkpoints, grabnet, nets
from hoikit.testbody import write_test_mano
from test_swap import cylinder


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("grabnet")
    (root / "grabnet" / "models").mkdir(parents=True)
    (root / "grabnet" / "configs").mkdir(parents=True)
    tf.write_pt_zip(root / "grabnet" / "models" / "coarsenet.pt", ref.random_state("grabnet_coarsenet", seed=1))
    tf.write_pt_zip(root / "grabnet" / "models" / "refinenet.pt",
                    {**ref.random_state("grabnet_refinenet", seed=2), **ref.rhm_train_state(batch=4)})
    # a stand-in basis (GrabNet's own is not reproducible; the user's copy is verified by md5)
    np.savez(root / "grabnet" / "configs" / "bps.npz", basis=nets.bps_sphere(4096, 0.15, seed=7).astype(np.float64))
    return root


@pytest.fixture(scope="module")
def mano(tmp_path_factory):
    return hoikit.load_model(write_test_mano(tmp_path_factory.mktemp("mano") / "MANO_RIGHT.npz"))


def test_grasps_for_an_object(folder, mano):
    assets = grabnet.load_assets(folder, mano, verify_md5=False)
    v, f = cylinder(0.03, 0.12)
    g = grabnet.grasps(v, f, assets, samples=4, seed=0)
    assert g["global_orient"].shape == (4, 3, 3) and g["hand_pose"].shape == (4, 15, 3, 3)
    assert g["vertices"].shape == (4, 778, 3) and g["transl"].shape == (4, 3) and g["aa"].shape == (4, 16, 3)
    for key in ("global_orient", "hand_pose", "transl", "vertices", "contact_m"):
        assert np.all(np.isfinite(g[key])), key
    r = g["hand_pose"].reshape(-1, 3, 3)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-5)
    assert set(g["seconds"]) == {"prepare", "coarsenet", "refinenet", "total"}
    assert g["object_scale"] == 1.0 and np.allclose(g["object_centre"], 0, atol=1e-9)
    # the same draws give the same grasps; other draws other ones
    again = grabnet.grasps(v, f, assets, samples=4, seed=0)
    np.testing.assert_array_equal(again["transl"], g["transl"])
    assert np.abs(grabnet.grasps(v, f, assets, samples=4, seed=1)["transl"] - g["transl"]).max() > 1e-6


def test_refinement_follows_the_numpy_reference(folder, mano):
    """One refinement step from the coarse grasp: the pipeline's inputs to RefineNet (posed MANO,
    distances to the object points) and its output, against the numpy step."""
    assets = grabnet.load_assets(folder, mano, verify_md5=False)
    v, f = cylinder(0.03, 0.12)
    points, _, _ = grabnet.prepare_object(v, f)
    z = np.random.RandomState(3).normal(size=(2, 16)).astype(np.float32)
    bps = nets.bps_encode(assets.basis, points)
    coarse = assets.coarse.decode(z, np.repeat(bps, 2, axis=0))
    r = nets.rot6d_to_matrix(coarse["pose_6d"].reshape(-1, 16, 6), "column")
    verts, h2o = grabnet._posed(assets, r, coarse["trans"], nets.PointIndex(points))
    brute = np.sqrt(((verts[:, :, None].astype(np.float64) - points[None, None]) ** 2).sum(-1)).min(-1)
    np.testing.assert_allclose(h2o, brute, atol=1e-6)
    state = ref.random_state("grabnet_refinenet", seed=2)
    want = ref.refinenet_step(state, h2o, r[:, 1:], r[:, 0], coarse["trans"])
    got = assets.refine.refine_step(h2o, r[:, 1:], r[:, 0], coarse["trans"])
    for k in ("pose_6d", "trans"):
        assert np.abs(got[k] - want[k]).max() <= 1e-4 * max(1.0, np.abs(want[k]).max())


def test_a_large_object_is_scaled_and_points_are_sampled_on_its_surface():
    v, f = cylinder(0.03, 0.12)
    points, centre, scale = grabnet.prepare_object(v * 1000 + 50, f)  # millimetres, off centre
    assert scale == pytest.approx(np.linalg.norm(v * 1000 + 50, axis=1).max() / 0.08)
    assert points.shape == (10_000, 3) and np.abs(points).max() <= 0.08 + 1e-9
    r = np.hypot(points[:, 0], points[:, 2])
    on_side = np.abs(points[:, 1]) < (0.06 * 1000 / scale) - 1e-6
    radius = 30 / scale  # on the (scaled) 48-sided cylinder's side: between its flats and its corners
    assert np.all(r[on_side] <= radius * (1 + 1e-6)) and np.all(r[on_side] >= radius * np.cos(np.pi / 48) * (1 - 1e-6))


def test_bad_input_and_missing_files(folder, mano, tmp_path):
    with pytest.raises(grabnet.GrabNetError, match="coarsenet.pt \\(missing\\)"):
        grabnet.load_assets(tmp_path, mano)
    with pytest.raises(grabnet.GrabNetError, match="bps.npz \\(wrong\\)"):
        grabnet.load_assets(folder, mano)  # the stand-in basis is not GrabNet's
    with pytest.raises(grabnet.GrabNetError, match="MANO right hand"):
        grabnet.load_assets(folder, hoikit.open_body(), verify_md5=False)
    assets = grabnet.load_assets(folder, mano, verify_md5=False)
    flat = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    with pytest.raises(grabnet.GrabNetError, match="degenerate"):
        grabnet.grasps(flat, np.array([[0, 1, 2]]), assets)
    with pytest.raises(grabnet.GrabNetError, match="samples"):
        grabnet.grasps(*cylinder(0.03, 0.12), assets, samples=0)
    md5 = hashlib.md5((folder / "grabnet" / "configs" / "bps.npz").read_bytes()).hexdigest()
    assert md5 != dict((n, m) for n, _, _, m in checkpoints.CONSTANTS)["bps.npz"]


def test_command_line_writes_a_take(folder, mano, tmp_path, monkeypatch, capsys):
    import json

    from hoikit import contact
    from hoikit.cli import main

    basis = folder / "grabnet" / "configs" / "bps.npz"
    md5 = hashlib.md5(basis.read_bytes()).hexdigest()  # the stand-in basis taken as the official one
    monkeypatch.setattr(checkpoints, "CONSTANTS", tuple((n, w, f, md5 if n == "bps.npz" else m)
                                                        for n, w, f, m in checkpoints.CONSTANTS))
    v, f = cylinder(0.03, 0.12)
    obj = tmp_path / "cyl.obj"
    obj.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    out, report = tmp_path / "g.npz", tmp_path / "g.json"
    assert main(["grabnet", str(obj), "--checkpoints", str(folder), "--mano", str(mano.path), "--samples", "3",
                 "--seed", "0", "--out", str(out), "--report", str(report)]) == 0
    take = contact.read_take(out)
    assert take.num_frames == 3 and take.poses.shape == (3, 16, 3) and len(take.object_vertices) == len(v)
    assert len(json.loads(report.read_text())["contact_mm"]) == 3
    assert "GrabNet: 3 grasps" in capsys.readouterr().out
    # without --mano: MANO_RIGHT is looked for in the checkpoints folder, and named when missing
    assert main(["grabnet", str(obj), "--checkpoints", str(folder), "--out", str(out)]) == 1
    assert "no MANO_RIGHT.npz" in capsys.readouterr().err
    (folder / "mano").mkdir(exist_ok=True)
    (folder / "mano" / "MANO_RIGHT.npz").write_bytes(Path(mano.path).read_bytes())
    assert main(["grabnet", str(obj), "--checkpoints", str(folder), "--samples", "2", "--out", str(out)]) == 0
    assert contact.read_take(out).num_frames == 2


def numpy_surface_samples(vertices, faces, n, seed):
    """The area-weighted draw as NumPy makes it (the reference for nets.surface_samples)."""
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    rng = np.random.RandomState(seed)
    tri = rng.choice(len(f), n, p=area / area.sum())
    a, b = rng.random_sample((2, n, 1))
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = v[f[tri]]
    return t[:, 0] + a * (t[:, 1] - t[:, 0]) + b * (t[:, 2] - t[:, 0])


def test_surface_samples_are_numpys_draws():
    from hoikit import mesh

    v, f = mesh.load_mesh(Path(__file__).parent / "data" / "meshes" / "ycb_006_mustard_bottle.obj")
    np.testing.assert_allclose(nets.surface_samples(v, f, 10000, 100), numpy_surface_samples(v, f, 10000, 100),
                               rtol=0, atol=1e-12)
    cv, cf = cylinder(0.03, 0.12)
    np.testing.assert_allclose(nets.surface_samples(cv, cf, 500, 7), numpy_surface_samples(cv, cf, 500, 7), atol=1e-12)
    with pytest.raises(ValueError, match="no triangle with an area"):
        nets.surface_samples(np.zeros((3, 3)), [[0, 1, 2]], 10, 0)
