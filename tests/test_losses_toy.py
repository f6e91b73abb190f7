"""The annealed-MCL toy of docs/method.md §5: WTA collapses hypotheses onto the barycenter, aWTA uses them all."""

import pytest
import torch
from torch import nn

from unitraj_awta.losses import WTA, AnnealedWTA, schedules

CENTERS = torch.tensor([[-1.0, 1.0], [0.0, -1.0], [1.0, 1.0]])
NUM_HYP, EPOCHS = 49, 200


def run_toy(method: str, seed: int) -> tuple[float, int]:
    """Train the docs/method.md §5 model with `method`; return (distortion, hypotheses that win >= 1 point)."""
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(1000 + seed)
    y = torch.cat([c + 0.1 * torch.randn(1000, 2, generator=g) for c in CENTERS])  # [N, 2], fixed
    x = torch.zeros(len(y), 2)  # unconditional problem
    trunk = nn.Sequential(nn.Linear(2, 128), nn.Sigmoid())
    heads = nn.Linear(128, 2 * NUM_HYP)  # the 49 Linear(128, 2) heads as one layer (same default init law)
    opt = torch.optim.Adam([*trunk.parameters(), *heads.parameters()], lr=1e-3, betas=(0.9, 0.999))
    for epoch in range(EPOCHS):  # one full-batch step per epoch
        f = heads(trunk(x)).view(-1, NUM_HYP, 2)  # [N, K, 2]
        d = ((f - y[:, None]) ** 2).sum(-1)  # [N, K] squared L2
        if method == "awta":
            q = AnnealedWTA().weights(d, {"temperature": schedules.exponential_temperature(epoch, 5.0, 0.95)})
        else:
            q = WTA().weights(d)
        loss = (q * d).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        d = ((heads(trunk(x)).view(-1, NUM_HYP, 2) - y[:, None]) ** 2).sum(-1)
        return d.min(-1).values.mean().item(), int(d.argmin(-1).unique().numel())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_awta_beats_wta_on_three_gaussians(seed):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the machine is shared; this is tiny anyway
    try:
        wta_dist, wta_used = run_toy("wta", seed)
        awta_dist, awta_used = run_toy("awta", seed)
    finally:
        torch.set_num_threads(threads)
    assert awta_dist < 0.5 * wta_dist, (awta_dist, wta_dist)
    assert awta_used >= 40, awta_used
    assert wta_used <= 20, wta_used
