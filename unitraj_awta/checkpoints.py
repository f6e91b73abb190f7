"""Checkpoint integrity: a SHA-256 file beside each checkpoint, and checks on load (docs/failures.md).

`CheckedCheckpoint` is Lightning's `ModelCheckpoint` that refuses to save non-finite weights and
writes `<name>.ckpt.sha256` (sha256sum's format) after each save, removing it with the checkpoint.
`verify_checkpoint` is what train.py (resume) and evaluate.py run before using a checkpoint: it
names the file and the fault for a missing or empty file, a checksum mismatch (a flipped bit), an
unreadable or truncated file, and non-finite or absurd weights (|w| > `MAX_ABS_WEIGHT`).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.callbacks import ModelCheckpoint

from unitraj_awta.atomic_io import write_text_atomic

#: no trained weight or buffer of these models comes near this; a flipped exponent bit does (1e36)
MAX_ABS_WEIGHT = 1.0e12
SUFFIX = ".sha256"


class CheckpointError(ValueError):
    """A checkpoint that cannot be trusted or read; the message names the file and the fault."""


def sha256_of(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def checksum_path(path: str | os.PathLike) -> Path:
    return Path(str(path) + SUFFIX)


def write_checksum(path: str | os.PathLike) -> Path:
    """Write `<path>.sha256` ("<hex>  <name>", as sha256sum does) atomically."""
    out = checksum_path(path)
    write_text_atomic(out, f"{sha256_of(path)}  {Path(path).name}\n")
    return out


def bad_tensor(state: dict[str, Any], limit: float = MAX_ABS_WEIGHT) -> str | None:
    """Name the first floating tensor of `state` holding a non-finite or absurd value (None if none)."""
    for name, value in state.items():
        if isinstance(value, torch.Tensor) and value.is_floating_point() and value.numel():
            v = value.detach()
            if not bool(torch.isfinite(v).all()):
                return f"{name!r} holds non-finite values ({int((~torch.isfinite(v)).sum())} of {v.numel()})"
            peak = float(v.abs().max())
            if peak > limit:
                return f"{name!r} holds an absurd value (|w| = {peak:.3g} > {limit:g})"
    return None


def verify_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """Load a checkpoint (weights_only) after checking it; return it. Raises `CheckpointError`."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise CheckpointError(f"checkpoint {p}: no such file")
    if p.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {p}: empty file (0 bytes); the run that wrote it was probably "
                              "killed while saving, or the disk was full: use another checkpoint")
    sidecar = checksum_path(p)
    if sidecar.is_file():
        recorded = sidecar.read_text().split()[0] if sidecar.read_text().strip() else ""
        actual = sha256_of(p)
        if recorded != actual:
            raise CheckpointError(f"checkpoint {p}: SHA-256 {actual[:16]}... differs from the one recorded when "
                                  f"it was saved ({sidecar.name}: {recorded[:16]}...): the file was changed or "
                                  "corrupted; use another checkpoint")
    try:
        ckpt = torch.load(p, map_location=map_location, weights_only=True)
    except Exception as e:  # EOFError, unpickling / zip errors of a truncated or foreign file
        raise CheckpointError(f"checkpoint {p}: cannot be read ({type(e).__name__}: {str(e)[:200]}); "
                              "truncated or not a checkpoint") from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("state_dict"), dict):
        raise CheckpointError(f"checkpoint {p}: not a Lightning checkpoint (no state_dict)")
    bad = bad_tensor(ckpt["state_dict"])
    if bad:
        raise CheckpointError(f"checkpoint {p}: weight {bad}; refusing to load it")
    return ckpt


class CheckedCheckpoint(ModelCheckpoint):
    """`ModelCheckpoint` that never saves non-finite weights and writes a `.sha256` beside each file."""

    def _save_checkpoint(self, trainer, filepath: str) -> None:
        bad = bad_tensor(trainer.lightning_module.state_dict())
        if bad:
            raise CheckpointError(f"refusing to save checkpoint {filepath}: weight {bad}")
        super()._save_checkpoint(trainer, filepath)
        if trainer.is_global_zero and Path(filepath).is_file():
            write_checksum(filepath)

    def _remove_checkpoint(self, trainer, filepath: str) -> None:
        super()._remove_checkpoint(trainer, filepath)
        if trainer.is_global_zero:
            checksum_path(filepath).unlink(missing_ok=True)
