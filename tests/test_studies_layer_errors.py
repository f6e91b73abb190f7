"""Per-layer endpoint errors of a multi-layer decoder (studies.layer_errors)."""

import math

import torch

from studies.layer_errors import endpoint_errors


def test_endpoint_errors_use_the_final_layers_winner_and_the_last_valid_step():
    B, K, T = 2, 3, 5
    target = torch.cumsum(torch.ones(B, T, 2), dim=1)  # (1, 1), (2, 2), ...
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[1, 3:] = False  # sample 1: last valid step 2
    final = target[:, None].repeat(1, K, 1, 1) + 50.0
    final[:, 2] = target  # hypothesis 2 wins in the final layer
    early = final.clone()
    early[:, 2, -1, 0] += 10.0  # layer 0: the winner's last step 10 m off, the step before exact
    early[:, 0] = target + 3.0  # another hypothesis is closer at the endpoint of layer 0
    early[1, 0, 2] = target[1, 2] + 1.0
    out = endpoint_errors([early, final], target, mask, torch.tensor([4, 2]))  # the last valid steps
    assert len(out) == 2
    assert out[0]["last"][0] == 10.0 and out[0]["prev"][0] == 0.0  # the winner of the final layer
    assert out[1]["last"][0] == 0.0
    assert math.isnan(out[0]["last"][1]) and math.isnan(out[0]["prev"][1])  # future not valid at every step
    # minFDE at the last valid step over all hypotheses: sample 0 -> hypothesis 0, 3 * sqrt(2) m
    assert torch.isclose(out[0]["minFDE"][0], torch.tensor(3 * math.sqrt(2)))
    # sample 1: step 2 is its last valid one, where hypothesis 2 is exact (its +10 m is at step 4)
    assert out[0]["minFDE"][1] == 0.0
    # a layer whose own best hypothesis is another one is still scored on the final layer's winner
    early[:, 1] = target + 0.1
    assert endpoint_errors([early, final], target, mask, torch.tensor([4, 2]))[0]["last"][0] == 10.0


def test_probe_names_the_run_without_a_local_checkpoint(tmp_path, monkeypatch, capsys):
    from studies import wta

    monkeypatch.setattr(wta, "RESULTS", tmp_path)
    (tmp_path / "mtr_tiny__wta__s0").mkdir()
    called = []
    rc = wta.probe_runs("doc", "samples", "| header |", lambda *a: called.append(a) or [], ["mtr_tiny__wta__s0"])
    out = capsys.readouterr()
    assert rc == 1 and not called
    assert "mtr_tiny__wta__s0: no checkpoints/last.ckpt" in out.err and out.out.startswith("| header |")
