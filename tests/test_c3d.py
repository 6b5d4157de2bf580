"""The C3D reader against the reference values of tests/data/README.md, an independent numpy
decode, and damaged copies of the real files (which must raise hoikit.ModelError, never crash)."""
import json
import random
import struct

import numpy as np
import pytest

from hoikit._native import NativeModelError as ModelError
from hoikit.c3d import inspect, read_c3d

SAMPLE02 = [f"c3dorg_sample02_{p}_{k}.c3d" for p in ("pc", "dec", "sgi") for k in ("int", "real")]
PROCESSOR = {"pc": "intel", "dec": "dec", "sgi": "mips"}

# file: (points, frames, rate, units, first frame, storage)
REFERENCE = {
    **{f: (36, 89, 50.0, "mm", 1, "int16" if f.endswith("int.c3d") else "float") for f in SAMPLE02},
    "cmu_02_05.c3d": (41, 1854, 120.0, "mm", 1, "float"),
    "pycgm_plugingait_fullbody_movement.c3d": (239, 323, 120.0, "mm", 695, "float"),
    "ezc3d_vicon_nexus_box_prop.c3d": (51, 580, 100.0, "mm", 1, "float"),
    "ezc3d_qualisys_qtm.c3d": (55, 340, 200.0, "mm", 705, "float"),
    "c3dorg_art_human_hands_fingers.c3d": (61, 969, 60.0, "mm", 1, "float"),
    "c3dorg_art_human_tools_int16.c3d": (37, 1162, 60.0, "mm", 1, "int16"),
    "c3dorg_nexgen_plugingait_metres.c3d": (40, 721, 128.0, "m", 1, "float"),
}

CMU_41 = ("LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAC LSHO LUPA LELB LFRM LWRA LWRB LFIN RSHO RUPA RELB RFRM "
          "RWRA RWRB RFIN LFWT RFWT LBWT RBWT LTHI LKNE LSHN LANK LHEE LTOE LMT5 RTHI RKNE RSHN RANK RHEE RTOE RMT5").split()
PIG_39 = ("LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAK LSHO LELB LWRA LWRB LFIN RSHO RELB RWRA RWRB RFIN "
          "LASI RASI LPSI RPSI LTHI LKNE LTIB LANK LHEE LTOE RTHI RKNE RTIB RANK RHEE RTOE LUPA LFRM RUPA RFRM").split()
BOX_8 = "gauche_ext gauche_int droite_int droite_ext avant_gauche avant_droit arriere_droit arriere_gauche".split()


@pytest.fixture(scope="module")
def c3d_dir(data_dir):
    return data_dir / "c3d"


def bbox(xyz):
    seen = xyz[~np.isnan(xyz[:, 0])]
    return seen.min(0), seen.max(0)


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_header_and_parameters_match_the_reference(c3d_dir, name):
    c = read_c3d(c3d_dir / name)
    points, frames, rate, units, first, storage = REFERENCE[name]
    assert (c.num_points, c.num_frames, c.rate, c.units, c.first_frame, c.storage) == (points, frames, rate, units, first, storage)
    assert len(c.labels) == len(c.subjects) == len(c.raw_labels) == len(c.descriptions) == points
    assert c.points().shape == (frames, points, 3) and c.points().dtype == np.float32
    assert c.residuals(0, 5).shape == (5, points)
    assert c.warnings == ([] if "sgi" not in name else ["parameter record 'LABELS' points past the parameter section; taken as the last record"])


