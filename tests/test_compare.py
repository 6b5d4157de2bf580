"""``hoikit compare`` (python/hoikit/compare.py) against analytic values.

The exact tests build both sides from one known motion, independently of the fitter: a fit npz
written by ``layouts.amass_arrays`` (the writer ``hoikit fit`` uses) from known axis-angle poses of
the open body, and a BVH file written here whose skeleton is the open body's own 55 joints
(OFFSETs = rest joint differences, Euler channels from the same rotations, Rodrigues and Euler
angles computed here in numpy, not by hoikit). Compared with itself, every angle and distance is 0;
with the reference's pelvis frame turned by a known constant rotation (the rest of the skeleton
kept in place), the pelvis angle is exactly that rotation, all of it in ``offset_deg``.
"""
import json
from types import SimpleNamespace

import numpy as np
import pytest

import hoikit
from hoikit import cli, compare, layouts, skeletons
from hoikit.compare import CompareError

SOURCE_FRAMES, START, FIT_FRAMES = 12, 2, 8  # the fit covers source frames 2..9 of 12
ORIENTATIONS = {"pelvis": "pelvis", "spine3": "spine3", "head": "head"}
LOCAL = ["spine1", "spine2", "spine3", "neck", "head"]


# ------------------------------------------------------------------------ independent maths


def rodrigues(aa):
    """(…, 3) axis-angle → (…, 3, 3), float64."""
    aa = np.asarray(aa, np.float64)
    theta = np.linalg.norm(aa, axis=-1)[..., None, None]
    k = aa / np.maximum(np.linalg.norm(aa, axis=-1, keepdims=True), 1e-300)
    x, y, z = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(x)
    kx = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2)
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def axis_rotation(axis: str, deg: float) -> np.ndarray:
    return rodrigues(np.radians(deg) * np.eye(3)["xyz".index(axis)])


def euler_deg(r, order: str) -> np.ndarray:
    """(…, 3, 3) → (…, 3) degrees of the channels in ``order`` ("ZYX": R = Rz Ry Rx; "XYZ": R = Rx Ry Rz)."""
    if order == "ZYX":
        a = np.arctan2(r[..., 1, 0], r[..., 0, 0])
        b = np.arcsin(np.clip(-r[..., 2, 0], -1, 1))
        c = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    else:
        a = np.arctan2(-r[..., 1, 2], r[..., 2, 2])
        b = np.arcsin(np.clip(r[..., 0, 2], -1, 1))
        c = np.arctan2(-r[..., 0, 1], r[..., 0, 0])
    angles = np.degrees(np.stack([a, b, c], -1))
    back = np.eye(3)
    for axis, deg in zip(order, np.moveaxis(angles, -1, 0)):
        back = back @ rodrigues(np.radians(deg)[..., None] * np.eye(3)["xyz".index(axis.lower())])
    assert np.abs(back - r).max() < 1e-9  # the decomposition is exact (no pose near gimbal lock)
    return angles


# ------------------------------------------------------------------------ synthetic files


@pytest.fixture(scope="module")
def body():
    return hoikit.open_body()


@pytest.fixture(scope="module")
def motion(body):
    """A known plausible motion of SOURCE_FRAMES frames: betas, axis-angle (F, 55, 3), transl (F, 3)."""
    rng = np.random.default_rng(7)
    pose = rng.normal(0.0, 0.25, (SOURCE_FRAMES, body.num_joints, 3))
    t = np.linspace(0, 1, SOURCE_FRAMES)[:, None]
    pose[:, 0] = np.array([0.1, 0.6, -0.05]) + t * np.array([0.0, 0.8, 0.1])  # the pelvis turns as it walks
    transl = np.array([0.2, 0.9, -0.4]) + t * np.array([1.0, 0.02, 0.5])
    betas = rng.normal(0.0, 0.8, body.num_betas)
    return betas, pose, transl


def write_fit(path, body, motion, up="y", **extra):
    """The fit npz of the motion's frames START..START+FIT_FRAMES, as ``hoikit fit`` writes it."""
    betas, pose, transl = motion
    window = slice(START, START + FIT_FRAMES)
    fit = SimpleNamespace(poses=pose[window].astype(np.float32), betas=betas.astype(np.float32),
                          transl=transl[window].astype(np.float32))
    arrays = layouts.amass_arrays(fit, body, rate=60.0, up=up, source_start=START, source_frames=SOURCE_FRAMES)
    arrays.update(extra)
    np.savez(path, **arrays)
    return path


