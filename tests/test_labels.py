"""Breakdown labels: the scalar Kalman filter equals the textbook matrix form; WOMD trajectory classes."""

import numpy as np

from unitraj_awta.data.labels import TrajectoryType, classify_trajectory, kalman_bucket, kalman_difficulty


def _matrix_kalman(past, pv, fut, fv, dt=0.1, q=1.0, r=0.1):
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    H = np.eye(2, 4)
    first = int(np.argmax(pv))
    x = np.array([*past[first], 0.0, 0.0])
    P = np.diag([1.0, 1.0, 100.0, 100.0])
    for t in range(first + 1, len(past)):
        x, P = F @ x, F @ P @ F.T + np.eye(4) * q * dt
        if pv[t]:
            K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.eye(2) * r)
            x, P = x + K @ (past[t] - H @ x), (np.eye(4) - K @ H) @ P
    last = int(np.flatnonzero(fv)[-1])
    return float(np.linalg.norm(x[:2] + x[2:] * (last + 1) * dt - fut[last]))


def test_kalman_equals_matrix_form():
    rng = np.random.default_rng(0)
    for _ in range(20):
        past = np.cumsum(rng.normal(1, 0.3, (21, 2)), 0)
        pv = rng.random(21) > 0.3
        fut = np.cumsum(rng.normal(1, 0.5, (60, 2)), 0) + past[-1]
        fv = rng.random(60) > 0.2
        if not pv.any() or not fv.any():
            continue
        assert abs(kalman_difficulty(past, pv, fut, fv) - _matrix_kalman(past, pv, fut, fv)) < 1e-9
    assert kalman_difficulty(past, np.zeros(21, bool), fut, fv) == 0.0
    assert [kalman_bucket(e) for e in (0.0, 29.9, 30.0, 59.9, 61.0)] == ["easy", "easy", "medium", "medium", "hard"]


def test_trajectory_classes():
    z, v = np.zeros(2), np.array([10.0, 0.0])
    assert classify_trajectory(z, 0, np.zeros(2), [1.0, 0.0], 0, np.zeros(2)) == TrajectoryType.STATIONARY
    assert classify_trajectory(z, 0, v, [60.0, 1.0], 0.0, v) == TrajectoryType.STRAIGHT
    assert classify_trajectory(z, 0, v, [60.0, 8.0], 0.1, v) == TrajectoryType.STRAIGHT_LEFT
    assert classify_trajectory(z, 0, v, [60.0, -8.0], -0.1, v) == TrajectoryType.STRAIGHT_RIGHT
    assert classify_trajectory(z, 0, v, [20.0, 20.0], np.pi / 2, v) == TrajectoryType.LEFT_TURN
    assert classify_trajectory(z, 0, v, [20.0, -20.0], -np.pi / 2, v) == TrajectoryType.RIGHT_TURN
    assert classify_trajectory(z, 0, v, [-10.0, 6.0], np.pi, v) == TrajectoryType.LEFT_U_TURN
    # the same displacement, rotated with the start heading, gives the same class
    c, s = np.cos(1.0), np.sin(1.0)
    assert classify_trajectory(z, 1.0, v, [20 * c - 20 * s, 20 * s + 20 * c], 1.0 + np.pi / 2, v) == \
        TrajectoryType.LEFT_TURN
