"""Frame-rate resampling against an independent float64 numpy slerp: target frame k is the source
at time k/dst, i.e. between frames floor(s) and ceil(s) with s = k·src/dst (not integer steps)."""
import numpy as np
import pytest

from hoikit import motion


def quat(aa):
    aa = np.asarray(aa, np.float64)
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    axis = np.divide(aa, angle, out=np.zeros_like(aa), where=angle > 0)
    return np.concatenate([np.cos(angle / 2), axis * np.sin(angle / 2)], -1)


def slerp(a, b, t):
    """Shortest-path slerp of unit quaternions (..., 4)."""
    d = np.sum(a * b, -1, keepdims=True)
    b = np.where(d < 0, -b, b)
    theta = np.arccos(np.clip(np.abs(d), -1, 1))
    s = np.sin(theta)
    wa = np.where(s > 1e-9, np.sin((1 - t) * theta) / np.where(s > 1e-9, s, 1), 1 - t)
    wb = np.where(s > 1e-9, np.sin(t * theta) / np.where(s > 1e-9, s, 1), t)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def reference(source, src, dst, interpolate):
    """The source evaluated at t = k/dst for every k that fits in its duration."""
    n = len(source)
    m = int(np.floor((n - 1) * dst / src + 1e-9)) + 1
    out = []
    for k in range(m):
        s = min(k * src / dst, n - 1)
        i0 = int(np.floor(s))
        i1 = min(i0 + 1, n - 1)
        out.append(interpolate(source[i0], source[i1], s - i0))
    return np.array(out)


def angle_between(qa, qb):
    """Rotation angle between two (sets of) unit quaternions, sign-independent: |a − b| = 2 sin(θ/4)
    (well conditioned for small angles, unlike arccos of the dot product)."""
    qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    qb = qb / np.linalg.norm(qb, axis=-1, keepdims=True)
    chord = np.minimum(np.linalg.norm(qa - qb, axis=-1), np.linalg.norm(qa + qb, axis=-1))
    return 4 * np.arcsin(np.clip(chord / 2, 0, 1))


def smooth_motion(n, joints=4, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)[:, None, None]
    return (rng.normal(0, 1.0, (1, joints, 3)) + rng.normal(0, 1.5, (1, joints, 3)) * np.sin(3 * t)).astype(np.float32)


@pytest.mark.parametrize("src, dst, n", [(120, 30, 240), (100, 30, 200), (50, 30, 100)])
def test_axis_angle_equals_slerp_of_the_source_at_target_times(src, dst, n):
    poses = smooth_motion(n)
    out = motion.resample_aa(poses, src, dst)
    m = int(np.floor((n - 1) * dst / src)) + 1
    assert out.shape == (m, 4, 3) and motion.resample_frame_count(n, src, dst) == m
    q = quat(poses)
    want = reference(q, src, dst, lambda a, b, w: slerp(a, b, w))
    err = angle_between(quat(out), want).max()
    print(f"{src} Hz -> {dst} Hz: max rotation error {err:.2e} rad over {m} frames")
    assert err < 1e-5


def test_100_to_30_is_not_an_integer_step():
    poses = smooth_motion(101)
    out = motion.resample_aa(poses, 100, 30)
    assert len(out) == 31  # 1 s at 30 Hz, not 34 frames of a 3-frame step
    q = quat(poses)
    # frame 1 is at t = 1/30 s = source position 3.333..., between frames 3 and 4
    np.testing.assert_array_less(angle_between(quat(out[1]), slerp(q[3], q[4], 1 / 3)), 1e-5)
    assert angle_between(quat(out[1]), q[3]).max() > 1e-3
    assert angle_between(quat(out[10]), q[33]).max() > 1e-3 and angle_between(quat(out[3]), q[10]).max() < 1e-6


def test_constant_velocity_rotation_is_reproduced():
    axis = np.array([0.36, 0.48, 0.8])  # unit
    omega = 2.5  # rad/s; angles stay below pi over the 1.2 s
    t_src = np.arange(121) / 100.0
    poses = (axis * omega * t_src[:, None])[:, None].astype(np.float32)
    out = motion.resample_aa(poses, 100, 30)
    t_dst = np.arange(len(out)) / 30.0
    np.testing.assert_allclose(out[:, 0], axis * omega * t_dst[:, None], atol=2e-6)
    assert len(out) == 37


def test_ends_clamp():
    poses = smooth_motion(121)
    out = motion.resample_aa(poses, 120, 30)
    assert len(out) == 31
    np.testing.assert_array_equal(out[0], poses[0])
    np.testing.assert_array_equal(out[-1], poses[-1])  # t = 1 s is exactly the last source frame
    np.testing.assert_array_equal(out, poses[::4])  # an aligned ratio copies frames unchanged
    short = motion.resample_aa(poses[:119], 120, 30)  # last target (t = 29/30) stays inside
    assert len(short) == 30
    one = motion.resample_aa(poses[:1], 120, 30)
    np.testing.assert_array_equal(one, poses[:1])
    up = motion.resample_linear(np.array([[0.0], [1.0]], np.float32), 10, 100)  # upsampling
    np.testing.assert_allclose(up[:, 0], np.arange(11) / 10, atol=1e-7)


def test_linear_translations():
    rng = np.random.default_rng(3)
    trans = rng.normal(0, 1, (150, 3)).astype(np.float32)
    out = motion.resample_linear(trans, 100, 30)
    want = reference(trans.astype(np.float64), 100, 30, lambda a, b, w: a + w * (b - a))
    assert out.shape == want.shape == (45, 3)
    np.testing.assert_allclose(out, want, atol=1e-6)
    markers = rng.normal(0, 1, (50, 7, 3)).astype(np.float32)  # any trailing shape
    assert motion.resample_linear(markers, 50, 30).shape == (30, 7, 3)


def test_quaternions_take_the_short_way():
    poses = smooth_motion(100, joints=3, seed=5)
    q = quat(poses)
    flipped = q * np.where(np.arange(100) % 2, -1.0, 1.0)[:, None, None]  # same rotations
    out = motion.resample_quat(flipped.astype(np.float32), 50, 30)
    want = reference(q, 50, 30, lambda a, b, w: slerp(a, b, w))
    assert out.shape == want.shape
    assert angle_between(out.astype(np.float64), want).max() < 1e-5
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-6)
    naive = reference(flipped, 50, 30, lambda a, b, w: (1 - w) * a + w * b)  # long way round
    naive /= np.linalg.norm(naive, axis=-1, keepdims=True)
    assert angle_between(naive, want).max() > 1e-2  # a sign-blind blend fails the 1e-5 check


def test_bad_arguments():
    with pytest.raises(ValueError, match="frame rates must be positive"):
        motion.resample_aa(smooth_motion(5), 0, 30)
    with pytest.raises(ValueError, match=r"poses must have shape \(N, J, 3\)"):
        motion.resample_aa(np.zeros((5, 3), np.float32), 60, 30)
    with pytest.raises(ValueError, match=r"quaternions must have shape \(N, J, 4\)"):
        motion.resample_quat(np.zeros((5, 2, 3), np.float32), 60, 30)
    with pytest.raises(ValueError, match="NaN"):
        motion.resample_linear(np.full((4, 3), np.nan), 60, 30)