def write_bvh(path, body, motion, *, unit=1.0, leading=1, trailing=0, pelvis_turn=None):
    """The motion on a BVH skeleton of the body's own joints (model axes, ``unit`` metres per BVH
    unit), with ``leading`` extra frames first. ``pelvis_turn`` (3×3): the Hips joint's frame is
    turned by it (local R0 @ T) while its children's OFFSETs and rotations absorb T, so every
    joint position and every other joint's frame stay as they are."""
    betas, pose, transl = motion
    names, parents = list(body.joint_names), list(body.parents)
    rest = body.joints_rest(betas.astype(np.float32)).astype(np.float64)
    local = rodrigues(pose)  # (F, J, 3, 3)
    offsets = np.array([rest[j] - rest[p] if p >= 0 else np.zeros(3) for j, p in enumerate(parents)])
    if pelvis_turn is not None:
        local = local.copy()
        local[:, 0] = local[:, 0] @ pelvis_turn
        for j, p in enumerate(parents):
            if p == 0:
                offsets[j] = pelvis_turn.T @ offsets[j]
                local[:, j] = pelvis_turn.T @ local[:, j]
    root = rest[0] + transl
    # Extra frames: other poses, so a misaligned window cannot pass.
    rng = np.random.default_rng(11)
    extra = lambda n: (rodrigues(rng.normal(0, 0.4, (n, len(names), 3))), rng.normal(0, 0.3, (n, 3)))  # noqa: E731
    (lead_r, lead_p), (trail_r, trail_p) = extra(leading), extra(trailing)
    local = np.concatenate([lead_r, local, trail_r])
    root = np.concatenate([lead_p, root, trail_p])
    children = {j: [c for c, p in enumerate(parents) if p == j] for j in range(len(names))}
    order = []  # depth first, the order of the channels in a frame
    lines = ["HIERARCHY"]

    def joint(j, depth):
        pad = "  " * depth
        kind = "ROOT" if parents[j] < 0 else "JOINT"
        rot = "Xrotation Yrotation Zrotation" if j % 2 else "Zrotation Yrotation Xrotation"  # both orders
        chans = ("Xposition Yposition Zposition " if parents[j] < 0 else "") + rot
        o = offsets[j] / unit
        lines.extend([f"{pad}{kind} {names[j]}", f"{pad}{{", f"{pad}  OFFSET {o[0]:.17g} {o[1]:.17g} {o[2]:.17g}",
                      f"{pad}  CHANNELS {len(chans.split())} {chans}"])
        order.append((j, "XYZ" if j % 2 else "ZYX"))
        for c in children[j]:
            joint(c, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 0.01 0", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(0, 0)
    lines += ["MOTION", f"Frames: {len(local)}", "Frame Time: 0.0166667"]
    for f in range(len(local)):
        values = list(root[f] / unit)
        for j, o in order:
            values.extend(euler_deg(local[f, j], o))
        lines.append(" ".join(f"{v:.17g}" for v in values))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_profile(path, body, scale=1.0):
    names = list(body.joint_names)
    spec = {"name": "self", "scale_m": scale, "up": "y", "joints": {n: n for n in names},
            "compare": {"orientations": ORIENTATIONS, "local": LOCAL}}
    path.write_text(json.dumps(spec))
    return skeletons.load(path)


def run_cli(argv, capsys):
    status = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


# ------------------------------------------------------------------------ parse_axes


def test_parse_axes_maps_reference_vectors_to_world():
    m = compare.parse_axes("z,x,y")  # world x = BVH z, world y = BVH x, world z = BVH y (CMU C3D vs BVH)
    assert np.array_equal(m @ [1, 2, 3], [3, 1, 2])
    assert np.array_equal(m @ [0, 1, 0], [0, 0, 1])  # BVH up (+Y) is world up (+Z)
    m = compare.parse_axes(" X, -Z ,Y")  # the model → Z-up mapping of layouts.pose_to_world
    assert np.array_equal(m @ [1, 2, 3], [1, -3, 2])
    assert np.array_equal(m, layouts._MODEL_TO_Z_UP)
    assert np.array_equal(compare.parse_axes("x,y,z"), np.eye(3))
    assert np.linalg.det(compare.parse_axes("-x,-y,z")) == pytest.approx(1.0)


@pytest.mark.parametrize("text", ["x,y,-z", "y,x,z", "-x,-y,-z"])
def test_parse_axes_refuses_mirrors(text):
    with pytest.raises(CompareError, match="mirror"):
        compare.parse_axes(text)


@pytest.mark.parametrize("text", ["x,y", "x,y,z,x", "x,x,z", "a,b,c", "", "x y z", "+x,y,z", "--x,y,z"])
def test_parse_axes_refuses_malformed(text):
    with pytest.raises(CompareError, match="three comma-separated signed axes"):
        compare.parse_axes(text)


# ------------------------------------------------------------------------ exact self-consistency


@pytest.mark.parametrize("up, axes, unit", [("y", None, 1.0), ("z", "x,-z,y", 0.01)],
                         ids=["y-up-metres", "z-up-fit-centimetre-bvh"])
def test_a_motion_compared_with_itself_is_zero(tmp_path, body, motion, up, axes, unit):
    fit = write_fit(tmp_path / "fit.npz", body, motion, up=up)
    bvh = write_bvh(tmp_path / "ref.bvh", body, motion, unit=unit)
    skeleton = write_profile(tmp_path / "self.json", body, scale=unit)
    r = compare.compare(fit, bvh, skeleton, body, axes=axes)
    assert r["offset"] == 1 and r["frames"] == FIT_FRAMES
    assert r["reference_frames"] == [START + 1, START + 1 + FIT_FRAMES]
    assert r["axes"] == (axes or "x,y,z") and r["scale_m"] == unit
    assert set(r["orientation"]) == {"pelvis", "spine3", "head"}
    for o in r["orientation"].values():
        assert o["angle_deg"]["frames"] == FIT_FRAMES
        assert o["angle_deg"]["max"] < 1e-3 and o["without_offset_deg"]["max"] < 1e-3
        assert o["offset_angle_deg"] < 1e-3 and np.abs(o["offset_deg"]).max() < 1e-3
    assert r["joint_distance_mm"]["max"] < 1e-3 and r["joint_distance_mm"]["frames"] == FIT_FRAMES * 55
    assert len(r["segments_deg"]) == 54  # every joint but the root, to its parent
    assert max(s["max"] for s in r["segments_deg"].values()) < 1e-3
    # Local rotations: the same angles on both sides, and they are the poses' own angles.
    _, pose, _ = motion
    for name in LOCAL:
        fit_s, ref_s = r["local_deg"]["fit"][name], r["local_deg"]["reference"][name]
        assert fit_s == pytest.approx(ref_s, abs=1e-3)
        truth = np.degrees(np.linalg.norm(pose[START:START + FIT_FRAMES, body.joint_names.index(name)], axis=-1))
        assert fit_s["median"] == pytest.approx(np.median(truth), abs=1e-3)
        assert fit_s["max"] == pytest.approx(truth.max(), abs=1e-3)
    assert "lines_deg" not in r


@pytest.mark.parametrize("axis, deg, expected", [("x", -10.0, (10, 0, 0)), ("y", 7.0, (0, -7, 0)),
                                                  ("z", 25.0, (0, 0, -25))])
def test_a_constant_pelvis_turn_is_the_offset(tmp_path, body, motion, axis, deg, expected):
    """The reference's Hips frame is the fit's pelvis frame turned by T (about the pelvis's own
    axis), so the fit's frame is the reference's turned by T⁻¹: ``offset_deg`` = T⁻¹'s rotation vector."""
    fit = write_fit(tmp_path / "fit.npz", body, motion)
    bvh = write_bvh(tmp_path / "ref.bvh", body, motion, pelvis_turn=axis_rotation(axis, deg))
    r = compare.compare(fit, bvh, write_profile(tmp_path / "self.json", body), body)
    o = r["orientation"]["pelvis"]
    assert o["angle_deg"]["median"] == pytest.approx(abs(deg), abs=0.01)
    assert o["angle_deg"]["p25"] == pytest.approx(abs(deg), abs=0.01)
    assert o["angle_deg"]["max"] == pytest.approx(abs(deg), abs=0.01)
    assert o["offset_deg"] == pytest.approx(expected, abs=0.011)  # rounded to 0.01
    assert o["offset_angle_deg"] == pytest.approx(abs(deg), abs=0.01)
    assert o["without_offset_deg"]["max"] < 1e-3
    for other in ("spine3", "head"):  # only the pelvis frame moved
        assert r["orientation"][other]["angle_deg"]["max"] < 1e-3
    assert r["joint_distance_mm"]["max"] < 1e-3
    assert max(s["max"] for s in r["segments_deg"].values()) < 1e-3


def test_a_varying_difference_is_not_an_offset(tmp_path, body, motion):
    """Half the frames agree and half differ by 20° about up: the constant part is the mean
    rotation (10° about up) and what is left is ±10° in every frame."""
    fit = write_fit(tmp_path / "fit.npz", body, motion)
    betas, pose, transl = motion
    pose = pose.copy()
    turned = np.arange(SOURCE_FRAMES) % 2 == 1
    pose[turned, 0] = [_aa(rodrigues(p) @ axis_rotation("y", 20.0)) for p in pose[turned, 0]]  # R0 @ Ry(20°)
    bvh = write_bvh(tmp_path / "ref.bvh", body, (betas, pose, transl))
    r = compare.compare(fit, bvh, write_profile(tmp_path / "self.json", body), body, offset=1)
    o = r["orientation"]["pelvis"]
    assert o["angle_deg"]["max"] == pytest.approx(20.0, abs=0.01)
    assert o["offset_angle_deg"] == pytest.approx(10.0, abs=0.01)
    assert o["without_offset_deg"]["median"] == pytest.approx(10.0, abs=0.01)
    assert o["without_offset_deg"]["max"] == pytest.approx(10.0, abs=0.01)


def _aa(r):
    """3×3 → axis-angle (angles below 180°)."""
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2 * np.sin(angle))
    return axis * angle


