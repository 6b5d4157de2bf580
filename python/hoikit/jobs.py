"""``hoikit run JOB.toml``: one declarative job over many takes, each step a ``hoikit`` verb.

A job file (docs/jobs.md) names an output folder, the takes and the steps. Each step is a verb of
the command line with its options as TOML keys; the runner fills in the input (the take, or the
take the previous step wrote) and where the step writes (``--out``, ``--report``). Every take runs
in its own folder: the steps write into ``<output>/<take>.partial/``, which becomes
``<output>/<take>/`` with its ``result.json`` only when every step succeeded, so nothing that looks
complete is ever half written. A re-run skips the takes whose result says done for the same job
text. Takes run one after another, in a process pool (``workers``), or on Dask (a local cluster
or a scheduler's address), with per-take retries; a summary lists every take.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
import shutil
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path

JOB_KEYS = {"output": str, "model": str, "checkpoints": str, "retries": int, "workers": int}
TAKE_KEYS = {"name": str, "input": str}
# verb → (the option its input goes to (None: the first positional), what it writes, whether that is a take)
STEPS = {
    "contacts": (None, ".json", False),
    "swap": (None, ".npz", True),
    "grip": (None, ".npz", True),
    "goal": ("--body", ".npz", True),
    "export": (None, ".glb", False),
    "fit": (None, ".npz", False),
    "fit-object": (None, ".npz", False),
    "fit-joints": (None, ".npz", False),  # a BVH skeleton → an AMASS-style fit (export reads it)
    "take": ("", ".npz", True),
    "grasp": (None, ".npz", False),  # auto-grasp of a mesh (the take's input or the step's own): export reads it
    "bake": (None, ".blend", False),  # no input of its own: --body and --object name earlier steps ("@1", "@2")
}
# options the runner sets itself (and each verb's input, STEPS[verb][0])
RUNNER_SET = {"out", "report"}
# options naming something a step writes: a relative path goes into the take's folder
OUTPUT_OPTIONS = {"render"}


class JobError(ValueError):
    """The job file is wrong: the message names the file, the line and the key."""


@dataclass
class Step:
    verb: str
    options: dict
    line: int


@dataclass
class Job:
    path: Path
    text: str
    output: Path
    takes: list
    steps: list
    model: str | None = None
    checkpoints: str | None = None
    retries: int = 0
    workers: int = 1
    digest: str = field(default="")


def _line_of(text: str, needle: str, start_line: int = 1) -> int:
    """The first line at or after ``start_line`` that defines ``needle`` (a key or a header)."""
    for k, line in enumerate(text.splitlines()[start_line - 1:], start_line):
        stripped = line.strip()
        if stripped.startswith(needle) and (stripped[len(needle):].lstrip()[:1] in ("=", "") or needle.startswith("[")):
            return k
    return start_line


def _headers(text: str, header: str) -> list[int]:
    return [k for k, line in enumerate(text.splitlines(), 1) if line.strip().startswith(header)]


def _check_keys(path, text, table: dict, known: dict, where: str, line: int):
    for key, value in table.items():
        at = _line_of(text, key, line)
        if key not in known:
            raise JobError(f"{path}:{at}: {where}: unknown key '{key}' (known: {', '.join(sorted(known))})")
        want = known[key]
        if want is not None and not (isinstance(value, want) and not (want is int and isinstance(value, bool))):
            raise JobError(f"{path}:{at}: {where}: '{key}' must be {want.__name__}, got {type(value).__name__} {value!r}")


@functools.lru_cache(maxsize=None)
def _verb_actions(verb: str) -> tuple:
    """The argparse actions of a ``hoikit`` verb (the parser is built once)."""
    from .cli import build_parser

    return tuple(next(a for a in build_parser()._subparsers._group_actions if hasattr(a, "choices")).choices[verb]._actions)


def _step_options(verb: str) -> dict:
    """The verb's settable options by their long names without dashes (the runner's own and the
    verb's input left out)."""
    out = {}
    for action in _verb_actions(verb):
        longs = [s for s in action.option_strings if s.startswith("--")]
        if longs and action.dest != "help" and action.dest not in RUNNER_SET and longs[0] != STEPS[verb][0]:
            out[longs[0][2:]] = action
    return out


