#!/usr/bin/env python3
"""Build the Blender extension zip: native wheel + add-on + manifest → dist/hoikit-<version>.zip.

    .venv/bin/python scripts/build_extension.py [--if-stale] [--no-zig] [--profile dev-fast]

1. `maturin build --release --zig --compatibility manylinux_2_28` (Blender's glibc baseline;
   a plain build gets the host's newer tag). Falls back to a plain build, loudly, if zig fails.
   `--profile dev-fast` builds without the release profile's LTO (2 minutes less on 2 cores: what
   the install test uses) into dist/dev-fast/, so it is never taken for the release zip.
2. Stages `addon/*`, the root manifest with `wheels` filled in, and `wheels/*.whl`.
3. Validates and builds with `blender_ext.py` from the installed bpy wheel (not vendored).
4. Checks the zip has a wheel for every declared platform (`--split-platforms` once produced a
   zip without one, silently: blender-notes §3.3).
"""
import argparse
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DIST = REPO / "dist"
MANIFEST = REPO / "blender_manifest.toml"
ASSETS = REPO / "python" / "hoikit" / "data" / "body_model"
ASSET_FILES = ("makehuman_base.obj", "rig.default.json", "weights.default.json", "LICENSE-CC0.md")
# What the wheel / the zip are made of: an output newer than all of these is fresh.
WHEEL_SOURCES = ("native", "python/hoikit", "pyproject.toml", "Cargo.toml", "Cargo.lock")
ZIP_SOURCES = WHEEL_SOURCES + ("addon", "blender_manifest.toml", "scripts/build_extension.py")
# Wheel platform tag → Blender platform (blender_ext.py: blender_platforms_from_wheel_platform).
PLATFORM_TAGS = (
    (re.compile(r"manylinux.*_x86_64|linux_x86_64"), "linux-x64"),
    (re.compile(r"manylinux.*_aarch64|linux_aarch64"), "linux-arm64"),
    (re.compile(r"win_amd64"), "windows-x64"),
    (re.compile(r"win_arm64"), "windows-arm64"),
    (re.compile(r"macosx_.*_x86_64"), "macos-x64"),
    (re.compile(r"macosx_.*_arm64"), "macos-arm64"),
    (re.compile(r"macosx_.*_universal2"), "macos-x64"),
    (re.compile(r"macosx_.*_universal2"), "macos-arm64"),
)


def log(message):
    print(f"[build_extension] {message}", flush=True)


def manifest_version() -> str:
    return tomllib.loads(MANIFEST.read_text())["version"]


def out_dir(profile: str = "release") -> Path:
    return DIST if profile == "release" else DIST / profile


def zip_path(profile: str = "release") -> Path:
    return out_dir(profile) / f"hoikit-{manifest_version()}.zip"


def newest_mtime(sources) -> float:
    newest = 0.0
    for name in sources:
        path = REPO / name
        files = path.rglob("*") if path.is_dir() else [path]
        newest = max([newest] + [f.stat().st_mtime for f in files if f.is_file()
                                 and "__pycache__" not in f.parts and f.suffix != ".so"])
    return newest


def is_fresh(output: Path, sources) -> bool:
    return output.is_file() and output.stat().st_mtime > newest_mtime(sources)