# ------------------------------------------------------------------------ the command line


@pytest.fixture
def files(tmp_path, body, motion):
    """A fit, its exact reference (one leading frame) and the self profile, as paths."""
    write_profile(tmp_path / "self.json", body)
    return SimpleNamespace(fit=write_fit(tmp_path / "fit.npz", body, motion),
                           bvh=write_bvh(tmp_path / "ref.bvh", body, motion),
                           profile=tmp_path / "self.json", dir=tmp_path)


def test_cli_report_and_table(files, capsys):
    report = files.dir / "out" / "compare.json"
    status, out, err = run_cli(["compare", files.fit, files.bvh, "--skeleton", files.profile, "--report", report], capsys)
    assert status == 0 and err == ""
    r = json.loads(report.read_text())
    assert {"orientation", "local_deg", "segments_deg", "joint_distance_mm", "offset", "axes", "scale_m",
            "frames", "reference_frames"} <= set(r)
    assert r["offset"] == 1 and r["orientation"]["pelvis"]["angle_deg"]["max"] < 1e-3
    rows = out.strip().splitlines()
    assert rows[0].split() == ["measure", "fit", "reference"]
    assert len(rows) == 1 + 3 + 1 + 1 + 54 + 1  # header, orientations, neck chain, local rotations, segments, distance
    assert r["neck_chain_deg"]["fit_deg"]["median"] == pytest.approx(r["neck_chain_deg"]["reference_deg"]["median"], abs=1e-3)
    assert rows[1].startswith("pelvis orientation vs pelvis") and "constant part 0.0°" in rows[1]
    assert any(row.startswith("local rotation spine1 / spine2 / spine3 / neck / head") for row in rows)
    assert any(row.startswith("direction left_hip->left_knee") for row in rows)
    assert rows[-1].startswith("joint distance (mapped joints)") and rows[-1].endswith("0.0 mm")


