"""GOAL's pipeline (issue 13): GNet's grasp and its optimisation, MNet's roll-out in the heading
frame of its current body, the near-goal hand interpolation and optimisation, the stop rules.

The networks themselves are checked against numpy in test_grabnet_goal_nets.py. Here:
gradients against finite differences; the MNet input against a numpy construction from the
documented layout (official-models.md §3.2, §3.4); and whole roll-outs with *scripted* networks
(the official layout with the output heads' weights zeroed, so GNet always decodes the rest
pose at a chosen place and MNet keeps the pose and walks 2 cm a frame forward), whose motion
is known in advance; random weights for the plumbing and the divergence guard."""
import hashlib
import json

import numpy as np
import pytest

import hoikit
from grip_fixtures import rest_right_hand, scripted_goal_states, write_goal_folder
from hoikit import checkpoints, contact, goal, nets
from hoikit.cli import main

BOX = np.array([[x, y, z] for x in (-0.04, 0.04) for y in (-0.06, 0.06) for z in (-0.04, 0.04)])
BOX_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
WALK = 0.02  # metres a frame, the scripted MNet's


@pytest.fixture(scope="module")
def smplx(tmp_path_factory):
    from hoikit.testbody import write_test_body

    path = write_test_body(tmp_path_factory.mktemp("goal_body") / "SMPLX_FULL.npz", size="full")
    return path, hoikit.load_model(path)


@pytest.fixture(scope="module")
def random_assets(smplx, tmp_path_factory):
    root = write_goal_folder(tmp_path_factory.mktemp("goal_random"), smplx[1])
    return root, goal.load_assets(root, verify_md5=False)


@pytest.fixture(scope="module")
def scripted(smplx, tmp_path_factory):
    """Scripted networks and an object where the rest-pose right hand is 0.9 m ahead (+z) of the
    start: GNet's goal is the rest pose standing 0.9 m ahead, MNet walks there."""
    model = smplx[1]
    obj = rest_right_hand(model) + [0.0, 0.0, 0.9]
    goal_in_gnet_frame = np.array([0.0, 0.0, 0.9]) - [obj[0], 0.0, obj[2]]  # GNet's frame: object at x = z = 0
    root = write_goal_folder(tmp_path_factory.mktemp("goal_scripted"), model,
                             states=scripted_goal_states(goal_in_gnet_frame, WALK))
    return root, goal.load_assets(root, verify_md5=False), obj


def official(monkeypatch, folder):
    """The folder's constant files taken as the official ones (their md5s patched in)."""
    md5 = {p.name: hashlib.md5(p.read_bytes()).hexdigest() for p in (folder / "consts").iterdir()}
    monkeypatch.setattr(checkpoints, "CONSTANTS", tuple((n, w, f, md5.get(n, m)) for n, w, f, m in checkpoints.CONSTANTS))


def yaw(angle):
    return np.array([0.0, angle, 0.0])


def fd_check(f, x, coords, h=1e-7, rtol=1e-4):
    _, g = f(x)
    for i in coords:
        up, dn = x.copy(), x.copy()
        up[i] += h
        dn[i] -= h
        fd = (f(up)[0] - f(dn)[0]) / (2 * h)
        assert abs(fd - g[i]) <= rtol * (abs(fd) + 1e-3), (i, fd, g[i])


# ------------------------------------------------------------------------------- gradients


def test_subset_equals_the_full_forward_and_its_gradient_finite_differences(smplx):
    model = smplx[1]
    rng = np.random.default_rng(0)
    ids = np.sort(rng.choice(model.num_vertices, 50, replace=False))
    betas = rng.normal(size=10) * 0.5
    s = model.subset(ids, betas)
    poses, transl = rng.normal(size=(2, 55, 3)) * 0.3, rng.normal(size=(2, 3))
    full, _ = model.forward(poses.astype(np.float32), betas=betas.astype(np.float32), transl=transl.astype(np.float32))
    np.testing.assert_allclose(s.forward(poses, transl), full[:, ids], atol=2e-5)
    weights = rng.normal(size=(2, 50, 3))
    gp, gt = s.gradient(poses, weights)
    np.testing.assert_allclose(gt, weights.sum(axis=1), rtol=1e-12)
    h = 1e-6
    for f, j, c in [(0, 0, 0), (1, 3, 1), (0, 21, 2), (1, 45, 0), (0, 15, 2)]:
        up, dn = poses.copy(), poses.copy()
        up[f, j, c] += h
        dn[f, j, c] -= h
        fd = ((s.forward(up, transl) - s.forward(dn, transl)) * weights).sum() / (2 * h)
        assert abs(fd - gp[f, j, c]) < 1e-6 * (1 + abs(fd))


