"""Forward + backward of the aWTA objective: ours against the official code's structure, same input, same run.

    .venv/bin/python -m benchmarks.bench_losses [--repeats 11] [--threads 1 2] [--cases wayformer mtr]

Cases (issue 16's table):
- ``wayformer``: B = 256, T = 60, C = 5, one layer, K = 6 and 64 (MF_aWTA's Wayformer criterion).
- ``mtr``: B = 32, T = 60, C = 7 (velocity), 6 decoder layers with ``use_last``, MTR's dense-future term
  over 64 agents, K = 6 and 64 (MF_aWTA's MTR_wo_anchor decoder loss + dense-future loss).

Three versions run alternately on the same tensors (so load on a shared machine hits all alike):
- ``ours``: `MultiHypothesisLoss(AnnealedWTA())`, configured as the official run (MTR: CE summed over the
  batch, velocity weight 0.5, dense weight 1).
- ``official aWTA``: `official_wayformer` / `official_mtr`, transcriptions of the official code's
  structure (plain autograd; the winner's NLL computed first as the official code does, then a loop
  over the modes, and for MTR over the layers, recomputing the assignment distance in every layer).
- ``official WTA path``: the same code with aWTA off: the distance to every mode, then the NLL of the
  nearest mode only (gathered). It is the floor the issue sets: aWTA must cost no more than it.

Also measured in the same run: the machine's memory bandwidth (a large tensor copy, per thread count), and
per case the bytes every version must move at least: read the predictions (all layers, plus the dense
future) and write their gradient of the same size, plus the small targets, masks and logits.
Prints markdown tables and writes benchmarks/results/losses.json. The largest relative differences of
ours against the official aWTA (value and gradients) are in the table: the same objective.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from unitraj_awta.atomic_io import write_json_atomic
from unitraj_awta.data.batch import random_batch
from unitraj_awta.losses import AnnealedWTA, MultiHypothesisLoss, Progress, native
from unitraj_awta.machine import cpu_name
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.module import loss_inputs

PROGRESS = Progress(epoch=5, step=0, max_epochs=150)
RESULTS = Path(__file__).resolve().parent / "results" / "losses.json"
LOG_STD, RHO = (-1.609, 5.0), 0.5
CASES = {  # name: (B, C, layers, dense agents)
    "wayformer": (256, 5, 1, 0),
    "mtr": (32, 7, 6, 64),
}


# ---------------------------------------------------------------- the official code's structure


def _gmm_nll(traj: torch.Tensor, gt: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """GMM NLL of one mode as the official code writes it: traj [B, T, >=5], gt [B, T, 2], m [B, T] -> [B]."""
    dx, dy = gt[:, :, 0] - traj[:, :, 0], gt[:, :, 1] - traj[:, :, 1]
    log_std1 = torch.clip(traj[:, :, 2], min=LOG_STD[0], max=LOG_STD[1])
    log_std2 = torch.clip(traj[:, :, 3], min=LOG_STD[0], max=LOG_STD[1])
    std1, std2 = torch.exp(log_std1), torch.exp(log_std2)
    rho = torch.clip(traj[:, :, 4], min=-RHO, max=RHO)
    coef = log_std1 + log_std2 + 0.5 * torch.log(1 - rho**2)
    expo = (0.5 / (1 - rho**2)) * (dx**2 / std1**2 + dy**2 / std2**2 - 2 * rho * dx * dy / (std1 * std2))
    return ((coef + expo) * m).sum(dim=-1)


def _nll_gmm_direct(scores, trajs, gt, m, temperature, awta, distance=None):
    """One call of the official `nll_loss_gmm_direct`: ADE sums to every mode (or the given ones), the
    nearest mode's NLL, then (aWTA) softmin weights and the loop over the modes. -> (reg [B], winner [B], q)."""
    B = trajs.shape[0]
    if distance is None:
        distance = ((trajs[:, :, :, 0:2].detach() if awta else trajs[:, :, :, 0:2]) - gt[:, None]).norm(dim=-1)
        distance = (distance * m[:, None]).sum(dim=-1)
    winner = distance.argmin(dim=-1)
    reg = _gmm_nll(trajs[torch.arange(B), winner], gt, m)
    _ = reg.detach().clone()  # the official code keeps the classic NLL for logging
    q = None
    if awta:
        q = torch.softmax(-(distance / m.sum(-1)[:, None]) / temperature, dim=-1).detach()
        reg = 0
        for k in range(q.shape[1]):
            reg = reg + _gmm_nll(trajs[:, k], gt, m) * q[:, k]
    return reg, winner, q