def test_cli_offset_lines_up_a_longer_reference(tmp_path, body, motion, capsys):
    """Five extra frames (one before, four after): refused without --offset, exact with --offset 1."""
    fit = write_fit(tmp_path / "fit.npz", body, motion)
    bvh = write_bvh(tmp_path / "ref.bvh", body, motion, leading=1, trailing=4)
    profile = tmp_path / "self.json"
    write_profile(profile, body)
    status, out, err = run_cli(["compare", fit, bvh, "--skeleton", profile], capsys)
    assert status == 1 and err.count("\n") == 1 and err.startswith("hoikit: error: ")
    assert "frame counts do not line up" in err and "17 frames" in err and "source 12" in err and "--offset" in err
    report = tmp_path / "r.json"
    status, out, err = run_cli(["compare", fit, bvh, "--skeleton", profile, "--offset", "1", "--report", report], capsys)
    assert status == 0, err
    r = json.loads(report.read_text())
    assert r["reference_frames"] == [START + 1, START + 1 + FIT_FRAMES]
    assert r["joint_distance_mm"]["max"] < 1e-3 and r["orientation"]["head"]["angle_deg"]["max"] < 1e-3
    status, out, err = run_cli(["compare", fit, bvh, "--skeleton", profile, "--offset", "0", "--report", report], capsys)
    assert status == 0 and json.loads(report.read_text())["joint_distance_mm"]["median"] > 10  # a frame off