def _check_step(path, text, table: dict, line: int, index: int) -> Step:
    where = f"step {index + 1}"
    verb = table.get("run")
    if verb is None:
        raise JobError(f"{path}:{line}: {where}: needs 'run' (one of {', '.join(STEPS)})")
    if verb not in STEPS:
        raise JobError(f"{path}:{_line_of(text, 'run', line)}: {where}: unknown step '{verb}' (one of {', '.join(STEPS)})")
    actions = _step_options(verb)
    options = {k: v for k, v in table.items() if k != "run"}
    if "input" in options:  # the step's own input instead of the running take: "@N" or a file
        actions = {**actions, "input": _INPUT}
    for key, value in options.items():
        at = _line_of(text, key, line)
        action = actions.get(key)
        if action is None:
            raise JobError(f"{path}:{at}: {where} ({verb}): unknown key '{key}' (known: {', '.join(sorted(actions))})")
        if isinstance(value, str) and value.startswith("@") and not (value[1:].isdigit() and 1 <= int(value[1:]) <= index):
            raise JobError(f"{path}:{at}: {where} ({verb}): '{key}' = '{value}' must name an earlier step (@1 … @{index})")
        _check_value(path, at, where, verb, key, value, action)
    return Step(verb, options, line)


class _Input:
    """What the runner's own 'input' key accepts: a string (a file, or "@N")."""
    nargs, type, choices = None, str, None


_INPUT = _Input()


def _check_value(path, at, where, verb, key, value, action):
    flag = action.nargs == 0
    kind = action.type or str
    ok = isinstance(value, bool) if flag else (isinstance(value, (int, float)) and not isinstance(value, bool)
                                               if kind in (int, float) else isinstance(value, (str, list)))
    if kind is int and ok and not flag and not isinstance(value, int):
        ok = False
    if not ok:
        want = "true or false" if flag else kind.__name__
        raise JobError(f"{path}:{at}: {where} ({verb}): '{key}' must be {want}, got {type(value).__name__} {value!r}")
    if action.choices and not flag and value not in action.choices:
        raise JobError(f"{path}:{at}: {where} ({verb}): '{key}' must be one of {', '.join(map(str, action.choices))}")


def load(path) -> Job:
    """The job file, checked: every key known, every value of its type, inputs present."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise JobError(f"{path}: cannot be read ({e.strerror or e})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise JobError(f"{path}: {e}") from None
    unknown = set(data) - {"job", "take", "step"}
    if unknown:
        key = sorted(unknown)[0]
        raise JobError(f"{path}:{_line_of(text, key)}: unknown table or key '{key}' (the file holds [job], [[take]], [[step]])")
    job = data.get("job", {})
    _check_keys(path, text, job, JOB_KEYS, "[job]", _line_of(text, "[job]"))
    if "output" not in job:
        raise JobError(f"{path}:{_line_of(text, '[job]')}: [job] needs 'output' (the folder the takes go to)")
    takes, steps = data.get("take", []), data.get("step", [])
    if not takes or not steps:
        raise JobError(f"{path}: the job needs at least one [[take]] and one [[step]]")
    base = path.parent
    take_lines, names = _headers(text, "[[take]]"), set()
    for k, (t, line) in enumerate(zip(takes, take_lines)):
        _check_keys(path, text, t, TAKE_KEYS, f"take {k + 1}", line)
        if "input" not in t:
            raise JobError(f"{path}:{line}: take {k + 1} needs 'input'")
        t["input"] = str((base / t["input"]).expanduser())
        t.setdefault("name", Path(t["input"]).stem)
        if t["name"] in names:
            raise JobError(f"{path}:{line}: take {k + 1}: the name '{t['name']}' is used twice")
        names.add(t["name"])
    step_lines = _headers(text, "[[step]]")
    checked = [_check_step(path, text, s, line, k) for k, (s, line) in enumerate(zip(steps, step_lines))]
    resolve = lambda v: str((base / v).expanduser()) if v else v  # noqa: E731
    return Job(path, text, (base / job["output"]).expanduser(), takes, checked, job.get("model"),
               resolve(job.get("checkpoints")), job.get("retries", 0), job.get("workers", 1),
               hashlib.sha256(text.encode()).hexdigest()[:16])


# ------------------------------------------------------------------------------- running


def _resolve(job: Job, value, outputs: list, step: Step, index: int):
    """"@N" is step N's output; a string naming a file beside the job file is that file."""
    if isinstance(value, str) and value.startswith("@"):
        n = int(value[1:]) if value[1:].isdigit() else 0
        if not 1 <= n <= index:
            raise JobError(f"{job.path}:{step.line}: step {index + 1} ({step.verb}): '{value}' must name an "
                           f"earlier step (@1 … @{index})")
        return str(outputs[n - 1])
    base = job.path.parent
    return str(base / value) if isinstance(value, str) and (base / value).exists() else value


