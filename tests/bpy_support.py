"""Blender fixtures and helpers for tests that run with the bpy wheel (`import bpy` is Blender).

Unit tests enable the add-on straight from the source tree: a temporary directory on sys.path
holds `hoikit_dev_addon`, a symlink to `addon/`, enabled with `addon_utils.enable`. Its name must
differ from the `hoikit` Python package, which the add-on imports (installed in the venv by
`scripts/dev_build.sh`, or `python/` when the native module was built in place). The installed
extension (`bl_ext.user_default.hoikit`) is tested separately in a fresh process
(test_extension_install.py).

Import the fixtures into a test module with `from bpy_support import addon, scene  # noqa: F401`.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DEV_ADDON = "hoikit_dev_addon"


def _ensure_hoikit_importable():
    try:
        import hoikit  # noqa: F401
    except ImportError:
        sys.path.insert(0, str(REPO / "python"))


def _raise(err):
    raise err


@pytest.fixture(scope="session")
def addon(tmp_path_factory):
    """The add-on module, enabled from the source tree for the whole session."""
    _ensure_hoikit_importable()
    import addon_utils

    root = tmp_path_factory.mktemp("addon_path")
    (root / DEV_ADDON).symlink_to(REPO / "addon", target_is_directory=True)
    sys.path.insert(0, str(root))
    module = addon_utils.enable(DEV_ADDON, default_set=True, handle_error=_raise)
    yield module
    addon_utils.disable(DEV_ADDON)
    sys.path.remove(str(root))


@pytest.fixture
def scene(addon):
    """An empty scene. read_homefile keeps add-ons (read_factory_settings would unregister them)."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


@pytest.fixture
def preferences(addon):
    """The add-on preferences, restored after the test."""
    import bpy

    prefs = bpy.context.preferences.addons[DEV_ADDON].preferences
    saved = {name: getattr(prefs, name) for name in ("smplx_dir", "mano_dir", "checkpoints_dir")}
    yield prefs
    for name, value in saved.items():
        setattr(prefs, name, value)


def model_to_blender(points) -> np.ndarray:
    """(x, y, z) model (Y up) → (x, -z, y) Blender (Z up), written independently of the add-on."""
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def evaluated_vertices(obj) -> np.ndarray:
    """(V, 3) world-space vertices of `obj` after modifiers (armature, shape keys)."""
    import bpy

    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(3 * len(mesh.vertices), dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
    finally:
        evaluated.to_mesh_clear()
    return co.reshape(-1, 3) @ np.asarray(obj.matrix_world)[:3, :3].T + np.asarray(obj.matrix_world)[:3, 3]


def pose_armature(armature, joint_names, axis_angle):
    """Set pose-bone quaternions from SMPL-X axis-angle (J, 3) (the rig maps them 1:1)."""
    import hoikit.rotations

    for name, quaternion in zip(joint_names, hoikit.rotations.aa_to_quat(axis_angle)):
        armature.pose.bones[name].rotation_quaternion = quaternion.tolist()


def set_shape_values(mesh_obj, prefix, values):
    for k, value in enumerate(np.asarray(values).tolist()):
        mesh_obj.data.shape_keys.key_blocks[f"{prefix}{k:03d}"].value = value


def datablock_counts() -> dict:
    """How many objects/meshes/armatures/shape-key blocks/actions exist (for "scene unchanged")."""
    import bpy

    kinds = ("objects", "meshes", "armatures", "shape_keys", "actions", "materials")
    return {kind: len(getattr(bpy.data, kind)) for kind in kinds}


def add_body(**options):
    """Run hoikit.add_body and return (armature, mesh object) of the new body."""
    import bpy

    bpy.ops.hoikit.add_body(**options)
    armature = bpy.context.active_object
    mesh_obj = next(child for child in armature.children if child.type == 'MESH')
    return armature, mesh_obj


def drive_capture_job(op, capture, context, events=()):
    """A `jobs.CaptureJob` operator's modal path tick by tick (headless Blender has no event
    loop): `events` once its job runs, then timer ticks until it leaves the modal state.
    Returns the stand-in operator (its `progress` and `reports`) and the result."""
    import time
    import types

    fake = types.SimpleNamespace(capture=capture, job=None, progress=[], reports=[], timer="timer",
                                 ERRORS=op.ERRORS, job_name=op.job_name, failure=op.failure)
    fake.show_progress = lambda context, what, fraction: fake.progress.append((what, fraction))
    fake.stop = lambda context: None
    fake.report = lambda kind, text: fake.reports.append((kind, text))
    for name in ("fail", "finish", "make_call"):
        setattr(fake, name, getattr(op, name).__get__(fake))
    while (result := op.step(fake, context)) == {'RUNNING_MODAL'} and fake.job is None:
        pass
    for kind in events:
        result = op.modal(fake, context, types.SimpleNamespace(type=kind))
    while result == {'RUNNING_MODAL'}:
        time.sleep(0.02)
        result = op.step(fake, context)
    return fake, result