def one_line_error(argv, capsys) -> str:
    status, out, err = run_cli(argv, capsys)
    assert status == 1 and out == ""
    assert err.startswith("hoikit: error: ") and err.count("\n") == 1, err
    return err


def test_cli_reference_of_another_skeleton(files, data_dir, capsys):
    makehuman = data_dir / "bvh" / "makehuman_default163_pose.bvh"
    err = one_line_error(["compare", files.fit, makehuman, "--skeleton", "cmu"], capsys)
    assert "makehuman_default163_pose.bvh: the reference has no joint" in err
    assert "LeftUpLeg" in err and "Hips" in err and "'cmu' skeleton profile" in err


def test_cli_fit_of_another_body(tmp_path, body, motion, files, capsys):
    fit = write_fit(tmp_path / "smplx_fit.npz", body, motion, hoikit_body="smplx")
    err = one_line_error(["compare", fit, files.bvh, "--skeleton", files.profile, "--body", "open"], capsys)
    assert "smplx_fit.npz" in err and "'smplx' body" in err and "'open' body" in err


@pytest.mark.parametrize("offset", ["10", "-3"])
def test_cli_offset_past_the_reference(files, offset, capsys):
    err = one_line_error(["compare", files.fit, files.bvh, "--skeleton", files.profile, "--offset", offset], capsys)
    assert f"the fit's {FIT_FRAMES} frames from source frame {START} with offset {offset}" in err
    assert f"the reference's {SOURCE_FRAMES + 1} frames" in err


def test_cli_fit_without_source_frames_needs_an_offset(tmp_path, body, motion, files, capsys):
    arrays = dict(np.load(files.fit))
    del arrays["hoikit_source_frames"]
    np.savez(tmp_path / "old.npz", **arrays)
    err = one_line_error(["compare", tmp_path / "old.npz", files.bvh, "--skeleton", files.profile], capsys)
    assert "does not record its source's frame count" in err and "--offset" in err
    assert run_cli(["compare", tmp_path / "old.npz", files.bvh, "--skeleton", files.profile, "--offset", "1"],
                   capsys)[0] == 0


@pytest.mark.parametrize("option, value, message", [("--axes", "x,y,-z", "mirror the skeleton"),
                                                    ("--axes", "x,y", "three comma-separated signed axes"),
                                                    ("--scale", "0", "must be positive"),
                                                    ("--scale", "-1", "must be positive")])
def test_cli_bad_axes_and_scale(files, option, value, message, capsys):
    err = one_line_error(["compare", files.fit, files.bvh, "--skeleton", files.profile, option, value], capsys)
    assert message in err


def test_cli_markers_of_another_capture(files, data_dir, capsys):
    c3d = data_dir / "c3d" / "cmu_01_01.c3d"
    err = one_line_error(["compare", files.fit, files.bvh, "--skeleton", files.profile, "--markers", c3d], capsys)
    assert "cmu_01_01.c3d: 2751 frames, but the fit was made from a capture of 12" in err


# ------------------------------------------------------------------------ real CMU pair, lines


