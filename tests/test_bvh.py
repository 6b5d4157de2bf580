"""The BVH reader (hoikit.bvh) against the real files and an independent numpy evaluation."""
import numpy as np
import pytest

import hoikit
from hoikit.bvh import inspect, read_bvh
import reference_bvh as ref

CMU, MAKEHUMAN = "cmu_01_01.bvh", "makehuman_default163_pose.bvh"

TWO_JOINTS = """HIERARCHY
ROOT a
{{
\tOFFSET 0 0 0
\tCHANNELS {channels}
\tJOINT b
\t{{
\t\tOFFSET 1 0 0
\t\tCHANNELS 0
\t\tEnd Site
\t\t{{
\t\t\tOFFSET 1 0 0
\t\t}}
\t}}
}}
MOTION
Frames: 1
Frame Time: 0.04
{values}
"""


def two_joints(tmp_path, channels, values, name="tiny.bvh"):
    path = tmp_path / name
    path.write_text(TWO_JOINTS.format(channels=channels, values=values))
    return path


def bvh_path(data_dir, name):
    return data_dir / "bvh" / name


def test_cmu_counts_and_frame_time(data_dir):
    b = read_bvh(bvh_path(data_dir, CMU))
    assert (len(b.joint_names), b.num_frames, b.motion.shape) == (31, 2752, (2752, 96))
    assert b.frame_time == 0.0083333 and b.rate == pytest.approx(120.0, rel=1e-4)
    assert b.channels[0] == ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
    assert all(c == ["Zrotation", "Yrotation", "Xrotation"] for c in b.channels[1:])
    assert b.joint_names[:3] == ["Hips", "LHipJoint", "LeftUpLeg"]
    assert b.parents.dtype == np.int32 and b.parents[0] == -1 and b.parents[2] == 1
    assert len(b.end_sites) == 7 and b.positions == "replace"


def test_makehuman_counts_and_delta_positions(data_dir):
    b = read_bvh(bvh_path(data_dir, MAKEHUMAN))
    assert (len(b.joint_names), b.num_frames, b.motion.shape) == (163, 1, (1, 891))
    assert b.frame_time == 0.041667 and len(b.end_sites) == 49
    six = [j for j, c in enumerate(b.channels) if len(c) == 6]
    assert len(six) == 134 and six[0] == 0  # the root and 133 other joints
    assert all(c[3:] == ["Xrotation", "Yrotation", "Zrotation"] for c in b.channels if len(c) == 6)
    # Its non-root position channels are deltas near zero, so "auto" adds them to the OFFSET and
    # the local translations equal the offsets; replacing would collapse every bone.
    assert b.positions == "add"
    t = b.local_translations()[0]
    np.testing.assert_allclose(t[six[1:]], b.offsets[six[1:]], atol=1e-3)


