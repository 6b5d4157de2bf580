"""``hoikit run JOB.toml`` (issue 14): a batch of three synthetic pick-and-carry takes and one
corrupt file through contacts, a prop swap and a GLB export. The corrupt take fails alone with a
clear entry; a re-run skips the finished takes; the same batch on a local Dask cluster of two
worker processes writes identical numbers; a job file with an unknown key, a wrong type or an
unknown step, or an unwritable output folder, is refused naming the line and the key."""
import json
import shutil

import numpy as np
import pytest

from hoikit import contact, jobs, synthetic
from hoikit.cli import main
from test_swap import cylinder

JOB = """\
[job]
output = "{output}"
retries = 1

[[take]]
input = "takes/a.npz"

[[take]]
input = "takes/b.npz"

[[take]]
name = "broken"
input = "takes/broken.npz"

[[take]]
input = "takes/c.npz"

[[step]]
run = "contacts"

[[step]]
run = "swap"
replacement = "cylinder.obj"
align = "principal"
no-physics = true

[[step]]
run = "export"
"""


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch")
    (root / "takes").mkdir()
    for name, carry in (("a", 0.4), ("b", 0.5), ("c", 0.6)):
        contact.write_take(root / "takes" / f"{name}.npz", **synthetic.pick_and_carry(carry_s=carry))
    (root / "takes" / "broken.npz").write_bytes((root / "takes" / "a.npz").read_bytes()[:300])  # truncated
    v, f = cylinder(0.04, 0.14)
    (root / "cylinder.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v)
                                       + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    return root


def write_job(root, output, text=JOB):
    path = root / f"{output}.toml"
    path.write_text(text.format(output=output))
    return path


def numbers(folder):
    """Every take's outputs without the timings: the contacts reports, the swap reports, the GLBs."""
    out = {}
    for take in sorted(p for p in folder.iterdir() if p.is_dir() and p.suffix != ".partial"):
        contacts = json.loads((take / "01_contacts.json").read_text())
        contacts.pop("seconds", None)
        swap = json.loads((take / "02_swap.report.json").read_text())
        swap = {k: v for k, v in swap.items() if k != "take" and "seconds" not in k and "per_second" not in k}
        out[take.name] = (contacts, swap, (take / "03_export.glb").read_bytes())
    return out


def test_a_batch_runs_skips_what_is_done_and_isolates_a_corrupt_take(batch, capsys):
    job = write_job(batch, "serial")
    assert main(["run", str(job)]) == 1  # one take failed
    summary = json.loads((batch / "serial" / "summary.json").read_text())
    assert summary["done"] == 3 and summary["failed"] == 1
    broken = next(t for t in summary["takes"] if t["take"] == "broken")
    assert broken["status"] == "failed" and "broken.npz" in broken["error"] and broken["attempts"] == 2
    assert not (batch / "serial" / "broken").exists()  # no folder that looks complete
    assert json.loads((batch / "serial" / "broken.partial" / "result.json").read_text())["status"] == "failed"
    for name in ("a", "b", "c"):
        result = json.loads((batch / "serial" / name / "result.json").read_text())
        assert result["status"] == "done" and [s["run"] for s in result["steps"]] == ["contacts", "swap", "export"]
        assert contact.read_take(batch / "serial" / name / "02_swap.npz").num_frames > 0
        assert (batch / "serial" / name / "log.txt").read_text().startswith("$ hoikit contacts")
        assert (batch / "serial" / name / "03_export.glb").read_bytes()[:4] == b"glTF"
    capsys.readouterr()
    # a re-run skips the finished takes and tries the broken one again
    assert main(["run", str(job)]) == 1
    again = json.loads((batch / "serial" / "summary.json").read_text())
    assert [t["skipped"] for t in again["takes"]] == [True, True, None, True]
    assert "a: skipped" in capsys.readouterr().out


def test_the_same_batch_on_a_dask_local_cluster_writes_identical_numbers(batch):
    pytest.importorskip("dask.distributed")
    serial = batch / "serial_ref"
    if not serial.exists():
        jobs.run(write_job(batch, "serial_ref"), progress=lambda _: None)
    summary = jobs.run(write_job(batch, "on_dask"), dask="local:2", progress=lambda _: None)
    assert summary["done"] == 3 and summary["failed"] == 1
    assert numbers(batch / "on_dask") == numbers(serial)
    pool = jobs.run(write_job(batch, "in_pool"), workers=2, progress=lambda _: None)
    assert pool["done"] == 3 and numbers(batch / "in_pool") == numbers(serial)


@pytest.mark.parametrize("edit, message", [
    (("no-physics = true", "no-physic = true"), r"bad\.toml:\d+: step 2 \(swap\): unknown key 'no-physic'"),
    (("no-physics = true", "no-physics = 3"), r"bad\.toml:25: step 2 \(swap\): 'no-physics' must be true or false"),
    (('run = "export"', 'run = "exprot"'), r"bad\.toml:28: step 3: unknown step 'exprot'"),
    (("retries = 1", 'retries = "one"'), r"bad\.toml:3: \[job\]: 'retries' must be int"),
    (("retries = 1", "retires = 1"), r"bad\.toml:3: \[job\]: unknown key 'retires'"),
    (('output = "{output}"', ""), r"\[job\] needs 'output'"),
    (('align = "principal"', 'align = "sideways"'), r"'align' must be one of"),
])
def test_a_wrong_job_file_names_the_line_and_the_key(batch, edit, message):
    text = JOB.replace(*edit)
    with pytest.raises(jobs.JobError, match=message):
        jobs.load(write_job(batch, "bad", text))


def test_an_unwritable_output_folder_is_refused(batch, capsys):
    (batch / "blocker").write_text("")
    job = write_job(batch, "blocked", JOB.replace('output = "{output}"', 'output = "blocker/out"'))
    assert main(["run", str(job)]) == 1
    assert "cannot be written" in capsys.readouterr().err


def test_a_missing_input_fails_its_take_only(batch):
    text = JOB.replace('input = "takes/c.npz"', 'input = "takes/nowhere.npz"')
    summary = jobs.run(write_job(batch, "missing", text), progress=lambda _: None)
    nowhere = next(t for t in summary["takes"] if t["take"] == "nowhere")
    assert nowhere["status"] == "failed" and "no such input file" in nowhere["error"]
    assert summary["done"] == 2
    shutil.rmtree(batch / "missing")
    assert np.isfinite(summary["seconds"])


def test_a_bvh_take_is_fitted_and_exported(tmp_path):
    """The BVH path: fit-joints (CMU's skeleton → the open body), then a GLB of the fit."""
    from pathlib import Path

    bvh = Path(__file__).parent / "data" / "bvh" / "cmu_02_05.bvh"
    job = tmp_path / "job.toml"
    job.write_text(f'[job]\noutput = "out"\n[[take]]\ninput = "{bvh}"\n[[step]]\nrun = "fit-joints"\nstop = 40\n'
                   '[[step]]\nrun = "export"\ninput = "@1"\n')  # the fit, not the take's BVH
    summary = jobs.run(job, progress=lambda _: None)
    assert summary["done"] == 1, summary
    glb = tmp_path / "out" / "cmu_02_05" / "02_export.glb"
    assert glb.read_bytes()[:4] == b"glTF"


def test_a_grasp_step_closes_a_hand_on_each_mesh_and_exports_it(tmp_path, data_dir):
    """Auto-grasp as a job step: one take per prop mesh, its grasp (with its report) exported as GLB."""
    import json

    mesh = data_dir / "meshes" / "ycb_006_mustard_bottle.obj"
    job = tmp_path / "job.toml"
    job.write_text(f'[job]\noutput = "out"\n[[take]]\ninput = "{mesh}"\n[[step]]\nrun = "grasp"\napproach = "1,0,0"\n'
                   '[[step]]\nrun = "export"\ninput = "@1"\n')
    summary = jobs.run(job, progress=lambda _: None)
    assert summary["done"] == 1, summary
    take = tmp_path / "out" / "ycb_006_mustard_bottle"
    report = json.loads((take / "01_grasp.report.json").read_text())
    assert "thumb" in report["fingers_in_contact"] and report["penetration_depth_mm"] <= 2.0
    assert (take / "02_export.glb").read_bytes()[:4] == b"glTF"
