"""Preprocessing across many machines: one job array through submitit (SLURM, or local processes).

The submitting machine lists the work items and records the job exactly as a one-machine run does
(`pipeline.prepare_job`: job.json, finished shards checked, leftovers dropped). Shard k goes to
array task k mod N, so the assignment is a pure function of the one listing; each task writes its own
shards into the one output on the shared file system (atomic renames, host-unique temporary names)
and skips the shards already finished. The manifest is written by whichever task finds every shard
finished after its own (`pipeline.finalize`, idempotent: its bytes depend only on the shards), by the
submitter when it waits, or by `python -m data_prep finalize --output DIR`. Resubmitting the same
command submits only the tasks that still have unfinished shards. The files end byte-identical to a
one-machine run of the same job.

Why submitit + SLURM: SLURM is the scheduler of the academic clusters this field trains on (our own
training goes there through Hydra), job arrays are its native unit for N independent tasks, and
submitit is already our Hydra launcher (`hydra-submitit-launcher`), so nothing new is installed; its
`LocalExecutor` runs the same code path as processes on one machine, which is what the tests use.
"""

from __future__ import annotations

from pathlib import Path

from data_prep.pipeline import finalize, prepare_job, process_shards
from data_prep.source import SceneSource
from unitraj_awta.data.cache import read_shard_report
from unitraj_awta.data.samples import SampleConfig


def assign(num_shards: int, tasks: int) -> list[list[int]]:
    """Shards of each task: shard k goes to task k mod `tasks`."""
    if tasks < 1:
        raise ValueError(f"--tasks must be positive, got {tasks}")
    return [list(range(t, num_shards, tasks)) for t in range(tasks)]


def run_task(source: SceneSource, output_dir: str, cfg: SampleConfig, chunks: dict[int, list[str]],
             num_shards: int, workers: int = 1) -> dict:
    """One array task: write the unfinished shards of `chunks` ({index: work items}), then finalize if
    every shard of the job is finished. Returns what it did."""
    out = Path(output_dir)
    todo = {k: items for k, items in chunks.items() if read_shard_report(out, k) is None}
    process_shards(source, out, cfg, todo, workers)
    complete = all(read_shard_report(out, k) is not None for k in range(num_shards))
    if complete:
        finalize(out)
    return {"shards_written": sorted(todo), "finalized": complete}


def make_executor(cluster: str, log_dir: Path, tasks: int, partition: str | None = None,
                  time_min: int = 240, cpus_per_task: int = 1, mem_gb: float | None = None,
                  slurm_args: dict | None = None):
    """A submitit executor: `slurm` (a job array of `tasks`, all allowed at once) or `local` (processes)."""
    import submitit

    if cluster == "local":
        ex = submitit.LocalExecutor(folder=str(log_dir))
        ex.update_parameters(timeout_min=time_min)
        return ex
    if cluster != "slurm":
        raise ValueError(f"--cluster must be 'slurm' or 'local', got {cluster!r}")
    ex = submitit.AutoExecutor(folder=str(log_dir), cluster="slurm")
    params = {"name": "data_prep", "timeout_min": time_min, "cpus_per_task": cpus_per_task,
              "slurm_array_parallelism": tasks}
    if partition:
        params["slurm_partition"] = partition
    if mem_gb:
        params["mem_gb"] = mem_gb
    if slurm_args:
        params["slurm_additional_parameters"] = dict(slurm_args)
    ex.update_parameters(**params)
    return ex


def run_distributed(source: SceneSource, output_dir: str | Path, cfg: SampleConfig, tasks: int,
                    cluster: str = "slurm", limit: int | None = None, overwrite: bool = False,
                    source_args: dict | None = None, wait: bool = True, log_dir: str | Path | None = None,
                    workers: int = 1, **executor_args) -> dict:
    """Convert `source` into `output_dir` with an array of `tasks` tasks; return a summary
    (`manifest` when `wait`, else the submitted job ids). `workers` processes per task.
    Logs go to `log_dir` (default `<output>.submitit/`, beside the output, never inside it)."""
    prep = prepare_job(source, output_dir, cfg, limit, overwrite, source_args)
    out = prep.out
    per_task = assign(len(prep.chunks), tasks)
    todo = set(prep.todo)
    submit = [t for t in range(tasks) if todo & set(per_task[t])]
    if not submit:
        return {"submitted": [], "manifest": finalize(out)}
    log_dir = Path(log_dir) if log_dir else out.with_name(out.name + ".submitit")
    ex = make_executor(cluster, log_dir, tasks, cpus_per_task=max(workers, 1), **executor_args)
    n = len(submit)
    jobs = ex.map_array(run_task, [source] * n, [str(out)] * n, [cfg] * n,
                        [{k: prep.chunks[k] for k in per_task[t]} for t in submit], [len(prep.chunks)] * n,
                        [workers] * n)
    summary = {"submitted": submit, "job_ids": [j.job_id for j in jobs], "log_dir": str(log_dir)}
    if not wait:
        return summary
    errors = []
    for t, job in zip(submit, jobs):
        try:
            job.result()
        except Exception as exc:  # name every failed task; finished shards are kept for a resubmit
            errors.append(f"task {t} (job {job.job_id}): {str(exc).strip().splitlines()[-1]}")
    manifest = finalize(out)
    if errors:
        raise RuntimeError(f"{out}: {len(errors)} of {n} tasks failed (their logs are in {log_dir}); rerun the "
                           "same command to redo only the unfinished shards:\n  " + "\n  ".join(errors))
    return dict(summary, manifest=manifest)
