"""hoikit checkpoints / hoikit.checkpoints: a folder's licensed files found, verified by their
keys and shapes (networks) or md5 (constant files), missing or wrong, with what to do."""
import json

import numpy as np

import grip_reference as ref
import torch_format as tf
from hoikit import checkpoints
from hoikit.cli import main


def test_an_empty_folder_lists_everything_as_missing(tmp_path, capsys):
    items = checkpoints.survey(tmp_path)
    assert {i.name for i in items} >= {"cnet.pt", "rnet.pt", "anet.pt", "verts_ids_0512.npy"}
    assert all(i.status == "missing" and i.site in i.detail for i in items)
    assert {"coarsenet.pt", "refinenet.pt", "bps.npz"} <= {i.name for i in checkpoints.of_feature(items, "GrabNet")}
    assert {"gnet.pt", "mnet.pt", "verts_ids_0512.npy", "rhand_smplx_ids.npy"} == {
        i.name for i in checkpoints.of_feature(items, "GOAL")}
    assert not checkpoints.ready(items)
    assert main(["checkpoints", str(tmp_path)]) == 3
    out = capsys.readouterr().out
    assert "missing" in out and "cnet.pt" in out and "GRIP needs" in out


def test_a_network_is_verified_by_its_keys_and_a_wrong_one_says_why(tmp_path, capsys):
    (tmp_path / "snapshots").mkdir()
    tf.write_pt_zip(tmp_path / "snapshots" / "rnet.pt", ref.random_state("grip_rnet", seed=1))
    tf.write_pt_zip(tmp_path / "anet.pt", ref.random_state("grip_rnet", seed=2))  # an RNet under ANet's name
    (tmp_path / "consts").mkdir()
    np.save(tmp_path / "consts" / "verts_ids_0512.npy", np.arange(400))  # not the official file
    by_name = {i.name: i for i in checkpoints.survey(tmp_path)}
    assert by_name["rnet.pt"].status == "verified" and by_name["rnet.pt"].path.endswith("snapshots/rnet.pt")
    assert by_name["anet.pt"].status == "wrong" and "GRIP RNet (load it as grip_rnet)" in by_name["anet.pt"].detail
    assert by_name["verts_ids_0512.npy"].status == "wrong" and "md5" in by_name["verts_ids_0512.npy"].detail
    assert by_name["cnet.pt"].status == "missing"
    assert main(["checkpoints", str(tmp_path), "--json"]) == 3
    listed = json.loads(capsys.readouterr().out)
    assert {d["name"]: d["status"] for d in listed}["rnet.pt"] == "verified"


def test_a_missing_folder_is_an_error(tmp_path, capsys):
    assert main(["checkpoints", str(tmp_path / "nowhere")]) == 1
    assert "nowhere" in capsys.readouterr().err


def test_a_constant_file_with_the_official_md5_is_verified(tmp_path, monkeypatch):
    import hashlib

    path = tmp_path / "consts" / "rhand_smplx_ids.npy"
    path.parent.mkdir()
    np.save(path, np.arange(7331, 8109))
    md5 = hashlib.md5(path.read_bytes()).hexdigest()
    table = tuple((n, w, f, md5 if n == "rhand_smplx_ids.npy" else m) for n, w, f, m in checkpoints.CONSTANTS)
    monkeypatch.setattr(checkpoints, "CONSTANTS", table)
    by_name = {i.name: i for i in checkpoints.survey(tmp_path)}
    assert by_name["rhand_smplx_ids.npy"].status == "verified"
