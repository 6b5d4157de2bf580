"""hoikit.mesh: loading OBJ/glTF meshes and their statistics, on analytic meshes and the real meshes in tests/data."""
import json
import math
import shutil
import struct

import numpy as np
import pytest

import hoikit
from hoikit.mesh import inspect, load_mesh

STAT_KEYS = {"vertices", "triangles", "bbox", "watertight", "volume_cm3", "area_m2", "euler", "genus",
             "components", "warnings"}
CUBE_V = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
CUBE_QUADS = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (0, 4, 7, 3)]
TEA_SET = "meshes/tea_set_polyhaven/tea_set_01_1k.gltf"


def write_obj(path, vertices, faces):
    """0-based faces; the .mtl it names does not exist, as in the YCB files."""
    lines = ["mtllib missing.mtl"] + [f"v {x} {y} {z}" for x, y, z in vertices]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def torus(n=24, big=1.0, small=0.25):
    u = np.arange(n) * 2 * math.pi / n
    uu, vv = np.meshgrid(u, u, indexing="ij")
    rho = big + small * np.cos(vv)
    verts = np.stack([rho * np.cos(uu), rho * np.sin(uu), small * np.sin(vv)], -1).reshape(-1, 3)
    at = lambda i, j: (i % n) * n + j % n
    quads = [(at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)) for i in range(n) for j in range(n)]
    return verts, quads


def check_json_ready(stats):
    json.dumps(stats, allow_nan=False)  # no NaN or infinity anywhere
    assert stats["kind"] == "mesh" and STAT_KEYS <= set(stats)


def test_unit_cube(tmp_path):
    path = write_obj(tmp_path / "cube.obj", CUBE_V, CUBE_QUADS)
    s = inspect(path)
    check_json_ready(s)
    assert set(s) == STAT_KEYS | {"kind", "format"} and s["format"] == "obj"
    assert (s["vertices"], s["triangles"], s["watertight"]) == (8, 12, True)
    assert s["area_m2"] == pytest.approx(6) and s["volume_cm3"] == pytest.approx(1e6)
    assert (s["euler"], s["genus"], s["components"], s["warnings"]) == (2, 0, 1, [])
    assert s["bbox"] == [[0, 0, 0], [1, 1, 1]]
    v, f = load_mesh(path)
    assert (v.shape, v.dtype, f.shape, f.dtype) == ((8, 3), np.float32, (12, 3), np.int32)
    assert f.tolist()[:2] == [[0, 3, 2], [0, 2, 1]], "quads are fan-split, winding kept"


def test_open_box(tmp_path):
    s = inspect(write_obj(tmp_path / "box.obj", CUBE_V, CUBE_QUADS[1:]))
    check_json_ready(s)
    assert (s["watertight"], s["volume_cm3"], s["genus"], s["euler"]) == (False, None, None, 1)
    assert s["area_m2"] == pytest.approx(5)
    assert "4 boundary" in s["warnings"][0]


def test_torus_has_genus_one(tmp_path):
    s = inspect(write_obj(tmp_path / "torus.obj", *torus()))
    assert (s["watertight"], s["euler"], s["genus"]) == (True, 0, 1)
    assert s["volume_cm3"] == pytest.approx(2 * math.pi**2 * 1.0 * 0.25**2 * 1e6, rel=0.03)


def test_seam_split_cube_is_welded(tmp_path):
    verts = [CUBE_V[i] for q in CUBE_QUADS for i in q]
    quads = [tuple(range(4 * k, 4 * k + 4)) for k in range(6)]
    s = inspect(write_obj(tmp_path / "seams.obj", verts, quads))
    assert (s["vertices"], s["watertight"], s["euler"], s["genus"]) == (24, True, 2, 0)
    assert s["volume_cm3"] == pytest.approx(1e6)