@pytest.mark.parametrize("name, positions", [(CMU, "replace"), (MAKEHUMAN, "add"), (MAKEHUMAN, "replace")])
def test_world_positions_match_numpy_reference(data_dir, name, positions):
    path = bvh_path(data_dir, name)
    b = read_bvh(path, positions)
    want = ref.world_positions(ref.parse(path), positions)
    frames = sorted({0, 1, len(want) // 2, len(want) - 1} & set(range(len(want))))
    for f in frames:
        got = b.world_positions(f, f + 1)[0]
        scale = max(1.0, np.abs(want[f]).max())
        assert got.dtype == np.float64
        assert np.abs(got - want[f]).max() <= 1e-6 * scale, (name, f)
    np.testing.assert_allclose(b.world_positions(), want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_local_rotations_match_numpy_reference(data_dir):
    path = bvh_path(data_dir, CMU)
    rots, _ = ref.local_transforms(ref.parse(path), "replace")
    got = read_bvh(path).local_rotations(100, 110)
    assert got.shape == (10, 31, 3, 3) and got.dtype == np.float32
    np.testing.assert_allclose(got, np.stack(rots, axis=1)[100:110], atol=1e-6)


def test_frame_ranges_follow_python_slices(data_dir):
    b = read_bvh(bvh_path(data_dir, CMU))
    whole = b.world_positions()
    np.testing.assert_array_equal(b.world_positions(-3), whole[-3:])
    np.testing.assert_array_equal(b.world_positions(5, 2), whole[5:5])
    assert b.local_translations(0, 10_000).shape == (2752, 31, 3)


def test_quarter_turn_about_z_moves_child_onto_y(tmp_path):
    b = read_bvh(two_joints(tmp_path, "3 Zrotation Yrotation Xrotation", "90 0 0"))
    np.testing.assert_allclose(b.world_positions()[0, 1], [0, 1, 0], atol=1e-12)
    assert b.end_sites[0][0] == 1 and np.array_equal(b.end_sites[0][1], [1, 0, 0])


def test_channel_order_is_the_rotation_order(tmp_path):
    # Same angles (X = 90°, Y = 90°): XYZ gives Rx·Ry·x̂ = ŷ, ZYX gives Ry·Rx·x̂ = −ẑ.
    xyz = read_bvh(two_joints(tmp_path, "3 Xrotation Yrotation Zrotation", "90 90 0", "xyz.bvh"))
    zyx = read_bvh(two_joints(tmp_path, "3 Zrotation Yrotation Xrotation", "0 90 90", "zyx.bvh"))
    np.testing.assert_allclose(xyz.world_positions()[0, 1], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(zyx.world_positions()[0, 1], [0, 0, -1], atol=1e-12)
    rx, ry = ref.axis_rotation("X", np.array([90.0]))[0], ref.axis_rotation("Y", np.array([90.0]))[0]
    np.testing.assert_allclose(xyz.local_rotations()[0, 0], rx @ ry, atol=1e-7)
    np.testing.assert_allclose(zyx.local_rotations()[0, 0], ry @ rx, atol=1e-7)


def test_root_position_channels_replace_the_offset(tmp_path):
    text = TWO_JOINTS.format(channels="6 Zposition Xposition Yposition Zrotation Yrotation Xrotation", values="3 1 2 0 0 0")
    path = tmp_path / "root.bvh"
    path.write_text(text.replace("OFFSET 0 0 0", "OFFSET 5 5 5"))
    np.testing.assert_array_equal(read_bvh(path).world_positions()[0], [[1, 2, 3], [2, 2, 3]])


def test_inspect(data_dir):
    path = bvh_path(data_dir, CMU)
    info = inspect(path)
    assert info["kind"] == "bvh" and info["frames"] == 2752 and info["units"] is None and info["subjects"] == []
    assert info["labels"][0] == "Hips" and info["rate"] == pytest.approx(120.0, rel=1e-4)
    fr = inspect(path, frame=10)["frame"]
    assert fr["index"] == 10 and fr["valid"] == 31 and len(fr["points"]) == 31
    np.testing.assert_allclose(fr["points"]["Hips"], read_bvh(path).motion[10, :3])
    lo, hi = np.array(fr["bbox"])
    assert np.all(lo <= fr["points"]["Head"]) and np.all(fr["points"]["Head"] <= hi)
    with pytest.raises(ValueError, match="frame 2752"):
        inspect(path, frame=2752)


GOOD = TWO_JOINTS.format(channels="3 Zrotation Yrotation Xrotation", values="90 0 0")
BAD = {
    "truncated": (GOOD[: GOOD.index("End Site")], "line 10: the file ends inside joint 'b'"),
    "no_motion": (GOOD[: GOOD.index("MOTION")], "no MOTION section"),
    "short_frame": (GOOD.replace("90 0 0", "90 0"), "line 19: frame 0 has 2 values, expected 3"),
    "missing_frames": (GOOD.replace("Frames: 1", "Frames: 4"), "ends after 1 of the 4 frames"),
    "huge_frame_count": (GOOD.replace("Frames: 1", "Frames: 1000000000000"), "1 of the 1000000000000 frames"),
    "not_a_number": (GOOD.replace("90 0 0", "90 x1 0"), "line 19: frame 0: 'x1' is not a number"),
    "nan": (GOOD.replace("90 0 0", "NaN 0 0"), "'NaN' is not a finite number"),
    "inf": (GOOD.replace("OFFSET 1 0 0\n\t\tCHANNELS", "OFFSET inf 0 0\n\t\tCHANNELS"), "line 8: OFFSET: 'inf' is not a finite"),
    "extra_brace": (GOOD.replace("MOTION", "}\nMOTION"), "line 16: '}' without a matching '{'"),
    "missing_brace": (GOOD.replace("\t}\n}\n", "\t}\n"), "MOTION inside the hierarchy"),
    "two_roots": (GOOD.replace("MOTION", "ROOT c\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nMOTION"), "a second ROOT"),
    "bad_channel": (GOOD.replace("3 Zrotation", "3 Qrotation"), "'Qrotation' is not a channel name"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_raise_model_error_naming_file_and_line(tmp_path, case):
    text, message = BAD[case]
    path = tmp_path / f"{case}.bvh"
    path.write_text(text)
    with pytest.raises(hoikit.ModelError) as e:
        read_bvh(path)
    assert str(e.value).startswith(str(path)) and message in str(e.value)


def test_missing_file_is_a_model_error(tmp_path):
    with pytest.raises(hoikit.ModelError, match="nothing.bvh"):
        read_bvh(tmp_path / "nothing.bvh")
