"""Blender: "Auto-grasp" closes the active body's hand onto a chosen mesh at the current frame,
keyed in a new action (the captured one is kept), and a failure changes nothing."""
import json

import numpy as np
import pytest

from bpy_support import add_body, addon, datablock_counts, evaluated_vertices, scene  # noqa: F401

bpy = pytest.importorskip("bpy")


def sphere_at_palm(armature, side="right", radius=0.04, gap=0.012):
    """A UV sphere in front of the body's rest palm, in world coordinates."""
    import hoikit
    from hoikit import grasp

    bpy.context.view_layer.update()  # the armature's matrix_world
    centre, normal, _ = grasp.palm_frame(hoikit.open_body(), side)
    model_point = centre + normal * (radius + gap)
    local = np.array([model_point[0], -model_point[2], model_point[1]])  # model → Blender axes
    world = np.array(armature.matrix_world) @ np.append(local, 1.0)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, location=world[:3], segments=48, ring_count=24)
    bpy.context.view_layer.update()  # the new object's matrix_world
    return bpy.context.active_object, world[:3]


def test_auto_grasp_keys_the_hand_in_a_new_action(addon, scene):
    armature, body = add_body()
    armature.location = (0.4, -0.2, 0.1)
    armature.animation_data_create().action = bpy.data.actions.new("captured")
    ball, centre = sphere_at_palm(armature)
    scene.hoikit_grasp.object = ball
    scene.frame_set(7)
    bpy.context.view_layer.objects.active = armature
    assert bpy.ops.hoikit.auto_grasp() == {'FINISHED'}
    assert armature.animation_data.action.name == "captured grasp"
    assert "captured" in bpy.data.actions and armature.animation_data.action != bpy.data.actions["captured"]
    report = json.loads(body["hoikit_grasp_report"])
    assert report["holds"] and report["frame"] == 7  # (its penetration counts the thigh beside the ball too)
    # In the scene: the evaluated hand touches the ball (analytic distance to its centre).
    bpy.context.view_layer.update()
    verts = evaluated_vertices(body)
    gap = np.linalg.norm(verts - centre, axis=1) - 0.04
    import hoikit
    from hoikit import grasp
    hand = grasp.hand_vertices(hoikit.open_body(), "right")
    assert gap[hand].min() > -0.003, f"{-gap[hand].min() * 1e3:.1f} mm inside"
    assert np.sort(gap[hand])[:50].max() < 0.003, "many hand vertices on the ball"


def test_hand_inside_the_object_is_reported_and_changes_nothing(addon, scene):
    armature, body = add_body()
    import hoikit
    from hoikit import grasp

    centre, _, _ = grasp.palm_frame(hoikit.open_body(), "right")
    world = np.array(armature.matrix_world) @ np.append([centre[0], -centre[2], centre[1]], 1.0)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.06, location=world[:3])
    bpy.context.view_layer.update()
    scene.hoikit_grasp.object = bpy.context.active_object
    bpy.context.view_layer.objects.active = armature
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="inside the object"):
        bpy.ops.hoikit.auto_grasp()
    assert datablock_counts() == before and "hoikit_grasp_report" not in body


def test_a_lateral_grasp_makes_a_fist_and_closes_the_thumb_on_a_plate(addon, scene):
    """Grasp "Lateral" on a plate lying on the side of the rest hand's index finger (where
    hoikit.grasp.place_lateral puts one, moved with the hand back to rest): the keyed fingers
    are the fist, and the thumb and the index hold the plate."""
    import hoikit
    from hoikit import grasp, rotations
    from hoikit.synthetic import box_mesh

    armature, body = add_body()
    model = hoikit.open_body()
    v, f = box_mesh((0.05, 0.025, 0.003))
    pose, transl = grasp.place_lateral(model, v, f, approach=(1, 0, 0), inset=0.015)
    turn, pelvis = rotations.aa_to_matrix(pose[0].astype(np.float32)).astype(np.float64), model.joints_rest()[0]
    rest = (v - pelvis - transl) @ turn + pelvis  # the plate in the frame of the body at rest
    plate = bpy.data.meshes.new("plate")
    plate.from_pydata([(x, -z, y) for x, y, z in rest], [], [tuple(int(i) for i in t) for t in f])
    obj = bpy.data.objects.new("plate", plate)
    scene.collection.objects.link(obj)
    scene.hoikit_grasp.object, scene.hoikit_grasp.kind = obj, 'LATERAL'
    bpy.context.view_layer.objects.active = armature
    assert bpy.ops.hoikit.auto_grasp() == {'FINISHED'}
    report = json.loads(body["hoikit_grasp_report"])
    assert report["kind"] == "lateral" and report["holds"], report
    assert {"thumb", "index"} <= set(report["fingers_in_contact"]) and report["penetration_depth_mm"] <= 1.0
    bone = armature.pose.bones["right_middle2"]
    fist = grasp.curled(model, np.zeros((model.num_joints, 3)))[model.joint_names.index("right_middle2")]
    angle = 2 * np.degrees(np.arccos(min(1.0, abs(bone.rotation_quaternion[0]))))
    assert abs(angle - np.degrees(np.linalg.norm(fist))) < 0.5, angle
