"""The preprocessing pipeline: any `SceneSource` -> sample cache, in parallel, resumable.

Work items are cut into shards of `source.items_per_shard`; each shard is read, turned into samples
and written atomically by one worker, so memory is bounded by a shard and a killed run loses at most
the shards in flight. The job (source settings, `limit`, sample config, shard size) is recorded in
`job.json` before the first worker starts, and each shard's report records the work items and
sample config it was written with. A rerun into the same output resumes only that very job: it
keeps the finished shards whose work items are this run's, redoes the others, and refuses anything
else with a message naming what differs (`overwrite=True` / `--overwrite` rebuilds instead). The
manifest is rebuilt from the job file and the shard reports in order (`finalize`), so an interrupted
and resumed run, or one spread over many machines (`data_prep/cluster.py`), ends byte-identical to an
uninterrupted one-machine run.
"""

from __future__ import annotations

import ctypes
import json
import multiprocessing as mp
import os
import shutil
import signal
import sys
import threading
import time
import traceback
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from data_prep.sanity import out_of_range
from data_prep.source import NOTE_PREFIX, Failure, SceneSource
from unitraj_awta.data.cache import (
    MANIFEST,
    SCHEMA_VERSION,
    CacheError,
    config_mismatch,
    read_shard_report,
    shard_name,
    write_json_atomic,
    write_shard,
)
from unitraj_awta.data.sample_checks import check_sample_config
from unitraj_awta.data.samples import SampleConfig, build_samples
from unitraj_awta.scene import Scene

JOB = "job.json"
#: what `overwrite` removes: this pipeline's own files, nothing else of the folder
_OWN_FILES = ("shard_*", MANIFEST, JOB, MANIFEST + ".tmp-*", JOB + ".tmp-*")


def process_shard(source: SceneSource, items: list[str], out_dir: str, index: int,
                  cfg: SampleConfig) -> dict:
    """Read the items of one shard, build their samples and write the shard; return its report."""
    samples = []
    failures: list[dict] = []
    notes: list[dict] = []
    dropped: Counter = Counter()
    scenes_read = 0
    for item in items:
        try:
            for got in source.read(item):
                if isinstance(got, Failure):
                    failures.append(got.to_dict())
                    continue
                assert isinstance(got, Scene)
                sid = str(got.scenario_id)
                bad = out_of_range(got)
                if bad:  # counted as a failed record, never turned into samples
                    failures.append(Failure(item, sid, bad).to_dict())
                    continue
                try:
                    new, report = build_samples(got, cfg)
                except Exception as exc:  # a bad scene must not stop the shard
                    failures.append(Failure(item, sid, f"sample building failed: {exc!r}").to_dict())
                    continue
                scenes_read += 1
                samples.extend(new)
                dropped.update(report.dropped)
                notes.extend({"file": item, "record": sid, "note": key[len(NOTE_PREFIX):], "detail": str(text)}
                             for key, text in sorted(got.meta.items()) if key.startswith(NOTE_PREFIX))
        except Exception as exc:  # a reader bug: record it against the item and go on
            failures.append(Failure(item, "", f"reader raised {exc!r}: "
                                    f"{traceback.format_exc(limit=2).splitlines()[-1]}").to_dict())
    report = {"shard": shard_name(index), "items": len(items), "scenes_read": scenes_read,
              "scenes_failed": len(failures), "dropped": dict(sorted(dropped.items())), "failures": failures,
              "notes": notes, "work_items": list(items), "sample_config": cfg.to_dict()}
    write_shard(Path(out_dir), index, samples, cfg, report)
    return read_shard_report(Path(out_dir), index)


def build_manifest(job: dict, reports: list[dict | None]) -> dict:
    """The manifest of a job (`job.json`) from its shard reports (None for an unfinished shard)."""
    done = [r for r in reports if r is not None]
    dropped: Counter = Counter()
    noted: Counter = Counter()
    for r in done:
        dropped.update(r["dropped"])
        noted.update(n["note"] for n in r.get("notes", []))
    return {
        "schema_version": SCHEMA_VERSION,
        "source": job["source"],
        "source_args": job["source_args"],
        "source_settings": job["settings"],
        "sample_config": job["sample_config"],
        "complete": len(done) == len(reports),
        "counts": {
            "work_items": job["work_items"],
            "scenes_read": sum(r["scenes_read"] for r in done),
            "scenes_failed": sum(r["scenes_failed"] for r in done),
            "samples_written": sum(r["samples_written"] for r in done),
            "samples_dropped": dict(sorted(dropped.items())),
            "scene_notes": dict(sorted(noted.items())),
        },
        "failures": [f for r in done for f in r["failures"]],
        "notes": [n for r in done for n in r.get("notes", [])],
        "shards": [{"name": r["shard"], "samples": r["samples_written"]} for r in done],
    }