def test_cmu_reference_lines_follow_the_capture_markers(tmp_path, body, data_dir, capsys):
    """CMU's own solve (BVH) of cmu_01_01.c3d: its hip and shoulder lines lie along the capture's
    waist and shoulder markers' left-right axes once the BVH is turned by the profile's
    capture_axes ('z,x,y', the default for a fit of a C3D) and lined up one frame later (auto).
    The fit is a stand-in (the open body at rest, lying in the Z-up world), so only the
    reference's numbers are judged."""
    start, frames = 1000, 4
    arrays = {"poses": np.zeros((frames, 165), np.float32), "trans": np.zeros((frames, 3), np.float32),
              "betas": np.zeros(body.num_betas, np.float32), "mocap_framerate": np.float64(120.0),
              "gender": "neutral", "surface_model_type": "smplx", "hoikit_body": "open",
              "hoikit_source_start": np.int64(start), "hoikit_source_frames": np.int64(2751),
              "hoikit_marker_labels": np.array(["LFWT", "RFWT", "LBWT", "RBWT"])}
    np.savez(tmp_path / "fit.npz", **arrays)
    c3d, bvh = data_dir / "c3d" / "cmu_01_01.c3d", data_dir / "bvh" / "cmu_01_01.bvh"
    report = tmp_path / "r.json"
    status, out, err = run_cli(["compare", tmp_path / "fit.npz", bvh, "--markers", c3d, "--report", report], capsys)
    assert status == 0, err
    r = json.loads(report.read_text())
    assert {"orientation", "local_deg", "segments_deg", "lines_deg"} <= set(r)
    assert r["axes"] == "z,x,y" and r["offset"] == 1 and r["reference_frames"] == [start + 1, start + 1 + frames]
    assert r["scale_m"] == pytest.approx(0.0254 / 0.45, rel=1e-4)
    hips, shoulders = r["lines_deg"]["hips"], r["lines_deg"]["shoulders"]
    assert hips["markers"] == ["LFWT", "LBWT", "RFWT", "RBWT"] and shoulders["markers"] == ["LSHO", "RSHO"]
    assert hips["reference_joints"] == ["LeftUpLeg", "RightUpLeg"]
    assert hips["reference"]["frames"] == frames and hips["reference"]["max"] < 5.0
    assert shoulders["reference"]["max"] < 8.0
    assert set(r["local_deg"]["reference"]) == {"LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head"}
    assert set(r["orientation"]) == {"pelvis", "spine3", "head"}
    rows = out.splitlines()
    assert any(row.startswith("hips line vs LFWT/LBWT/RFWT/RBWT left-right") for row in rows)
    assert any(row.startswith("shoulders line vs LSHO/RSHO left-right") for row in rows)
    # The BVH in its own axes (no turn) is far off: the axes convention is what lines them up.
    status, out, err = run_cli(["compare", tmp_path / "fit.npz", bvh, "--markers", c3d, "--report", report,
                                "--axes", "x,y,z"], capsys)
    assert status == 0 and json.loads(report.read_text())["lines_deg"]["hips"]["reference"]["median"] > 45


def _skeletal(names, positions):
    f, j = positions.shape[:2]
    eye = np.broadcast_to(np.eye(3), (f, j, 3, 3))
    return compare.Skeletal(list(names), np.full(j, -1), positions, eye, eye)