def test_adam_descends_holds_masked_entries_and_keeps_the_best():
    target = np.array([1.0, -2.0, 0.5])
    x, values = goal.adam(np.zeros(3), lambda x: (((x - target) ** 2).sum(), 2 * (x - target)),
                          goal.Adam(lr=0.05, steps=400), mask=np.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(x[:2], target[:2], atol=1e-3)
    assert x[2] == 0.0 and len(values) == 401 and values[-1] < values[0]
    # on |x| Adam oscillates about 0 by its step: the best iterate is returned, not the last
    x, values = goal.adam(np.array([0.0123]), lambda x: (np.abs(x).sum(), np.sign(x)), goal.Adam(lr=0.01, steps=50))
    assert abs(x[0]) == pytest.approx(min(values))


def test_grasp_energy_gradient_matches_finite_differences(smplx, random_assets):
    model, assets = smplx[1], random_assets[1]
    body = goal.Body.of(model, np.linspace(-0.5, 0.5, 10), assets)
    rng = np.random.default_rng(1)
    aa, t = rng.normal(size=(55, 3)) * 0.2, np.array([0.05, -0.1, 0.02])  # feet below the ground: its term is on
    hand = body.hand.forward(aa[None], t[None])[0]
    points = hand + rng.normal(size=hand.shape) * 0.03
    net = {"aa": aa + rng.normal(size=aa.shape) * 0.1, "transl": t + 0.01, "offsets": rng.normal(size=(99, 3)) * 0.02,
           "gaze": np.array([0.0, 0.3, 0.95])}
    f = goal.gnet_energy(body, assets, nets.PointIndex(points), points, net)
    x = np.concatenate([aa.ravel(), t])
    assert body.sampled.forward(aa[None], t[None])[0, :, 1].min() < -0.02
    fd_check(f, x, [0, 1, 2, 5, 11, 40, 63, 120, 125, 150, 164, 165, 166, 167])


def test_approach_energy_gradient_matches_finite_differences(smplx, random_assets):
    model, assets = smplx[1], random_assets[1]
    body = goal.Body.of(model, None, assets)
    rng = np.random.default_rng(2)
    n = 3
    aa, t = rng.normal(size=(n, 55, 3)) * 0.2, rng.normal(size=(n, 3)) * 0.1
    hv = body.hand.forward(aa, t)
    points = hv[0] + 0.05
    targets = hv + rng.normal(size=hv.shape) * 0.02
    net = {"aa": aa + rng.normal(size=aa.shape) * 0.05, "transl": t + rng.normal(size=t.shape) * 0.01}
    g = {"aa": rng.normal(size=(55, 3)) * 0.2, "offsets": rng.normal(size=(99, 3)) * 0.01}
    f = goal.approach_energy(body, assets, nets.PointIndex(points), points, net, g, targets, np.array([0.3, 0.7, 1.0]))
    x = np.concatenate([aa.ravel(), t.ravel()])
    fd_check(f, x, [3, 61, 144, 250, 350, 401, 463, 480, n * 165, n * 165 + 4, n * 165 + 8])


def test_grasp_optimisation_lowers_the_energy(smplx, random_assets):
    model, assets = smplx[1], random_assets[1]
    body = goal.Body.of(model, None, assets)
    index = nets.PointIndex(BOX + [0, 1.0, 0])
    dec_x = goal.gnet_inputs(body.betas, index, [0, 1.0, 0], assets.basis, np.zeros((1, 16)))
    assert dec_x.shape == (1, 1053)
    np.testing.assert_allclose(dec_x[0, 13:1037], index.distances(assets.basis + [0, 1.0, 0]), rtol=1e-6)
    net = {k: v[0] for k, v in goal.gnet_decode(assets, dec_x).items()}
    aa, t, values = goal.optimise_grasp(body, assets, index, BOX + [0, 1.0, 0], net)
    assert values[-1] < 0.95 * values[0] and np.isfinite(aa).all()
    f = goal.gnet_energy(body, assets, index, BOX + [0, 1.0, 0], net)
    assert f(np.concatenate([aa.ravel(), t]))[0] == pytest.approx(min(values))
    np.testing.assert_array_equal(aa[22:40], net["aa"][22:40])  # jaw, eyes, left hand: not optimised


# ------------------------------------------------------------------------------ MNet frame


def rodrigues(a):
    t = np.linalg.norm(a)
    if t < 1e-12:
        return np.eye(3)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]) / t
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def test_heading_frame_faces_plus_z_with_the_translation_at_the_origin(smplx):
    model = smplx[1]
    root = model.joints_rest()[0].astype(np.float64)
    aa = np.zeros((1, 55, 3))
    aa[0, 0] = [0.2, 2.1, -0.1]
    transl = np.array([[0.7, 0.05, -1.3]])
    r, off = goal.heading_frame(aa[0, 0], transl[0], root)
    turned, t2 = goal.rotate_body(aa, transl, r, root)
    _, joints = model.forward(turned.astype(np.float32), transl=(t2 - off).astype(np.float32))
    forward = rodrigues(turned[0, 0])[:, 2]
    assert abs(forward[0]) < 1e-6 and forward[2] > 0
    assert abs((t2 - off)[0, 0]) < 1e-9 and abs((t2 - off)[0, 2]) < 1e-9  # as the official frame: transl, not pelvis
    np.testing.assert_allclose(joints[0, 0], root + (t2 - off)[0], atol=2e-5)
    # turning about the origin: the posed body's points turn with it
    v0, _ = model.forward(aa.astype(np.float32), transl=transl.astype(np.float32))
    v1, _ = model.forward(turned.astype(np.float32), transl=t2.astype(np.float32))
    np.testing.assert_allclose(v1[0], v0[0] @ r.T, atol=2e-5)


