"""GLB export from the Rust core (issue 14): the synthetic pick-and-carry take on the open body.
Its joints are recomputed here from the file alone (pygltflib reads it; the node hierarchy and the
animation samplers are evaluated in numpy) and compared with hoikit's own forward pass at every
frame; the object's keys against the take's; a Z-up take comes out Y up; bad input and
unwritable folders fail without leaving a file."""
import json

import numpy as np
import pytest

import hoikit
from hoikit import contact, export, synthetic
from hoikit.cli import main

pygltflib = pytest.importorskip("pygltflib")


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "carry.npz"
    contact.write_take(path, **synthetic.pick_and_carry(carry_s=0.5))
    return path


def read(path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an independent reader's warning fails the test
        g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()

    def array(index):
        a = g.accessors[index]
        view = g.bufferViews[a.bufferView]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a.type]
        dtype = {5126: np.float32, 5123: np.uint16, 5125: np.uint32}[a.componentType]
        start = (view.byteOffset or 0) + (a.byteOffset or 0)
        return np.frombuffer(blob, dtype, a.count * width, start).reshape(a.count, width)

    return g, array


def quat_matrix(q):
    x, y, z, w = np.moveaxis(np.asarray(q, np.float64), -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def joint_world_positions(path):
    """(F, J, 3) joint positions from the file: node translations/rotations, animated or not."""
    g, array = read(path)
    skin = g.skins[0]
    anim = g.animations[0]
    frames = g.accessors[anim.samplers[0].input].count
    rot = {n: np.tile(g.nodes[n].rotation or [0, 0, 0, 1], (frames, 1)) for n in range(len(g.nodes))}
    tra = {n: np.tile(g.nodes[n].translation or [0, 0, 0], (frames, 1)) for n in range(len(g.nodes))}
    for c in anim.channels:
        out = array(anim.samplers[c.sampler].output)
        (rot if c.target.path == "rotation" else tra)[c.target.node] = out
    parent = {child: n for n, node in enumerate(g.nodes) for child in (node.children or [])}
    world = {}

    def resolve(n):
        if n not in world:
            r, t = quat_matrix(rot[n]), np.asarray(tra[n], np.float64)
            if n in parent:
                pr, pt = resolve(parent[n])
                r, t = pr @ r, pt + np.einsum("fij,fj->fi", pr, t)
            world[n] = (r, t)
        return world[n]

    return np.stack([resolve(n)[1] for n in skin.joints], axis=1), g, array


def test_the_glb_joints_are_hoikits_at_every_frame(take, tmp_path):
    t = contact.read_take(take)
    out = export.export(take, tmp_path / "carry.glb")
    positions, g, array = joint_world_positions(out)
    model = hoikit.open_body()
    _, joints = model.forward(t.poses, transl=t.trans)
    assert positions.shape == joints.shape == (t.num_frames, model.num_joints, 3)
    assert np.abs(positions - joints).max() < 1e-4  # 0.1 mm
    assert [g.nodes[n].name for n in g.skins[0].joints] == model.joint_names
    times = array(g.animations[0].samplers[0].input)[:, 0]
    np.testing.assert_allclose(times, np.arange(t.num_frames) / t.framerate, rtol=1e-6)
    # the object: its node's keys are the take's rotations and translations
    obj = next(n for n, node in enumerate(g.nodes) if node.name == t.object_name)
    keys = {c.target.path: array(g.animations[0].samplers[c.sampler].output) for c in g.animations[0].channels
            if c.target.node == obj}
    np.testing.assert_allclose(quat_matrix(keys["rotation"]), t.object_rotations, atol=1e-5)
    np.testing.assert_allclose(keys["translation"], t.object_translations, atol=1e-6)
    # skinning data: 8 influences in two sets, weights summing to one
    prim = g.meshes[g.nodes[next(n for n, node in enumerate(g.nodes) if node.skin is not None)].mesh].primitives[0]
    w = array(prim.attributes.WEIGHTS_0) + 0
    w1 = array(prim.attributes.WEIGHTS_1)
    np.testing.assert_allclose(w.sum(axis=1) + w1.sum(axis=1), 1.0, atol=1e-5)


def test_the_skinned_mesh_matches_the_forward_pass(take, tmp_path):
    """Skinning the file's rest mesh with its own weights and joints gives hoikit's posed vertices
    (no pose correctives: the file has none by default)."""
    t = contact.read_take(take)
    out = export.export(take, tmp_path / "carry.glb")
    positions, g, array = joint_world_positions(out)
    body = next(n for n in g.nodes if n.skin is not None)
    prim = g.meshes[body.mesh].primitives[0]
    rest = array(prim.attributes.POSITION).astype(np.float64)
    joints = np.concatenate([array(prim.attributes.JOINTS_0), array(prim.attributes.JOINTS_1)], axis=1)
    weights = np.concatenate([array(prim.attributes.WEIGHTS_0), array(prim.attributes.WEIGHTS_1)], axis=1)
    ibm = array(g.skins[0].inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    model = hoikit.open_body()
    frame = t.num_frames // 2
    verts, _ = model.forward(t.poses[frame], transl=t.trans[frame], correctives=False)
    _, pos = positions, positions[frame]
    # world rotations of the joints at that frame, from the file
    g2 = pygltflib.GLTF2().load(str(out))
    anim = g2.animations[0]
    rot = {c.target.node: array(anim.samplers[c.sampler].output)[frame] for c in anim.channels if c.target.path == "rotation"}
    local = [quat_matrix(rot[n]) for n in g.skins[0].joints]
    world = []
    for k, p in enumerate(model.parents):
        world.append(local[k] if p < 0 else world[p] @ local[k])
    mats = np.zeros((len(world), 4, 4))
    mats[:, :3, :3], mats[:, :3, 3], mats[:, 3, 3] = world, pos, 1.0
    skin = np.einsum("vk,vkij->vij", weights, (mats @ ibm)[joints])
    skinned = np.einsum("vij,vj->vi", skin[:, :3, :3], rest) + skin[:, :3, 3]
    assert np.abs(skinned - verts).max() < 2e-4


def test_a_z_up_take_comes_out_y_up(take, tmp_path):
    from hoikit import motion

    t = contact.read_take(take)
    model = hoikit.open_body()
    root = model.joints_rest()[0].astype(np.float64)
    back = motion.Z_UP_TO_Y_UP.T  # the take's Y-up scene turned to Z up
    poses, trans = motion.turn_body(t.poses, t.trans, back, root)
    z_up = tmp_path / "z_up.npz"
    contact.write_take(z_up, model="open", poses=poses, trans=trans, framerate=t.framerate,
                       object_rotations=back @ t.object_rotations, object_translations=t.object_translations @ back.T,
                       object_vertices=t.object_vertices, object_faces=t.object_faces, up_axis="z")
    positions, _, _ = joint_world_positions(export.export(z_up, tmp_path / "z_up.glb"))
    _, joints = model.forward(t.poses, transl=t.trans)
    assert np.abs(positions - joints).max() < 2e-4


def test_command_line_export_and_its_errors(take, tmp_path, capsys):
    out = tmp_path / "cli" / "carry.glb"
    assert main(["export", str(take), "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"glTF" and "exported" in capsys.readouterr().out
    assert main(["export", str(take), "--out", str(tmp_path / "carry.fbx")]) == 1
    assert "unknown export format 'fbx'" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["export", str(take), "--out", str(blocker / "x.glb")]) == 1
    assert "cannot be written" in capsys.readouterr().err
    assert not list(tmp_path.glob("**/.*.tmp"))


def corrective_take(tmp_path, frames, seed):
    """A take of random poses on the SMPL-X-format test body (the open body has no correctives):
    (take path, model, poses)."""
    from hoikit.testbody import write_test_body

    path = write_test_body(tmp_path / "SMPLX_TEST.npz")
    model = hoikit.load_model(path)
    poses = np.random.default_rng(seed).normal(size=(frames, model.num_joints, 3)).astype(np.float32) * 0.3
    take = tmp_path / "t.npz"
    contact.write_take(take, model=str(path), poses=poses, trans=np.zeros((frames, 3)), framerate=24.0,
                       object_rotations=np.tile(np.eye(3), (frames, 1, 1)), object_translations=np.zeros((frames, 3)),
                       object_vertices=np.eye(3), object_faces=[[0, 1, 2]])
    return take, model, poses


def test_pose_correctives_are_morph_targets(tmp_path):
    """One morph target per pose feature, their weights R − I of each frame; off by default."""
    from hoikit import rotations

    take, model, poses = corrective_take(tmp_path, 3, seed=0)
    g, array = read(export.export(take, tmp_path / "c.glb", correctives=True))
    prim = g.meshes[next(n for n in g.nodes if n.skin is not None).mesh].primitives[0]
    assert model.num_pose_correctives > 0 and len(prim.targets) == model.num_pose_correctives
    weights = next(array(g.animations[0].samplers[c.sampler].output) for c in g.animations[0].channels
                   if c.target.path == "weights")
    want = rotations.pose_features(rotations.aa_to_matrix(poses))
    np.testing.assert_allclose(weights.reshape(3, -1), want, atol=1e-6)
    g, _ = read(export.export(take, tmp_path / "plain.glb"))
    assert not g.meshes[next(n for n in g.nodes if n.skin is not None).mesh].primitives[0].targets


def usd_check(take, out, correctives=False):
    import os
    import subprocess
    import sys
    from pathlib import Path

    pytest.importorskip("pxr")
    here = Path(__file__).parent
    run = subprocess.run([sys.executable, str(here / "usd_check.py"), str(take), str(out), "1" if correctives else "0"],
                         capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(here)})
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1])


def test_usd_joints_through_usdskel_are_hoikits(take, tmp_path):
    t = contact.read_take(take)
    r = usd_check(take, tmp_path / "carry.usdc")
    assert r["valid"] and r["joints"] == hoikit.open_body().num_joints and len(r["errors"]) == t.num_frames
    assert max(r["errors"]) < 1e-4 and r["object_error"] < 1e-5
    assert r["fps"] == t.framerate and r["up"] == "Y"
    assert r["blend_shapes"] == 0


def test_usd_pose_correctives_are_blend_shapes(tmp_path):
    take, model, _ = corrective_take(tmp_path, 2, seed=1)
    r = usd_check(take, tmp_path / "t.usda", correctives=True)
    assert r["blend_shapes"] == model.num_pose_correctives and max(r["errors"]) < 1e-4