def _argv(job: Job, step: Step, index: int, current: str, folder: Path, outputs: list) -> tuple[list, Path]:
    """The verb's command line: its input, its options, its outputs in ``folder``."""
    input_flag, suffix, _ = STEPS[step.verb]
    if step.verb == "export" and str(step.options.get("format", "glb")).startswith("usd"):
        suffix = ".usdc"
    out = folder / f"{index + 1:02d}_{step.verb}{suffix}"
    options = {k: str(folder / v) if k in OUTPUT_OPTIONS and not Path(str(v)).is_absolute() else
               _resolve(job, v, outputs, step, index) for k, v in step.options.items()}
    current = options.pop("input", current)
    argv = [step.verb] + ([current] if input_flag is None else [input_flag, current] if input_flag else [])
    actions = {**_step_options(step.verb), "input": _INPUT}
    if "model" in actions and "model" not in options and job.model:
        options["model"] = job.model
    if "checkpoints" in actions and "checkpoints" not in options and job.checkpoints:
        options["checkpoints"] = job.checkpoints
    for key, value in options.items():
        if actions[key].nargs == 0:
            argv += [f"--{key}"] if value else []
        elif isinstance(value, list):
            argv.append(f"--{key}=" + ",".join(map(str, value)))
        else:
            argv.append(f"--{key}={value}")
    if step.verb == "contacts":
        argv += ["--report", str(out)]
    else:
        argv += ["--out", str(out)]
        if "report" in {a.dest for a in _verb_actions(step.verb)}:
            argv += ["--report", str(out.with_suffix(".report.json"))]
    return argv, out


def run_take(job: Job, take: dict) -> dict:
    """One take through every step (in this process). Returns its result (also in its folder)."""
    from .cli import main

    final = job.output / take["name"]
    previous = _read_result(final)
    if previous.get("status") == "done" and previous.get("job") == job.digest:
        return {**previous, "skipped": True}
    partial = job.output / f"{take['name']}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    log, current, steps = io.StringIO(), take["input"], []
    result = {"take": take["name"], "input": take["input"], "job": job.digest, "status": "failed", "steps": steps}
    started = time.perf_counter()
    try:
        if not Path(current).exists():
            raise FileNotFoundError(f"{current}: no such input file")
        for k, step in enumerate(job.steps):
            argv, out = _argv(job, step, k, current, partial, [partial / Path(e["output"]).name for e in steps])
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                print(f"$ hoikit {' '.join(argv)}")
                code = main(argv)
            entry = {"run": step.verb, "argv": argv, "exit": code, "seconds": round(time.perf_counter() - t0, 3),
                     "output": str(final / out.name)}
            steps.append(entry)
            if code != 0:
                raise RuntimeError(f"step {k + 1} ({step.verb}) failed: {_last_error(log.getvalue())}")
            if STEPS[step.verb][2]:
                current = str(out)
        result["status"] = "done"
    except Exception as e:  # one take's failure is its own: it goes in its result
        result["error"] = str(e)
        log.write(traceback.format_exc())
    result["seconds"] = round(time.perf_counter() - started, 3)
    (partial / "log.txt").write_text(log.getvalue())
    _write_json(partial / "result.json", result)
    if result["status"] == "done":
        shutil.rmtree(final, ignore_errors=True)
        os.replace(partial, final)
    return result


