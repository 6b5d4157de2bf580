"""The built extension zip installs headlessly and its bundled native wheel works.

Slow: the first run builds the wheel with zig (4-5 min on 2 cores; the dev-fast profile, without
the release build's LTO, into dist/dev-fast/); later runs reuse it while it is newer than every
source (`build_extension.py --if-stale`). One build per session.
"""
import importlib.util
import json
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BUILD_SCRIPT = REPO / "scripts" / "build_extension.py"
PROFILE = "dev-fast"  # the release profile's LTO adds 2 minutes to CI, and packaging is the same

# Runs in a fresh interpreter: a new Blender with user resources in a temp dir.
INSTALL_SCRIPT = r'''
import json, sys, time
from pathlib import Path

zip_path, user_dir, repo_python = sys.argv[1:4]
# The venv's editable install puts the source tree on sys.path; the wheel must work without it.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(repo_python).resolve()]
import bpy

start = time.perf_counter()
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
install_s = time.perf_counter() - start
import hoikit
module = "bl_ext.user_default.hoikit"
bpy.ops.wm.read_homefile(use_empty=True)
bpy.ops.hoikit.add_body()
body = bpy.context.active_object
print("RESULT " + json.dumps({
    "enabled": module in bpy.context.preferences.addons,
    "hoikit_file": hoikit.__file__,
    "open_body_vertices": hoikit.open_body().num_vertices,
    "objects": sorted(o.name for o in bpy.data.objects),
    "body_kind": body["hoikit_kind"],
    "mesh_vertices": len(body.children[0].data.vertices),
    "install_s": install_s,
}))
'''


def load_build_script():
    spec = importlib.util.spec_from_file_location("build_extension", BUILD_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def extension_zip():
    start = time.perf_counter()
    result = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--if-stale", "--profile", PROFILE], cwd=REPO,
                            capture_output=True, text=True, timeout=1200)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    print(f"build_extension.py --if-stale --profile {PROFILE}: {time.perf_counter() - start:.1f} s")
    return load_build_script().zip_path(PROFILE)


def test_zip_validates_and_has_a_wheel_per_platform(extension_zip):
    build = load_build_script()
    tool, tags = build.blender_ext_paths()
    result = subprocess.run([sys.executable, str(tool), "validate", f"--valid-tags={tags}",
                             str(extension_zip)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    build.check_zip_platforms(extension_zip)  # exits on failure
    with zipfile.ZipFile(extension_zip) as archive:
        wheel_name = next(n for n in archive.namelist() if n.endswith(".whl"))
        assert "manylinux_2_28_x86_64" in wheel_name, "zig fallback used: wheel needs a newer glibc"
        assert "abi3" in wheel_name


def test_install_in_fresh_blender(extension_zip, tmp_path):
    user_dir = tmp_path / "blender_user"
    script = tmp_path / "install_and_run.py"
    script.write_text(INSTALL_SCRIPT)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user_dir), HOME=str(tmp_path))
    start = time.perf_counter()
    result = subprocess.run([sys.executable, str(script), str(extension_zip), str(user_dir),
                             str(REPO / "python")], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - start
    lines = [line for line in result.stdout.splitlines() if line.startswith("RESULT ")]
    assert result.returncode == 0 and lines, result.stdout[-4000:] + result.stderr[-4000:]
    info = json.loads(lines[-1].removeprefix("RESULT "))
    print(f"install {info['install_s']:.2f} s, whole subprocess {wall:.1f} s")
    assert info["enabled"]
    assert Path(info["hoikit_file"]).is_relative_to(user_dir), info["hoikit_file"]
    assert info["open_body_vertices"] > 1000
    assert info["body_kind"] == "open"
    assert info["mesh_vertices"] == info["open_body_vertices"]
    assert len(info["objects"]) == 2


BAKE_SCRIPT = r'''
import sys
from pathlib import Path
take, blend = sys.argv[1:3]
from hoikit import bake, contact, synthetic
contact.write_take(take, **synthetic.pick_and_carry(carry_s=0.2))
bake.bake(take, blend, source_addon=False)  # the installed extension, not the checkout's addon/
print("BAKED", Path(blend).stat().st_size)
'''


def _tree_mode(root: Path, dirs: int, files: int) -> None:
    for p in sorted(root.rglob("*"), reverse=True) + [root]:
        p.chmod(dirs if p.is_dir() else files)


def test_bake_enables_the_extension_from_a_read_only_system_repository(extension_zip, tmp_path):
    """A farm's shared, read-only extension folder (BLENDER_SYSTEM_EXTENSIONS holding
    system/hoikit/): `bake` enables bl_ext.system.hoikit explicitly in a fresh Blender whose user
    folder is empty; only that user folder is written (the wheel goes into its .local)."""
    system = tmp_path / "shared_extensions"
    with zipfile.ZipFile(extension_zip) as archive:
        archive.extractall(system / "system" / "hoikit")
    _tree_mode(system, 0o555, 0o444)
    env = dict(os.environ, BLENDER_SYSTEM_EXTENSIONS=str(system), BLENDER_USER_RESOURCES=str(tmp_path / "user"),
               HOME=str(tmp_path))
    try:
        result = subprocess.run([sys.executable, "-c", BAKE_SCRIPT, str(tmp_path / "carry.npz"), str(tmp_path / "carry.blend")],
                                cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    finally:
        _tree_mode(system, 0o755, 0o644)  # so that pytest can clean up
    assert result.returncode == 0 and "BAKED" in result.stdout, result.stdout[-3000:] + result.stderr[-3000:]
    assert (tmp_path / "carry.blend").stat().st_size > 100_000
    assert any((tmp_path / "user").rglob("site-packages")), "the wheel went into the user folder"