def test_mnet_input_follows_the_documented_layout(smplx, random_assets):
    """Built here from the full forward pass (another code path), the heading computed anew."""
    model, assets = smplx[1], random_assets[1]
    betas = np.linspace(0.3, -0.3, 10)
    body = goal.Body.of(model, betas, assets)
    rng = np.random.default_rng(3)
    h_aa = rng.normal(size=(11, 55, 3)) * 0.1
    h_aa[:, 0] += [0, 1.0, 0]
    h_t = rng.normal(size=(11, 3)) * 0.05
    g_aa, g_t = rng.normal(size=(55, 3)) * 0.1, np.array([0.4, 0.0, 0.6])
    obj = np.array([0.5, 0.9, 0.9])
    x, _ = goal.mnet_inputs(body, assets, h_aa, h_t, g_aa, g_t, obj)
    assert x.shape == (1, 7543)
    x = x[0].astype(np.float64)

    f = rodrigues(h_aa[-1, 0])[:, 2]
    a = -np.arctan2(f[0], f[2])
    r = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    b32 = betas.astype(np.float32)
    root = model.joints_rest(b32)[0].astype(np.float64)
    off = r @ (h_t[-1] + root) - root
    off[1] = 0
    frame = lambda p: p @ r.T - off  # noqa: E731
    world, _ = model.forward(h_aa[-2:].astype(np.float32), betas=b32, transl=h_t[-2:].astype(np.float32))
    goal_world, _ = model.forward(g_aa[None].astype(np.float32), betas=b32, transl=g_t[None].astype(np.float32))
    v = frame(world[:, assets.sampled].astype(np.float64))
    gv = frame(goal_world[0, assets.sampled].astype(np.float64))
    hand = frame(goal_world[0, assets.mano_right].astype(np.float64))
    rh = assets.right_hand
    local = np.array([[rodrigues(p) for p in frame_aa] for frame_aa in h_aa[-5:]])
    local[:, 0] = r @ local[:, 0]
    basis = assets.basis + (r @ obj - off)
    nearest = hand[np.argmin(((basis[:, None] - hand[None]) ** 2).sum(-1), axis=1)]
    pelvis = (h_t[-5:] + root) @ r.T - root - off
    want = np.concatenate([local[:, :, :2, :].ravel(), pelvis.ravel(), betas, ((v[1] - v[0]) * 30).ravel(),
                           np.exp(-5 * np.linalg.norm(v[1, rh] - gv[rh], axis=1)), v[1].ravel(),
                           (v[1, rh] - gv[rh]).ravel(), (nearest - basis).ravel()])
    sizes = [1650, 15, 10, 1200, 99, 1200, 297, 3072]
    for name, a0, n in zip(("fullpose", "transl", "betas", "vel", "dist", "verts", "to_goal", "bps_rh"),
                           np.cumsum([0] + sizes[:-1]), sizes):
        np.testing.assert_allclose(x[a0:a0 + n], want[a0:a0 + n], atol=2e-4, err_msg=name)