def blender_ext_paths():
    """(blender_ext.py, tags.py) inside the installed bpy wheel, found without importing bpy."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        sys.exit("bpy is not installed in this Python: run with the project's .venv/bin/python")
    root = Path(spec.origin).parent
    tool = next(root.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"), None)
    tags = next(root.glob("*/scripts/modules/_bpy_internal/extensions/tags.py"), None)
    if tool is None:
        sys.exit(f"blender_ext.py not found under {root}")
    return tool, tags


def ensure_assets():
    """The open-body assets are committed in the package; the wheel must carry them."""
    missing = [name for name in ASSET_FILES if not (ASSETS / name).is_file()]
    if missing:
        sys.exit(f"open-body assets missing in {ASSETS}: {', '.join(missing)} (restore them with git checkout)")


def build_wheel(use_zig: bool, wheel_dir: Path, profile: str) -> Path:
    ensure_assets()
    shutil.rmtree(wheel_dir, ignore_errors=True)
    venv_bin = str(Path(sys.executable).parent)
    env = dict(os.environ, PATH=venv_bin + os.pathsep + os.environ.get("PATH", ""))  # zig lives here
    maturin = shutil.which("maturin", path=env["PATH"]) or sys.exit("maturin not found")
    command = [maturin, "build", *(["--release"] if profile == "release" else ["--profile", profile]),
               "-o", str(wheel_dir)]
    if use_zig:
        zig = command + ["--zig", "--compatibility", "manylinux_2_28"]
        if subprocess.run(zig, cwd=REPO, env=env).returncode == 0:
            return single_wheel(wheel_dir)
        log("WARNING: the zig (manylinux_2_28) build failed; building for the host glibc instead. "
            "That wheel may not load in official Blender builds (glibc 2.28).")
    subprocess.run(command, cwd=REPO, env=env, check=True)
    return single_wheel(wheel_dir)


def single_wheel(wheel_dir: Path) -> Path:
    wheels = sorted(wheel_dir.glob("hoikit-*.whl"))
    if len(wheels) != 1:
        sys.exit(f"expected one hoikit wheel in {wheel_dir}, found {wheels}")
    return wheels[0]


def check_wheel(wheel: Path):
    names = zipfile.ZipFile(wheel).namelist()
    if not any(re.match(r"hoikit/_native\..*(so|pyd)$", n) for n in names):
        sys.exit(f"{wheel.name} has no hoikit/_native extension module")
    missing = [f for f in ASSET_FILES if f"hoikit/data/body_model/{f}" not in names]
    if missing:
        sys.exit(f"{wheel.name} lacks open-body assets: {missing}")


def stage(staging: Path, wheel=None):
    """addon/* + manifest (+ the wheel, listed in `wheels`) in ``staging``."""
    shutil.rmtree(staging, ignore_errors=True)
    shutil.copytree(REPO / "addon", staging, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    wheels = ""
    if wheel is not None:
        (staging / "wheels").mkdir()
        shutil.copy2(wheel, staging / "wheels" / wheel.name)
        wheels = f'"./wheels/{wheel.name}"'
    text, count = re.subn(r"(?m)^wheels\s*=\s*\[[^\]]*\]", f"wheels = [{wheels}]",
                          MANIFEST.read_text())
    if count != 1:
        sys.exit(f"{MANIFEST} needs exactly one `wheels = [...]` line to fill in")
    (staging / "blender_manifest.toml").write_text(text)


def blender_ext(*args):
    tool, tags = blender_ext_paths()
    tag_args = [f"--valid-tags={tags}"] if tags else []
    if subprocess.run([sys.executable, str(tool), args[0], *tag_args, *args[1:]]).returncode:
        sys.exit(f"blender_ext.py {args[0]} failed (see above)")


def platforms_of(wheel_name: str) -> set:
    """Blender platforms a wheel serves, from its (possibly compressed) platform tag."""
    tags = wheel_name.removesuffix(".whl").split("-")[-1].split(".")
    if "any" in tags:
        return {"any"}
    return {platform for pattern, platform in PLATFORM_TAGS for tag in tags if pattern.fullmatch(tag)}


def check_zip_platforms(zip_file: Path):
    """Every platform the manifest declares must have a wheel in the zip (and vice versa)."""
    with zipfile.ZipFile(zip_file) as archive:
        manifest = tomllib.loads(archive.read("blender_manifest.toml").decode())
        wheels = [n for n in archive.namelist() if n.startswith("wheels/") and n.endswith(".whl")]
    declared = [w.removeprefix("./") for w in manifest.get("wheels", [])]
    if sorted(declared) != sorted(wheels):
        sys.exit(f"{zip_file.name}: manifest lists {declared}, zip holds {wheels}")
    covered = set().union(set(), *(platforms_of(Path(w).name) for w in wheels))
    missing = [p for p in manifest.get("platforms", []) if p not in covered and "any" not in covered]
    if missing:
        sys.exit(f"{zip_file.name}: no native wheel for declared platform(s) {missing}")
    log(f"{zip_file.name}: wheels {[Path(w).name for w in wheels]} cover {manifest['platforms']}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--if-stale", action="store_true",
                        help="keep a zip / wheel that is newer than every file it is made of")
    parser.add_argument("--no-zig", action="store_true", help="plain maturin build (host glibc tag)")
    parser.add_argument("--profile", default="release",
                        help="cargo profile of the wheel (dev-fast: no LTO, quicker; into dist/dev-fast/)")
    args = parser.parse_args(argv)
    target = zip_path(args.profile)
    wheel_dir, staging = out_dir(args.profile) / "wheels", out_dir(args.profile) / "staging" / "hoikit"
    if args.if_stale and is_fresh(target, ZIP_SOURCES):
        log(f"{target} is up to date")
        return target
    start = time.perf_counter()
    stage(staging)  # validate the manifest before the slow wheel build
    blender_ext("validate", str(staging))
    wheels = sorted(wheel_dir.glob("hoikit-*.whl"))
    if args.if_stale and len(wheels) == 1 and is_fresh(wheels[0], WHEEL_SOURCES):
        wheel = wheels[0]
        log(f"reusing up-to-date {wheel.name}")
    else:
        wheel = build_wheel(not args.no_zig, wheel_dir, args.profile)
        log(f"wheel {wheel.name} built in {time.perf_counter() - start:.1f} s")
    check_wheel(wheel)
    stage(staging, wheel)
    blender_ext("validate", str(staging))
    target.unlink(missing_ok=True)
    blender_ext("build", "--source-dir", str(staging), "--output-filepath", str(target))
    blender_ext("validate", str(target))
    check_zip_platforms(target)
    log(f"{target} ({target.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - start:.1f} s")
    return target


if __name__ == "__main__":
    main()