# ---------------------------------------------------------------------------------------- the job

def job_record(source: SceneSource, cfg: SampleConfig, limit: int | None, items_per_shard: int,
               num_items: int = 0, source_args: dict | None = None) -> dict:
    """What makes two runs the same job (job.json), and what `finalize` needs to write the manifest
    without the source (the number of work items, the command's source arguments)."""
    return {"schema_version": SCHEMA_VERSION, "source": source.name, "settings": source.settings(),
            "limit": limit, "items_per_shard": int(items_per_shard), "sample_config": cfg.to_dict(),
            "work_items": int(num_items), "source_args": dict(source_args or {}, limit=limit)}


def job_mismatch(recorded: dict, asked: dict) -> str | None:
    """Name the first difference between the recorded job and this run's (None when the same)."""
    for key in ("schema_version", "source", "limit", "items_per_shard"):
        if recorded.get(key) != asked.get(key):
            return f"{key!r}: cache has {recorded.get(key)!r}, this run asks for {asked.get(key)!r}"
    old, new = recorded.get("settings") or {}, asked.get("settings") or {}
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            return f"source setting {key!r}: cache has {old.get(key)!r}, this run asks for {new.get(key)!r}"
    return config_mismatch(asked["sample_config"], recorded.get("sample_config") or {})


def _refuse(out: Path, what: str) -> CacheError:
    return CacheError(f"{out}: {what}. Rerun with the same settings to resume that job, pass --overwrite "
                      "(overwrite=True) to rebuild it, or choose another --output")


def _clear(out: Path) -> None:
    """Remove this pipeline's files from `out` (shards, manifest, job file), nothing else."""
    for pattern in _OWN_FILES:
        for p in out.glob(pattern):
            shutil.rmtree(p) if p.is_dir() else p.unlink()


def _check_shards(out: Path, chunks: list[list[str]], cfg: SampleConfig) -> list[dict | None]:
    """Reports of the finished shards, each checked to hold this job's work items and config."""
    reports: list[dict | None] = []
    for k, items in enumerate(chunks):
        rep = read_shard_report(out, k)
        if rep is not None:
            if rep.get("work_items") != items:
                held = rep.get("work_items")
                first = next((i for i, (a, b) in enumerate(zip(held or [], items)) if a != b),
                             min(len(held or []), len(items)))
                raise _refuse(out, f"{shard_name(k)} was written from other work items than this run's "
                              f"(item {first}: shard has {(held or [None] * (first + 1))[first:first + 1]}, "
                              f"this run has {items[first:first + 1]}): the input changed")
            diff = config_mismatch(cfg.to_dict(), rep.get("sample_config") or {})
            if diff:
                raise _refuse(out, f"{shard_name(k)} was written with another sample config: {diff}")
        reports.append(rep)
    extra = sorted(p.name for p in out.glob("shard_*") if p.is_dir() and ".tmp-" not in p.name
                   and p.name > shard_name(len(chunks) - 1))
    if extra:
        raise _refuse(out, f"holds {extra[0]}, beyond the {len(chunks)} shards of this run: the input changed")
    return reports


# ------------------------------------------------------------------------------------------ workers

def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(1.0)


