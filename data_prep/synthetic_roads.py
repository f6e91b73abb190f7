"""The roads of a synthetic scene (`data_prep.synthetic`): one junction in its own frame, its lanes and
branches, and its map; the agents and their motion are in `synthetic`."""

from __future__ import annotations

import numpy as np

from unitraj_awta.geometry import wrap_angle
from unitraj_awta.scene import PolylineType

LANE_WIDTH = 3.5
INNER_RADIUS = 12.0  # where arms meet the junction
ARM_LENGTH = 90.0


def left_normal(d: np.ndarray) -> np.ndarray:
    """[..., 2] directions -> [..., 2] the same turned 90 degrees to the left."""
    return np.stack([-d[..., 1], d[..., 0]], axis=-1)


def _arc(start: np.ndarray, heading: float, curvature: float, length: float, step: float = 1.0) -> np.ndarray:
    """[n, 2] points of a constant-curvature curve."""
    s = np.arange(0.0, length + 1e-9, step)
    th = heading + curvature * s
    if abs(curvature) < 1e-9:
        xy = start + np.stack([np.cos(heading) * s, np.sin(heading) * s], -1)
    else:
        xy = start + np.stack([(np.sin(th) - np.sin(heading)) / curvature,
                               -(np.cos(th) - np.cos(heading)) / curvature], -1)
    return xy


def tangents(xy: np.ndarray) -> np.ndarray:
    """[n, 2] polyline -> [n, 2] unit tangents."""
    d = np.gradient(xy, axis=0)
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)


def _bezier(p0, d0, p3, d3, n: int = 40, h: float | None = None) -> np.ndarray:
    if h is None:
        h = 0.45 * float(np.linalg.norm(p3 - p0)) + 1.0
    p1, p2 = p0 + h * d0, p3 - h * d3
    t = np.linspace(0.0, 1.0, n)[:, None]
    return ((1 - t) ** 3) * p0 + 3 * ((1 - t) ** 2) * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3


class Junction:
    """Lanes of one junction in its local frame: per arm an incoming and an outgoing lane."""

    def __init__(self, rng: np.random.Generator, kind: str):
        if kind == "cross":
            angles = np.array([0.0, 0.5, 1.0, 1.5]) * np.pi + rng.uniform(-0.15, 0.15, 4)
        elif kind == "tee":
            angles = np.array([0.0, 0.5, 1.0]) * np.pi + rng.uniform(-0.15, 0.15, 3)
        else:  # fork: one road splitting into two curved roads
            angles = np.array([np.pi, rng.uniform(0.25, 0.45), -rng.uniform(0.25, 0.45)])
        curv = rng.uniform(-1 / 120, 1 / 120, len(angles)) if kind != "cross" else np.zeros(len(angles))
        self.kind = kind
        self.angles = angles
        self.centerlines, self.incoming, self.outgoing = [], [], []
        for th, k in zip(angles, curv):
            u = np.array([np.cos(th), np.sin(th)])
            c = _arc(INNER_RADIUS * u, th, k, ARM_LENGTH)
            n = left_normal(tangents(c))
            self.centerlines.append(c)
            self.incoming.append((c + n * LANE_WIDTH / 2)[::-1])  # drives towards the centre
            self.outgoing.append(c - n * LANE_WIDTH / 2)

    def branches(self, arm: int) -> list[tuple[int, np.ndarray]]:
        """(rank, connector polyline) of each branch from `arm`'s incoming lane, ranked
        straight, right, left, U-turn (only those the junction has)."""
        inc = self.incoming[arm]
        p0, d0 = inc[-1], tangents(inc)[-1]
        heading_in = np.arctan2(d0[1], d0[0])
        options = []
        for j, out in enumerate(self.outgoing):
            d3 = tangents(out)[0]
            turn = wrap_angle(np.arctan2(d3[1], d3[0]) - heading_in)
            if j == arm:
                kind = 3
            elif abs(turn) < np.pi / 4:
                kind = 0
            elif turn < 0:
                kind = 1
            else:
                kind = 2
            if kind == 3 and self.kind != "cross":
                continue
            h = 9.0 if kind == 3 else None
            options.append((kind, j, _bezier(p0, d0, out[0], d3, h=h)))
        options.sort(key=lambda o: o[0])
        return [(rank, np.concatenate([inc, conn[1:-1], self.outgoing[j]]))
                for rank, (_, j, conn) in enumerate(options)]


def densify(path: np.ndarray, step: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """[n, 2] path -> (points [m, 2] every `step` metres of arc length, their arc lengths [m])."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-6])
    s, path = s[keep], path[keep]
    grid = np.arange(0.0, s[-1], step)
    return np.stack([np.interp(grid, s, path[:, 0]), np.interp(grid, s, path[:, 1])], -1), grid


def junction_map(junction: Junction) -> tuple[list[np.ndarray], list[PolylineType]]:
    """Polylines [n, 2] and types of the junction: per arm its lanes, centre line, road edges, the
    connectors of its branches, a crosswalk, and a stop sign on the second arm of a T-junction."""
    polylines, types = [], []
    for arm, c in enumerate(junction.centerlines):
        n = left_normal(tangents(c))
        polylines += [junction.incoming[arm], junction.outgoing[arm], c,
                      c + n * LANE_WIDTH, c - n * LANE_WIDTH]
        types += [PolylineType.LANE_SURFACE_STREET, PolylineType.LANE_SURFACE_STREET,
                  PolylineType.ROAD_LINE_SOLID_DOUBLE_YELLOW, PolylineType.ROAD_EDGE_BOUNDARY,
                  PolylineType.ROAD_EDGE_BOUNDARY]
        for _, path in junction.branches(arm):  # connectors only (the arms are already there)
            k0, k1 = len(junction.incoming[arm]) - 1, len(path) - len(junction.outgoing[0]) + 1
            polylines.append(path[k0:k1])
            types.append(PolylineType.LANE_SURFACE_STREET)
        # crosswalk across the arm just outside the junction
        p, q = c[1], c[4]
        nn = n[1] * (LANE_WIDTH + 0.5)
        polylines.append(np.stack([p + nn, q + nn, q - nn, p - nn, p + nn]))
        types.append(PolylineType.CROSSWALK)
        if junction.kind == "tee" and arm == 1:
            polylines.append(junction.incoming[arm][-1:] + n[0] * LANE_WIDTH)
            types.append(PolylineType.STOP_SIGN)
    return polylines, types


def clutter_feature(rng: np.random.Generator, junction: Junction) -> tuple[np.ndarray, PolylineType]:
    """A driveway, short road line or speed bump beside an arm (dense scenes): polyline [3, 2], type."""
    arm = int(rng.integers(len(junction.angles)))
    c = junction.centerlines[arm]
    i = int(rng.integers(5, len(c) - 6))
    n = left_normal(tangents(c))[i]
    side = 1 if rng.random() < 0.5 else -1
    a = c[i] + side * n * LANE_WIDTH
    polyline = np.stack([a, a + side * n * 6.0, c[i + 4] + side * n * (LANE_WIDTH + 6.0)])
    return polyline, [PolylineType.DRIVEWAY, PolylineType.ROAD_LINE_BROKEN_SINGLE_WHITE,
                      PolylineType.SPEED_BUMP][int(rng.integers(3))]
