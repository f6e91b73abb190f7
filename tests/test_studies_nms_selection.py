"""The NMS-selection probe of the 64-query baseline: which of its hypotheses each selection keeps."""

from types import SimpleNamespace

import pytest
import torch

from studies.nms_selection import anchor_spacing, selection_errors
from unitraj_awta.models.prediction import Prediction


def _straight(end_x: float, end_y: float, T: int = 4) -> torch.Tensor:
    """[T, 5] a trajectory from the origin to (end_x, end_y), unit sigmas."""
    s = torch.linspace(0.25, 1.0, T)[:, None]
    return torch.cat([s * torch.tensor([end_x, end_y]), torch.zeros(T, 3)], dim=-1)


def test_selections_keep_what_the_scores_and_the_threshold_allow():
    # 8 queries on a line along y = 0, 10 m apart; the truth ends at x = 70 (the last query's anchor);
    # the six best scores sit on the queries that end at 0-7.5 m (1.5 m apart), the one at 70 m scores low
    ends = [0.0, 1.5, 3.0, 4.5, 6.0, 7.5, 40.0, 70.0]
    trajs = torch.stack([_straight(x, 0.0) for x in ends])[None]  # [1, 8, 4, 5]
    logits = torch.tensor([[8.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0]])
    anchors = torch.tensor([[x, 0.0] for x in (0.0, 10, 20, 30, 40, 50, 60, 70)])
    pred = Prediction(trajs=trajs, logits=logits, anchors=anchors)
    target = _straight(70.0, 1.0)[None, :, 0:2]
    mask = torch.ones(1, 4, dtype=torch.bool)
    out = selection_errors(pred, target, mask, torch.tensor([3]), thresholds=(1.0, 2.0, 50.0))
    fde = {k: float(v["minFDE"][0]) for k, v in out.items() if not k.startswith("_")}
    assert fde["all"] == pytest.approx(1.0)  # the query at 70 m, 1 m off
    assert fde["nearest anchor"] == pytest.approx(1.0)  # anchor 70 is nearest, and that query is at 70 m
    # the six best scores end at 0-7.5 m: 62.5 m from the truth
    assert fde["top 6"] == pytest.approx((62.5 ** 2 + 1) ** 0.5)
    # 1 m suppresses nothing (top 6); 2 m suppresses every other one of the 1.5 m-spaced ends, keeping
    # 0, 3, 6, 40, 70 (and one more), so the 70 m query is kept; 50 m keeps 0, then 70 m
    assert fde["nms 1 m"] == pytest.approx(fde["top 6"])
    assert fde["nms 2 m"] == pytest.approx(1.0) and fde["nms 50 m"] == pytest.approx(1.0)
    assert out["top 6"]["miss"][0] == 1.0 and out["nms 2 m"]["miss"][0] == 0.0
    assert not out["_rank"]["nearest_in_top6"][0]
    pred_first = Prediction(trajs=trajs, logits=logits.flip(-1), anchors=anchors)  # the 70 m query scores best
    assert selection_errors(pred_first, target, mask, torch.tensor([3]), ())["_rank"]["nearest_in_top6"][0]


def test_selection_needs_many_queries_with_anchors():
    trajs = torch.zeros(2, 6, 4, 5)
    with pytest.raises(ValueError, match="more than 6 modes"):
        selection_errors(Prediction(trajs=trajs, logits=torch.zeros(2, 6), anchors=torch.zeros(6, 2)),
                         torch.zeros(2, 4, 2), torch.ones(2, 4), torch.tensor([3, 3]))
    with pytest.raises(ValueError, match="intention points"):
        selection_errors(Prediction(trajs=torch.zeros(2, 8, 4, 5), logits=torch.zeros(2, 8)),
                         torch.zeros(2, 4, 2), torch.ones(2, 4), torch.tensor([3, 3]))


def test_anchor_spacing_is_the_median_nearest_neighbour_distance():
    grid = torch.tensor([[0.0, 0.0], [3.0, 0.0], [13.0, 0.0], [13.0, 5.0]])  # nearest: 3, 3, 5, 5
    assert anchor_spacing(grid) == pytest.approx(3.0)  # torch's median of an even count is the lower one
    assert anchor_spacing(grid[None].expand(2, -1, -1)) == pytest.approx(3.0)


def test_command_line_passes_thresholds_and_lists_them_in_help(tmp_path, monkeypatch, capsys):
    import unitraj_awta.module as module_mod
    from studies import nms_selection, wta

    monkeypatch.setattr(wta, "RESULTS", tmp_path)
    (tmp_path / "mtr_tiny_nms__wta_anchor__s0" / "checkpoints").mkdir(parents=True)
    (tmp_path / "mtr_tiny_nms__wta_anchor__s0" / "checkpoints" / "last.ckpt").write_bytes(b"")
    monkeypatch.setattr(module_mod, "load_module", lambda ckpt: SimpleNamespace(eval=lambda: "module"))
    seen = []
    monkeypatch.setattr(nms_selection, "selection_rows",
                        lambda *a: seen.append(a) or [f"| {a[0]} | nms 3 m | 1.00 | 0.100 |"])
    assert nms_selection.main(["mtr_tiny_nms__wta_anchor__s0", "--thresholds", "3", "7", "--samples", "5"]) == 0
    (name, _path, module, samples, thresholds), = seen
    assert (name, module, samples, thresholds) == ("mtr_tiny_nms__wta_anchor__s0", "module", 5, (3.0, 7.0))
    assert capsys.readouterr().out.endswith("| mtr_tiny_nms__wta_anchor__s0 | nms 3 m | 1.00 | 0.100 |\n")
    with pytest.raises(SystemExit):
        nms_selection.main(["--help"])
    assert "--thresholds" in capsys.readouterr().out
