"""`LightningDataModule` over sample caches (built by data_prep; the library never builds one)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import lightning as L
from torch.utils.data import DataLoader

from unitraj_awta.data.cache import CacheError
from unitraj_awta.data.dataset import SampleDataset, collate_samples
from unitraj_awta.data.features import MAP_FEAT_DIM, FeatureConfig
from unitraj_awta.data.features import agent_feat_dim as feat_dim_for
from unitraj_awta.data.sample_checks import check_sample_config
from unitraj_awta.data.samples import SampleConfig


def empty_cache_message(cache_dir: str | Path, split: str, manifest: dict) -> str:
    """Why a cache with no sample cannot be used, with what its manifest says about the build."""
    counts = manifest.get("counts", {})
    reasons = sorted({f.get("reason", "")[:120] for f in manifest.get("failures", [])})[:3]
    hint = f"; first failure reasons: {reasons}" if reasons else ""
    return (f"data.{split}_dir={cache_dir}: the cache holds no samples (work items {counts.get('work_items')}, "
            f"scenes read {counts.get('scenes_read')}, failed {counts.get('scenes_failed')}, dropped "
            f"{counts.get('samples_dropped')}){hint}. Rebuild it (python -m data_prep ...) from input that "
            "has agents to predict, or point data." + split + "_dir at another cache")


class ForecastDataModule(L.LightningDataModule):
    """Train / val / test loaders over caches built with `sample` config.

    Args:
        train_dir, val_dir, test_dir: cache directories (test optional).
        sample: the sample config the caches must have been built with (refused otherwise).
        prepare: called by `prepare_data` (once per node, before the loaders): the entry point's hook
            that creates missing caches, e.g. data_prep.splits.synthetic_split_maker(cfg.data).
            The data config's ``synthetic`` block is read by that hook, not here.
        agent_feat_dim, map_feat_dim, past_len, future_len: declared feature sizes that models read
            from the data config; checked against the sample config here.
    """

    def __init__(self, train_dir: str, val_dir: str, sample: dict, test_dir: str | None = None,
                 features: dict | None = None, prepare: Callable[[], None] | None = None, batch_size: int = 32,
                 val_batch_size: int | None = None, num_workers: int = 0, pin_memory: bool = False,
                 persistent_workers: bool = False, shuffle: bool = True, drop_last: bool = False,
                 agent_feat_dim: int | None = None, map_feat_dim: int | None = None,
                 past_len: int | None = None, future_len: int | None = None, **_: object):
        super().__init__()
        check_sample_config(dict(sample), prefix="data.sample.")
        self.sample = SampleConfig.from_dict(dict(sample))
        self.features = FeatureConfig(**(features or {}))
        checks = {"agent_feat_dim": (agent_feat_dim, feat_dim_for(self.sample.past_len)),
                  "map_feat_dim": (map_feat_dim, MAP_FEAT_DIM),
                  "past_len": (past_len, self.sample.past_len), "future_len": (future_len, self.sample.future_len)}
        for key, (got, want) in checks.items():
            if got is not None and int(got) != want:
                raise ValueError(f"data.{key}={got} disagrees with the sample config (needs {want})")
        self.dirs = {"train": train_dir, "val": val_dir, "test": test_dir}
        self.prepare = prepare
        self.batch_size = batch_size
        self.val_batch_size = val_batch_size or batch_size
        self.loader_kw: dict[str, Any] = {"num_workers": num_workers, "pin_memory": pin_memory,
                          "persistent_workers": persistent_workers and num_workers > 0,
                          "collate_fn": collate_samples}
        self.shuffle, self.drop_last = shuffle, drop_last
        self.datasets: dict[str, SampleDataset] = {}

    def prepare_data(self) -> None:
        if self.prepare is not None:
            self.prepare()

    def dataset(self, split: str) -> SampleDataset:
        """The split's ("train", "val" or "test") dataset, opened once; for in-order passes over the training
        split (e.g. studies.train_fit), which `train_dataloader` shuffles."""
        if split not in self.datasets:
            cache_dir = self.dirs[split]
            if not cache_dir:
                raise ValueError(f"data.{split}_dir is not set")
            dataset = SampleDataset(cache_dir, self.sample, self.features)
            if len(dataset) == 0:
                raise CacheError(empty_cache_message(cache_dir, split, dataset.reader.manifest))
            self.datasets[split] = dataset
        return self.datasets[split]

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit"):
            self.dataset("train")
            self.dataset("val")
        if stage == "validate":
            self.dataset("val")
        if stage in ("test", "predict"):
            self.dataset("test" if self.dirs["test"] else "val")

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.dataset("train"), batch_size=self.batch_size, shuffle=self.shuffle,
                          drop_last=self.drop_last, **self.loader_kw)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.dataset("val"), batch_size=self.val_batch_size, shuffle=False, **self.loader_kw)

    def test_dataloader(self) -> DataLoader:
        split = "test" if self.dirs["test"] else "val"
        return DataLoader(self.dataset(split), batch_size=self.val_batch_size, shuffle=False, **self.loader_kw)

    predict_dataloader = test_dataloader
