"""hoikit bake: a take made into a .blend and Workbench previews by Blender headless (a child
process with the bpy module), the add-on enabled explicitly; a bad take is one clear error and
leaves no file."""
import numpy as np
import pytest

from hoikit import contact, synthetic
from hoikit.cli import main

bpy = pytest.importorskip("bpy")


def test_a_take_becomes_a_blend_and_previews(tmp_path, capsys):
    take = tmp_path / "carry.npz"
    contact.write_take(take, **synthetic.pick_and_carry(carry_s=0.3))
    n = contact.read_take(take).num_frames
    assert main(["bake", str(take), "--out", str(tmp_path / "carry.blend"), "--render", str(tmp_path / "png"),
                 "--frames", f"1,{n}"]) == 0
    head = (tmp_path / "carry.blend").read_bytes()[:7]
    assert head == b"BLENDER" or head[:4] == b"\x28\xb5\x2f\xfd"  # plain, or zstd (Blender 5 compresses)
    pngs = sorted(p.name for p in (tmp_path / "png").iterdir())
    assert pngs == ["front_0001.png", f"front_{n:04d}.png", "side_0001.png", f"side_{n:04d}.png"]
    image = bpy.data.images.load(str(tmp_path / "png" / "side_0001.png"))
    pixels = np.array(image.pixels[:], np.float32).reshape(-1, 4)[:, :3]
    background = np.array([0.92, 0.93, 0.95])
    assert (np.abs(pixels - background).max(axis=1) > 0.1).mean() > 0.005  # the body is in the picture
    assert "2 previews" not in capsys.readouterr().out  # 4: two frames from two sides


def test_a_bad_take_is_refused(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a take")
    assert main(["bake", str(bad), "--out", str(tmp_path / "bad.blend")]) == 1
    assert "bad.npz" in capsys.readouterr().err
    assert not (tmp_path / "bad.blend").exists()


STAND_IN = '''#!{python}
"""A stand-in for a Blender executable (none is installed here): it takes Blender's command line
and runs the --python-expr code with this Python's bpy module, sys.argv as Blender leaves it."""
import sys
argv = sys.argv[1:]
assert argv[:4] == ["-b", "--factory-startup", "--python-exit-code", "1"], argv
code = argv[argv.index("--python-expr") + 1]
sys.argv = ["blender"] + argv
exec(compile(code, "<python-expr>", "exec"), {{"__name__": "__main__"}})
'''


def test_a_blender_executable_is_run_in_the_background_with_factory_settings(tmp_path, capsys):
    import sys

    blender = tmp_path / "blender"
    blender.write_text(STAND_IN.format(python=sys.executable))
    blender.chmod(0o755)
    take = tmp_path / "carry.npz"
    contact.write_take(take, **synthetic.pick_and_carry(carry_s=0.2))
    assert main(["bake", str(take), "--out", str(tmp_path / "carry.blend"), "--blender", str(blender)]) == 0
    assert (tmp_path / "carry.blend").stat().st_size > 100_000
    assert main(["bake", str(take), "--out", str(tmp_path / "x.blend"), "--blender", str(tmp_path / "nowhere")]) == 1
    assert "nowhere: no such Blender executable" in capsys.readouterr().err
