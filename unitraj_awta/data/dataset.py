"""Torch `Dataset` over a sample cache and the collate function that pads samples into a `Batch`."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from unitraj_awta.data.batch import COLLATE, Batch, targets
from unitraj_awta.data.cache import CacheReader
from unitraj_awta.data.features import FeatureConfig, agent_features, map_features
from unitraj_awta.data.samples import SampleConfig


class SampleDataset(Dataset):
    """Samples of one cache directory, expanded into model features.

    Args:
        cache_dir: directory written by `python -m data_prep ...`.
        expected_config: the sample config training needs; a cache built otherwise is refused.
        features: load-time feature options.
    """

    def __init__(self, cache_dir: str, expected_config: SampleConfig | dict | None = None,
                 features: FeatureConfig | None = None):
        self.cache_dir = str(cache_dir)
        self.features = features or FeatureConfig()
        self.expected_config = expected_config
        self._reader: CacheReader | None = None
        self._len = len(self.reader)

    @property
    def reader(self) -> CacheReader:
        # opened lazily so each DataLoader worker maps the shards itself
        if self._reader is None:
            self._reader = CacheReader(self.cache_dir, self.expected_config)
        return self._reader

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_reader"] = None
        return state

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, index: int) -> dict:
        s = self.reader[index]
        assert s.map_points is not None  # the reader always rebuilds them
        agent = agent_features(s.agent_states, s.agent_valid, s.agent_type, s.agent_is_sdc, self.features)
        mfeat, mmask = map_features(s.map_points, s.map_offsets, s.map_types, self.features)
        return {
            "agent_feats": agent, "agent_mask": s.agent_valid, "agent_type": s.agent_type.astype(np.int64),
            "map_feats": mfeat, "map_mask": mmask,
            "agent_future": s.agent_future, "agent_future_mask": s.agent_future_valid,
            "object_type": s.object_type, "trajectory_type": s.trajectory_type,
            "kalman_difficulty": s.kalman_difficulty, "mode_label": s.mode_label, "origin": s.origin,
            "sample_index": int(index), "scenario_id": s.scenario_id, "track_id": s.track_id,
        }


def _pad(arrays: list[np.ndarray], dtype) -> torch.Tensor:
    """Stack arrays of equal rank, zero-padding every axis to the batch maximum."""
    shape = np.max([a.shape for a in arrays], axis=0) if arrays else ()
    out = np.zeros((len(arrays), *shape), dtype=dtype)
    for i, a in enumerate(arrays):
        out[i][tuple(slice(0, n) for n in a.shape)] = a
    return torch.from_numpy(out)


def collate_samples(items: list[dict]) -> Batch:
    """Pad a list of `SampleDataset` items to the batch's largest N / M / P and build a `Batch`, each
    field as its `COLLATE` metadata says, the target fields from `agent_future`."""
    values: dict[str, Any] = {}
    for f in fields(Batch):
        if COLLATE not in f.metadata:
            continue
        how, dtype = f.metadata[COLLATE]
        column = [it[f.name] for it in items]
        if how == "pad":
            values[f.name] = _pad(column, dtype)
        elif how == "stack":
            values[f.name] = torch.from_numpy(np.asarray(column, dtype))
        else:
            values[f.name] = column
    values.update(targets(values["agent_future"], values["agent_future_mask"]))
    return Batch(**values)