def test_degenerate_triangles(tmp_path):
    s = inspect(write_obj(tmp_path / "degen.obj", CUBE_V, CUBE_QUADS + [(0, 0, 5)]))
    assert s["watertight"] and s["triangles"] == 13 and s["volume_cm3"] == pytest.approx(1e6)
    assert s["warnings"][0].startswith("1 degenerate triangles")
    s = inspect(write_obj(tmp_path / "flat.obj", [(0, 0, 0), (1, 0, 0), (2, 0, 0)], [(0, 1, 2)]))
    check_json_ready(s)
    assert (s["area_m2"], s["watertight"], s["volume_cm3"], s["genus"]) == (0, False, None, None)


def test_empty_meshes(tmp_path):
    s = inspect(write_obj(tmp_path / "points.obj", CUBE_V[:3], []))
    check_json_ready(s)
    assert (s["vertices"], s["triangles"], s["area_m2"], s["watertight"]) == (3, 0, 0, False)
    assert (s["volume_cm3"], s["euler"], s["genus"], s["warnings"]) == (None, None, None, ["no triangles"])
    empty = tmp_path / "empty.gltf"
    empty.write_text('{"asset": {"version": "2.0"}}')
    s = inspect(empty)
    check_json_ready(s)
    assert (s["format"], s["vertices"], s["bbox"], s["nodes"]) == ("gltf", 0, None, [])
    v, f = load_mesh(empty)
    assert v.shape == (0, 3) and f.shape == (0, 3)


YCB = {  # file: (vertices, euler, volume cm³, extents m), from tests/data/README.md
    "ycb_006_mustard_bottle.obj": (7866, 2, 611.7, (0.096, 0.058, 0.192)),
    "ycb_035_power_drill.obj": (7866, 2, 580.0, (0.163, 0.123, 0.187)),
    "ycb_011_banana.obj": (7866, 2, 171.4, (0.196, 0.079, 0.038)),
    "ycb_037_scissors.obj": (7860, -4, 46.6, (0.204, 0.087, 0.020)),
}