def test_hand_targets_follow_thesis_eq_4_12():
    current = np.zeros((99, 3))
    goal_hand = np.tile([0.0, 0.0, 0.05], (99, 1))
    moving = np.array([np.tile([0.0, 0.0, 0.01 * k], (99, 1)) for k in range(1, 11)])
    targets, w, over = goal.hand_targets(current, moving, goal_hand)
    np.testing.assert_allclose(w, np.minimum(1.0, 0.2 * np.arange(1, 11)))
    np.testing.assert_allclose(targets[1, 0], [0, 0, 0.02], atol=1e-12)
    assert over
    far = np.tile([0.0, 0.0, 1.0], (99, 1))
    _, w, over = goal.hand_targets(current, moving, far)
    assert not over and w[-1] == pytest.approx(0.1)
    _, _, stopped = goal.hand_targets(current, np.zeros((10, 99, 3)), far)
    assert stopped  # the hand does not move: the approach is over


# ---------------------------------------------------------------------------- roll-outs


def test_scripted_networks_walk_to_the_goal_and_stop_there(smplx, scripted):
    model, (_, assets, obj) = smplx[1], scripted
    seen = []
    r = goal.generate(model, np.zeros((1, 55, 3)), np.zeros((1, 3)), None, BOX, np.eye(3), obj, assets, seed=0,
                      progress=lambda done, total: seen.append((done, total)))[0]
    assert r["reached"] and r["ended"].startswith("the hand reached the goal")
    assert r["warnings"] == []
    steps = int(r["ended"].split("step ")[1].rstrip(")"))
    assert 3 <= steps <= 6
    # the walk: 2 cm a frame along +z until the optimisation takes over near the goal
    np.testing.assert_allclose(np.diff(r["transl"][:11], axis=0), np.tile([0, 0, WALK], (10, 1)), atol=1e-6)
    np.testing.assert_allclose(r["aa"][:31], 0.0, atol=1e-6)  # MNet keeps the rest pose
    np.testing.assert_array_equal(r["aa"][-1], r["goal_aa"])
    np.testing.assert_array_equal(r["transl"][-1], r["goal_transl"])
    assert abs(r["goal_transl"][2] - 0.9) < 0.02  # the optimised goal stays near GNet's
    assert r["grasp_energy"][-1] < r["grasp_energy"][0]
    assert r["approach_energy"] and all(e[-1] < e[0] for e in r["approach_energy"])
    body = goal.Body.of(model, None, assets)
    hand = body.hand.forward(r["aa"][-2:-1], r["transl"][-2:-1])[0]
    goal_hand = body.hand.forward(r["goal_aa"][None], r["goal_transl"][None])[0]
    assert np.linalg.norm(hand - goal_hand, axis=1).mean() < 0.02  # the last generated frame meets the goal
    assert [d for d, _ in seen] == [*range(1, steps + 2), 1 + goal.MAX_STEPS]  # an early stop finishes the bar
    assert all(t == 1 + goal.MAX_STEPS for _, t in seen)


