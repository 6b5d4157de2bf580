// SPDX-License-Identifier: MIT
// Flamenco job type for hoikit batches (docs/jobs.md). Put this file in the `scripts/` folder next
// to flamenco-manager. A job names a hoikit job file (TOML) that every worker can read, and the
// takes to run; each take becomes one task running `hoikit run JOB --take NAME` on a worker
// (resumable: a take already done is skipped), then one task writes the batch summary.

const JOB_TYPE = {
    label: "hoikit batch",
    description: "Runs a hoikit job file: one task per take, then the summary",
    settings: [
        { key: "job_file", type: "string", subtype: "file_path", required: true,
          description: "The hoikit job file (TOML), on a path every worker can read" },
        { key: "takes", type: "string", required: true,
          description: "The names of the takes to run, separated by commas (as in the job file)" },
        { key: "hoikit", type: "string", default: "hoikit",
          description: "The hoikit command on the workers (a path, or 'hoikit' on $PATH)" },
    ],
};

function takeNames(text) {
    const names = text.split(",").map((s) => s.trim()).filter((s) => s.length > 0);
    if (names.length === 0) {
        throw "hoikit batch: the 'takes' setting names no take";
    }
    const seen = new Set();
    for (const name of names) {
        if (seen.has(name)) {
            throw `hoikit batch: the take '${name}' is named twice`;
        }
        seen.add(name);
    }
    return names;
}

function hoikitTask(title, exe, args) {
    const task = author.Task(title, "misc");
    task.addCommand(author.Command("exec", { exe: exe, args: args }));
    return task;
}

function compileJob(job) {
    const settings = job.settings;
    const takes = takeNames(settings.takes);
    const runs = takes.map((name) =>
        hoikitTask(`hoikit ${name}`, settings.hoikit, ["run", settings.job_file, "--take", name]));
    for (const task of runs) {
        job.addTask(task);
    }
    // The whole job file again: every take is done by now and skipped; this writes summary.json.
    const summary = hoikitTask("hoikit summary", settings.hoikit, ["run", settings.job_file]);
    for (const task of runs) {
        summary.addDependency(task);
    }
    job.addTask(summary);
}