@pytest.mark.parametrize("name", SAMPLE02)
def test_sample02_variants(c3d_dir, name):
    c = read_c3d(c3d_dir / name)
    assert c.processor == PROCESSOR[name.split("_")[2]]
    assert c.scale == pytest.approx(0.281182 if c.storage == "int16" else -0.281182, rel=1e-5)
    assert c.labels[:6] == ["RFT1", "RFT2", "RFT3", "RSK1", "RSK2", "RSK3"]
    lo, hi = bbox(c.points(44, 45)[0])
    np.testing.assert_allclose(lo, [-59.6, 844.7, 41.6], atol=0.05)
    np.testing.assert_allclose(hi, [555.1, 1557.2, 1393.3], atol=0.05)
    # The README calls frame 0 entirely invalid; in all six files 16 of its 36 markers are (RFT1-3 among them).
    first = c.points(0, 1)[0]
    assert np.isnan(first[:3]).all() and np.isnan(first[:, 0]).sum() == 16
    assert (c.analog_labels[:3], c.analog_rate, c.analog_samples_per_frame) == (["FX1", "FY1", "FZ1"], 200.0, 4)
    assert c.analog().shape == (89 * 4, 16)
    assert [e["label"] for e in c.events[:3]] == ["RHS", "STRT", "RMS"]
    assert c.events[0]["time"] == pytest.approx(0.38)


def test_sample02_variants_agree(c3d_dir):
    """Within one int16 quantum (|scale| = 0.28 mm): the files were not all rounded alike."""
    files = [read_c3d(c3d_dir / n) for n in SAMPLE02]
    ref = files[0]
    for c in files[1:]:
        np.testing.assert_allclose(c.points(), ref.points(), atol=0.2812, equal_nan=True, err_msg=c.path)
        np.testing.assert_allclose(c.residuals(), ref.residuals(), atol=1e-3, equal_nan=True)
        np.testing.assert_allclose(c.analog(), ref.analog(), atol=1e-3)
    ints = [c for c in files if c.storage == "int16" and c.processor != "dec"]
    np.testing.assert_array_equal(ints[0].points(), ints[1].points())


def test_cmu_marker_set_and_first_frame(c3d_dir):
    c = read_c3d(c3d_dir / "cmu_02_05.c3d")
    assert sorted(c.labels) == sorted(CMU_41)
    assert set(c.subjects) == {"TakeoMonday"} and all(r.startswith("TakeoMonday:") for r in c.raw_labels)
    rbwt = c.points(0, 1)[0, c.labels.index("RBWT")]
    np.testing.assert_allclose(rbwt, [-158.742, 532.915, 999.431], atol=1e-3)
    assert c.analog_labels == [] and c.analog().shape == (0, 0)