def test_line_entries_against_known_marker_axes():
    """Fit hip line along +X; the capture's waist markers' left-right axis turned 30° about Z
    (Plug-in Gait names with a subject prefix); the reference's hip line on the markers' axis;
    one frame misses a marker (left out, not averaged around); no shoulder markers."""
    frames = 5
    turn = np.radians(30.0)
    lr = np.array([np.cos(turn), np.sin(turn), 0.0])  # left-right axis of the markers
    fwd = np.array([-np.sin(turn), np.cos(turn), 0.0])
    centre = np.array([0.3, -0.2, 1.0])
    fit = _skeletal(["left_hip", "right_hip", "left_shoulder", "right_shoulder"],
                    np.broadcast_to(np.array([[0.1, 0, 1], [-0.1, 0, 1], [0.2, 0, 1.5], [-0.2, 0, 1.5]]),
                                    (frames, 4, 3)).copy())
    ref = _skeletal(["LHip", "RHip"], np.broadcast_to(np.array([centre + 0.09 * lr, centre - 0.09 * lr]),
                                                      (frames, 2, 3)).copy())
    labels = ["Sub:LASI", "Sub:RASI", "Sub:LPSI", "Sub:RPSI", "Sub:C7"]
    asis, psis = centre + 0.1 * fwd, centre - 0.08 * fwd
    points = np.broadcast_to(np.array([asis + 0.12 * lr, asis - 0.12 * lr, psis + 0.05 * lr, psis - 0.05 * lr,
                                       centre + [0, 0, 0.5]]), (frames, 5, 3)).copy()
    points[2, 2] = np.nan  # LPSI missing in frame 2
    joints = {"LHip": "left_hip", "RHip": "right_hip"}
    out = compare.line_entries(fit, ref, joints, labels, points)
    assert set(out) == {"hips"}
    hips = out["hips"]
    assert hips["markers"] == ["LASI", "LPSI", "RASI", "RPSI"]
    assert hips["fit"]["frames"] == frames - 1 and hips["reference"]["frames"] == frames - 1
    assert hips["fit"]["median"] == pytest.approx(30.0, abs=1e-9) and hips["fit"]["max"] == pytest.approx(30.0, abs=1e-9)
    assert hips["reference"]["max"] < 1e-6
    assert hips["reference_joints"] == ["LHip", "RHip"]
    # The CMU names win when both sets are there; the shoulders appear with LSHO/RSHO.
    labels += ["LFWT", "LBWT", "RFWT", "RBWT", "LSHO", "RSHO"]
    cmu = np.array([centre + 0.1 * fwd + 0.12 * lr, centre - 0.1 * fwd + 0.12 * lr, centre + 0.1 * fwd - 0.12 * lr,
                    centre - 0.1 * fwd - 0.12 * lr, [0.2, 0.01, 1.5], [-0.2, -0.01, 1.5]])
    points = np.concatenate([points, np.broadcast_to(cmu, (frames, 6, 3))], axis=1)
    out = compare.line_entries(fit, ref, joints, labels, points)
    assert out["hips"]["markers"] == ["LFWT", "LBWT", "RFWT", "RBWT"] and out["hips"]["fit"]["frames"] == frames
    assert out["shoulders"]["fit"]["median"] == pytest.approx(np.degrees(np.arctan2(0.02, 0.4)), abs=1e-9)
    assert "reference" not in out["shoulders"]  # the reference's shoulders are not mapped


def test_segment_direction_splits_a_constant_offset_from_what_varies():
    """A fit whose knee sits where the reference's would after a constant 12° turn of the thigh
    in the reference hip's own axes: 12° in every frame, all of it constant."""
    rng = np.random.default_rng(7)
    frames = 50
    rot = lambda axis, deg: rodrigues(np.asarray(axis, float) / np.linalg.norm(axis) * np.radians(deg))  # noqa: E731
    hip_frames = np.stack([rot(rng.normal(size=3), rng.uniform(0, 40)) for _ in range(frames)])
    thigh = np.array([0.0, -0.42, 0.03])
    offset = rot([1.0, 0.0, 0.0], 12.0)
    names, parents = ["hip", "knee"], np.array([-1, 0])
    hips = rng.normal(size=(frames, 3))
    def skeletal(local_dir):
        positions = np.stack([hips, hips + np.einsum("fij,j->fi", hip_frames, local_dir)], axis=1)
        globals_ = np.stack([hip_frames, hip_frames], axis=1)
        return compare.Skeletal(names, parents, positions, globals_, globals_)
    ref, fit = skeletal(thigh), skeletal(offset @ thigh)
    entry = compare.segment_entries(fit, ref, {"hip": "hip", "knee": "knee"})["hip->knee"]
    assert entry["median"] == pytest.approx(12.0, abs=1e-6)
    assert entry["constant_deg"] == pytest.approx(12.0, abs=1e-6)
    assert entry["without_constant_deg"]["max"] < 1e-4


def _posed(names, globals_):
    f, j = globals_.shape[:2]
    return compare.Skeletal(list(names), np.full(j, -1), np.zeros((f, j, 3)), globals_, globals_)