def _die_with_parent(parent: int) -> None:
    """Worker initializer: end this worker when the parent dies (even by SIGKILL), so no orphan goes
    on writing shards. Linux: the kernel sends SIGTERM (prctl PR_SET_PDEATHSIG); elsewhere a thread
    polls the parent's pid."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    armed = False
    if sys.platform.startswith("linux"):
        try:
            armed = ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if os.getppid() != parent:  # died before the signal was armed
        os._exit(1)


@dataclass
class PreparedJob:
    """A job recorded in its output and checked against what is there: the shards still to write."""

    out: Path
    chunks: list[list[str]]
    job: dict
    reports: list[dict | None]

    @property
    def todo(self) -> list[int]:
        return [k for k, r in enumerate(self.reports) if r is None]


def prepare_job(source: SceneSource, output_dir: str | Path, cfg: SampleConfig, limit: int | None = None,
                overwrite: bool = False, source_args: dict | None = None) -> PreparedJob:
    """List the work items, cut them into shards, record the job in `output_dir` (refusing another
    job's output unless `overwrite`), drop half-written leftovers and read the finished shards."""
    check_sample_config(cfg)
    out = Path(output_dir).expanduser()
    items = source.work_items()
    if limit is not None:
        if limit < 1:
            raise ValueError(f"--limit must be positive, got {limit}")
        items = items[:limit]
    n = source.items_per_shard
    chunks = [items[i:i + n] for i in range(0, len(items), n)]
    job = job_record(source, cfg, limit, n, len(items), source_args)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CacheError(f"{out}: cannot create the output directory: {e.strerror or e}") from e
    job_path, manifest_path = out / JOB, out / MANIFEST
    if overwrite:
        _clear(out)
    elif job_path.is_file():
        try:
            recorded = json.loads(job_path.read_text())
        except (OSError, ValueError) as e:
            raise _refuse(out, f"its {JOB} cannot be read ({e})") from e
        diff = job_mismatch(recorded, job)
        if diff:
            raise _refuse(out, f"holds the cache of another job ({diff})")
    elif manifest_path.is_file() or any(p.is_dir() for p in out.glob("shard_*")):
        raise _refuse(out, f"holds a cache with no {JOB} (written by an older version, or a job killed before "
                      "it recorded itself): nothing says which job its shards belong to")
    write_json_atomic(job_path, job)  # before the first worker starts
    for leftover in out.glob("shard_*.tmp-*"):
        shutil.rmtree(leftover, ignore_errors=True)
    return PreparedJob(out, chunks, job, _check_shards(out, chunks, cfg))


def finalize(output_dir: str | Path) -> dict:
    """Write the manifest of the job in `output_dir` from its job file and shard reports; return it.
    Idempotent: any machine may run it, the bytes depend on the finished shards only."""
    out = Path(output_dir).expanduser()
    try:
        job = json.loads((out / JOB).read_text())
    except (OSError, ValueError) as e:
        raise CacheError(f"{out}: no readable {JOB} ({e}): not the output of `python -m data_prep`") from e
    if job.get("schema_version") != SCHEMA_VERSION:
        raise CacheError(f"{out / JOB}: key 'schema_version': job has {job.get('schema_version')!r}, this code "
                         f"writes {SCHEMA_VERSION}; rebuild with --overwrite")
    num_shards = -(-int(job["work_items"]) // int(job["items_per_shard"]))
    manifest = build_manifest(job, [read_shard_report(out, k) for k in range(num_shards)])
    write_json_atomic(out / MANIFEST, manifest)
    return manifest


def process_shards(source: SceneSource, out: Path, cfg: SampleConfig, chunks: dict[int, list[str]],
                   workers: int, on_done=None) -> None:
    """Write the shards `chunks` ({index: work items}), `workers` at a time, in index order of
    completion callbacks `on_done(index, report)`; no half-written shard survives a failure."""
    todo = sorted(chunks)
    try:
        if workers <= 1:
            for k in todo:
                rep = process_shard(source, chunks[k], str(out), k, cfg)
                if on_done:
                    on_done(k, rep)
        else:
            ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_die_with_parent,
                                       initargs=(os.getpid(),))
            try:
                futures = {k: pool.submit(process_shard, source, chunks[k], str(out), k, cfg) for k in todo}
                for k in todo:
                    rep = futures[k].result()
                    if on_done:
                        on_done(k, rep)
            finally:  # on an error, do not start the shards still queued
                pool.shutdown(wait=True, cancel_futures=True)
    except BaseException:
        for k in todo:  # leftovers of shards that failed while others were in flight (ours only)
            for leftover in out.glob(f"{shard_name(k)}.tmp-*"):
                shutil.rmtree(leftover, ignore_errors=True)
        raise


def run_pipeline(source: SceneSource, output_dir: str | Path, cfg: SampleConfig, workers: int = 1,
                 limit: int | None = None, progress: bool = True, source_args: dict | None = None,
                 overwrite: bool = False) -> dict:
    """Build (or resume building) the cache of `source` in `output_dir` on this machine; return the manifest.

    Raises `CacheError` if `output_dir` holds another job (unless `overwrite`), or a shard cannot be
    written (the message names it; finished shards are kept), `SampleConfigError` for a bad config.
    """
    prep = prepare_job(source, output_dir, cfg, limit, overwrite, source_args)
    out, chunks, reports = prep.out, prep.chunks, prep.reports
    bar = tqdm(total=prep.job["work_items"],
               initial=sum(len(chunks[k]) for k in range(len(chunks)) if reports[k]),
               unit="scene", desc=f"{source.name}", disable=not progress, file=sys.stderr, smoothing=0.1)

    def finished(k: int, rep: dict) -> None:
        reports[k] = rep
        bar.update(len(chunks[k]))
        bar.set_postfix(samples=sum(r["samples_written"] for r in reports if r), failed=sum(
            r["scenes_failed"] for r in reports if r))
        write_json_atomic(out / MANIFEST, build_manifest(prep.job, reports))

    try:
        process_shards(source, out, cfg, {k: chunks[k] for k in prep.todo}, workers, finished)
    finally:
        bar.close()
    return finalize(out)
