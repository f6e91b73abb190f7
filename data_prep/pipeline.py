"""The preprocessing pipeline: any `SceneSource` -> sample cache, in parallel, resumable.

Work items are cut into shards of `source.items_per_shard`; each shard is read, turned into samples
and written atomically by one worker, so memory is bounded by a shard and a killed run loses at most
the shards in flight. A rerun on the same output keeps finished shards (they carry their own report)
and redoes the others; the manifest is rebuilt from the shard reports in order, so an interrupted
and resumed run ends byte-identical to an uninterrupted one.
"""

from __future__ import annotations

import multiprocessing as mp
import shutil
import sys
import traceback
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tqdm import tqdm

from data_prep.source import Failure, SceneSource
from unitraj_awta.data.cache import (
    MANIFEST,
    SCHEMA_VERSION,
    CacheError,
    read_shard_report,
    shard_name,
    write_json_atomic,
    write_shard,
)
from unitraj_awta.data.samples import SampleConfig, build_samples
from unitraj_awta.scene import Scene


def process_shard(source: SceneSource, items: list[str], out_dir: str, index: int,
                  cfg: SampleConfig) -> dict:
    """Read the items of one shard, build their samples and write the shard; return its report."""
    samples = []
    failures: list[dict] = []
    dropped: Counter = Counter()
    scenes_read = 0
    for item in items:
        try:
            for got in source.read(item):
                if isinstance(got, Failure):
                    failures.append(got.to_dict())
                    continue
                assert isinstance(got, Scene)
                try:
                    new, report = build_samples(got, cfg)
                except Exception as exc:  # a bad scene must not stop the shard
                    failures.append(Failure(item, str(got.scenario_id), f"sample building failed: {exc!r}")
                                    .to_dict())
                    continue
                scenes_read += 1
                samples.extend(new)
                dropped.update(report.dropped)
        except Exception as exc:  # a reader bug: record it against the item and go on
            failures.append(Failure(item, "", f"reader raised {exc!r}: "
                                    f"{traceback.format_exc(limit=2).splitlines()[-1]}").to_dict())
    report = {"shard": shard_name(index), "items": len(items), "scenes_read": scenes_read,
              "scenes_failed": len(failures), "dropped": dict(sorted(dropped.items())), "failures": failures}
    write_shard(Path(out_dir), index, samples, cfg, report)
    return read_shard_report(Path(out_dir), index)


def _manifest(source: SceneSource, cfg: SampleConfig, reports: list[dict | None], num_items: int,
              extra: dict) -> dict:
    done = [r for r in reports if r is not None]
    dropped: Counter = Counter()
    for r in done:
        dropped.update(r["dropped"])
    return {
        "schema_version": SCHEMA_VERSION,
        "source": source.name,
        "source_args": extra,
        "sample_config": cfg.to_dict(),
        "complete": len(done) == len(reports),
        "counts": {
            "work_items": num_items,
            "scenes_read": sum(r["scenes_read"] for r in done),
            "scenes_failed": sum(r["scenes_failed"] for r in done),
            "samples_written": sum(r["samples_written"] for r in done),
            "samples_dropped": dict(sorted(dropped.items())),
        },
        "failures": [f for r in done for f in r["failures"]],
        "shards": [{"name": r["shard"], "samples": r["samples_written"]} for r in done],
    }


def run_pipeline(source: SceneSource, output_dir: str | Path, cfg: SampleConfig, workers: int = 1,
                 limit: int | None = None, progress: bool = True, source_args: dict | None = None) -> dict:
    """Build (or resume building) the cache of `source` in `output_dir`; return the manifest."""
    out = Path(output_dir)
    items = source.work_items()
    if limit is not None:
        items = items[:limit]
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / MANIFEST
    if manifest_path.is_file():
        import json

        old = json.loads(manifest_path.read_text())
        if old.get("sample_config") != cfg.to_dict() or old.get("source") != source.name:
            raise CacheError(f"{out}: holds a cache of {old.get('source')!r} with another sample config; "
                             "use a new output directory")
    for leftover in out.glob("shard_*.tmp-*"):
        shutil.rmtree(leftover, ignore_errors=True)
    n = source.items_per_shard
    chunks = [items[i:i + n] for i in range(0, len(items), n)]
    reports: list[dict | None] = [read_shard_report(out, k) for k in range(len(chunks))]
    todo = [k for k, r in enumerate(reports) if r is None]
    extra = dict(source_args or {}, limit=limit)
    bar = tqdm(total=len(items), initial=sum(len(chunks[k]) for k in range(len(chunks)) if reports[k]),
               unit="scene", desc=f"{source.name}", disable=not progress, file=sys.stderr, smoothing=0.1)

    def finished(k: int, rep: dict) -> None:
        reports[k] = rep
        bar.update(len(chunks[k]))
        bar.set_postfix(samples=sum(r["samples_written"] for r in reports if r), failed=sum(
            r["scenes_failed"] for r in reports if r))
        write_json_atomic(manifest_path, _manifest(source, cfg, reports, len(items), extra))

    if workers <= 1:
        for k in todo:
            finished(k, process_shard(source, chunks[k], str(out), k, cfg))
    else:
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {k: pool.submit(process_shard, source, chunks[k], str(out), k, cfg) for k in todo}
            for k in todo:
                finished(k, futures[k].result())
    bar.close()
    manifest = _manifest(source, cfg, reports, len(items), extra)
    write_json_atomic(manifest_path, manifest)
    return manifest
