"""A synthetic optical capture written as a real one arrives (hoikit.synthetic.write_capture:
C3D markers of the pick-and-carry, the dummy box and its marker places), then the command line
over it: fit, fit-object, take. The C3D is checked against an independent numpy decode; the
fitted box against the true motion; the body's joints against the true ones."""
import numpy as np
import pytest

import hoikit
from hoikit import contact, layouts, motion, synthetic
from hoikit.c3d import read_c3d
from hoikit.cli import main
from test_c3d import numpy_decode


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return synthetic.write_capture(tmp_path_factory.mktemp("capture"), carry_s=0.3)


def test_the_c3d_holds_the_markers_as_an_independent_decode_reads_them(capture):
    c = read_c3d(capture["c3d"])
    xyz, analog = numpy_decode(capture["c3d"])
    assert analog.size == 0 and c.rate == 60.0 and not c.warnings
    np.testing.assert_array_equal(c.points(), xyz.astype(np.float32))
    assert "box" in c.subjects and len(c.labels) == 41 + 6
    box = xyz[:, -6:] / 1000.0  # mm → m, Z up
    t = capture["truth"]
    places = layouts.load(capture["correspondence"])
    world = np.einsum("fij,vj->fvi", t["object_rotations"], t["object_vertices"]) + t["object_translations"][:, None]
    want = layouts.model_to_world(np.stack([places.surface_points(v, t["object_faces"]) for v in world]), up="z")
    np.testing.assert_allclose(box, want, atol=1e-6)


def test_fit_fit_object_and_take_rebuild_the_motion(capture, tmp_path):
    c3d, d = str(capture["c3d"]), tmp_path
    assert main(["fit", c3d, "--layout", "cmu41", "--out", str(d / "fit.npz")]) == 0
    assert main(["fit-object", c3d, "--subject", "box", "--mesh", str(capture["mesh"]), "--correspondence",
                 str(capture["correspondence"]), "--out", str(d / "box.npz")]) == 0
    assert main(["take", "--body", str(d / "fit.npz"), "--object", str(d / "box.npz"), "--mesh", str(capture["mesh"]),
                 "--out", str(d / "take.npz")]) == 0
    take, t = contact.read_take(d / "take.npz"), capture["truth"]
    assert take.up_axis == "z" and take.num_frames == len(t["poses"]) and take.framerate == 60.0
    # the box: the fitted pose is the true one, turned to Z up
    to_z = layouts.model_to_world(np.eye(3), up="z").T  # columns: the model axes in the capture's
    np.testing.assert_allclose(take.object_translations, t["object_translations"] @ to_z.T, atol=1e-4)
    np.testing.assert_allclose(take.object_rotations, to_z @ t["object_rotations"], atol=1e-4)
    # the body: its joints within a centimetre of the truth (41 markers, no fingers)
    model = hoikit.open_body()
    fit = motion.read_amass(d / "fit.npz")
    _, got = model.forward(fit.full_pose, transl=fit.trans, betas=fit.betas)
    _, want = model.forward(t["poses"], transl=t["trans"])
    body_joints = slice(0, 22)
    error = np.linalg.norm(got[:, body_joints] - layouts.model_to_world(want[:, body_joints], up="z"), axis=2)
    assert np.median(error) < 0.01, np.median(error)
    # a fit and an object fit of different lengths are refused
    assert main(["fit-object", c3d, "--subject", "box", "--stop", "50", "--out", str(d / "short.npz")]) == 0
    assert main(["take", "--body", str(d / "fit.npz"), "--object", str(d / "short.npz"), "--mesh",
                 str(capture["mesh"]), "--out", str(d / "bad.npz")]) == 1


def test_the_capture_pipeline_as_one_job(capture, tmp_path):
    """C3D → fit, fit-object → take (naming the earlier steps' outputs) → contacts → GLB."""
    import json

    from hoikit import jobs

    job = tmp_path / "job.toml"
    job.write_text(f'''[job]
output = "out"

[[take]]
name = "carry"
input = "{capture['c3d']}"

[[step]]
run = "fit"
layout = "cmu41"

[[step]]
run = "fit-object"
subject = "box"
mesh = "{capture['mesh']}"
correspondence = "{capture['correspondence']}"

[[step]]
run = "take"
body = "@1"
object = "@2"
mesh = "{capture['mesh']}"

[[step]]
run = "contacts"

[[step]]
run = "export"
''')
    summary = jobs.run(job, progress=lambda _: None)
    assert summary["done"] == 1, summary
    result = json.loads((tmp_path / "out" / "carry" / "result.json").read_text())
    assert [s["run"] for s in result["steps"]] == ["fit", "fit-object", "take", "contacts", "export"]
    assert contact.read_take(tmp_path / "out" / "carry" / "03_take.npz").num_frames == len(capture["truth"]["poses"])
    assert (tmp_path / "out" / "carry" / "05_export.glb").read_bytes()[:4] == b"glTF"
    bad = job.read_text().replace('body = "@1"', 'body = "@4"')
    job.write_text(bad)
    with pytest.raises(jobs.JobError, match=r"'body' = '@4' must name an earlier step \(@1 … @2\)"):
        jobs.load(job)
