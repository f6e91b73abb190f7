"""Challenge submissions: AV2 parquet read back by av2's own reader; WOMD proto round trip; world frame."""

import numpy as np
import pytest
from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

from unitraj_awta.submission.av2 import build_av2_submission, write_av2_submission
from unitraj_awta.submission.common import agent_to_world, load_predictions
from unitraj_awta.submission.womd import read_womd_submission, write_womd_submission


def fake_predictions(T, tracks=(("s1", "11"), ("s2", "21"), ("s2", "22"), ("s3", "31")), K=6, seed=0):
    g = np.random.default_rng(seed)
    N = len(tracks)
    logits = g.normal(size=(N, K))
    return {"scenario_id": np.array([s for s, _ in tracks]), "track_id": np.array([t for _, t in tracks]),
            "trajs_world": np.cumsum(g.normal(size=(N, K, T, 2)), axis=2) + 1000.0,
            "probs": np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)}


def test_agent_frame_to_world_frame():
    trajs = np.array([[[[1.0, 0.0], [0.0, 2.0]]]])  # [1, 1, 2, 2]: 1 m ahead, then 2 m to the left
    origin = np.array([[10.0, 20.0, np.pi / 2]])  # agent at (10, 20) heading north
    np.testing.assert_allclose(agent_to_world(trajs, origin)[0, 0], [[10.0, 21.0], [8.0, 20.0]], atol=1e-12)


def test_av2_parquet_is_read_back_by_av2(tmp_path):
    preds = fake_predictions(T=60)
    out = write_av2_submission(preds, tmp_path / "sub.parquet")
    sub = ChallengeSubmission.from_parquet(out)
    assert set(sub.predictions) == {"s1", "s2", "s3"}
    for sid, (probs, tracks) in sub.predictions.items():
        assert probs.shape == (6,) and np.isclose(probs.sum(), 1.0) and (np.diff(probs) <= 1e-12).all()
        for tid, trajs in tracks.items():
            i = int(np.flatnonzero((preds["scenario_id"] == sid) & (preds["track_id"] == tid))[0])
            order = np.argsort(-preds["probs"][i], kind="stable")  # each track's modes, most likely first
            np.testing.assert_allclose(trajs, preds["trajs_world"][i][order])
    # one track: its own probabilities; two tracks: the mean of their sorted probabilities
    np.testing.assert_allclose(sub.predictions["s1"][0], np.sort(preds["probs"][0])[::-1])
    np.testing.assert_allclose(sub.predictions["s2"][0], np.sort(preds["probs"][1:3], axis=1)[:, ::-1].mean(0))
    assert set(sub.predictions["s2"][1]) == {"21", "22"}


def test_av2_focal_only_and_shape_errors():
    preds = fake_predictions(T=60)
    sub = build_av2_submission(preds["scenario_id"], preds["track_id"], preds["trajs_world"], preds["probs"],
                               focal_track_ids={"s1": "11", "s2": "22", "s3": "31"})
    assert set(sub.predictions["s2"][1]) == {"22"}
    with pytest.raises(ValueError, match="focal"):
        build_av2_submission(preds["scenario_id"], preds["track_id"], preds["trajs_world"], preds["probs"],
                             focal_track_ids={"s1": "11", "s2": "99", "s3": "31"})
    with pytest.raises(ValueError, match="60 future steps"):
        build_av2_submission(preds["scenario_id"], preds["track_id"], preds["trajs_world"][:, :, :50], preds["probs"])
    with pytest.raises(ValueError, match="6 modes"):
        build_av2_submission(preds["scenario_id"], preds["track_id"], preds["trajs_world"][:, :4], preds["probs"][:, :4])


def test_womd_proto_round_trip(tmp_path):
    preds = fake_predictions(T=80)
    out = write_womd_submission(preds, tmp_path / "sub.binproto", account_name="me@example.com",
                                method_name="awta-mtr", authors=["A", "B"], affiliation="Lab")
    sub = read_womd_submission(out)
    assert sub.account_name == "me@example.com" and list(sub.authors) == ["A", "B"]
    assert sub.submission_type == sub.SubmissionType.MOTION_PREDICTION
    assert [s.scenario_id for s in sub.scenario_predictions] == ["s1", "s2", "s3"]
    s2 = sub.scenario_predictions[1].single_predictions.predictions
    assert [p.object_id for p in s2] == [21, 22]
    i = 2  # track 22
    order = np.argsort(-preds["probs"][i], kind="stable")
    got = s2[1].trajectories
    assert len(got) == 6
    np.testing.assert_allclose([t.confidence for t in got], preds["probs"][i][order], rtol=1e-6)
    for t, k in zip(got, order):
        assert len(t.trajectory.center_x) == 16  # 2 Hz over 8 s: steps 4, 9, ..., 79
        np.testing.assert_allclose(t.trajectory.center_x, preds["trajs_world"][i, k, 4::5, 0], rtol=1e-6)
        np.testing.assert_allclose(t.trajectory.center_y, preds["trajs_world"][i, k, 4::5, 1], rtol=1e-6)


def test_womd_refuses_other_horizons(tmp_path):
    with pytest.raises(ValueError, match="8 s horizon"):
        write_womd_submission(fake_predictions(T=60), tmp_path / "x.binproto", account_name="a", method_name="m")


def test_cli_from_saved_predictions(tmp_path):
    from unitraj_awta.submission.__main__ import main

    preds = fake_predictions(T=60)
    np.savez(tmp_path / "p.npz", **preds)
    assert set(load_predictions(tmp_path / "p.npz")) == set(preds)
    main(["av2", "--predictions", str(tmp_path / "p.npz"), "--output", str(tmp_path / "s.parquet")])
    assert len(ChallengeSubmission.from_parquet(tmp_path / "s.parquet").predictions) == 3
    np.savez(tmp_path / "bad.npz", probs=preds["probs"])
    with pytest.raises(ValueError, match="save_predictions"):
        load_predictions(tmp_path / "bad.npz")
