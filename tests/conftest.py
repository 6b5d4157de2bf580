"""Shared pytest fixtures. Blender-specific fixtures live in tests/bpy_support.py."""
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"shared test data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(scope="session")
def test_body_path(tmp_path_factory) -> Path:
    """The synthetic SMPL-X-format test body (small size), written once per session."""
    from hoikit.testbody import write_test_body

    path = tmp_path_factory.mktemp("models") / "SMPLX_TEST.npz"
    write_test_body(path, seed=0)
    return path
