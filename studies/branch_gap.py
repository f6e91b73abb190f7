"""Where a run's minFDE6 differs from its WTA partner's: the paired gap split by the generator's branch.

Two runs evaluated on the same validation samples (the study's runs share one split) differ in mean minFDE6
by

    mean_i(a_i) - mean_i(w_i) = sum_b (1 / N) * sum_{i in branch b} (a_i - w_i),

so each branch's term is its share of the gap, in metres of the overall mean, and the terms add up to the
gap. A branch can lose ground on few samples by a lot (U-turns: 48 of 2,030) or on many by a little
(straight: 1,329); this splits the two, which per-branch miss rates do not (they weigh each branch alike).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

#: the generator's branch ranks (`data_prep.synthetic`: 0 = straight, the likeliest, ... 3 = U-turn)
BRANCHES = ("straight", "right", "left", "U-turn")


def gap_by_branch(run: Mapping[str, np.ndarray], partner: Mapping[str, np.ndarray],
                  n_branches: int = len(BRANCHES)) -> np.ndarray:
    """Each branch's share of ``mean(run minFDE) - mean(partner minFDE)``, in metres.

    Args:
        run, partner: per-sample results of two runs (`studies.wta.evaluate_run`: ``minFDE`` [N],
            ``label`` [N] branch rank, ``index`` [N] sample index in the validation split).
        n_branches: length of the result; a label outside [0, n_branches) is an error.

    Returns:
        [n_branches] float64; sums to the gap of the means (up to rounding).

    Raises:
        ValueError: the two were not evaluated on the same samples in the same order, or a label is
            out of range.
    """
    for key in ("minFDE", "label", "index"):
        if key not in run or key not in partner:
            raise ValueError(f"per-sample results need {key!r} (eval.npz of `python -m studies.wta evaluate`)")
    if run["index"].shape != partner["index"].shape or not np.array_equal(run["index"], partner["index"]):
        raise ValueError(f"the two runs were evaluated on different samples ({len(run['index'])} and "
                         f"{len(partner['index'])}, or another order): a paired gap needs the same ones")
    label = np.asarray(run["label"], np.int64)
    if not np.array_equal(label, np.asarray(partner["label"], np.int64)):
        raise ValueError("the two runs' branch labels differ on the same samples")
    if label.size and (label.min() < 0 or label.max() >= n_branches):
        raise ValueError(f"branch labels span {label.min()}..{label.max()}, outside 0..{n_branches - 1}")
    diff = np.asarray(run["minFDE"], np.float64) - np.asarray(partner["minFDE"], np.float64)
    return np.bincount(label, weights=diff, minlength=n_branches) / max(len(diff), 1)


def gap_table(evals: Mapping[tuple[str, str, str], Mapping[str, np.ndarray]], keys: list[tuple[str, str]],
              partner_of: Callable[[str, str], str | None]) -> str:
    """Markdown table: per (model, loss) in `keys` with a partner, the mean over the seeds both have of the
    minFDE6 gap and of each branch's share of it (± std over seeds when there are several).

    Args:
        evals: per-sample results by (model, loss, "s<seed>").
        keys: the (model, loss) rows to list, in order.
        partner_of: (model, loss) -> the loss of the run it is compared with, or None for no row.
    """
    head = "| model | run | against | seeds paired | minFDE6 gap (m) | " + " | ".join(BRANCHES) + " |"
    lines = [head, "|---|---|---|---|---|" + "---|" * len(BRANCHES)]
    for model, loss in keys:
        partner = partner_of(model, loss)
        if partner is None:
            continue
        seeds = sorted(s for (m, lo, s) in evals if m == model and lo == loss and (model, partner, s) in evals)
        if not seeds:
            continue
        parts = np.stack([gap_by_branch(evals[(model, loss, s)], evals[(model, partner, s)]) for s in seeds])
        cells = [_mean_std(parts.sum(axis=1))] + [_mean_std(parts[:, b]) for b in range(len(BRANCHES))]
        lines.append(f"| {model} | {loss} | {partner} | {len(seeds)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _mean_std(values: np.ndarray) -> str:
    if len(values) == 1:
        return f"{values[0]:+.2f}"
    return f"{values.mean():+.2f} ± {values.std(ddof=1):.2f}"
