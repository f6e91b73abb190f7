"""The study's run list (`make study` = ``python -m studies.plan``): each step is one `studies.wta` or
`studies.free_hypotheses` command line; every step is resumable (finished runs are skipped).

    python -m studies.plan            # every step, in order
    python -m studies.plan --dry-run  # print them

Budget (issue 13): 4,000 training / 600 validation scenes (426 optimizer steps of 32 per epoch), 30 epochs,
seeds 0-2; aWTA with the official schedule (T0 10 m, rho 0.834 per epoch) and the paper's rule (awta_auto:
T0=auto, cool_by 0.66); 2 runs at a time, one thread each. CPU cost with the synthetic sample of 2026-12-15
(64 lane segments x 6 points, 2.5 m apart) and MTR-tiny's map PointNet of 2026-12-18, two runs at a time:
~50-70 s an epoch for Wayformer-tiny (~0.45-0.57 CPU-hour a run), ~120-140 s for MTR-tiny (~1.1), ~20-28 s for
mlp_reference (~0.25) on a 2-core AMD EPYC VM (a 2-core Xeon VM took ~45 / ~120 / ~15 s). `run` (3 models x 6
losses x 3 seeds) ~33 CPU-hours, the grid (3 T0 x 3 rho x 3 seeds, Wayformer-tiny; its T0 10 / rho 0.834 cell
is the table's aWTA run) ~12, MTR-tiny with its lr decay after aWTA's split (WTA + aWTA x 3 seeds) ~7,
MTR-tiny aWTA from T0 = 2 m (rho 0.834, 3 seeds) ~3, the L2 ablation ~3, MTR-tiny 64 queries + NMS ~7 (250-300
s an epoch, ~2.3 CPU-hours a run: 64 queries through the decoder), MTR-tiny with learned query content (WTA +
aWTA from T0 = 2 m x 3 seeds) ~7: 102 runs, ~74 CPU-hours in all (~37 hours of wall time on 2 cores; measured
2026-12-24 over the 80 runs done: 0.51 / 1.12 / 0.21 CPU-hour a run of the three models). Measured when the
plan was complete (2026-12-25): 70.6 CPU-hours, the sum of the 102 runs' training epochs. A run must finish on
the machine it started on: checkpoints are not committed, so a run killed at the end of a sitting starts again
in the next one.
"""

from __future__ import annotations

import argparse
import sys

from studies import free_hypotheses, wta

#: MTR-tiny's lr halvings moved from 40/60/80/90 % of the run (epochs 12/18/24/27 of 30) to 70/80/90/95 %
#: (21/24/27/28): with the official aWTA schedule its hypotheses split over epochs 6-18 (T 3.4 -> 0.4 m),
#: so the default decay cuts the lr inside the split, and aWTA refines at 1/2-1/4 of WTA's lr
#: (docs/method.md §7.10). Quoted: Hydra's override grammar takes the interpolation as a string.
LATE_LR = "model.scheduler.milestones='${epochs_at:${trainer.max_epochs},[0.7,0.8,0.9,0.95]}'"
#: MTR-tiny's queries start from a learned content (N(0, 1)) rather than MTR's zeros
QRANDOM = "model.query_init=random"

#: (module, argv) steps: the table, MTR-tiny with its lr decay after aWTA's split, MTR-tiny aWTA from
#: T0 = 2 m, MTR-tiny with learned query content, the L2 ablation, the T0 x rho grid, MTR with anchors,
#: free hypotheses, report
PLAN: list[tuple[str, list[str]]] = [
    ("wta", ["run"]),
    ("wta", ["run", "--models", "mtr_tiny", "--losses", "wta", "awta", "--set", LATE_LR, "--tag", "_late_lr"]),
    # MTR-tiny splits slowly from T0 = 10 m (epochs 6-18): does it split sooner from below the split, as
    # Wayformer-tiny does (epoch 2-3 from T0 = 2 m against epoch 8)?
    ("wta", ["grid", "--models", "mtr_tiny", "--T0s", "2", "--rhos", "0.834"]),
    # ... and with a learned initial query content instead of MTR's zeros, with which the six queries
    # differ only by their intention-point embeddings (3 seeds: aWTA from T0 = 2 m / WTA 0.88 +- 0.08,
    # with zero content 1.13 +- 0.35; docs/method.md §7.10)
    ("wta", ["run", "--models", "mtr_tiny", "--losses", "wta", "--set", QRANDOM, "--tag", "_qrandom"]),
    ("wta", ["run", "--models", "mtr_tiny", "--losses", "awta", "--T0", "2", "--rho", "0.834", "--set", QRANDOM,
             "--tag", "_T2_qrandom"]),
    ("wta", ["run", "--models", "wayformer_tiny", "--losses", "wta", "awta", "--set", "loss.regression=l2",
             "--tag", "_l2"]),
    ("wta", ["grid", "--models", "wayformer_tiny"]),
    ("wta", ["run", "--models", "mtr_tiny_nms", "--losses", "wta", "--set", "loss.assign=anchor",
             "--tag", "_anchor"]),
    ("free_hypotheses", []),
    ("wta", ["report"]),
]

MAINS = {"wta": wta.main, "free_hypotheses": free_hypotheses.main}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dry-run", action="store_true", help="print the steps, run nothing")
    args = ap.parse_args(argv)
    for module, step in PLAN:
        print(f"python -m studies.{module} {' '.join(step)}", flush=True)
        if args.dry_run:
            continue
        rc = MAINS[module](step)
        if rc:
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())