def official_wayformer(pred: Prediction, batch, temperature: float, awta: bool = True) -> torch.Tensor:
    """MF_aWTA's Wayformer criterion: mean_b(reg + CE(logits, nearest mode))."""
    gt, m = batch.target[..., :2], batch.target_mask.float()
    reg, winner, _ = _nll_gmm_direct(pred.logits, pred.trajs, gt, m, temperature, awta)
    return (reg + F.cross_entropy(pred.logits, winner, reduction="none")).mean()


def official_mtr(pred: Prediction, batch, temperature: float, awta: bool = True, vel_weight: float = 0.5):
    """MF_aWTA's MTR_wo_anchor decoder loss (use_last, 6 layers) plus MTR's dense-future loss."""
    target, m = batch.target, batch.target_mask.float()
    gt = target[:, :, 0:2]
    last = pred.layer_trajs[-1].detach().clone()
    use_last = ((last[:, :, :, 0:2] - gt[:, None]).norm(dim=-1) * m[:, None]).sum(dim=-1)  # from the last layer
    total = 0
    B = gt.shape[0]
    for trajs, scores in zip(pred.layer_trajs, pred.layer_logits):
        gmm, vel = trajs[:, :, :, 0:5], trajs[:, :, :, 5:7]
        reg, winner, q = _nll_gmm_direct(scores, gmm, gt, m, temperature, awta, distance=use_last.clone())
        vel_l = (F.l1_loss(vel[torch.arange(B), winner], target[:, :, 2:4], reduction="none")
                 * m[:, :, None]).sum(dim=-1).sum(dim=-1)
        if awta:
            vel_l = 0.0
            for k in range(q.shape[1]):
                v = F.l1_loss(vel[:, k], target[:, :, 2:4], reduction="none")
                vel_l = vel_l + (v * m[:, :, None]).sum(dim=-1).sum(dim=-1) * q[:, k]
        cls = F.cross_entropy(scores, winner, reduction="none")
        total = total + (reg + vel_weight * vel_l + cls.sum(dim=-1)).mean()
    total = total / len(pred.layer_trajs)
    # dense future: one mode per agent, NLL through the same function (winner index 0) + velocity L1
    dense = pred.dense_future
    fut, fmask = batch.agent_future, batch.agent_future_mask.float()
    Bn, N, T, _ = dense.shape
    vel_d = (F.l1_loss(dense[..., 5:7], fut[..., 2:4], reduction="none") * fmask[..., None]).sum(-1).sum(-1)
    flat = dense[..., 0:5].contiguous().view(Bn * N, 1, T, 5)
    nll_d, _, _ = _nll_gmm_direct(None, flat, fut[..., 0:2].contiguous().view(Bn * N, T, 2),
                                  fmask.view(Bn * N, T), temperature, False,
                                  distance=torch.zeros(Bn * N, 1))
    per_agent = vel_d + nll_d.view(Bn, N)
    has = fmask.sum(dim=-1) > 0
    dense_l = ((per_agent * has.float()).sum(dim=-1) / has.sum(dim=-1).clamp_min(1.0)).mean()
    return total + dense_l


# ---------------------------------------------------------------- inputs, timing, bandwidth


