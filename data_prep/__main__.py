"""`python -m data_prep <source> ...`: raw scenes -> one agent-centric cache (see README).

A rerun into an existing --output resumes the very same job only (same source settings, --limit and
sample config); anything else is refused with the difference named, unless --overwrite.
--cluster slurm --tasks N spreads the shards over a SLURM job array (submitit; --cluster local runs the
same array as local processes); `python -m data_prep finalize --output DIR` writes the manifest of such a
run from its finished shards (the last task does it too).
ScenarioNet input is read with pickle, which runs code from the files: read only databases you trust."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from data_prep.presets import preset_names, sample_config_from_args


def _add_common(p: argparse.ArgumentParser, needs_input: bool) -> None:
    if needs_input:
        p.add_argument("--input", required=True, help="raw data (file, directory or glob)")
    p.add_argument("--output", required=True,
                   help="cache directory to write (a rerun of the same job resumes; another job is refused)")
    p.add_argument("--overwrite", action="store_true",
                   help="rebuild the cache in --output from scratch, even if it holds another job")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--limit", type=int, default=None, help="read at most this many scenes / records")
    p.add_argument("--preset", choices=preset_names(), default="wayformer",
                   help="sample sizes, conf/data/sample/<preset>.yaml: wayformer (32 agents x 384 x 30), mtr "
                   "(64 x 768 x 20) or synthetic (32 x 64 x 30, resampled: train.py's data=synthetic)")
    p.add_argument("--current-frame", type=int, default=None,
                   help="current frame index in the raw frames (default 20 = UniTraj's window for real data; "
                   "pass the official one, e.g. 49 for AV2 or 10 for WOMD, for challenge submissions)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any sample-config key in Hydra's override syntax (data.sample.KEY=VALUE), "
                   "e.g. --set max_agents=16 --set object_types=[VEHICLE,CYCLIST]")
    p.add_argument("--no-progress", action="store_true")
    c = p.add_argument_group("many machines (docs/usage.md: preprocessing on a cluster)")
    c.add_argument("--cluster", choices=("slurm", "local"), default=None,
                   help="run as a job array through submitit: slurm, or local processes standing in for machines")
    c.add_argument("--tasks", type=int, default=None, help="array tasks (shard k goes to task k mod N)")
    c.add_argument("--partition", default=None, help="SLURM partition")
    c.add_argument("--time-min", type=int, default=240, help="time limit per task, minutes")
    c.add_argument("--mem-gb", type=float, default=None, help="memory per task, GB")
    c.add_argument("--slurm-arg", action="append", default=[], metavar="KEY=VALUE",
                   help="any other sbatch option, e.g. --slurm-arg account=myproj --slurm-arg qos=normal")
    c.add_argument("--log-dir", default=None, help="submitit logs (default <output>.submitit/)")
    c.add_argument("--no-wait", action="store_true",
                   help="submit and return; the last task writes the manifest")


def build_source(args: argparse.Namespace):
    if args.source == "synthetic":
        from data_prep.synthetic import SyntheticSource

        return SyntheticSource(args.num_scenes, seed=args.seed, dense=args.dense)
    if args.source == "av2":
        from data_prep.av2 import Av2Source

        return Av2Source(args.input)
    if args.source == "womd":
        from data_prep.womd import WomdSource

        return WomdSource(args.input)
    if args.source == "scenarionet":
        from data_prep.scenarionet import ScenarioNetSource

        return ScenarioNetSource(args.input)
    raise SystemExit(f"unknown source {args.source!r}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "intention-points":
        from data_prep.intention_points import main as ip_main

        return ip_main(argv[1:])
    if argv and argv[0] == "finalize":
        return _finalize_main(argv[1:])
    parser = argparse.ArgumentParser(prog="python -m data_prep", description=__doc__)
    sub = parser.add_subparsers(dest="source", required=True)
    syn = sub.add_parser("synthetic", help="generated multimodal intersection scenes")
    _add_common(syn, needs_input=False)
    syn.add_argument("--num-scenes", type=int, required=True)
    syn.add_argument("--seed", type=int, default=0)
    syn.add_argument("--dense", action="store_true", help="realistic-size scenes (~80 tracks, ~300 polylines)")
    for name, what in (("av2", "Argoverse 2 motion forecasting split directory"),
                       ("womd", "WOMD TFRecord file, directory or glob"),
                       ("scenarionet", "ScenarioNet database directory (read with pickle: TRUSTED input only, "
         "a pickle runs code from the file)")):
        _add_common(sub.add_parser(name, help=what, description=what), needs_input=True)
    sub.add_parser("intention-points", help="k-means intention points from a cache (see --help)")
    sub.add_parser("finalize", help="write the manifest of a cluster run from its finished shards (see --help)")
    args = parser.parse_args(argv)

    from data_prep.pipeline import run_pipeline
    from unitraj_awta.data.cache import CacheError

    if getattr(args, "input", None):
        args.input = os.path.expanduser(args.input)  # also when quoted, as for a glob
    args.output = os.path.expanduser(args.output)
    try:
        cfg = sample_config_from_args(args)
        source = build_source(args)
        source_args = {k: v for k, v in vars(args).items() if k in ("input", "num_scenes", "seed", "dense", "preset")}
        if args.cluster:
            return _run_cluster(args, source, cfg, source_args)
        manifest = run_pipeline(source, args.output, cfg, workers=args.workers, limit=args.limit,
                                progress=not args.no_progress, overwrite=args.overwrite, source_args=source_args)
    except (OSError, ValueError, RuntimeError, CacheError) as exc:  # CacheError, SampleConfigError: ValueErrors
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"output": args.output, **manifest["counts"]}, indent=2))
    return 0


def _run_cluster(args: argparse.Namespace, source, cfg, source_args: dict) -> int:
    from data_prep.cluster import run_distributed

    if not args.tasks:
        raise ValueError("--cluster needs --tasks N (array tasks)")
    slurm_args = dict(kv.split("=", 1) for kv in args.slurm_arg if "=" in kv)
    if len(slurm_args) != len(args.slurm_arg):
        raise ValueError(f"--slurm-arg takes KEY=VALUE, got {args.slurm_arg}")
    extra = {"time_min": args.time_min}
    if args.cluster == "slurm":
        extra.update(partition=args.partition, mem_gb=args.mem_gb, slurm_args=slurm_args)
    got = run_distributed(source, args.output, cfg, args.tasks, cluster=args.cluster, limit=args.limit,
                          overwrite=args.overwrite, source_args=source_args, wait=not args.no_wait,
                          log_dir=args.log_dir, workers=args.workers, **extra)
    manifest = got.pop("manifest", None)
    print(json.dumps({"output": args.output, **got, **(manifest["counts"] if manifest else {}),
                      **({"complete": manifest["complete"]} if manifest else {})}, indent=2))
    return 0


def _finalize_main(argv: list[str]) -> int:
    from data_prep.pipeline import finalize
    from unitraj_awta.data.cache import CacheError

    p = argparse.ArgumentParser(prog="python -m data_prep finalize",
                                description="Write manifest.json of a (cluster) run from its job file and "
                                "finished shards; names the shards still missing.")
    p.add_argument("--output", required=True, help="the run's output directory")
    args = p.parse_args(argv)
    try:
        manifest = finalize(os.path.expanduser(args.output))
    except (OSError, CacheError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    done = {s["name"] for s in manifest["shards"]}
    print(json.dumps({"output": args.output, "complete": manifest["complete"], **manifest["counts"]}, indent=2))
    if not manifest["complete"]:
        job = json.loads((Path(os.path.expanduser(args.output)) / "job.json").read_text())
        n = -(-job["work_items"] // job["items_per_shard"])
        missing = [f"shard_{k:05d}" for k in range(n) if f"shard_{k:05d}" not in done]
        print(f"incomplete: {len(missing)} shard(s) unfinished, e.g. {missing[:5]}; resubmit the same "
              "command to write them", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
