"""Research studies run on top of the framework (not part of the library, not benchmarks of its speed).

- `studies.wta`: the WTA-family study (train, report); its run list is `studies.plan.PLAN`.
- `studies.references`: oracle / best-single / constant-velocity rows for a synthetic validation split.
- `studies.free_hypotheses`: annealing of free hypotheses against each agent's possible futures.

Each run commits ``metrics.json``, ``history.csv``, ``resolved_config.yaml`` and ``eval.npz`` (its
per-sample validation results, written when the run ends: what the report reads) under
``studies/results/wta/<run>/`` (see .gitignore); checkpoints and Hydra's files stay local.
"""
