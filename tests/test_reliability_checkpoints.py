"""Issue 14, checkpoints: a SHA-256 file beside each checkpoint; a flipped bit, non-finite or absurd
weights are refused on load (D11); an empty or truncated file is an error naming it (D18); a
checkpoint of non-finite weights is never written."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from tests.helpers.train_runs import train_tiny
from unitraj_awta.checkpoints import CheckedCheckpoint, CheckpointError, sha256_of, verify_checkpoint
from unitraj_awta.module import load_module


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ckpt")
    return train_tiny(tmp)


def _first_weight(ckpt: dict) -> str:
    return next(k for k, v in ckpt["state_dict"].items() if v.is_floating_point() and v.numel() > 1)


def test_each_checkpoint_has_a_matching_checksum_file(run):
    ckpts = sorted((run / "checkpoints").glob("*.ckpt"))
    assert {p.name.split("-")[0] for p in ckpts} == {"best", "last.ckpt"}
    for p in ckpts:
        line = (p.parent / (p.name + ".sha256")).read_text()
        assert line == f"{sha256_of(p)}  {p.name}\n"  # sha256sum -c reads it
    assert sorted(p.name for p in (run / "checkpoints").glob("*.sha256")) == sorted(p.name + ".sha256" for p in ckpts)


def test_d11_a_flipped_byte_is_caught_by_the_checksum(run, tmp_path):
    import shutil

    src = run / "checkpoints" / "last.ckpt"
    bad = tmp_path / "last.ckpt"
    shutil.copy(src, bad)
    shutil.copy(src.parent / "last.ckpt.sha256", tmp_path / "last.ckpt.sha256")
    data = bytearray(bad.read_bytes())
    data[len(data) // 2] ^= 0x10
    bad.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=f"checkpoint {bad}: SHA-256 .* differs from the one recorded"):
        load_module(bad)


@pytest.mark.parametrize("value, what", [(5.9e36, "absurd value"), (float("nan"), "non-finite values"),
                                         (float("inf"), "non-finite values")])
def test_d11_non_finite_or_absurd_weights_are_refused_without_a_checksum(run, tmp_path, value, what):
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    name = _first_weight(ckpt)
    ckpt["state_dict"][name].view(-1)[3] = value  # e.g. one flipped exponent bit
    path = tmp_path / "edited.ckpt"
    torch.save(ckpt, path)
    with pytest.raises(CheckpointError, match=f"weight '{name}' holds (an )?{what}"):
        load_module(path)


def test_d18_empty_checkpoint_is_named(tmp_path):
    path = tmp_path / "empty.ckpt"
    path.write_bytes(b"")
    with pytest.raises(CheckpointError, match=f"checkpoint {path}: empty file \\(0 bytes\\)"):
        load_module(path)


def test_d18_truncated_checkpoint_is_named(run, tmp_path):
    data = (run / "checkpoints" / "last.ckpt").read_bytes()
    path = tmp_path / "cut.ckpt"
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(CheckpointError, match=f"checkpoint {path}: cannot be read .*truncated or not a checkpoint"):
        verify_checkpoint(path)


def test_d18_resume_from_an_empty_checkpoint_is_refused_before_training(tmp_path):
    path = tmp_path / "empty.ckpt"
    path.write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty file"):
        train_tiny(tmp_path, f"ckpt_path={path}")
    assert not (tmp_path / "run").exists()


def test_non_finite_weights_are_never_saved(tmp_path):
    module = torch.nn.Linear(2, 1)
    with torch.no_grad():
        module.weight[0, 1] = float("nan")
    trainer = SimpleNamespace(lightning_module=module, is_global_zero=True)
    with pytest.raises(CheckpointError, match=r"refusing to save checkpoint .*x.ckpt: weight 'weight' holds"):
        CheckedCheckpoint(dirpath=tmp_path)._save_checkpoint(trainer, str(tmp_path / "x.ckpt"))
    assert not list(tmp_path.iterdir())
