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

import argparse
import sys

import torch

from studies import wta

Tensor = torch.Tensor


def endpoint_errors(layer_trajs: list[Tensor], target: Tensor, mask: Tensor) -> list[dict[str, Tensor]]:
    """Per layer, per sample: ``minFDE`` [B] (all K hypotheses at the last valid step), and ``prev`` /
    ``last`` [B] the final layer's winner's error at the second-to-last / last step (NaN where the
    sample's future is not valid at every step).

    Args:
        layer_trajs: L x [B, K, T, >=2] predictions, the last being the final layer.
        target: [B, T, >=2] ground truth; mask: [B, T] valid steps (every sample has one).
    """
    mask = mask.bool()
    B, K, T = layer_trajs[-1].shape[:3]
    rows = torch.arange(B)
    last_valid = (mask.long() * torch.arange(1, T + 1)).argmax(-1)  # the last valid step
    goal = target[rows, last_valid, 0:2]  # [B, 2]
    final = layer_trajs[-1][..., 0:2]
    ade = ((final - target[:, None, :, 0:2]).norm(dim=-1) * mask[:, None]).sum(-1) / mask.sum(-1)[:, None]
    winner = ade.argmin(-1)  # [B]
    full = mask.all(-1)
    out = []
    for trajs in layer_trajs:
        xy = trajs[..., 0:2]
        ends = xy[rows, :, last_valid]  # [B, K, 2]
        step_err = (xy[rows, winner] - target[..., 0:2]).norm(dim=-1)  # [B, T]
        nan = torch.full((B,), float("nan"))
        out.append({"minFDE": (ends - goal[:, None]).norm(dim=-1).amin(-1),
                    "prev": torch.where(full, step_err[:, -2], nan), "last": torch.where(full, step_err[:, -1], nan)})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="run folder names under studies/results/wta")
    ap.add_argument("--samples", type=int, default=1024, help="validation samples, the first in cache order")
    args = ap.parse_args(argv)
    from unitraj_awta.module import load_module

    torch.set_num_threads(1)
    print("| run | layer | minFDE6 | winner's error at step T-1 | at step T |\n|---|---|---|---|---|")
    for name in args.runs:
        path = wta.RESULTS / name
        ckpt = path / "checkpoints" / "last.ckpt"
        if not ckpt.is_file():
            print(f"{path}: no checkpoints/last.ckpt on this machine (checkpoints are not committed)", file=sys.stderr)
            return 1
        module = load_module(ckpt).eval()
        parts: list[list[dict[str, Tensor]]] = []
        seen = 0
        for batch in wta.val_datamodule(path, val_batch_size=64).val_dataloader():
            if seen >= args.samples:
                break
            with torch.no_grad():
                pred = module.model(batch)
            if pred.layer_trajs is None:
                print(f"{path}: the model has one decoder layer; nothing to compare", file=sys.stderr)
                return 1
            parts.append(endpoint_errors([t.float() for t in pred.layer_trajs], batch.target.float(),
                                         batch.target_mask))
            seen += batch.target.shape[0]
        for i in range(len(parts[0])):
            col = {k: torch.cat([p[i][k] for p in parts])[:args.samples] for k in ("minFDE", "prev", "last")}
            print(f"| {name} | {i} | {float(col['minFDE'].mean()):.2f} | {float(col['prev'].nanmean()):.2f} | "
                  f"{float(col['last'].nanmean()):.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
