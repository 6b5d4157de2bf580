"""Shared pytest fixtures. Blender-specific fixtures live in tests/bpy_support.py."""
import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA_DIR = REPO / "tests" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The third-party captures and meshes the tests use (sources and licences: tests/data/README.md)."""
    return DATA_DIR


@pytest.fixture(scope="session")
def test_body_path(tmp_path_factory) -> Path:
    """The synthetic SMPL-X-format test body (small size), written once per session."""
    from hoikit.testbody import write_test_body

    path = tmp_path_factory.mktemp("models") / "SMPLX_TEST.npz"
    write_test_body(path, seed=0)
    return path


# Started first, so under two workers (scripts/test.sh) their long waits (a wheel build, renders)
# overlap the rest of the suite instead of ending it.
SLOW_FIRST = ("test_extension_install.py", "test_guide.py")


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: item.path.name not in SLOW_FIRST)  # stable: file order otherwise kept


_EXIT_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["status"] = int(exitstatus)


def pytest_unconfigure(config):
    """bpy 4.2's module crashes (SIGSEGV) while the interpreter shuts down after add-ons and
    operators ran; it is a teardown bug of that release, after every test has finished. Leave at
    once with pytest's own status there, so the crash cannot mask or fake a result."""
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.version < (4, 3, 0) and "status" in _EXIT_STATUS:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["status"])
