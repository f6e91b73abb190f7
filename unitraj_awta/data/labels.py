"""Per-sample labels for metric breakdowns: WOMD trajectory type and Kalman difficulty."""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from unitraj_awta.geometry import last_valid_index, rotate_into_frame, wrap_angle


class TrajectoryType(IntEnum):
    STATIONARY = 0
    STRAIGHT = 1
    STRAIGHT_LEFT = 2
    STRAIGHT_RIGHT = 3
    LEFT_TURN = 4
    RIGHT_TURN = 5
    LEFT_U_TURN = 6
    RIGHT_U_TURN = 7


# Thresholds of WOMD's track classifier (motion metrics utilities).
_MAX_SPEED_STATIONARY = 2.0
_MAX_DISPLACEMENT_STATIONARY = 5.0
_MAX_LATERAL_STRAIGHT = 5.0
_MIN_LONGITUDINAL_U_TURN = -5.0
_MAX_HEADING_DIFF_STRAIGHT = np.pi / 6.0

KALMAN_BUCKETS = (("easy", 0.0, 30.0), ("medium", 30.0, 60.0), ("hard", 60.0, np.inf))




def classify_trajectory(start_xy: np.ndarray, start_heading: float, start_v: np.ndarray,
                        end_xy: np.ndarray, end_heading: float, end_v: np.ndarray) -> TrajectoryType:
    """WOMD's rule-based class of a track from its first and last state (any common frame)."""
    delta = np.asarray(end_xy, np.float64) - np.asarray(start_xy, np.float64)
    dx, dy = rotate_into_frame(delta, np.cos(start_heading), np.sin(start_heading))
    max_speed = max(float(np.hypot(*start_v)), float(np.hypot(*end_v)))
    heading_diff = float(wrap_angle(end_heading - start_heading))
    if max_speed < _MAX_SPEED_STATIONARY and float(np.hypot(*delta)) < _MAX_DISPLACEMENT_STATIONARY:
        return TrajectoryType.STATIONARY
    if abs(heading_diff) < _MAX_HEADING_DIFF_STRAIGHT:
        if abs(dy) < _MAX_LATERAL_STRAIGHT:
            return TrajectoryType.STRAIGHT
        return TrajectoryType.STRAIGHT_RIGHT if dy < 0 else TrajectoryType.STRAIGHT_LEFT
    if heading_diff < -_MAX_HEADING_DIFF_STRAIGHT and dy < 0:
        return TrajectoryType.RIGHT_U_TURN if dx < _MIN_LONGITUDINAL_U_TURN else TrajectoryType.RIGHT_TURN
    if dx < _MIN_LONGITUDINAL_U_TURN:
        return TrajectoryType.LEFT_U_TURN
    return TrajectoryType.LEFT_TURN


def kalman_difficulty(past_xy: np.ndarray, past_valid: np.ndarray, future_xy: np.ndarray,
                      future_valid: np.ndarray, dt: float = 0.1, process_noise: float = 1.0,
                      measurement_noise: float = 0.1) -> float:
    """Error (m) of a constant-velocity Kalman filter's forecast at the last valid future step.

    past_xy: [Tp, 2], past_valid: [Tp], future_xy: [T, 2], future_valid: [T]. Returns 0 when there is no
    valid future step or no valid past.
    """
    if not future_valid.any() or not past_valid.any():
        return 0.0
    # x and y are two independent [position, velocity] filters with the same noise and the same
    # measurements' timing, so they share one covariance: run it on scalars (no 4x4 matrices).
    q = process_noise * dt
    r = measurement_noise
    first = int(np.argmax(past_valid))
    pos = past_xy[first].astype(np.float64).copy()
    vel = np.zeros(2)
    p00, p01, p11 = 1.0, 0.0, 100.0
    for t in range(first + 1, past_xy.shape[0]):
        pos = pos + vel * dt
        p00, p01, p11 = p00 + 2 * dt * p01 + dt * dt * p11 + q, p01 + dt * p11, p11 + q
        if past_valid[t]:
            s = p00 + r
            k0, k1 = p00 / s, p01 / s
            innov = past_xy[t] - pos
            pos = pos + k0 * innov
            vel = vel + k1 * innov
            p00, p01, p11 = (1 - k0) * p00, (1 - k0) * p01, p11 - k1 * p01
    last = int(last_valid_index(future_valid))
    horizon = (last + 1) * dt
    pred = pos + vel * horizon
    return float(np.linalg.norm(pred - future_xy[last]))


def kalman_bucket(error: float) -> str:
    for name, lo, hi in KALMAN_BUCKETS:
        if lo <= error < hi:
            return name
    return "hard"