def _last_error(log: str) -> str:
    lines = [line for line in log.splitlines() if line.startswith("hoikit: error:")]
    return lines[-1][len("hoikit: error: "):] if lines else "see log.txt"


def _read_result(folder: Path) -> dict:
    try:
        return json.loads((folder / "result.json").read_text())
    except (OSError, ValueError):
        return {}


def _write_json(path: Path, data: dict):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def _retrying(job: Job, take: dict) -> dict:
    for attempt in range(job.retries + 1):
        result = run_take(job, take)
        if result["status"] == "done":
            break
    result["attempts"] = attempt + 1
    return result


def _run_path(path: str, take: dict) -> dict:
    """What a worker process runs: the job is re-read there (jobs are small, and files travel)."""
    return _retrying(load(path), take)


def run(path, workers: int | None = None, dask: str | None = None, takes=None, progress=print) -> dict:
    """Every take of the job at ``path`` (or those named in ``takes``); returns the summary (also
    ``<output>/summary.json``, or ``summary-<take>.json`` for a selection: a farm task's). ``workers``
    > 1 runs takes in a process pool; ``dask`` "local:N" on a local Dask cluster of N worker
    processes, or a scheduler address ("tcp://host:8786")."""
    job = load(path)
    if takes:
        unknown = sorted(set(takes) - {t["name"] for t in job.takes})
        if unknown:
            raise JobError(f"{job.path}: no take named {', '.join(unknown)} (the job has "
                           f"{', '.join(t['name'] for t in job.takes)})")
        job.takes = [t for t in job.takes if t["name"] in takes]
    try:
        job.output.mkdir(parents=True, exist_ok=True)
        probe = job.output / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise JobError(f"{job.output}: the output folder cannot be written ({e.strerror or e})") from None
    started = time.perf_counter()
    workers = workers or job.workers
    if dask:
        results = _on_dask(str(job.path), job.takes, dask)
    elif workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        import multiprocessing

        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(_run_path, [str(job.path)] * len(job.takes), job.takes))
    else:
        results = [_retrying(job, t) for t in job.takes]
    for r in results:
        progress(f"{r['take']}: {'skipped (done before)' if r.get('skipped') else r['status']}"
                 + (f" — {r['error']}" if r.get("error") else ""))
    summary = {"job": str(job.path), "digest": job.digest, "seconds": round(time.perf_counter() - started, 3),
               "done": sum(r["status"] == "done" for r in results), "failed": sum(r["status"] != "done" for r in results),
               "takes": [{k: r.get(k) for k in ("take", "status", "error", "seconds", "attempts", "skipped")} for r in results]}
    name = "summary.json" if not takes else f"summary-{'+'.join(sorted(takes))}.json"
    _write_json(job.output / name, summary)
    return summary


def _on_dask(path: str, takes: list, address: str) -> list:
    """The takes as Dask tasks (retries are per take, inside the task, as in the other modes)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise JobError("--dask needs the dask[distributed] package (pip install 'dask[distributed]')") from None
    if address.startswith("local:"):
        n = int(address.split(":", 1)[1] or 2)
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            return client.gather([client.submit(_run_path, path, t, pure=False) for t in takes])
    with Client(address) as client:
        return client.gather([client.submit(_run_path, path, t, pure=False) for t in takes])
