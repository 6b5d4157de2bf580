"""hoikit Blender extension: bodies from SMPL-X or the open body, built by the Rust core.

The add-on only creates objects and writes data/keys; every computation happens in the
`hoikit` package (bundled as a wheel).
"""
from . import contacts, exporting, fitting, generating, grasping, gripping, headless, importers, keyframes, operators, panels, preferences, swapping  # noqa: F401  (keyframes, headless: for scripts)

_MODULES = (preferences, operators, importers, panels, fitting, contacts, grasping, swapping, gripping, generating, exporting)


def register():
    for module in _MODULES:
        module.register()


def unregister():
    for module in reversed(_MODULES):
        module.unregister()
