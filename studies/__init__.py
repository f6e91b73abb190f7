"""Research studies run on top of the framework (not part of the library, not benchmarks of its speed).

- `studies.wta`: the WTA-family study (train, report); its run list is `studies.plan.PLAN`.
- `studies.references`: oracle / best-single / constant-velocity rows for a synthetic validation split.
- `studies.free_hypotheses`: annealing of free hypotheses against each agent's possible futures.

Each run commits only ``metrics.json``, ``history.csv`` and ``resolved_config.yaml`` under
``studies/results/wta/<run>/`` (see .gitignore); checkpoints and Hydra's files stay local.
"""
