"""The train-vs-val check of study runs: metrics pooled over every sample of the loader."""

from types import SimpleNamespace

import torch

from studies.train_fit import split_metrics
from unitraj_awta.data.batch import random_batch
from unitraj_awta.metrics import forecasting_metrics
from unitraj_awta.models.mlp_reference import MLPReference


def test_split_metrics_pool_samples_not_batch_means():
    torch.manual_seed(0)
    model = MLPReference(agent_feat_dim=39, past_len=21, future_len=60, hidden=32).eval()
    batches = [random_batch(batch_size=5, num_polylines=4, num_points=20),
               random_batch(batch_size=1, num_polylines=4, num_points=20)]
    got = split_metrics(SimpleNamespace(model=model), batches)
    fde, miss = [], []
    with torch.no_grad():
        for b in batches:
            sel = model.select_modes(model(b), 6)
            m = forecasting_metrics(sel.trajs[..., 0:2], sel.probabilities(), b.target[..., 0:2], b.target_mask)
            fde.append(m["minFDE"])
            miss.append(m["miss"].float())
    per_sample = torch.cat(fde)
    assert abs(got["minFDE6"] - float(per_sample.mean())) < 1e-5
    assert abs(got["minFDE6"] - float((fde[0].mean() + fde[1].mean()) / 2)) > 1e-3  # not a mean of batch means
    assert got["MR"] == float(torch.cat(miss).mean())
