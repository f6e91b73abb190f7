"""How well the many-query baseline's score head ranks its queries, against the best ranking the data
allow: for finished study runs of a many-query MTR (`mtr_tiny_nms`), from each run's local
``checkpoints/last.ckpt``, on its first training samples and on validation samples.

    python -m studies.score_head mtr_tiny_nms__wta_anchor__s0 [--samples 2048]

With the anchor assignment the score head is trained by cross-entropy to pick the query whose intention
point is nearest the true endpoint (the "true anchor"). On the synthetic split the generator knows every
future a sample could have had, with its probability, so the best ranking any score head could learn is
known: each intention point scored by the probability of the futures whose endpoint is nearest it
(`bayes_anchor_probs`). Per run and split: how often the true anchor is the head's first choice and among
its 6 highest scores, the same for that Bayes ranking, how many of the head's 6 are the Bayes 6, and the
head's cross-entropy on the true anchor (nats; log K for a uniform head). NMS keeps its modes in score
order, so a head far below the Bayes ranking loses branches however good the trajectories are
(`studies.nms_selection`). Train close to val means the head underfits.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import torch

from studies import wta
from studies.references import sample_futures

Tensor = torch.Tensor

TOP = 6
COLUMNS = ("head top-1", "Bayes top-1", "head top-6", "Bayes top-6", "top-6 overlap", "head CE (nats)")


def nearest_anchor(points: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Index of the anchor nearest each point: points [..., 2], anchors [K, 2] -> [...] int."""
    return np.linalg.norm(points[..., None, :] - anchors, axis=-1).argmin(-1)


def bayes_anchor_probs(ends: np.ndarray, prob: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """[K] the probability that a sample's endpoint is nearest each anchor: the possible futures' endpoints
    ends [J, 2] with probabilities prob [J] (summing to 1), summed per nearest anchor (anchors [K, 2])."""
    out = np.zeros(len(anchors))
    np.add.at(out, nearest_anchor(ends, anchors), prob)
    return out


def ranking_stats(logits: Tensor, bayes: Tensor, true_anchor: Tensor, top: int = TOP) -> dict[str, Tensor]:
    """Per-sample hits of the head's and the Bayes ranking, [B] each.

    Args:
        logits: [B, K] the head's scores.
        bayes: [B, K] `bayes_anchor_probs` per sample.
        true_anchor: [B] long, the anchor nearest the true endpoint.

    Returns:
        ``head_top1``, ``bayes_top1``, ``head_topk``, ``bayes_topk`` (bool), ``overlap`` (the fraction of the
        head's `top` that are among the Bayes `top`) and ``ce`` (the head's cross-entropy on the true anchor).
        Ties in either ranking go to the lower index.
    """
    order_h = torch.sort(logits.float(), dim=-1, descending=True, stable=True).indices
    order_b = torch.sort(bayes.float(), dim=-1, descending=True, stable=True).indices
    t = true_anchor[:, None]
    top_h, top_b = order_h[:, :top], order_b[:, :top]
    overlap = (top_h[:, :, None] == top_b[:, None, :]).any(-1).float().mean(-1)
    return {"head_top1": order_h[:, 0] == true_anchor, "bayes_top1": order_b[:, 0] == true_anchor,
            "head_topk": (top_h == t).any(-1), "bayes_topk": (top_b == t).any(-1), "overlap": overlap,
            "ce": torch.nn.functional.cross_entropy(logits.float(), true_anchor, reduction="none")}


def split_stats(module, loader) -> tuple[dict[str, float], int]:
    """`ranking_stats` means over `loader`'s batches (of synthetic scenes: their futures come from the
    generator by scenario id), and the number of queries K."""
    parts: list[dict[str, Tensor]] = []
    for batch in loader:
        with torch.no_grad():
            pred = module.model(batch)
        if pred.anchors is None:
            raise ValueError("the score-head probe needs a model with intention points (model=mtr_tiny_nms)")
        B, K = pred.logits.shape
        anchors = pred.anchors[..., 0:2].float().expand(B, K, 2).numpy()
        ends = batch.target[torch.arange(B), batch.target_final_idx, 0:2].numpy()  # [B, 2] true endpoints
        bayes, true = np.zeros((B, K)), np.zeros(B, np.int64)
        for b in range(B):
            alts, prob = sample_futures(batch.scenario_id[b], batch.track_id[b], batch.origin[b].numpy(),
                                        batch.target.shape[1])
            bayes[b] = bayes_anchor_probs(alts[:, int(batch.target_final_idx[b])], prob, anchors[b])
            true[b] = nearest_anchor(ends[b], anchors[b])
        parts.append(ranking_stats(pred.logits, torch.from_numpy(bayes), torch.from_numpy(true)))
    return {k: float(torch.cat([p[k] for p in parts]).float().mean()) for k in parts[0]}, K


def head_rows(name: str, path, module, samples: int) -> list[str]:
    """The table lines of one run: its first `samples` training samples, then validation samples."""
    dm = wta.val_datamodule(path, val_batch_size=64)
    lines = []
    for split in ("train", "val"):
        st, K = split_stats(module, wta.in_order_loader(dm, split, samples))
        lines.append(f"| {name} | {split} | {st['head_top1']:.3f} | {st['bayes_top1']:.3f} | {st['head_topk']:.3f} "
                     f"| {st['bayes_topk']:.3f} | {st['overlap']:.3f} | {st['ce']:.2f} (uniform {math.log(K):.2f}) |")
    return lines


def main(argv: list[str] | None = None) -> int:
    header = ("| run | split | " + " | ".join(COLUMNS) + " |\n|" + "---|" * (len(COLUMNS) + 2))
    return wta.probe_runs(__doc__ or "", "samples of each split, the first in cache order", header, head_rows, argv)


if __name__ == "__main__":
    sys.exit(main())
