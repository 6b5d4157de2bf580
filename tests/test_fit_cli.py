"""`hoikit fit` and `hoikit fit-object` on real captures: outputs, reports, read-back through the
AMASS reader, and one-line errors. Numbers are checked against the Python API and against
geometry computed here (marker places on the re-posed body)."""
import json
import subprocess
import sys

import numpy as np
import pytest

import hoikit
from hoikit import layouts, rigid
from hoikit.animation import c3d_points_m

BOX = "c3d/ezc3d_vicon_nexus_box_prop.c3d"
ART_TOOLS = "c3d/c3dorg_art_human_tools_int16.c3d"
CMU = "c3d/cmu_02_05.c3d"
STAT_KEYS = {"median", "p95", "max", "count"}


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "hoikit.cli", *map(str, args)], capture_output=True, text=True)


def assert_one_line_error(result, *fragments):
    assert result.returncode == 1, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hoikit: error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


# --------------------------------------------------------------------------- fit-object

def test_fit_object_box(data_dir, tmp_path):
    out, report_path = tmp_path / "box.npz", tmp_path / "box.json"
    result = run_cli("fit-object", data_dir / BOX, "--subject", "boite", "--out", out, "--report", report_path)
    assert result.returncode == 0, result.stderr
    report = json.loads(report_path.read_text())
    saved = np.load(out)
    c3d = hoikit.read_c3d(data_dir / BOX)
    ids, _ = rigid.select_markers(c3d.labels, c3d.subjects, subject="boite")
    expected = rigid.fit_rigid(c3d_points_m(c3d)[:, ids], outlier_distance=0.02)
    np.testing.assert_allclose(saved["rotations"], expected.rotations, atol=1e-6)
    np.testing.assert_allclose(saved["translations"], expected.translations, atol=1e-6)
    assert list(saved["labels"]) == [c3d.labels[i] for i in ids] and float(saved["mocap_framerate"]) == 100.0
    assert report["frames"] == 580 and report["frames_fitted"] == 580 and report["frames_per_second"] > 0
    assert set(report["residual_mm"]["overall"]) == STAT_KEYS
    assert set(report["residual_mm"]["per_marker"]) == set(saved["labels"])
    assert report["residual_mm"]["frame_rms"]["max"] <= 2.0  # acceptance: ≤ 2 mm per frame
    assert report["frames_flagged"]["count"] == 0
    np.testing.assert_allclose(report["residual_mm"]["overall"]["median"],
                               np.nanmedian(expected.residuals) * 1000, rtol=1e-5)


def test_fit_object_art_tool_and_its_choice(data_dir, tmp_path):
    out = tmp_path / "tool.npz"
    assert_one_line_error(run_cli("fit-object", data_dir / ART_TOOLS, "--subject", "Tools", "--out", out),
                          "2 ART bodies (TOOL1, TOOL2)", "--art-body")
    result = run_cli("fit-object", data_dir / ART_TOOLS, "--art-body", "TOOL2", "--out", out)
    assert result.returncode == 0, result.stderr
    saved = np.load(out)
    np.testing.assert_allclose(saved["reference"], [[0, 0, 0], [0, 0.02, 0], [0, 0, 0.02]], atol=2e-4)
    assert np.nanmax(saved["rms"]) < 0.002


def test_fit_object_on_a_mesh_with_a_correspondence(data_dir, tmp_path):
    """The box's own marker constellation as a mesh: the mesh fit must give the same motion."""
    c3d = hoikit.read_c3d(data_dir / BOX)
    ids, _ = rigid.select_markers(c3d.labels, c3d.subjects, subject="boite")
    constellation = rigid.fit_rigid(c3d_points_m(c3d)[:, ids])
    mesh = tmp_path / "box.obj"
    order = [3, 0, 5, 1, 7, 2, 6, 4]  # mesh vertex k holds marker order[k]
    lines = [f"v {x} {y} {z}" for x, y, z in constellation.reference[order]]
    mesh.write_text("\n".join(lines + ["f 1 2 3", "f 3 4 5", "f 5 6 7", "f 7 8 1"]) + "\n")
    markers = [{"label": c3d.labels[ids[m]], "vertex": k} for k, m in enumerate(order)]
    correspondence = layouts.new("box", ("mesh", 8), markers, default_offset_m=0.0).save(tmp_path / "box.json")
    out = tmp_path / "fit.npz"
    result = run_cli("fit-object", data_dir / BOX, "--subject", "boite", "--mesh", mesh,
                     "--correspondence", correspondence, "--out", out)
    assert result.returncode == 0, result.stderr
    saved = np.load(out)
    np.testing.assert_allclose(saved["rotations"], constellation.rotations, atol=1e-4)
    np.testing.assert_allclose(saved["translations"], constellation.translations, atol=1e-4)
    assert_one_line_error(run_cli("fit-object", data_dir / BOX, "--subject", "boite", "--mesh", mesh,
                                  "--out", out), "--mesh and --correspondence go together")


def test_fit_object_bad_input_is_one_line(data_dir, tmp_path):
    out = tmp_path / "x.npz"
    assert_one_line_error(run_cli("fit-object", data_dir / BOX, "--subject", "nobody", "--out", out),
                          "no subject 'nobody'")
    assert_one_line_error(run_cli("fit-object", data_dir / BOX, "--names", "gauche_ext,droite_ext",
                                  "--out", out), "at least 3 markers, 2 selected")
    assert_one_line_error(run_cli("fit-object", data_dir / BOX, "--subject", "boite", "--start", "9999",
                                  "--out", out), "no frame shows all 8 markers")
    assert_one_line_error(run_cli("fit-object", tmp_path / "missing.c3d", "--subject", "boite", "--out", out),
                          "missing.c3d")
    assert not out.exists()