def test_the_walk_follows_the_start_bodys_facing(smplx, scripted):
    """A start turned 0.7 rad: MNet's +z is the body's forward, so the walk goes along it."""
    model, assets = smplx[1], scripted[1]
    start = np.zeros((1, 55, 3))
    start[0, 0] = yaw(0.7)
    far = np.array([3.0 * np.sin(0.7), 1.0, 3.0 * np.cos(0.7)])
    r = goal.generate(model, start, np.zeros((1, 3)), None, BOX, np.eye(3), far, assets, seed=0)[0]
    assert r["ended"] == "10 steps" and not r["reached"] and len(r["aa"]) == 101
    assert any("3.00 m" in w or "m from the body" in w for w in r["warnings"])
    np.testing.assert_allclose(r["transl"][10] - r["transl"][0], 10 * WALK * np.array([np.sin(0.7), 0, np.cos(0.7)]),
                               atol=1e-6)
    np.testing.assert_allclose(r["aa"][:, 0], np.tile(yaw(0.7), (101, 1)), atol=1e-5)


def test_random_weights_run_end_to_end_and_stop_by_a_rule(smplx, random_assets):
    model, assets = smplx[1], random_assets[1]
    results = goal.generate(model, np.zeros((3, 55, 3)), np.zeros((3, 3)), None, BOX, np.eye(3), [0.1, 0.9, 0.8],
                            assets, samples=2, seed=4)
    assert len(results) == 2
    for r in results:
        assert np.isfinite(r["aa"]).all() and np.isfinite(r["transl"]).all()
        assert r["ended"] == "10 steps" or "diverged" in r["ended"] or r["reached"]
        assert len(r["aa"]) == len(r["transl"]) >= 1
        assert set(r["seconds"]) >= {"gnet", "grasp_optimisation", "mnet", "features", "approach_optimisation"}
    assert np.abs(results[0]["goal_aa"] - results[1]["goal_aa"]).max() > 1e-4  # two draws, two grasps


def test_placement_outside_the_trained_range_is_warned(smplx, scripted):
    model, assets = smplx[1], scripted[1]
    body = goal.Body.of(model, None, assets)
    rest = np.zeros((55, 3))
    assert goal.check_placement(body, rest, np.zeros(3), [0.0, 1.0, 0.9]) == []
    assert "2.50 m" in goal.check_placement(body, rest, np.zeros(3), [0.0, 1.0, 2.5])[0]
    assert any("behind" in w for w in goal.check_placement(body, rest, np.zeros(3), [0.0, 1.0, -0.9]))


def test_bad_input_is_refused_with_the_reason(smplx, scripted, tmp_path):
    model, assets = smplx[1], scripted[1]
    run = lambda **kw: goal.generate(**{**dict(model=model, start_aa=np.zeros((1, 55, 3)),  # noqa: E731
                                                start_transl=np.zeros((1, 3)), betas=None, object_vertices=BOX,
                                                object_rotation=np.eye(3), object_translation=[0, 1, 0.9],
                                                assets=assets), **kw})
    with pytest.raises(goal.GoalError, match="degenerate"):
        run(object_vertices=np.zeros((8, 3)))
    with pytest.raises(goal.GoalError, match="NaN"):
        run(object_vertices=np.full((8, 3), np.nan))
    with pytest.raises(goal.GoalError, match="SMPL-X"):
        run(model=hoikit.open_body())
    with pytest.raises(goal.GoalError, match="cancelled"):
        run(progress=lambda done, total: False)
    with pytest.raises(goal.GoalError, match="gnet.pt \\(missing\\).*mnet.pt \\(missing\\).*goal.is.tue.mpg.de"):
        goal.load_assets(tmp_path)


# --------------------------------------------------------------------------- command line