@pytest.mark.parametrize("name", YCB)
def test_ycb_meshes_match_the_readme(data_dir, name):
    vertices, euler, volume, extents = YCB[name]
    path = data_dir / "meshes" / name
    assert "mtllib" in path.read_text()[:200] and not list(path.parent.glob("*.mtl")), "the .mtl is missing"
    s = inspect(path)
    check_json_ready(s)
    assert (s["vertices"], s["triangles"], s["watertight"], s["euler"]) == (vertices, 15728, True, euler)
    assert s["volume_cm3"] == pytest.approx(volume, rel=0.01)
    assert np.subtract(*s["bbox"][::-1]) == pytest.approx(extents, abs=1e-3)
    assert s["genus"] == (1 - euler // 2) and "nodes" not in s
    v, f = load_mesh(path)
    assert v.shape == (vertices, 3) and f.shape == (15728, 3) and f.min() == 0 and f.max() == vertices - 1


def test_tea_set_gltf(data_dir):
    s = inspect(data_dir / TEA_SET)
    check_json_ready(s)
    assert (s["format"], s["triangles"], len(s["nodes"])) == ("gltf", 40296, 10)
    assert sum(n["triangles"] for n in s["nodes"]) == 40296
    assert all(n["watertight"] and STAT_KEYS <= set(n) for n in s["nodes"])
    assert s["watertight"] and s["components"] == 10
    cup = next(n for n in s["nodes"] if n["name"] == "tea_set_01_cup_small_01")
    assert (cup["genus"], cup["euler"], cup["components"]) == (1, 0, 1)
    # glTF is Y-up: the cup is 0.067 m tall (Y); 0.107 along X, 0.133 along Z (with the handle).
    assert np.subtract(*cup["bbox"][::-1]) == pytest.approx([0.107, 0.067, 0.133], abs=1e-3)


def test_gltf_node_selection(data_dir):
    path = data_dir / TEA_SET
    v, f = load_mesh(path, node="cup_small_01")
    s = inspect(path, node="cup_small_01")
    assert (len(v), len(f)) == (s["vertices"], s["triangles"]) == (2328, 4156)
    assert [n["name"] for n in s["nodes"]] == ["tea_set_01_cup_small_01"]
    assert s["watertight"] and s["genus"] == 1
    # World coordinates: the node's translation (0.153, 0, 0.061) is applied.
    assert v.mean(0)[[0, 2]] == pytest.approx([0.153, 0.061], abs=0.03)
    assert load_mesh(path, node="tea_set_01_teapot_01_lid")[1].shape == (3712, 3)
    with pytest.raises(hoikit.ModelError, match=r"tea_set_01_1k\.gltf: no node named 'cup' \(mesh nodes: tea_set_01_plate"):
        load_mesh(path, node="cup")
    with pytest.raises(hoikit.ModelError, match="OBJ files have no nodes"):
        inspect(data_dir / "meshes" / "ycb_011_banana.obj", node="x")


def test_truncated_files_name_the_file(data_dir, tmp_path):
    src = (data_dir / TEA_SET).read_bytes()
    cut = tmp_path / "cut.gltf"
    cut.write_bytes(src[: len(src) // 2])
    with pytest.raises(hoikit.ModelError, match=r"cut\.gltf: not a valid glTF file"):
        inspect(cut)
    whole = tmp_path / "whole.gltf"
    whole.write_bytes(src)
    bin_src = (data_dir / TEA_SET).with_name("tea_set_01.bin").read_bytes()
    (tmp_path / "tea_set_01.bin").write_bytes(bin_src[:1000])
    with pytest.raises(hoikit.ModelError, match=r"whole\.gltf: buffer 0 has 1000 bytes, the file declares 941776"):
        load_mesh(whole)
    (tmp_path / "tea_set_01.bin").unlink()
    with pytest.raises(hoikit.ModelError, match=r"whole\.gltf: buffer 0: cannot read .*tea_set_01\.bin"):
        load_mesh(whole)
    text = (data_dir / "meshes" / "ycb_006_mustard_bottle.obj").read_text()
    obj = tmp_path / "cut.obj"
    obj.write_text(text[: text.index("\nv ", 1000) + 12])  # ends inside a vertex line
    with pytest.raises(hoikit.ModelError, match=r"cut\.obj: line \d+: vertex has 1 coordinates"):
        load_mesh(obj)


def test_other_errors(tmp_path):
    assert issubclass(hoikit.ModelError, ValueError)
    with pytest.raises(hoikit.ModelError, match=r"nothere\.obj"):
        inspect(tmp_path / "nothere.obj")
    stl = tmp_path / "x.stl"
    stl.write_bytes(b"solid x")
    with pytest.raises(hoikit.ModelError, match=r"x\.stl: unsupported mesh format"):
        load_mesh(stl)


def test_buffer_is_found_next_to_the_gltf(data_dir, tmp_path):
    """Relative to the .gltf, not to the working directory; textures are never read."""
    dest = tmp_path / "copy"
    shutil.copytree((data_dir / TEA_SET).parent, dest, ignore=shutil.ignore_patterns("textures"))
    s = inspect(dest / "tea_set_01_1k.gltf")
    assert s["triangles"] == 40296 and s["warnings"] == []


def test_glb_matches_gltf(data_dir, tmp_path):
    doc = json.loads((data_dir / TEA_SET).read_text())
    del doc["buffers"][0]["uri"]  # the buffer becomes the GLB binary chunk
    chunk = json.dumps(doc).encode()
    chunk += b" " * (-len(chunk) % 4)
    binary = (data_dir / TEA_SET).with_name("tea_set_01.bin").read_bytes()
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(chunk) + 8 + len(binary)
    glb = tmp_path / "tea.glb"
    glb.write_bytes(struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(chunk), b"JSON") + chunk
                    + struct.pack("<I4s", len(binary), b"BIN\0") + binary)
    a, b = inspect(glb), inspect(data_dir / TEA_SET)
    assert a["format"] == "gltf" and a == b
    assert np.array_equal(load_mesh(glb)[0], load_mesh(data_dir / TEA_SET)[0])
