"""File > Import > hoikit take: the body and the object of a take where the take puts them, for a
Y-up take (the rig turns model axes to Blender's) and a Z-up one (shown as is), at the take's frame
rate; a bad file changes nothing."""
import numpy as np
import pytest

from bpy_support import addon, scene  # noqa: F401  (fixtures)

bpy = pytest.importorskip("bpy")

BLENDER_AXES = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)


@pytest.fixture(scope="module")
def takes(tmp_path_factory):
    import hoikit
    from hoikit import contact, motion, synthetic

    root = tmp_path_factory.mktemp("takes")
    carry = synthetic.pick_and_carry(carry_s=0.3)
    contact.write_take(root / "y_up.npz", **carry)
    t = contact.read_take(root / "y_up.npz")
    rest = hoikit.open_body().joints_rest()[0].astype(np.float64)
    to_z = motion.Z_UP_TO_Y_UP.T
    poses, trans = motion.turn_body(t.poses, t.trans, to_z, rest)
    contact.write_take(root / "z_up.npz", model="open", poses=poses, trans=trans, framerate=t.framerate,
                       object_rotations=to_z @ t.object_rotations, object_translations=t.object_translations @ to_z.T,
                       object_vertices=t.object_vertices, object_faces=t.object_faces, object_name=t.object_name,
                       up_axis="z")
    return root, t


@pytest.mark.parametrize("name", ["y_up", "z_up"])
def test_the_take_is_where_the_take_puts_it(addon, scene, takes, name):
    import hoikit

    root, t = takes
    assert bpy.ops.hoikit.import_take(filepath=str(root / f"{name}.npz")) == {'FINISHED'}
    armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    box = bpy.data.objects[t.object_name]
    model = hoikit.open_body()
    _, joints = model.forward(t.poses, transl=t.trans)
    assert scene.render.fps == int(t.framerate) and scene.frame_end - scene.frame_start + 1 == t.num_frames
    for f in (0, t.num_frames // 2, t.num_frames - 1):
        scene.frame_set(scene.frame_start + f)
        m = np.array(armature.matrix_world)
        heads = np.array([(m @ np.append(np.array(armature.pose.bones[n].head), 1))[:3] for n in model.joint_names])
        np.testing.assert_allclose(heads, joints[f] @ BLENDER_AXES.T, atol=1e-4)
        world = np.array(box.matrix_world)
        verts = np.array([v.co for v in box.data.vertices]) @ world[:3, :3].T + world[:3, 3]
        want = (t.object_vertices @ t.object_rotations[f].T + t.object_translations[f]) @ BLENDER_AXES.T
        np.testing.assert_allclose(verts, want, atol=1e-5)


def test_a_bad_take_changes_nothing(addon, scene, tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a take")
    before = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="bad.npz"):
        bpy.ops.hoikit.import_take(filepath=str(bad))
    assert len(bpy.data.objects) == before