def test_marker_convention_separates_the_rest_convention_from_the_fit_error():
    """The thorax markers sit at p in the fit's rest frame and at Qᵀp in the reference joint's
    frame (a rest convention Q of 9° about X). The fit's thorax is the reference's turned by Qᵀ
    (what the convention alone explains) and then by a 2° error E about Y: the convention comes
    out as Q and what is left is E, whatever the motion."""
    rng = np.random.default_rng(3)
    frames = 6
    q, e = axis_rotation("x", 9.0), axis_rotation("y", 2.0)
    ref_g = np.array([rodrigues(rng.normal(0, 0.5, 3)) for _ in range(frames)])
    placed = {"C7": np.array([0.0, 0.1, -0.1]), "T10": np.array([0.0, -0.15, -0.12]),
              "CLAV": np.array([0.0, 0.08, 0.08]), "STRN": np.array([0.0, -0.05, 0.11])}
    origin = np.array([0.2, 1.3, -0.4])
    captured = {n: np.einsum("fab,b->fa", ref_g, q.T @ p) + origin for n, p in placed.items()}
    captured["T10"][1] = np.nan  # a gap: that frame is left out
    fit = _posed(["spine3"], (ref_g @ q.T @ e)[:, None])
    ref = _posed(["Spine1"], ref_g[:, None])
    out = compare.marker_convention(fit, ref, "spine3", "Spine1", captured, placed)
    assert out["markers"] == ["C7", "T10", "CLAV", "STRN"]
    assert out["turn_deg"] == pytest.approx([9.0, 0.0, 0.0], abs=0.01) and out["angle_deg"] == pytest.approx(9.0, abs=1e-3)
    assert out["without_deg"]["median"] == pytest.approx(2.0, abs=1e-3) and out["without_deg"]["max"] == pytest.approx(2.0, abs=1e-3)
    assert compare.marker_convention(fit, ref, "spine3", "Spine1", {k: v for k, v in captured.items() if k != "C7"}, placed) is None


def test_neck_chain_is_the_total_turn_from_thorax_to_head():
    """Thorax → head turns of 10° about X and then 20° about X: 30° in all, for either skeleton
    whatever the joints between, and at least half of it at one of two joints."""
    frames = 4
    thorax = np.array([rodrigues(np.array([0.1 * k, 0.3, 0.0])) for k in range(frames)])
    neck, head = thorax @ axis_rotation("x", 10.0), thorax @ axis_rotation("x", 30.0)
    fit = _posed(["spine3", "neck", "head"], np.stack([thorax, neck, head], 1))
    ref = _posed(["Spine1", "Head"], np.stack([thorax, head @ axis_rotation("z", 4.0)], 1))
    out = compare.chain_entry(fit, ref, {"Spine1": "spine3", "Head": "head"})
    assert out["fit"] == ["spine3", "head"] and out["reference"] == ["Spine1", "Head"]
    assert out["fit_deg"]["median"] == pytest.approx(30.0, abs=1e-6)
    expected = np.degrees(np.arccos((np.trace(axis_rotation("x", 30.0) @ axis_rotation("z", 4.0)) - 1) / 2))
    assert out["reference_deg"]["median"] == pytest.approx(expected, abs=1e-6)


def test_landmark_distances_from_each_skeletons_joint_centre():
    """Shoulder markers 6 cm above the fit's shoulder and 18 cm above the reference's; wrist bar
    markers either side of the fit's wrist (centroid on it); a gap in one frame is left out;
    joints without their landmarks in the capture are not listed."""
    frames = 4
    fit = _skeletal(["left_shoulder", "left_wrist", "left_knee"], np.broadcast_to(
        np.array([[0.2, 1.4, 0.0], [0.25, 0.8, 0.1], [0.1, 0.5, 0.0]]), (frames, 3, 3)).copy())
    ref = _skeletal(["LeftArm", "LeftHand", "LeftLeg"], fit.positions - [0.0, 0.12, 0.0])
    labels = ["Sub:LSHO", "LWRA", "LWRB"]
    points = np.broadcast_to(np.array([[0.2, 1.46, 0.0], [0.25, 0.8, 0.13], [0.25, 0.8, 0.07]]), (frames, 3, 3)).copy()
    points[1, 1] = np.nan
    joints = {"LeftArm": "left_shoulder", "LeftHand": "left_wrist", "LeftLeg": "left_knee"}
    out = compare.landmark_entries(fit, ref, joints, labels, points)
    assert set(out) == {"left_shoulder", "left_wrist"}
    shoulder, wrist = out["left_shoulder"], out["left_wrist"]
    assert shoulder["markers"] == ["LSHO"] and shoulder["reference"] == "LeftArm"
    assert shoulder["fit_mm"]["median"] == pytest.approx(60.0) and shoulder["reference_mm"]["median"] == pytest.approx(180.0)
    assert wrist["markers"] == ["LWRA", "LWRB"] and wrist["fit_mm"]["frames"] == frames - 1
    assert wrist["fit_mm"]["max"] == pytest.approx(0.0, abs=1e-9) and wrist["reference_mm"]["median"] == pytest.approx(120.0)
