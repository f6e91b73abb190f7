"""Settings every test shares: no wandb run (online or offline) from any test or the subprocesses it starts.

Helpers shared by several test files live in tests/helpers/ (hand-made scenes, model builders, copies of
the real sample data, tiny training runs); test files never import each other.
"""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("WANDB_MODE", "disabled")

from unitraj_awta.config_resolvers import register_resolvers  # noqa: E402

# conf/'s resolvers (derived feature sizes, the run name), as train.py / evaluate.py register them
register_resolvers()


@pytest.fixture(autouse=True)
def _float_mode_restored():
    """A test that runs train.py's `train` in this process switches it to flush-to-zero (flush_denormal);
    put the process back to IEEE subnormals after each test, so no test sees another's float mode."""
    yield
    torch.set_flush_denormal(False)
