"""Dataset + collate + LightningDataModule produce correctly padded, masked batches."""

import numpy as np
import torch

from data_prep.pipeline import run_pipeline
from data_prep.splits import synthetic_split_maker
from data_prep.synthetic import SyntheticSource
from unitraj_awta.data.datamodule import ForecastDataModule
from unitraj_awta.data.dataset import SampleDataset, collate_samples
from unitraj_awta.data.samples import SampleConfig

CFG = SampleConfig(max_agents=12, max_polylines=48, max_points=20)


def test_collate_pads_to_batch_max_with_masks(tmp_path):
    run_pipeline(SyntheticSource(5), tmp_path, CFG, progress=False)
    ds = SampleDataset(str(tmp_path), CFG)
    items = [ds[i] for i in range(len(ds))]
    b = collate_samples(items)
    N = max(it["agent_feats"].shape[0] for it in items)
    M = max(it["map_feats"].shape[0] for it in items)
    assert b.agent_feats.shape == (len(items), N, 21, 39)
    assert b.map_feats.shape[:2] == (len(items), M) and b.map_feats.shape[3] == 29
    for i, it in enumerate(items):
        n, m = it["agent_feats"].shape[0], it["map_feats"].shape[0]
        assert torch.equal(b.agent_feats[i, :n], torch.from_numpy(it["agent_feats"]))
        assert not b.agent_mask[i, n:].any() and (b.agent_feats[i, n:] == 0).all()
        assert not b.map_mask[i, m:].any()
    assert torch.equal(b.target, b.agent_future[:, 0])
    last = [int(np.flatnonzero(it["agent_future_mask"][0])[-1]) for it in items]
    assert b.target_final_idx.tolist() == last
    assert b.origin.dtype == torch.float64 and len(b.scenario_id) == len(items)


def test_datamodule_creates_synthetic_split_and_loads(tmp_path):
    data = {"train_dir": str(tmp_path / "tr"), "val_dir": str(tmp_path / "va"), "sample": CFG.to_dict(),
            "synthetic": {"train_scenes": 4, "val_scenes": 2, "seed": 0}}
    dm = ForecastDataModule(**data, prepare=synthetic_split_maker(data), batch_size=3, agent_feat_dim=39,
                            map_feat_dim=29, past_len=21, future_len=60)
    assert not (tmp_path / "tr").exists()  # nothing is built before Lightning's prepare_data hook
    dm.prepare_data()
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch.batch_size == 3 and batch.agent_mask[:, 0, -1].all()
    val_ids = {s for b in dm.val_dataloader() for s in b.scenario_id}
    train_ids = {s for b in dm.train_dataloader() for s in b.scenario_id}
    assert val_ids and not (val_ids & train_ids)


def test_declared_dims_must_match(tmp_path):
    import pytest

    with pytest.raises(ValueError, match="agent_feat_dim=40"):
        ForecastDataModule(train_dir="x", val_dir="y", sample=CFG.to_dict(), agent_feat_dim=40)


def test_datamodule_without_prepare_hook_builds_nothing(tmp_path):
    """The library never builds a cache: with no hook a synthetic block is ignored and a missing cache fails."""
    dm = ForecastDataModule(train_dir=str(tmp_path / "tr"), val_dir=str(tmp_path / "va"), sample=CFG.to_dict(),
                            synthetic={"train_scenes": 4, "val_scenes": 2, "seed": 0})
    dm.prepare_data()
    assert not (tmp_path / "tr").exists()
    assert synthetic_split_maker({"train_dir": "a", "val_dir": "b", "sample": {}, "synthetic": None}) is None


def test_prepare_hook_survives_pickling(tmp_path):
    """ddp_spawn pickles the datamodule with its hook: the hook must pickle and still build the split."""
    import pickle

    data = {"train_dir": str(tmp_path / "tr"), "val_dir": str(tmp_path / "va"), "sample": CFG.to_dict(),
            "synthetic": {"train_scenes": 2, "val_scenes": 1, "seed": 0}}
    pickle.loads(pickle.dumps(synthetic_split_maker(data)))()
    assert (tmp_path / "tr" / "manifest.json").is_file() and (tmp_path / "va" / "manifest.json").is_file()
