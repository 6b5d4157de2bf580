"""GRIP's pipeline (issue 12): sensors → CNet → posed hands → proximity → RNet over a whole take,
on an SMPL-X-format test body with random weights in the official checkpoint format. Checks the
plumbing (shapes, frame rates, which joints change, progress, cancel, bad input); the networks
and features themselves are checked against numpy in test_nets.py and test_grip_features.py."""
import numpy as np
import pytest

import hoikit
from grip_fixtures import write_assets_folder
from hoikit import contact, grip, synthetic
from hoikit.testbody import write_test_body


@pytest.fixture(scope="module")
def body(tmp_path_factory):
    path = write_test_body(tmp_path_factory.mktemp("grip") / "SMPLX_FULL.npz", size="full")
    return path, hoikit.load_model(path)


@pytest.fixture(scope="module")
def folder(body, tmp_path_factory):
    return write_assets_folder(tmp_path_factory.mktemp("checkpoints"), body[1])


@pytest.fixture(scope="module")
def take(body, tmp_path_factory):
    path, model = body
    t = synthetic.pick_and_carry(model, fps=60.0, carry_s=1.0)  # 60 fps: GRIP runs at 30 and back
    t["model"] = str(path)
    return contact.read_take(contact.write_take(tmp_path_factory.mktemp("take") / "carry.npz", **t))


def test_hands_for_a_take(body, folder, take):
    _, model = body
    assets = grip.load_assets(folder, verify_md5=False)
    assert len(assets.sampled["right"]) == 99 and assets.basis.shape == (1024, 3)
    calls = []
    poses, report = grip.generate_take(take, assets, progress=lambda done, total: calls.append((done, total)))
    src = take.poses
    assert poses.shape == src.shape and np.all(np.isfinite(poses))
    np.testing.assert_array_equal(poses[:, :16], src[:, :16])  # the body is kept exactly
    np.testing.assert_array_equal(poses[:, 20:25], src[:, 20:25])  # but for the arms ANet corrects
    assert np.abs(poses[:, 25:] - src[:, 25:]).max() > 1e-3  # the hands are the networks'
    assert report["frames"] == len(src) and report["grip_frames"] == pytest.approx(len(src) / 2, abs=1)
    assert set(report["stages_seconds"]) == {"resample", "anet", "sensors", "cnet", "proximity", "rnet"}
    assert calls[-1] == (6, 6)
    # the hand rotations are rotations (the 6D heads' outputs made orthonormal)
    r = hoikit.rotations.aa_to_matrix(poses[:, 25:].reshape(-1, 3))
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-4)


def test_cancel_and_bad_input(body, folder, take, tmp_path):
    assets = grip.load_assets(folder, verify_md5=False)
    with pytest.raises(grip.GripError, match="cancelled"):
        grip.generate_take(take, assets, progress=lambda done, total: done < 2)
    with pytest.raises(grip.GripError, match="SMPL-X"):
        grip.generate_take(take, assets, model="open")
    short = slice(0, 12)  # 12 frames at 60 fps: 6 at GRIP's 30, less than its 10-frame look-ahead
    with pytest.raises(grip.GripError, match="10 frames ahead.*12 frames at 60"):
        grip.generate(body[1], take.poses[short], take.trans[short], take.betas, take.object_vertices,
                      take.object_rotations[short], take.object_translations[short], take.framerate, assets)
    with pytest.raises(grip.GripError, match="no mesh"):
        grip.generate(body[1], take.poses, take.trans, take.betas, np.zeros((0, 3)), take.object_rotations,
                      take.object_translations, take.framerate, assets)
    # the official md5s are asked for unless told otherwise; an empty folder names every file
    with pytest.raises(grip.GripError, match="verts_ids_0512.npy"):
        grip.load_assets(folder)
    with pytest.raises(grip.GripError, match="cnet.pt.*missing"):
        grip.load_assets(tmp_path)


def test_command_line(body, folder, take, tmp_path, monkeypatch, capsys):
    """``hoikit grip`` with the constant files taken as official (their md5s patched in)."""
    import hashlib
    import json

    from hoikit import checkpoints
    from hoikit.cli import main

    md5 = {p.name: hashlib.md5(p.read_bytes()).hexdigest() for p in (folder / "consts").iterdir()}
    monkeypatch.setattr(checkpoints, "CONSTANTS", tuple((n, w, f, md5.get(n, m)) for n, w, f, m in checkpoints.CONSTANTS))
    assert main(["checkpoints", str(folder)]) == 0
    out, report = tmp_path / "gripped.npz", tmp_path / "grip.json"
    assert main(["grip", str(take.path), "--checkpoints", str(folder), "--out", str(out), "--report", str(report)]) == 0
    back = contact.read_take(out)
    assert back.poses.shape == take.poses.shape and back.framerate == take.framerate
    np.testing.assert_array_equal(back.poses[:, :16], take.poses[:, :16])
    assert json.loads(report.read_text())["grip_frames"] > 0
    assert "frames/s" in capsys.readouterr().out
    assert main(["grip", str(take.path), "--checkpoints", str(tmp_path), "--out", str(out)]) == 1
    assert "cnet.pt (missing)" in capsys.readouterr().err


def test_an_open_body_take_through_smplx(body, folder, tmp_path):
    """The open body shares SMPL-X's skeleton: GRIP runs on SMPL-X and the fingers are applied."""
    path, _ = body
    t = synthetic.pick_and_carry(carry_s=0.5)  # the open body
    take = contact.read_take(contact.write_take(tmp_path / "open.npz", **t))
    assets = grip.load_assets(folder, verify_md5=False)
    with pytest.raises(grip.GripError, match="SMPL-X"):
        grip.generate_take(take, assets)
    poses, report = grip.generate_take(take, assets, model=str(path))
    assert "open body" in report["open_body"] and "approximate" in report["open_body"]
    np.testing.assert_array_equal(poses[:, :16], take.poses[:, :16])
    assert np.abs(poses[:, 25:] - take.poses[:, 25:]).max() > 1e-3 and np.all(np.isfinite(poses))
