"""train.py's `flush_denormal`: subnormal floats are flushed to zero in every thread of torch's pool."""

from __future__ import annotations

import subprocess
import sys

from tests.helpers.real_data_copies import REPO

PROBE = """
import torch
from omegaconf import OmegaConf
from train import set_float_mode
set_float_mode(OmegaConf.create({{"flush_denormal": {flush}}}))
torch.set_num_threads(2)
y = torch.full((4_000_000,), 1e-39) * 1.5  # runs on both threads of the pool
print(int((y != 0).sum()))
"""


def _nonzero(flush: bool) -> int:
    out = subprocess.run([sys.executable, "-c", PROBE.format(flush=flush)], cwd=REPO, capture_output=True,
                         text=True, timeout=300, check=True)
    return int(out.stdout.strip().splitlines()[-1])


def test_flush_denormal_zeroes_subnormals_on_every_thread():
    assert _nonzero(True) == 0


def test_without_flush_subnormals_survive():
    # the probe can see the difference: the machine keeps subnormals unless told otherwise
    assert _nonzero(False) == 4_000_000
