"""Per decoder layer: how far each layer's hypotheses are from the ground truth, step by step, for finished
study runs of a multi-layer decoder (MTR), from each run's local ``checkpoints/last.ckpt``.

    python -m studies.layer_errors mtr_tiny__wta_late_lr__s0 mtr_tiny__awta_T2_rho0.834__s0 [--samples 1024]

For every layer: minFDE6 over all six hypotheses, and the error of the final layer's winner (least ADE)
at the second-to-last and the last step, on the first ``--samples`` validation samples (the per-step
errors on the samples whose whole future is valid). MTR trains every layer with the final layer's winner,
so a layer whose last step is far off while the step before is close is not predicting its endpoint: the
next layer's loss has trained it as that layer's query centre (`MTRDecoder`'s ``detach_query_center``).
"""

from __future__ import annotations

import sys

import torch

from studies import wta

Tensor = torch.Tensor


def endpoint_errors(layer_trajs: list[Tensor], target: Tensor, mask: Tensor, final_idx: Tensor) -> list[dict[str, Tensor]]:
    """Per layer, per sample: ``minFDE`` [B] (all K hypotheses at the last valid step), and ``prev`` /
    ``last`` [B] the error of the final layer's winner (the loss's k*, least ADE) at the second-to-last /
    last step (NaN where the sample's future is not valid at every step).

    Args:
        layer_trajs: L x [B, K, T, >=2] predictions, the last being the final layer.
        target: [B, T, >=2] ground truth; mask: [B, T] valid steps; final_idx: [B] the last valid step
            (`Batch.target_final_idx`).
    """
    from unitraj_awta.losses.objective import assignment_distance

    mask = mask.bool()
    B = target.shape[0]
    rows = torch.arange(B)
    goal = target[rows, final_idx, 0:2]  # [B, 2]
    winner = assignment_distance("ade", layer_trajs[-1], target, mask).argmin(-1)  # [B]
    full = mask.all(-1)
    nan = torch.full((B,), float("nan"))
    out = []
    for trajs in layer_trajs:
        xy = trajs[..., 0:2]
        ends = xy[rows, :, final_idx]  # [B, K, 2]
        step_err = (xy[rows, winner] - target[..., 0:2]).norm(dim=-1)  # [B, T]
        out.append({"minFDE": (ends - goal[:, None]).norm(dim=-1).amin(-1),
                    "prev": torch.where(full, step_err[:, -2], nan), "last": torch.where(full, step_err[:, -1], nan)})
    return out


def layer_rows(name: str, path, module, samples: int) -> list[str]:
    """One table line per decoder layer of a run, over its first `samples` validation samples."""
    parts: list[list[dict[str, Tensor]]] = []
    for batch in wta.val_datamodule(path, val_batch_size=64).val_dataloader():
        if sum(p[0]["minFDE"].shape[0] for p in parts) >= samples:
            break
        with torch.no_grad():
            pred = module.model(batch)
        if pred.layer_trajs is None:
            raise ValueError(f"{path}: the model has one decoder layer; nothing to compare")
        parts.append(endpoint_errors([t.float() for t in pred.layer_trajs], batch.target.float(), batch.target_mask,
                                     batch.target_final_idx.long()))
    lines = []
    for i in range(len(parts[0])):
        col = {k: torch.cat([p[i][k] for p in parts])[:samples] for k in ("minFDE", "prev", "last")}
        lines.append(f"| {name} | {i} | {float(col['minFDE'].mean()):.2f} | {float(col['prev'].nanmean()):.2f} | "
                     f"{float(col['last'].nanmean()):.2f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    return wta.probe_runs(__doc__ or "", "validation samples, the first in cache order",
                          "| run | layer | minFDE6 | winner's error at step T-1 | at step T |\n|---|---|---|---|---|",
                          layer_rows, argv)


if __name__ == "__main__":
    sys.exit(main())
