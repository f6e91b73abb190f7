"""Two processes creating the same synthetic split at once (every node's local rank 0 on a shared file
system, or two study runs) take turns: both succeed, the split is built once, and it holds the bytes a
single process writes. (Without the lock both build it: the atomic writes keep the bytes right, but the
work is done twice; with a large split on many nodes that is hours.)"""

from __future__ import annotations

import json
import multiprocessing as mp
from pathlib import Path

from data_prep.splits import ensure_synthetic_split
from tests.helpers.real_data_copies import digest
from unitraj_awta.data.samples import SampleConfig

CFG = dict(max_agents=8, max_polylines=16, max_points=10)


def _create(cache: str, barrier, errors, builds) -> None:
    import data_prep.splits as splits

    real = splits.run_pipeline

    def counted(*args, **kwargs):
        with builds.get_lock():
            builds.value += 1
        return real(*args, **kwargs)

    splits.run_pipeline = counted  # this child's copy only
    barrier.wait()  # start together, so that without the lock both would build the same folder
    try:
        ensure_synthetic_split(cache, 12, 3, SampleConfig(**CFG))
    except Exception as exc:  # reported to the parent, which fails the test with it
        errors.put(repr(exc))


def test_concurrent_creators_take_turns_and_write_the_single_process_bytes(tmp_path: Path):
    single = tmp_path / "single"
    ensure_synthetic_split(single, 12, 3, SampleConfig(**CFG))
    shared = tmp_path / "shared"
    ctx = mp.get_context("fork")
    barrier, errors, builds = ctx.Barrier(2), ctx.Queue(), ctx.Value("i", 0)
    procs = [ctx.Process(target=_create, args=(str(shared), barrier, errors, builds)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(300)
    assert [p.exitcode for p in procs] == [0, 0]
    assert errors.empty(), errors.get()
    assert builds.value == 1  # the second found the finished split
    manifest = json.loads((shared / "manifest.json").read_text())
    assert manifest["complete"] and manifest["counts"]["scenes_read"] == 12
    ours, ref = digest(shared), digest(single)
    ours.pop("job.json", None), ref.pop("job.json", None)  # job.json names the folder it was written to
    assert ours == ref and len(ours) > 2
