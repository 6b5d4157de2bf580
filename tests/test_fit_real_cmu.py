"""Issue 10: body fits that look right on real captures, judged against CMU's own skeleton solve of
the same takes (tests/data: 01_01 and 02_05 as raw markers and as CMU's BVH). `hoikit fit` with
the cmu41 layout on the open body, then `hoikit compare` (the comparison is tested on analytic
cases in test_compare.py). Medians over each take."""
import json

import pytest

from hoikit import cli

TAKES = {"01_01": (2751, 1), "02_05": (1854, 1)}


@pytest.fixture(scope="module")
def reports(data_dir, tmp_path_factory):
    out, result = tmp_path_factory.mktemp("fit_real_cmu"), {}
    for take in TAKES:
        c3d, bvh = data_dir / f"c3d/cmu_{take}.c3d", data_dir / f"bvh/cmu_{take}.bvh"
        fit, fit_report, cmp = out / f"{take}.npz", out / f"{take}_fit.json", out / f"{take}_compare.json"
        assert cli.main(["fit", str(c3d), "--layout", "cmu41", "--out", str(fit), "--report", str(fit_report)]) == 0
        assert cli.main(["compare", str(fit), str(bvh), "--markers", str(c3d), "--report", str(cmp)]) == 0
        result[take] = (json.loads(fit_report.read_text()), json.loads(cmp.read_text()))
    return result


def medians(report):
    c = report[1]
    m = {f"{k} orientation": v["angle_deg"]["median"] for k, v in c["orientation"].items()}
    m.update({f"{k} line": v["fit"]["median"] for k, v in c["lines_deg"].items()})
    m.update({f"{k} local": v["median"] for k, v in c["local_deg"]["fit"].items()})
    m.update({k: v["median"] for k, v in c["segments_deg"].items()})
    overall = report[0]["residual_mm"]["overall"]
    m.update({"residual median": overall["median"], "residual p95": overall["p95"]})
    return m


def test_takes_line_up_with_cmus_solve(reports):
    for take, (frames, offset) in TAKES.items():
        c = reports[take][1]
        assert (c["frames"], c["offset"], c["axes"]) == (frames, offset, "z,x,y")


TARGETS_01_01 = {
    "pelvis orientation": 8.0, "hips line": 3.0, "shoulders line": 3.0,
    "spine1 local": 15.0, "spine2 local": 15.0, "spine3 local": 15.0, "neck local": 15.0, "head local": 15.0,
    "left_hip->left_knee": 6.0, "right_hip->right_knee": 6.0, "left_knee->left_ankle": 6.0, "right_knee->right_ankle": 6.0,
    "left_shoulder->left_elbow": 6.0, "left_elbow->left_wrist": 8.0, "right_elbow->right_wrist": 8.0,
    "residual median": 5.0, "residual p95": 12.0,
}
# Not met (issue 10 stays open for them), each (target, bound here). The right upper arm's constant
# part is where CMU's skeleton puts its shoulder (18-19 cm from the acromion marker, ours 6-8 cm);
# what varies is under 2°. The thorax is the two skeletons' rest conventions: see
# test_thorax_error_is_mostly_the_rest_convention.
SHORT_01_01 = {"spine3 orientation": (10.0, 11.0), "right_shoulder->right_elbow": (6.0, 7.0)}


def test_cmu_01_01_fit_is_anatomically_plausible(reports):
    m = medians(reports["01_01"])
    failed = {k: round(m[k], 2) for k, limit in TARGETS_01_01.items() if not m[k] <= limit}
    assert not failed, failed
    for k, (target, bound) in SHORT_01_01.items():
        assert m[k] <= bound, (k, m[k], f"target {target}")
    # the reference's own hip and shoulder lines against the same markers (the table)
    lines = reports["01_01"][1]["lines_deg"]
    assert lines["hips"]["reference"]["median"] < 1.5 and lines["shoulders"]["reference"]["median"] < 2.5


def test_thorax_error_is_mostly_the_rest_convention(reports):
    """Where the thorax markers sit in CMU's Spine1 frame against where they sit on the fitted
    body's rest (no pose involved) is a 5-8° pitch; the fitted thorax, once that is removed, is
    within 5° of CMU's on both takes."""
    for take in TAKES:
        c = reports[take][1]["orientation"]["spine3"]["marker_convention"]
        assert 4.0 < c["angle_deg"] < 9.0 and abs(c["turn_deg"][0]) > 0.9 * c["angle_deg"], (take, c)
        assert c["without_deg"]["median"] < 5.0, (take, c)


def test_two_neck_joints_cannot_share_02_05s_head_turn_under_15_degrees(reports):
    """CMU's own thorax-to-head turn in 02_05 is about 30° (its Neck and Neck1 carry 16° each).
    Composed turns add at most, so one of two joints carries at least half the total: our fit's
    larger neck/head rotation is at least half its own total, and that total is CMU's plus the
    thorax convention."""
    chain = reports["02_05"][1]["neck_chain_deg"]
    assert chain["reference_deg"]["median"] > 29.0
    m = medians(reports["02_05"])
    assert max(m["neck local"], m["head local"]) >= chain["fit_deg"]["median"] / 2 - 0.5
    assert chain["fit_deg"]["median"] < chain["reference_deg"]["median"] + 8.0


def test_direction_errors_are_constant_offsets(reports):
    """Every segment follows CMU's motion: once the constant offset between the two skeletons'
    joint placements is removed, under 3° is left (median, both takes)."""
    for take in TAKES:
        for name, s in reports[take][1]["segments_deg"].items():
            if name != "neck->head":
                assert s["without_constant_deg"]["median"] < 3.0, (take, name, s)


def test_cmu_02_05_spine_and_residual(reports):
    """The same code, unchanged, on the second take: spine locals and the residual meet the
    targets. The neck and head do not yet (about 18°; CMU's own Neck and Neck1 are at 16°)."""
    m = medians(reports["02_05"])
    for k in ("spine1 local", "spine2 local", "spine3 local"):
        assert m[k] <= 15.0, (k, m[k])
    assert m["residual median"] <= 5.0
    assert m["neck local"] <= 20.0 and m["head local"] <= 20.0, (m["neck local"], m["head local"])
