"""Torch `Dataset` over a sample cache and the collate function that pads samples into a `Batch`."""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from unitraj_awta.data.batch import Batch
from unitraj_awta.data.cache import CacheReader
from unitraj_awta.data.features import FeatureConfig, agent_features, map_features
from unitraj_awta.data.samples import SampleConfig
from unitraj_awta.geometry import last_valid_index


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
        out[(i, *tuple(slice(0, n) for n in a.shape))] = a
    return torch.from_numpy(out)


def collate_samples(items: list[dict]) -> Batch:
    """Pad a list of `SampleDataset` items to the batch's largest N / M / P and build a `Batch`."""
    agent_future = _pad([it["agent_future"] for it in items], np.float32)
    agent_future_mask = _pad([it["agent_future_mask"] for it in items], np.bool_)
    target_mask = agent_future_mask[:, 0]
    final_idx = last_valid_index(target_mask)
    return Batch(
        agent_feats=_pad([it["agent_feats"] for it in items], np.float32),
        agent_mask=_pad([it["agent_mask"] for it in items], np.bool_),
        agent_type=_pad([it["agent_type"] for it in items], np.int64),
        map_feats=_pad([it["map_feats"] for it in items], np.float32),
        map_mask=_pad([it["map_mask"] for it in items], np.bool_),
        target=agent_future[:, 0].clone(), target_mask=target_mask.clone(), target_final_idx=final_idx,
        agent_future=agent_future, agent_future_mask=agent_future_mask,
        object_type=torch.tensor([it["object_type"] for it in items], dtype=torch.long),
        trajectory_type=torch.tensor([it["trajectory_type"] for it in items], dtype=torch.long),
        kalman_difficulty=torch.tensor([it["kalman_difficulty"] for it in items], dtype=torch.float32),
        mode_label=torch.tensor([it["mode_label"] for it in items], dtype=torch.long),
        origin=torch.tensor(np.stack([it["origin"] for it in items]), dtype=torch.float64),
        sample_index=torch.tensor([it["sample_index"] for it in items], dtype=torch.long),
        scenario_id=[it["scenario_id"] for it in items], track_id=[it["track_id"] for it in items],
    )