def make_inputs(case: str, K: int, T: int = 60, seed: int = 0):
    B, C, layers, n_agents = CASES[case]
    batch = random_batch(batch_size=B, num_agents=max(n_agents, 2), num_polylines=2, num_points=2,
                         future_len=T, seed=seed)
    g = torch.Generator().manual_seed(seed + 1)

    def traj(*shape):
        t = torch.randn(*shape, generator=g)
        t[..., 0:2] = t[..., 0:2] * 5 + torch.cumsum(torch.randn(*shape[:-1], 2, generator=g), -2)
        return t.requires_grad_()

    tl = [traj(B, K, T, C) for _ in range(layers)]
    ll = [torch.randn(B, K, generator=g).requires_grad_() for _ in range(layers)]
    dense = traj(B, n_agents, T, 7) if n_agents else None
    pred = Prediction(trajs=tl[-1], logits=ll[-1], layer_trajs=tl if layers > 1 else None,
                      layer_logits=ll if layers > 1 else None, dense_future=dense)
    leaves = tl + ll + ([dense] if dense is not None else [])
    return pred, batch, leaves


def bytes_to_move(leaves: list[torch.Tensor], batch, dense: bool) -> int:
    """The least any version must move per call: read every prediction once and write its gradient once,
    and read the targets and masks once (float32)."""
    pred = sum(t.numel() * t.element_size() for t in leaves)
    tgt = batch.target.numel() * 4 + batch.target_mask.numel()
    if dense:
        tgt += batch.agent_future.numel() * 4 + batch.agent_future_mask.numel()
    return 2 * pred + tgt


def copy_bandwidth(nbytes: int = 256 << 20, repeats: int = 7) -> float:
    """GB/s of a large tensor copy (read + write counted), with the current intra-op threads: the
    machine's practical memory bandwidth for streaming elementwise work."""
    src = torch.ones(nbytes // 4)
    dst = torch.empty_like(src)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        dst.copy_(src)
        best = min(best, time.perf_counter() - t0)
    return 2 * nbytes / best / 1e9


def time_alternating(fns: dict, leaves: list[torch.Tensor], repeats: int) -> dict:
    """Run the candidates alternately, 2 warm-up rounds; per name the median wall ms, the median process
    CPU ms (all threads) and the loss and gradients of its last run."""
    out = {name: {"wall": [], "cpu": []} for name in fns}
    for i in range(repeats + 2):
        for name, fn in fns.items():
            for leaf in leaves:
                leaf.grad = None
            w0, c0 = time.perf_counter(), time.process_time()
            loss = fn()
            loss.backward()
            w1, c1 = time.perf_counter(), time.process_time()
            if i >= 2:
                out[name]["wall"].append(1e3 * (w1 - w0))
                out[name]["cpu"].append(1e3 * (c1 - c0))
            out[name]["loss"] = loss.detach()
            out[name]["grads"] = [leaf.grad.clone() for leaf in leaves]
    for r in out.values():
        r["wall_ms"], r["cpu_ms"] = statistics.median(r.pop("wall")), statistics.median(r.pop("cpu"))
    return out


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max().clamp(min=1e-30))


