"""What the WTA + NMS baseline keeps of its hypotheses: for finished study runs of a many-query MTR
(`mtr_tiny_nms`), minFDE6 / MR@2m of the 6 modes that NMS keeps at several thresholds, beside what its
queries hold, from each run's local ``checkpoints/last.ckpt``.

    python -m studies.nms_selection mtr_tiny_nms__wta_anchor__s0 [--samples 4096] [--thresholds 2.5 10]

Rows per run: every query (``all``, the best any selection of them could do), the query of the intention
point nearest the true endpoint alone (``nearest anchor``, the one the anchor assignment trains on the
sample), the 6 highest scores (``top 6``) and NMS on endpoints at each threshold (``nms <t> m``, 2.5 m
being MTR's). The header line gives the median distance from each intention point to its nearest
neighbour and how often the nearest-anchor query is among the 6 highest scores. The spacing is a guide to
the threshold's scale, not a bound: predicted endpoints move off their anchors, so NMS below the spacing
still suppresses some modes (compare its rows with ``top 6``).
"""

from __future__ import annotations

import argparse
import sys

import torch

from studies import wta

Tensor = torch.Tensor

THRESHOLDS = (1.0, 2.5, 5.0, 10.0, 20.0)


def selection_errors(pred, target: Tensor, mask: Tensor, final_idx: Tensor, thresholds=THRESHOLDS
                     ) -> dict[str, dict[str, Tensor]]:
    """Per sample, per selection of `pred`'s modes: ``forecasting_metrics``' ``minFDE`` and ``miss`` [B].

    Args:
        pred: a `Prediction` with K > 6 modes and its queries' `anchors` ([K, 2] or [B, K, 2]).
        target: [B, T, >=2] ground truth; mask: [B, T] valid steps; final_idx: [B] the last valid step
            (`Batch.target_final_idx`).
        thresholds: NMS distances (m, on endpoints).

    Returns:
        ``{"all", "nearest anchor", "top 6", "nms <t> m" ...: {"minFDE", "miss"}}`` and
        ``"_rank"``: ``{"nearest_in_top6": [B] bool}``.
    """
    from unitraj_awta.metrics import forecasting_metrics
    from unitraj_awta.models.selection import select_nms, select_top

    if pred.anchors is None or pred.num_modes <= 6:
        raise ValueError(f"a prediction with {pred.num_modes} modes and anchors={pred.anchors is not None}: "
                         "NMS selection needs more than 6 modes with intention points (model=mtr_tiny_nms)")
    B = target.shape[0]
    rows = torch.arange(B)
    gt, mask = target[..., 0:2].float(), mask.bool()
    goal = gt[rows, final_idx.long()]  # [B, 2]
    anchors = pred.anchors[..., 0:2].float()
    anchors = anchors.expand(B, -1, -1) if anchors.dim() == 2 else anchors
    nearest = (anchors - goal[:, None]).norm(dim=-1).argmin(-1)  # [B] the query the anchor assignment trains

    def metrics(trajs: Tensor, probs: Tensor) -> dict[str, Tensor]:
        m = forecasting_metrics(trajs[..., 0:2].float(), probs.float(), gt, mask)
        return {"minFDE": m["minFDE"], "miss": m["miss"].float()}

    probs = pred.probabilities()
    out = {"all": metrics(pred.trajs, probs),
           "nearest anchor": metrics(pred.trajs[rows, nearest][:, None], torch.ones(B, 1))}
    top = select_top(pred, 6)
    out["top 6"] = metrics(top.trajs, top.probabilities())
    for t in thresholds:
        sel = select_nms(pred, 6, threshold=t)
        out[f"nms {t:g} m"] = metrics(sel.trajs, sel.probabilities())
    top_idx = pred.logits.topk(6, dim=-1).indices
    out["_rank"] = {"nearest_in_top6": (top_idx == nearest[:, None]).any(-1)}
    return out


def anchor_spacing(anchors: Tensor) -> float:
    """Median distance (m) from each intention point ([K, 2] or [B, K, 2], the first sample's) to its
    nearest neighbour."""
    a = anchors[0] if anchors.dim() == 3 else anchors
    d = torch.cdist(a[:, 0:2].float(), a[:, 0:2].float())
    d.fill_diagonal_(float("inf"))
    return float(d.amin(-1).median())


def selection_rows(name: str, path, module, samples: int, thresholds=THRESHOLDS) -> list[str]:
    """The table lines of one run over its first `samples` validation samples."""
    parts: list[dict[str, dict[str, Tensor]]] = []
    spacing = float("nan")
    seen = 0
    for batch in wta.val_datamodule(path, val_batch_size=64).val_dataloader():
        if seen >= samples:
            break
        with torch.no_grad():
            pred = module.model(batch)
        parts.append(selection_errors(pred, batch.target, batch.target_mask, batch.target_final_idx, thresholds))
        spacing = anchor_spacing(pred.anchors)
        seen += batch.target.shape[0]
    col = {k: {m: torch.cat([p[k][m] for p in parts])[:samples] for m in parts[0][k]} for k in parts[0]}
    n = len(col["all"]["minFDE"])
    in_top6 = float(col["_rank"]["nearest_in_top6"].float().mean())
    lines = [f"| {name} | ({n} samples; intention points {spacing:.1f} m from their nearest; nearest-anchor "
             f"query among the top 6 scores on {in_top6:.1%}) | - | - |"]
    for k, m in col.items():
        if not k.startswith("_"):
            lines.append(f"| {name} | {k} | {float(m['minFDE'].mean()):.2f} | {float(m['miss'].mean()):.3f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    options = argparse.ArgumentParser(add_help=False)
    options.add_argument("--thresholds", type=float, nargs="+", default=list(THRESHOLDS),
                         help="NMS distances on the endpoints, in metres (default: %(default)s)")
    known, _ = options.parse_known_args(argv)
    return wta.probe_runs(__doc__ or "", "validation samples, the first in cache order",
                          "| run | selection | minFDE6 | MR |\n|---|---|---|---|",
                          lambda name, path, module, samples: selection_rows(name, path, module, samples,
                                                                             tuple(known.thresholds)), argv,
                          options)


if __name__ == "__main__":
    sys.exit(main())
