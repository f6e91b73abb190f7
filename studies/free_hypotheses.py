"""Free-hypothesis annealing on the synthetic futures: aWTA and WTA with no network (issue 13, item 4).

    python -m studies.free_hypotheses [--scenes 40] [--out docs/study]

For each moving agent of the first `--scenes` synthetic validation scenes, the generator's possible
futures (every branch x speed profile, `data_prep.synthetic.scene_futures`) with their probabilities are
the data distribution. K = 6 hypotheses, free trajectories [K, T, 2] started together at the futures'
weighted mean (plus a few centimetres of noise), minimise the expected assignment-weighted ADE

    L(h) = sum_j p_j sum_k q_jk ADE(h_k, f_j),   q_j = softmax(-ADE(h, f_j) / T)  (aWTA)  or one-hot (WTA)

by `steps` EM iterations per temperature level (`anneal`), T falling geometrically (WTA: the same
number of iterations at T = 0). As T falls, the hypotheses stay together (the weighted geometric median) until T is of the
order of the futures' spread, then split: the split temperature is read against the spread
``sum_j p_j ADE(f_j, mean)``. Writes ``free_hypotheses.png`` and ``free_hypotheses.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import torch

from unitraj_awta.atomic_io import replacing

ROOT = Path(__file__).resolve().parents[1]
VAL_SEED = 1_000_003  # the validation seed of the default synthetic split (seed 0)
SPLIT_FRACTION = 0.1  # hypotheses have split once their spread is this fraction of the futures'

Tensor = torch.Tensor


def futures_set(seed: int = VAL_SEED, scenes: int = 40) -> tuple[Tensor, Tensor]:
    """Possible futures of every mover of scenes 0..scenes-1 of `seed`, padded to the largest count.

    Returns:
        xy: [S, J, T, 2] float64, each sample's futures minus their weighted mean at the first step.
        prob: [S, J] float64, 0 on padding.
    """
    from data_prep.synthetic import scene_futures

    xs, ps = [], []
    for i in range(scenes):
        for fut in scene_futures(seed, i).values():
            xy = fut.xy - (fut.prob[:, None] * fut.xy[:, 0]).sum(0)
            xs.append(xy)
            ps.append(fut.prob)
    J = max(len(p) for p in ps)
    xy = np.zeros((len(xs), J) + xs[0].shape[1:])
    prob = np.zeros((len(xs), J))
    for s, (x, p) in enumerate(zip(xs, ps)):
        xy[s, :len(p)], prob[s, :len(p)] = x, p
    return torch.from_numpy(xy), torch.from_numpy(prob)


def _ade(h: Tensor, f: Tensor) -> Tensor:
    """h [S, K, T, 2], f [S, J, T, 2] -> [S, J, K] mean L2 over the steps."""
    return torch.linalg.vector_norm(f[:, :, None] - h[:, None], dim=-1).mean(-1)


def futures_spread(xy: Tensor, prob: Tensor) -> Tensor:
    """[S] ``sum_j p_j ADE(f_j, fbar)``, fbar the probability-weighted mean future."""
    mean = (prob[..., None, None] * xy).sum(1, keepdim=True)
    return (prob * _ade(mean, xy)[..., 0]).sum(-1)


def distortion(h: Tensor, xy: Tensor, prob: Tensor) -> Tensor:
    """[S] expected minADE: ``sum_j p_j min_k ADE(h_k, f_j)``."""
    return (prob * _ade(h, xy).min(-1).values).sum(-1)


def temperatures(T_hi: float = 40.0, T_lo: float = 0.05, rho: float = 0.85) -> list[float]:
    """Geometric levels from T_hi down to T_lo (inclusive of the first level below T_lo)."""
    n = int(math.ceil(math.log(T_lo / T_hi) / math.log(rho))) + 1
    return [T_hi * rho ** i for i in range(n)]


def anneal(xy: Tensor, prob: Tensor, levels: list[float], num_hyp: int = 6, method: str = "awta",
           regression: str = "squared_l2", steps: int = 30, init_noise: float = 0.05, seed: int = 0,
           eps: float = 1e-6) -> dict[str, Tensor]:
    """Optimise K free hypotheses against each sample's futures, level by level.

    Each step recomputes the weights q from the current hypotheses (aWTA: softmax(-ADE / T); WTA: one-hot
    on the nearest) and moves every hypothesis to the minimiser of its weighted regression for fixed q
    (an EM / deterministic-annealing iteration, no learning rate): ``squared_l2`` (what a Gaussian NLL
    with a shared sigma does to the means) the futures' mean weighted by ``p_j q_jk``; ``l2`` (mean
    Euclidean error) one Weiszfeld step, per time step, towards their weighted geometric median.

    Args:
        xy: [S, J, T, 2] futures; prob: [S, J] their probabilities (0 = padding).
        levels: temperatures (metres of ADE), `steps` iterations each; for ``method="wta"`` only their
            number matters (every level runs at T = 0).
        num_hyp: K.
        regression: ``squared_l2`` or ``l2`` (see above); the assignment distance is ADE for both.
        init_noise: std (m) of the constant offset each hypothesis gets at the start of every level
            (they start together at the futures' weighted mean).

    Returns:
        ``spread``: [L, S] mean distance of the hypotheses to their centroid (m of ADE) after each level;
        ``distortion``: [L, S] expected minADE after each level; ``hyp``: [S, K, T, 2] the final ones.
    """
    if method not in ("awta", "wta"):
        raise ValueError(f"method must be 'awta' or 'wta', got {method!r}")
    if regression not in ("squared_l2", "l2"):
        raise ValueError(f"regression must be 'squared_l2' or 'l2', got {regression!r}")
    g = torch.Generator().manual_seed(seed)
    S = xy.shape[0]
    mean = (prob[..., None, None] * xy).sum(1, keepdim=True)  # [S, 1, T, 2]
    h = mean.expand(S, num_hyp, *mean.shape[2:])
    spread, dist = [], []
    for T_level in levels:
        # a fresh nudge at every level (as deterministic annealing does; in a network, SGD's noise): above
        # the critical T the iterations pull the hypotheses back together, below it the nudge grows
        h = h + torch.randn(S, num_hyp, 1, 2, generator=g, dtype=xy.dtype) * init_noise
        for _ in range(steps):
            D = _ade(h, xy)  # [S, J, K]
            if method == "awta":
                q = torch.softmax(-D / T_level, dim=-1)
            else:
                q = torch.nn.functional.one_hot(D.argmin(-1), num_hyp).to(D.dtype)
            w = prob[..., None] * q  # [S, J, K]
            if regression == "l2":  # Weiszfeld weights
                r = torch.linalg.vector_norm(xy[:, :, None] - h[:, None], dim=-1).clamp_min(eps)  # [S, J, K, T]
                a = w[..., None] / r
            else:
                a = w[..., None].expand(*w.shape, xy.shape[2])
            num = (a[..., None] * xy[:, :, None]).sum(1)  # [S, K, T, 2]
            den = a.sum(1)[..., None]
            h = torch.where(den > 0, num / den.clamp_min(1e-30), h)  # a hypothesis no future weighs: stays
        centre = h.mean(1, keepdim=True)
        spread.append(torch.linalg.vector_norm(h - centre, dim=-1).mean((1, 2)))
        dist.append(distortion(h, xy, prob))
    return {"spread": torch.stack(spread), "distortion": torch.stack(dist), "hyp": h}


def split_temperature(levels: list[float], spread: Tensor, reference: Tensor,
                      fraction: float = SPLIT_FRACTION) -> Tensor:
    """[S] the first (highest) temperature after which the hypotheses' spread exceeds `fraction` x
    `reference` [S] (NaN if they never split)."""
    split = spread > fraction * reference[None]  # [L, S]
    first = torch.argmax(split.int(), dim=0)
    T = torch.tensor(levels, dtype=spread.dtype)[first]
    return torch.where(split.any(0), T, torch.full_like(T, math.nan))


RUNS = (("awta", "squared_l2"), ("wta", "squared_l2"), ("awta", "l2"), ("wta", "l2"))


def study(scenes: int = 40, seed: int = 0, steps: int = 30) -> dict:
    """aWTA and WTA (x squared / plain L2 regression) on the futures of `scenes` validation scenes."""
    xy, prob = futures_set(scenes=scenes)
    levels = temperatures()
    runs = {f"{m}/{r}": anneal(xy, prob, levels, method=m, regression=r, steps=steps, seed=seed) for m, r in RUNS}
    spread_f = futures_spread(xy, prob)
    t_split = {r: split_temperature(levels, runs[f"awta/{r}"]["spread"], spread_f) for _, r in RUNS}
    return {"xy": xy, "prob": prob, "levels": levels, "runs": runs, "spread": spread_f, "T_split": t_split}


def table(res: dict) -> str:
    spread = res["spread"].numpy()
    lines = [f"{len(spread)} agents of the first validation scenes (seed {VAL_SEED}), K = 6 free hypotheses, "
             f"{len(res['levels'])} temperature levels {res['levels'][0]:g} → {res['levels'][-1]:.2g} m "
             "(assignment distance: ADE).",
             "", "| quantity | median | 10 % | 90 % |", "|---|---|---|---|"]

    def row(name, v):
        v = v[np.isfinite(v)]
        if not len(v):
            return f"| {name} | - | - | - |"
        return f"| {name} | {np.median(v):.2f} | {np.quantile(v, 0.1):.2f} | {np.quantile(v, 0.9):.2f} |"

    lines.append(row("futures' spread Σ p ADE(f, mean) (m)", spread))
    split_counts = []
    for reg, t_split in res["T_split"].items():
        t = t_split.numpy()
        lines.append(row(f"aWTA split temperature, {reg} regression (m)", t))
        lines.append(row(f"split temperature / spread, {reg}", t / spread))
        split_counts.append(f"{int(np.isfinite(t).sum())} of {len(t)} ({reg})")
    for name, run in res["runs"].items():
        lines.append(row(f"{name}: final expected minADE (m)", run["distortion"][-1].numpy()))
    lines += ["", f"Split: the hypotheses' mean distance to their centroid first exceeds {SPLIT_FRACTION:g} x the "
              f"futures' spread; agents that split: {', '.join(split_counts)}. squared_l2 moves each hypothesis "
              "to the weighted mean of the futures (what a Gaussian NLL does to its means), l2 to their "
              "weighted geometric median, which sits on a heavy future and holds the collapse to a far lower T."]
    return "\n".join(lines)


def figure(res: dict, path: Path, sample: int | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = np.array(res["levels"])
    spread = res["spread"].numpy()
    if sample is None:  # the agent with the most futures and the widest spread
        counts = (res["prob"] > 0).sum(-1).numpy()
        sample = int(np.argmax(counts * 1000 + spread))
    colours = {"awta/squared_l2": "tab:red", "wta/squared_l2": "tab:blue", "awta/l2": "tab:orange",
               "wta/l2": "tab:cyan"}
    fig, axes = plt.subplots(1, 3, figsize=(17, 4.8))
    ax = axes[0]
    xy, prob = res["xy"][sample].numpy(), res["prob"][sample].numpy()
    for f, p in zip(xy, prob):
        if p > 0:
            ax.plot(f[:, 0], f[:, 1], color="0.6", lw=0.5 + 8 * p)
    for name in ("awta/squared_l2", "wta/squared_l2"):
        for h in res["runs"][name]["hyp"][sample].numpy():
            ax.plot(h[:, 0], h[:, 1], color=colours[name], lw=1.2, alpha=0.8)
            ax.plot(h[-1, 0], h[-1, 1], "o", color=colours[name], ms=4)
        ax.plot([], [], color=colours[name], label=f"{name} hypotheses")
    ax.plot([], [], color="0.6", label="possible futures (width = p)")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title(f"agent {sample}: futures and the final K = 6 hypotheses", fontsize=10)
    ax = axes[1]
    x = levels[:, None] / spread[None]
    for reg in res["T_split"]:
        rel = res["runs"][f"awta/{reg}"]["spread"].numpy() / spread[None]
        for s in range(rel.shape[1]):
            ax.loglog(x[:, s], np.maximum(rel[:, s], 1e-3), color=colours[f"awta/{reg}"], alpha=0.2, lw=0.8)
        ax.plot([], [], color=colours[f"awta/{reg}"], label=f"aWTA, {reg} regression")
    ax.axhline(SPLIT_FRACTION, color="k", ls=":", lw=0.8)
    ax.axvline(1.0, color="k", ls="--", lw=0.8)
    ax.invert_xaxis()
    ax.set_xlabel("T / futures' spread (falling to the right)")
    ax.set_ylabel("hypotheses' spread / futures' spread")
    ax.legend(fontsize=8)
    ax.set_title("where the hypotheses split, against the data's spread", fontsize=10)
    ax = axes[2]
    for name, run in res["runs"].items():
        d = run["distortion"].numpy().mean(1)
        ax.semilogx(levels, d, color=colours[name], marker=".", label=name + (" (T = 0)" if "wta/" in name[:4] else ""))
    ax.invert_xaxis()
    ax.set_xlabel("temperature level T (m of ADE; WTA: same iterations at T = 0)")
    ax.set_ylabel("expected minADE, mean over agents (m)")
    ax.legend(fontsize=8)
    ax.set_title("distortion as the temperature falls", fontsize=10)
    fig.tight_layout()
    with replacing(path) as f:
        fig.savefig(f, format="png", dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--steps", type=int, default=30, help="iterations per temperature level")
    ap.add_argument("--out", default=str(ROOT / "docs" / "study"))
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    res = study(args.scenes, steps=args.steps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = table(res)
    (out / "free_hypotheses.md").write_text(text + "\n")
    figure(res, out / "free_hypotheses.png")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
