"""The Flamenco job type (farm/flamenco/hoikit_batch.js), run under Node with a stand-in for
Flamenco's `author` API that records what the compiler makes: one task per take running
`hoikit run JOB --take NAME`, then a summary task depending on all of them; bad settings are
refused with a message. (Flamenco itself is not installed here; its documented API is.)"""
import json
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "farm" / "flamenco" / "hoikit_batch.js"
HARNESS = """
const fs = require("fs");
const tasks = [];
global.author = {
  Task: (name, type) => { const t = {name, type, commands: [], deps: [],
    addCommand(c) { this.commands.push(c); }, addDependency(d) { this.deps.push(d.name); }}; return t; },
  Command: (name, parameters) => ({name, parameters}),
};
eval(fs.readFileSync(process.argv[2], "utf8") + "\\n;global.compileJob = compileJob; global.JOB_TYPE = JOB_TYPE;");
const job = {settings: JSON.parse(process.argv[3]), addTask(t) { tasks.push(t); }};
try { compileJob(job); console.log(JSON.stringify({type: JOB_TYPE, tasks})); }
catch (e) { console.log(JSON.stringify({error: String(e)})); }
"""


def compile_job(settings, tmp_path):
    node = shutil.which("node") or shutil.which("nodejs")
    if node is None:
        pytest.skip("node is not installed")
    harness = tmp_path / "harness.js"
    harness.write_text(HARNESS)
    run = subprocess.run([node, str(harness), str(SCRIPT), json.dumps(settings)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


def test_one_task_per_take_then_the_summary(tmp_path):
    out = compile_job({"job_file": "jobs/batch.toml", "takes": "a, b,c", "hoikit": ".venv/bin/hoikit"}, tmp_path)
    assert out["type"]["label"] == "hoikit batch"
    assert {s["key"] for s in out["type"]["settings"]} == {"job_file", "takes", "hoikit"}
    tasks = out["tasks"]
    assert [t["name"] for t in tasks] == ["hoikit a", "hoikit b", "hoikit c", "hoikit summary"]
    for name, task in zip("abc", tasks):
        (command,) = task["commands"]
        assert command == {"name": "exec", "parameters": {"exe": ".venv/bin/hoikit",
                                                          "args": ["run", "jobs/batch.toml", "--take", name]}}
    assert tasks[-1]["deps"] == ["hoikit a", "hoikit b", "hoikit c"]
    assert tasks[-1]["commands"][0]["parameters"]["args"] == ["run", "jobs/batch.toml"]


@pytest.mark.parametrize("takes, message", [(" , ", "names no take"), ("a,b,a", "'a' is named twice")])
def test_bad_settings_are_refused(tmp_path, takes, message):
    assert message in compile_job({"job_file": "j.toml", "takes": takes, "hoikit": "hoikit"}, tmp_path)["error"]


def test_a_take_selection_runs_only_that_take(tmp_path):
    """What each Flamenco task runs: `hoikit run JOB --take NAME` (the runner side)."""
    from hoikit import contact, jobs, synthetic

    (tmp_path / "takes").mkdir()
    for name in ("a", "b"):
        contact.write_take(tmp_path / "takes" / f"{name}.npz", **synthetic.pick_and_carry(carry_s=0.3))
    job = tmp_path / "job.toml"
    job.write_text('[job]\noutput = "out"\n[[take]]\ninput = "takes/a.npz"\n[[take]]\ninput = "takes/b.npz"\n'
                   '[[step]]\nrun = "export"\n')
    summary = jobs.run(job, takes=["b"], progress=lambda _: None)
    assert [t["take"] for t in summary["takes"]] == ["b"] and (tmp_path / "out" / "summary-b.json").exists()
    assert not (tmp_path / "out" / "a").exists()
    with pytest.raises(jobs.JobError, match="no take named z"):
        jobs.run(job, takes=["z"])