# ---------------------------------------------------------------------------------- fit

def test_fit_body_bad_input_is_one_line(data_dir, tmp_path):
    out = tmp_path / "x.npz"
    assert_one_line_error(run_cli("fit", data_dir / CMU, "--layout", "nope", "--out", out), "nope: no such layout")
    assert_one_line_error(run_cli("fit", data_dir / CMU, "--layout", "testbody_dense", "--out", out),
                          "testbody_dense.json: the layout is for a smplx model with 10475 vertices; this model has 13380")
    assert_one_line_error(run_cli("fit", data_dir / BOX, "--layout", "cmu41", "--subject", "boite", "--out", out),
                          "no label matches the layout 'cmu41'")
    assert not out.exists()


def test_fit_body_cmu_capture(data_dir, tmp_path):
    """Acceptance: the open body on all 1,854 frames of CMU 02_05 with the CMU 41 layout."""
    pytest.importorskip("hoikit.fit")
    out, report_path = tmp_path / "cmu.npz", tmp_path / "cmu.json"
    result = run_cli("fit", data_dir / CMU, "--body", "open", "--layout", "cmu41", "--out", out,
                     "--report", report_path)
    assert result.returncode == 0, result.stderr
    report = json.loads(report_path.read_text())
    overall = report["residual_mm"]["overall"]
    assert report["frames"] == 1854 and report["frames_per_second"] > 0
    assert overall["median"] <= 15.0 and overall["p95"] <= 30.0, overall
    assert len(report["residual_mm"]["per_marker"]) == 41 and report["labels"]["unknown"] == []
    # The result reads back as AMASS, and re-posing the body with it puts the fitted marker
    # places (Stage I, stored alongside) onto the captured markers in the file's Z-up world.
    sequence = hoikit.read_amass(out)
    assert sequence.full_pose.shape == (1854, 55, 3) and sequence.rate == 120.0
    saved = np.load(out)
    body = hoikit.open_body()
    fitted = layouts.from_placement(saved["hoikit_marker_labels"], saved["hoikit_marker_vertex"],
                                    saved["hoikit_marker_face"], saved["hoikit_marker_barycentric"],
                                    saved["hoikit_marker_offset"], body)
    c3d = hoikit.read_c3d(data_dir / CMU)
    captured = c3d_points_m(c3d)[:, [c3d.labels.index(label) for label in fitted.labels]]
    frames = [0, 927, 1853]
    verts, _ = body.forward(sequence.full_pose[frames], betas=sequence.betas, transl=sequence.trans[frames])
    for k, f in enumerate(frames):
        distance = np.linalg.norm(fitted.surface_points(verts[k], body.faces) - captured[f], axis=1)
        assert np.nanmedian(distance) < 0.015, (f, np.nanmedian(distance))


# --------------------------------------------------------------------------- fit-joints

CMU_BVH = "bvh/cmu_01_01.bvh"


def bvh_rate(data_dir):
    return hoikit.read_bvh(data_dir / CMU_BVH).rate  # 1 / 0.008333 s


def test_fit_joints_cmu_bvh(data_dir, tmp_path):
    out, report_path = tmp_path / "joints.npz", tmp_path / "joints.json"
    result = run_cli("fit-joints", data_dir / CMU_BVH, "--stop", 400, "--out", out, "--report", report_path)
    assert result.returncode == 0, result.stderr
    report = json.loads(report_path.read_text())
    assert report["frames"] == 400 and report["skeleton"] == "cmu" and len(report["mapped"]) == 16
    assert report["error_mm"]["median"] < 5.0 and report["error_mm"]["p95"] < 12.0, report["error_mm"]
    # Independent check: pose the open body from the AMASS-style result and measure its joints
    # against the BVH's, scaled as the profile says.
    seq = hoikit.read_amass(out)
    assert seq.num_frames == 400 and seq.body_kind == "open" and seq.rate == pytest.approx(bvh_rate(data_dir))
    body = hoikit.open_body()
    _, joints = body.forward(seq.full_pose, betas=seq.betas, transl=seq.trans)
    bvh = hoikit.read_bvh(data_dir / CMU_BVH)
    targets = bvh.world_positions(0, 400) * report["scale_m"]
    names = list(bvh.joint_names)
    errors = np.concatenate([np.linalg.norm(joints[:, body.joint_names.index(j)] - targets[:, names.index(n)], axis=1)
                             for n, j in report["mapped"].items()]) * 1000
    assert np.median(errors) == pytest.approx(report["error_mm"]["median"], abs=0.05)
    assert np.percentile(errors, 95) == pytest.approx(report["error_mm"]["p95"], abs=0.2)


def test_fit_joints_bad_input_is_one_line(data_dir, tmp_path):
    out = tmp_path / "x.npz"
    assert_one_line_error(run_cli("fit-joints", data_dir / CMU_BVH, "--skeleton", "nope", "--out", out),
                          "no shipped skeleton profile 'nope'", "cmu")
    makehuman = data_dir / "bvh/makehuman_default163_pose.bvh"
    assert_one_line_error(run_cli("fit-joints", makehuman, "--out", out), str(makehuman), "'cmu' skeleton profile")
    bad = tmp_path / "bad.json"
    bad.write_text('{"joints": {}}')
    assert_one_line_error(run_cli("fit-joints", data_dir / CMU_BVH, "--skeleton", bad, "--out", out), str(bad))
    assert not out.exists()