def test_plug_in_gait_points_and_gaps(c3d_dir):
    c = read_c3d(c3d_dir / "pycgm_plugingait_fullbody_movement.c3d")
    assert set(PIG_39) <= set(c.labels)
    assert sum(l.startswith("*") for l in c.labels) == 42
    mid = c.points(c.num_frames // 2, c.num_frames // 2 + 1)[0]
    assert (~np.isnan(mid[:, 0])).sum() == 231
    assert (len(c.analog_labels), c.analog_rate, c.analog_samples_per_frame) == (69, 1080.0, 9)


def test_vicon_subject_prefixes(c3d_dir):
    c = read_c3d(c3d_dir / "ezc3d_vicon_nexus_box_prop.c3d")
    box = [l for l, s in zip(c.labels, c.subjects) if s == "boite"]
    assert box == BOX_8 and c.subjects.count("Daphnee") == 43
    assert c.parameter("SUBJECTS", "LABEL_PREFIXES") == ["boite:", "Daphnee:"]
    assert (len(c.analog_labels), c.analog_rate, c.analog(0, 2).shape) == (38, 2000.0, (40, 38))


def test_qualisys_names_and_events(c3d_dir):
    c = read_c3d(c3d_dir / "ezc3d_qualisys_qtm.c3d")
    assert {"L_IAS", "L_IPS", "SXS", "CV7", "L_FLE", "L_FAL", "L_HLE"} <= set(c.labels)
    assert {f"{s}_WAND{i}" for s in "LR" for i in range(1, 5)} <= set(c.labels)
    assert [e["label"] for e in c.events] == ["LHS", "RTO", "RHS", "LTO", "LHS", "RTO", "RHS"]
    times = [e["time"] for e in c.events]
    assert times == sorted(times) and times[0] == pytest.approx(3.59)
    assert (c.analog_rate, c.analog_samples_per_frame) == (2000.0, 10)


def test_art_prefixes_and_six_dof_triplets(c3d_dir):
    hands = read_c3d(c3d_dir / "c3dorg_art_human_hands_fingers.c3d")
    assert set(hands.subjects) == {"Human4"} and hands.labels[:7] == ["PELV", "LLSP", "ULSP", "LTSP", "UTSP", "NECK", "HEAD"]
    tools = read_c3d(c3d_dir / "c3dorg_art_human_tools_int16.c3d")
    assert tools.scale == pytest.approx(0.048)
    i = tools.raw_labels.index("Tools:TOOL1")
    assert tools.raw_labels[i + 1 : i + 3] == ["Tools:TOOL1Y", "Tools:TOOL1Z"] and tools.subjects[i] == "Tools"


def test_nexgen_is_in_metres_and_y_up(c3d_dir):
    c = read_c3d(c3d_dir / "c3dorg_nexgen_plugingait_metres.c3d")
    assert (c.units, c.metres_per_unit) == ("m", 1.0)
    pts = c.points()
    assert np.nanmin(pts[..., 1]) > -0.01 and 1.5 < np.nanmax(pts[..., 1]) < 1.7
    assert c.labels[:4] == ["C7", "CLAV", "LANK", "LASI"]


def test_frame_ranges_and_parameters(c3d_dir):
    c = read_c3d(c3d_dir / "c3dorg_sample02_pc_real.c3d")
    np.testing.assert_array_equal(c.points(10, 20), c.points()[10:20])
    np.testing.assert_array_equal(c.points(-2), c.points()[-2:])
    assert c.points(80, 1000).shape[0] == 9 and c.points(50, 40).shape[0] == 0
    np.testing.assert_array_equal(c.analog(3, 4), c.analog()[12:16])
    assert c.parameter("POINT", "UNITS") == "mm"
    assert len(c.parameter("POINT", "LABELS")) == 75
    offset = c.parameter("analog", "offset")
    assert offset.dtype == np.int16 and offset.shape == (32,) and offset[0] == 2048
    assert c.parameter("FPLOC", "OBJ").shape == (2, 4, 3) and c.parameter("FPLOC", "MAX") == 2
    with pytest.raises(KeyError, match="POINT:NOPE"):
        c.parameter("POINT", "NOPE")


def test_inspect_is_json_ready(c3d_dir):
    info = inspect(c3d_dir / "c3dorg_sample02_dec_int.c3d", frame=44)
    json.dumps(info, allow_nan=False)
    assert (info["kind"], info["frames"], info["rate"], info["units"], info["first_frame"]) == ("c3d", 89, 50.0, "mm", 1)
    assert info["labels"][0] == "RFT1" and info["subjects"][0] == ""
    frame = info["frame"]
    assert (frame["index"], frame["valid"]) == (44, 36)
    np.testing.assert_allclose(frame["bbox"], [[-59.6, 844.7, 41.6], [555.1, 1557.2, 1393.3]], atol=0.05)
    first = inspect(c3d_dir / "c3dorg_sample02_dec_int.c3d", frame=0)["frame"]
    assert first["points"]["RFT1"] is None and first["valid"] == 20
    cmu = inspect(c3d_dir / "cmu_02_05.c3d", frame=0)["frame"]["points"]
    np.testing.assert_allclose(cmu["RBWT"], [-158.742, 532.915, 999.431], atol=1e-3)
    assert "TakeoMonday:RBWT" not in cmu
    assert "frame" not in inspect(c3d_dir / "cmu_02_05.c3d")
    with pytest.raises(ModelError, match="frame 89 is out of range"):
        inspect(c3d_dir / "c3dorg_sample02_dec_int.c3d", frame=89)


def numpy_decode(path):
    """Independent decode of an Intel float file: header words, then the data section as one array."""
    raw = path.read_bytes()
    word = lambda n: struct.unpack_from("<H", raw, 2 * (n - 1))[0]
    points, analog, first, last, data_start = word(2), word(3), word(4), word(5), word(9)
    frames = last - first + 1
    data = np.frombuffer(raw, "<f4", frames * (4 * points + analog), (data_start - 1) * 512).reshape(frames, -1)
    xyzr = data[:, : 4 * points].reshape(frames, points, 4)
    xyz = np.where((xyzr[..., 3:] < 0), np.nan, xyzr[..., :3])
    return xyz, data[:, 4 * points :]


@pytest.mark.parametrize("name", ["cmu_02_05.c3d", "c3dorg_sample02_pc_real.c3d"])
def test_matches_an_independent_numpy_decode(c3d_dir, name):
    c = read_c3d(c3d_dir / name)
    xyz, analog = numpy_decode(c3d_dir / name)
    np.testing.assert_array_equal(c.points(), xyz.astype(np.float32))
    if analog.size:
        per_sample = analog.reshape(-1, c.analog_samples_per_frame, analog.shape[1] // c.analog_samples_per_frame)
        raw = per_sample.reshape(-1, per_sample.shape[2])[:, : len(c.analog_labels)]
        channels = len(c.analog_labels)
        scale = c.parameter("ANALOG", "SCALE")[:channels] * c.parameter("ANALOG", "GEN_SCALE")
        expected = (raw - c.parameter("ANALOG", "OFFSET")[:channels]) * scale
        np.testing.assert_allclose(c.analog(), expected, rtol=1e-6)


# --- damaged files -----------------------------------------------------------------------------


def records(raw):
    """(name, record start, next-offset position, type-byte position) of each record of an Intel file."""
    pos, out = (raw[0] - 1) * 512 + 4, []
    while raw[pos] and raw[pos + 1]:
        n = abs(struct.unpack_from("b", raw, pos)[0])
        name, at = raw[pos + 2 : pos + 2 + n].decode(), pos + 2 + n
        out.append((name, pos, at, at + 2))
        offset = struct.unpack_from("<h", raw, at)[0]
        if offset == 0:
            break
        pos = at + offset
    return out


def record(raw, name):
    return next(r for r in records(raw) if r[0] == name)


def write(tmp_path, raw, name="bad.c3d"):
    p = tmp_path / name
    p.write_bytes(bytes(raw))
    return p


def read_everything(path):
    c = read_c3d(path)
    return c.points(), c.residuals(), c.analog(), c.events, [c.parameter(g, n) for g, n in c.parameter_names()]


@pytest.mark.parametrize("name", ["c3dorg_sample02_pc_int.c3d", "c3dorg_sample02_sgi_real.c3d", "c3dorg_nexgen_plugingait_metres.c3d"])
def test_truncated_files_raise(c3d_dir, tmp_path, name):
    raw = (c3d_dir / name).read_bytes()
    c = read_c3d(c3d_dir / name)
    per_frame = (4 * c.num_points + c.analog_samples_per_frame * len(c.analog_labels)) * (2 if c.storage == "int16" else 4)
    data_end = (int(c.parameter("POINT", "DATA_START")) - 1) * 512 + c.num_frames * per_frame
    step = max(1, len(raw) // 400)
    for cut in list(range(0, len(raw), step)) + [1, 511, 512, 515, data_end - 1, data_end]:
        path = write(tmp_path, raw[:cut])
        if cut < data_end:
            with pytest.raises(ModelError, match="bad.c3d: "):
                read_c3d(path)
        else:
            np.testing.assert_array_equal(read_c3d(path).points(), c.points())


def test_missing_empty_and_foreign_files(c3d_dir, tmp_path):
    with pytest.raises(ModelError, match="nope.c3d"):
        read_c3d(tmp_path / "nope.c3d")
    with pytest.raises(ModelError, match="the file is empty"):
        read_c3d(write(tmp_path, b""))
    raw = bytearray((c3d_dir / "c3dorg_sample02_pc_int.c3d").read_bytes())
    raw[1] = 0x51
    with pytest.raises(ModelError, match="byte 2 is 0x51, expected 0x50"):
        read_c3d(write(tmp_path, raw))


def test_parameter_block_past_the_end(c3d_dir, tmp_path):
    raw = bytearray((c3d_dir / "c3dorg_sample02_pc_int.c3d").read_bytes())
    raw[0] = 250
    with pytest.raises(ModelError, match="parameter section .* runs past the end of the file"):
        read_c3d(write(tmp_path, raw))
    raw[0], raw[512 + 2] = 2, 200  # 200 parameter blocks
    with pytest.raises(ModelError, match=r"parameter section \(200 blocks\)"):
        read_c3d(write(tmp_path, raw))


def test_corrupt_record_offsets(c3d_dir, tmp_path):
    original = (c3d_dir / "cmu_02_05.c3d").read_bytes()
    raw = bytearray(original)
    _, start, at, _ = record(raw, "SCALE")
    struct.pack_into("<h", raw, at, -(at - start))  # back to the record's own start: a loop
    with pytest.raises(ModelError, match="'SCALE' at byte .* points back to byte"):
        read_c3d(write(tmp_path, raw))
    struct.pack_into("<h", raw, at, 32000)  # past the section: documented fallback, the chain ends there
    c = read_c3d(write(tmp_path, raw))
    assert any("points past the parameter section" in w for w in c.warnings)
    assert c.labels[0] == "M000" and "POINT:UNITS is missing; assumed mm" in c.warnings
    raw = bytearray(original)
    _, _, _, ty = record(raw, "USED")
    raw[ty] = 3
    with pytest.raises(ModelError, match="parameter 'USED' at byte .* has unknown type 3"):
        read_c3d(write(tmp_path, raw))


def test_nan_and_inf_samples_are_missing(c3d_dir, tmp_path):
    name = "c3dorg_sample02_pc_real.c3d"
    raw = bytearray((c3d_dir / name).read_bytes())
    c = read_c3d(c3d_dir / name)
    frame_bytes = (4 * 36 + 64) * 4
    at = 12 * 512 + 44 * frame_bytes
    struct.pack_into("<f", raw, at, float("nan"))  # frame 44, point 0, x
    struct.pack_into("<f", raw, at + 16 + 8, float("inf"))  # frame 44, point 1, z
    bad = read_c3d(write(tmp_path, raw))
    mid, ref = bad.points(44, 45)[0], c.points(44, 45)[0]
    assert np.isnan(mid[:2]).all() and np.isnan(bad.residuals(44, 45)[0, :2]).all()
    np.testing.assert_array_equal(mid[2:], ref[2:])


def test_too_few_labels_are_generated_and_reported(c3d_dir, tmp_path):
    raw = bytearray((c3d_dir / "cmu_02_05.c3d").read_bytes())
    _, _, _, ty = record(raw, "LABELS")
    assert raw[ty : ty + 4] == bytes([0xFF, 2, 32, 41])
    raw[ty + 3] = 38  # three labels fewer; the data after them is then read as the description
    c = read_c3d(write(tmp_path, raw))
    assert c.labels[37] == "RFHD" and c.labels[38:] == ["M038", "M039", "M040"]
    assert c.subjects[38:] == ["", "", ""]
    assert any(w.startswith("3 of 41 points have no label") for w in c.warnings)


def test_absurd_point_count(c3d_dir, tmp_path):
    raw = bytearray((c3d_dir / "c3dorg_sample02_pc_int.c3d").read_bytes())
    struct.pack_into("<H", raw, 2, 65535)
    with pytest.raises(ModelError, match="the data section holds 0 frames but TRIAL|declares 89"):
        read_c3d(write(tmp_path, raw))


@pytest.mark.parametrize("name", ["c3dorg_sample02_pc_int.c3d", "c3dorg_sample02_dec_real.c3d", "c3dorg_sample02_sgi_int.c3d"])
def test_random_mutations_never_crash(c3d_dir, tmp_path, name):
    """Fixed-seed byte mutations of the header and parameters: each opens (and reads) or raises ModelError."""
    original = (c3d_dir / name).read_bytes()
    rng = random.Random(1234)
    opened = 0
    for i in range(700):
        raw = bytearray(original)
        for _ in range(rng.randint(1, 8)):
            at = rng.randrange(0, 6 * 1024) if rng.random() < 0.9 else rng.randrange(len(raw))
            raw[at] = rng.choice([0, 0xFF, 0x7F, 0x80, rng.randrange(256)])
        path = write(tmp_path, raw, f"m{i % 10}.c3d")
        try:
            read_everything(path)
            opened += 1
        except ModelError:
            pass
    assert opened > 50