def run_case(case: str, K: int, threads: int, repeats: int, bandwidth: float) -> dict:
    pred, batch, leaves = make_inputs(case, K)
    mtr = case == "mtr"
    ours = MultiHypothesisLoss(AnnealedWTA(T0=10.0, rho=0.834), vel_weight=0.5,
                               cls_reduction="sum" if mtr else "mean", dense_weight=1.0 if mtr else 0.0)
    temperature = ours.weighting.schedule_values(PROGRESS, K)["temperature"]
    official = official_mtr if mtr else official_wayformer
    res = time_alternating({
        "ours": lambda: ours(**loss_inputs(pred, batch), progress=PROGRESS)[0],
        "official_awta": lambda: official(pred, batch, temperature, awta=True),
        "official_wta": lambda: official(pred, batch, temperature, awta=False),
    }, leaves, repeats)
    o, a, w = res["ours"], res["official_awta"], res["official_wta"]
    nbytes = bytes_to_move(leaves, batch, mtr)
    row = {"case": case, "B": batch.batch_size, "T": batch.target.shape[1], "K": K, "C": leaves[0].shape[-1],
           "layers": len(pred.layer_trajs or [pred.trajs]), "dense_agents": CASES[case][3], "threads": threads,
           "bytes": nbytes, "copy_GBps": bandwidth, "bandwidth_floor_ms": 1e3 * nbytes / (bandwidth * 1e9)}
    for name, r in res.items():
        row[f"{name}_wall_ms"], row[f"{name}_cpu_ms"] = r["wall_ms"], r["cpu_ms"]
    row["speedup_vs_official_awta"] = a["wall_ms"] / o["wall_ms"]
    row["ours_over_official_wta"] = o["wall_ms"] / w["wall_ms"]
    row["ours_GBps"] = nbytes / (o["wall_ms"] * 1e-3) / 1e9
    row["ours_fraction_of_bandwidth"] = row["ours_GBps"] / bandwidth
    row["rel_diff_loss"] = rel(o["loss"], a["loss"])
    row["rel_diff_grad"] = max(rel(x, y) for x, y in zip(o["grads"], a["grads"]))
    return row


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--modes", type=int, nargs="+", default=[6, 64])
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)
    torch.manual_seed(0)
    saved = torch.get_num_threads()
    rows, bandwidths = [], {}
    try:
        for threads in args.threads:
            torch.set_num_threads(threads)
            bandwidths[threads] = copy_bandwidth()
            for case in args.cases:
                for K in args.modes:
                    rows.append(run_case(case, K, threads, args.repeats, bandwidths[threads]))
            bandwidths[threads] = max(bandwidths[threads], copy_bandwidth())  # again after the cases
            for r in rows:
                if r["threads"] == threads:  # the best of the two measurements: the machine's capability
                    r["copy_GBps"] = bandwidths[threads]
                    r["bandwidth_floor_ms"] = 1e3 * r["bytes"] / (bandwidths[threads] * 1e9)
                    r["ours_fraction_of_bandwidth"] = r["ours_GBps"] / bandwidths[threads]
    finally:
        torch.set_num_threads(saved)
    with open("/proc/loadavg") as f:
        load = f.read().split()[:3]
    meta = {"command": "python -m benchmarks.bench_losses", "date": time.strftime("%Y-%m-%d"), "cpu": cpu_name(),
            "logical_cpus": os.cpu_count(), "torch": torch.__version__, "repeats": args.repeats,
            "native_kernel": native.library(torch.float32) is not None, "load_average_after": load,
            "copy_GBps": bandwidths,
            "statistic": "median over alternating runs of forward+backward; wall ms decides the ratios"}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out, {"meta": meta, "rows": rows})
    print(f"CPU: {meta['cpu']} ({meta['logical_cpus']} logical), torch {meta['torch']}, native kernel: "
          f"{meta['native_kernel']}, median of {args.repeats} alternating runs, load average after {load}\n")
    print("| case | K | threads | ours ms | official aWTA ms | official WTA path ms | vs official aWTA "
          "| ours / WTA path | bytes (MB) | floor ms (copy GB/s) | ours GB/s (% of copy) | rel. diff loss / grad |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['K']} | {r['threads']} | {r['ours_wall_ms']:.2f} | {r['official_awta_wall_ms']:.1f} "
              f"| {r['official_wta_wall_ms']:.2f} | {r['speedup_vs_official_awta']:.1f}x "
              f"| {r['ours_over_official_wta']:.2f} | {r['bytes'] / 1e6:.1f} "
              f"| {r['bandwidth_floor_ms']:.2f} ({r['copy_GBps']:.1f}) "
              f"| {r['ours_GBps']:.1f} ({100 * r['ours_fraction_of_bandwidth']:.0f} %) "
              f"| {r['rel_diff_loss']:.1e} / {r['rel_diff_grad']:.1e} |")
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