def test_command_line_writes_takes_at_the_bodys_frame_rate(smplx, scripted, tmp_path, monkeypatch, capsys):
    path, model = smplx
    folder, _, obj = scripted
    official(monkeypatch, folder)
    body = tmp_path / "start.npz"
    contact.write_take(body, model=str(path), poses=np.zeros((20, 55, 3)), trans=np.zeros((20, 3)),
                       object_rotations=np.tile(np.eye(3), (20, 1, 1)), object_translations=np.zeros((20, 3)),
                       framerate=60.0, object_vertices=BOX, object_faces=BOX_FACES)
    mesh = tmp_path / "box.obj"
    mesh.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in BOX) + "".join(f"f {a + 1} {b + 1} {c + 1}\n"
                                                                           for a, b, c in BOX_FACES))
    out = tmp_path / "goal.npz"
    args = ["goal", "--body", str(body), "--object", str(mesh), "--object-pose=" + ",".join(map(str, obj)),
            "--checkpoints", str(folder), "--seed", "0", "--out", str(out), "--report", str(tmp_path / "r.json")]
    assert main(args) == 0
    take = contact.read_take(out)
    report = json.loads((tmp_path / "r.json").read_text())["samples"][0]
    assert report["reached"] and take.framerate == 60.0
    at30 = len(goal.generate(model, np.zeros((1, 55, 3)), np.zeros((1, 3)), None, BOX, np.eye(3), obj,
                             goal.load_assets(folder), seed=0)[0]["aa"])
    assert take.num_frames == report["frames"] == 2 * at30 - 1
    np.testing.assert_allclose(take.object_translations[0], obj, atol=1e-6)
    assert "reached the goal" in capsys.readouterr().out
    annotated = contact.annotate(out)  # the take reads like any other: the hand touches the box at the end
    assert annotated.num_frames == take.num_frames and annotated.body_offsets[-1] > annotated.body_offsets[-2]
    assert main(args[:-4] + ["--samples", "2", "--out", str(out)]) == 0
    assert (tmp_path / "goal_1.npz").exists() and (tmp_path / "goal_2.npz").exists()


def test_command_line_names_what_is_missing(smplx, tmp_path, capsys):
    path, _ = smplx
    body = tmp_path / "start.npz"
    contact.write_take(body, model=str(path), poses=np.zeros((2, 55, 3)), trans=np.zeros((2, 3)),
                       object_rotations=np.tile(np.eye(3), (2, 1, 1)), object_translations=np.zeros((2, 3)),
                       framerate=30.0, object_vertices=BOX, object_faces=BOX_FACES)
    mesh = tmp_path / "box.obj"
    mesh.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in BOX) + "f 1 2 3\n")
    assert main(["goal", "--body", str(body), "--object", str(mesh), "--object-pose", "0,1,0.9",
                 "--checkpoints", str(tmp_path), "--out", str(tmp_path / "o.npz")]) == 1
    err = capsys.readouterr().err
    assert "gnet.pt (missing)" in err and "Traceback" not in err
    assert main(["goal", "--body", str(body), "--object", str(mesh), "--object-pose", "0,1",
                 "--checkpoints", str(tmp_path), "--out", str(tmp_path / "o.npz")]) == 1
    assert "--object-pose" in capsys.readouterr().err


def test_a_z_up_start_goes_to_y_up_and_back(smplx):
    model = smplx[1]
    root = model.joints_rest()[0].astype(np.float64)
    rng = np.random.default_rng(5)
    aa, t = rng.normal(size=(4, 55, 3)) * 0.2, rng.normal(size=(4, 3))
    a2, t2 = goal.from_y_up(*goal.to_y_up(aa, t, root, "z"), root, "z")
    np.testing.assert_allclose(a2, aa, atol=1e-5)
    np.testing.assert_allclose(t2, t, atol=1e-9)
    v0, _ = model.forward(aa.astype(np.float32), transl=t.astype(np.float32))
    ay, ty = goal.to_y_up(aa, t, root, "z")
    v1, _ = model.forward(ay.astype(np.float32), transl=ty.astype(np.float32))
    np.testing.assert_allclose(v1, v0 @ goal.Z_UP_TO_Y_UP.T, atol=3e-5)
