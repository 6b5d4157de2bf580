"""Finding and loading body models: the add-on's only gateway to the hoikit package."""
from pathlib import Path

import bpy

SMPLX_GENDERS = ("NEUTRAL", "MALE", "FEMALE")
SMPLX_GENDER_ITEMS = [(g, g.title(), f"SMPLX_{g}.npz") for g in SMPLX_GENDERS]  # for EnumProperty
PROP_KIND = "hoikit_kind"
PROP_PATH = "hoikit_path"
PROP_GENDER = "hoikit_gender"

# Reloading an SMPL-X file (~100 MB with posedirs) on every button press is slow.
_cache = {}


class BodyModelError(Exception):
    """A model could not be found or loaded; the message is written for the user."""


def hoikit_package():
    try:
        import hoikit
    except ImportError as err:
        raise BodyModelError(f"the hoikit package is not importable ({err}); reinstall the extension") from err
    return hoikit


def smplx_file(smplx_dir: str, gender: str) -> Path:
    """The SMPL-X file for a gender under the preferences folder (or its smplx/ subfolder)."""
    if not smplx_dir:
        raise BodyModelError(f"SMPLX_{gender}.npz: set the SMPL-X folder in the hoikit preferences")
    root = Path(bpy.path.abspath(smplx_dir))
    candidates = [root / f"SMPLX_{gender}.npz", root / "smplx" / f"SMPLX_{gender}.npz"]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise BodyModelError(f"SMPL-X model file not found: {candidates[0]} (nor {candidates[1]})")


def load_model(kind: str, path: str = ""):
    """The hoikit Model for a stored source; `kind` is Model.kind, `path` its file."""
    hoikit = hoikit_package()
    if kind == "open":
        return hoikit.open_body()
    file = Path(path)
    if not file.is_file():
        raise BodyModelError(f"model file not found: {file}")
    stat = file.stat()
    key = (kind, str(file.resolve()), stat.st_mtime_ns, stat.st_size)
    if key not in _cache:
        try:
            model = hoikit.load_model(str(file), kind=kind if kind in ("smplx", "mano") else None)
        except (ValueError, OSError) as err:  # hoikit.ModelError is a ValueError
            message = str(err) if file.name in str(err) else f"{file}: {err}"
            raise BodyModelError(f"could not load the model: {message}") from err
        _cache.clear()  # keep one model: they are large
        _cache[key] = model
    return _cache[key]


def source_props(model, path="") -> dict:
    """Custom properties recording where a body's model came from (`path` as loaded)."""
    return {PROP_KIND: model.kind, PROP_PATH: str(path)}


def model_of(obj):
    """The Model a body object was built from (raises BodyModelError)."""
    return load_model(obj[PROP_KIND], obj.get(PROP_PATH, ""))
