"""Skeleton profiles for joint-target fits (``hoikit fit-joints``): how a mocap skeleton's joints
map to the body model's, its unit and up axis. Shipped profiles live in ``data/skeletons``;
any JSON file of the same form works (docs/layouts.md, "Joint-target fits")."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

_SHIPPED = Path(__file__).parent / "data" / "skeletons"


@dataclass(frozen=True)
class Skeleton:
    name: str
    joints: dict        # mocap joint name -> model joint name
    scale_m: float      # metres per file unit
    up: str             # "y" or "z"
    # For ``hoikit compare``: reference joint -> model joint whose anatomical frames are compared,
    # the reference's spine/neck/head joints whose local rotations are listed, and how the lab's
    # C3D captures relate to the skeleton's axes (world x, y, z = signed skeleton axes).
    orientations: dict = field(default_factory=dict)
    local: tuple = ()
    capture_axes: str | None = None


def shipped() -> list[str]:
    return sorted(p.stem for p in _SHIPPED.glob("*.json"))


def load(name_or_path) -> Skeleton:
    """A shipped profile by name (``cmu``) or a JSON file."""
    path = Path(name_or_path)
    if not path.suffix:
        path = _SHIPPED / f"{name_or_path}.json"
        if not path.exists():
            raise ValueError(f"no shipped skeleton profile '{name_or_path}' (shipped: {', '.join(shipped())})")
    try:
        spec = json.loads(path.read_text())
        joints = {str(k): str(v) for k, v in spec["joints"].items()}
        compare = spec.get("compare", {})
        skeleton = Skeleton(str(spec.get("name", path.stem)), joints, float(spec.get("scale_m", 1.0)),
                            str(spec.get("up", "y")),
                            {str(k): str(v) for k, v in compare.get("orientations", {}).items()},
                            tuple(str(n) for n in compare.get("local", ())), compare.get("capture_axes"))
    except (KeyError, TypeError, AttributeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a skeleton profile ({e.__class__.__name__}: {e})") from None
    if skeleton.up not in ("y", "z") or not skeleton.scale_m > 0 or not joints:
        raise ValueError(f"{path}: needs 'joints', a positive 'scale_m' and 'up' of 'y' or 'z'")
    return skeleton
