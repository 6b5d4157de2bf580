"""hoikit: human-object interaction tools for motion capture, on a Rust core.

The public Python API (see docs/api.md). Everything here is a thin layer over ``hoikit._native``.
"""
from ._model import Model, ModelError, load_model, open_body, open_body_assets_dir
from . import rotations
from .bvh import read_bvh
from .c3d import read_c3d
from .motion import read_amass, read_grab

__version__ = "0.1.0"

__all__ = [
    "Model", "ModelError", "load_model", "open_body", "open_body_assets_dir", "rotations",
    "read_amass", "read_bvh", "read_c3d", "read_grab", "__version__",
]
