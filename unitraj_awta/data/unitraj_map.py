"""UniTraj's map rules: "box" (its Wayformer's `get_map_data`) and "split" (its MTR's
`get_manually_split_map_data`), see `map_selection` for what each keeps.

UniTraj's map points (both rules): the polyline types it knows (`UNITRAJ_MAP_TYPES`); road lines
and edges, and lanes of fewer than `max_points` points, interpolated every `point_spacing` metres from
the start (the end point dropped, as UniTraj's `interpolate_polyline`); other points as they are.
They are computed only near the agents (`unitraj_points`). Differences from UniTraj's code are listed
in docs/samples.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from unitraj_awta.data.map_segments import MapSegments, gather_segments, scene_center
from unitraj_awta.geometry import to_agent_frame
from unitraj_awta.scene import PolylineType, Scene

_P = PolylineType
_UNITRAJ_LANES = frozenset(int(t) for t in (_P.LANE_FREEWAY, _P.LANE_SURFACE_STREET, _P.LANE_BIKE))
#: interpolated whatever their length (UniTraj's road lines and road edges)
_UNITRAJ_ALWAYS_INTERPOLATED = frozenset(int(t) for t in (
    _P.ROAD_LINE_BROKEN_SINGLE_WHITE, _P.ROAD_LINE_SOLID_SINGLE_WHITE, _P.ROAD_LINE_SOLID_DOUBLE_WHITE,
    _P.ROAD_LINE_BROKEN_SINGLE_YELLOW, _P.ROAD_LINE_BROKEN_DOUBLE_YELLOW, _P.ROAD_LINE_SOLID_SINGLE_YELLOW,
    _P.ROAD_LINE_SOLID_DOUBLE_YELLOW, _P.ROAD_LINE_PASSING_DOUBLE_YELLOW, _P.ROAD_EDGE_BOUNDARY,
    _P.ROAD_EDGE_MEDIAN))
#: the polyline types UniTraj's table knows; it maps the others (undefined lanes, unknown road lines,
#: driveways, drivable areas) to 0 and skips them
UNITRAJ_MAP_TYPES = _UNITRAJ_LANES | _UNITRAJ_ALWAYS_INTERPOLATED | frozenset(
    int(t) for t in (_P.STOP_SIGN, _P.CROSSWALK, _P.SPEED_BUMP))


def interpolate_from_start(points: np.ndarray, offsets: np.ndarray, spacing: float
                           ) -> tuple[np.ndarray, np.ndarray]:
    """UniTraj's `interpolate_polyline`, vectorised: points every `spacing` metres of planar arc
    length from the start, strictly before the end (the end point is dropped); a one-point
    polyline stays as it is, a zero-length one becomes empty. z is interpolated (UniTraj zeroes it).

    points: [P, 3] float64, offsets: [L + 1] -> (new points [Q, 3] float64, new offsets [L + 1]).
    """
    L = offsets.shape[0] - 1
    counts = np.diff(offsets)
    if L == 0 or points.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros(L + 1, np.int64)
    poly_of_point = np.repeat(np.arange(L), counts)
    step = np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1)
    step[poly_of_point[1:] != poly_of_point[:-1]] = 0.0  # no arc across polylines
    gs = np.concatenate([[0.0], np.cumsum(step)])
    first = offsets[:-1]
    last = np.maximum(offsets[1:] - 1, first)
    length = np.where(counts > 0, gs[last] - gs[first], 0.0)
    # np.arange(0, length, spacing) has ceil(length / spacing) values
    n_out = np.where(counts == 1, 1, np.ceil(length / spacing).astype(np.int64))
    n_out = np.where(counts == 0, 0, n_out)
    new_offsets = np.concatenate([[0], np.cumsum(n_out)]).astype(np.int64)
    poly_of_q = np.repeat(np.arange(L), n_out)
    k = np.arange(new_offsets[-1]) - new_offsets[poly_of_q]
    q = gs[first[poly_of_q]] + k * spacing
    # the link j -> j + 1 holding q, kept inside its own polyline
    j = np.searchsorted(gs, q, side="right") - 1
    j = np.clip(j, first[poly_of_q], np.maximum(last[poly_of_q] - 1, first[poly_of_q]))
    nxt = np.minimum(j + 1, last[poly_of_q])
    denom = gs[nxt] - gs[j]
    t = np.divide(q - gs[j], denom, out=np.zeros_like(q), where=denom > 0)[:, None]
    out = points[j] * (1 - t) + points[nxt] * t
    return out, new_offsets


@dataclass
class UnitrajPoints:
    """UniTraj's map points near some agents: for each kept point its polyline and its index `k` in
    that polyline as UniTraj's full preprocessing would number it, sorted by (polyline, k).

    x, y: [Q] float64 world coordinates (z on demand: `z_at`, most points are not kept);
    poly: [Q] scene polyline index; k: [Q];
    n_full: [L] points each scene polyline has in UniTraj's full map (0 for the types it drops);
    interpolated: [L] bool.
    """

    x: np.ndarray
    y: np.ndarray
    poly: np.ndarray
    k: np.ndarray
    n_full: np.ndarray
    interpolated: np.ndarray
    heights: _Heights

    def z_at(self, idx: np.ndarray) -> np.ndarray:
        """[len(idx)] float64 z of the points `idx`, as x and y are made."""
        h = self.heights
        part = h.order[idx]
        out = np.empty(part.shape[0])
        copied = part < h.copied.shape[0]
        out[copied] = h.raw_z[h.copied[part[copied]]]
        link = part[~copied] - h.copied.shape[0]
        j, t = h.j[link], h.t[link]
        out[~copied] = h.raw_z.take(j) * (1 - t) + h.raw_z.take(j + 1) * t
        return out


class _Heights(NamedTuple):
    """How `UnitrajPoints` makes z: its points in making order (`order` [Q]: the making rank of each
    point), the first ones copying the raw points `copied` [C], the others interpolating the raw link
    j -> j + 1 at t ([Q - C] each); raw_z: [P] the raw points' z."""

    raw_z: np.ndarray
    order: np.ndarray
    copied: np.ndarray
    j: np.ndarray
    t: np.ndarray


def _segment_distance(a: np.ndarray, b: np.ndarray, foci: np.ndarray) -> np.ndarray:
    """[N] distance from the nearest of `foci` [n, 2] to each planar segment a[i] -> b[i] ([N, 2])."""
    ab = b - a
    ll = np.einsum("ij,ij->i", ab, ab)
    out = np.full(a.shape[0], np.inf)
    for f in foci:
        af = f - a
        t = np.clip(np.divide(np.einsum("ij,ij->i", af, ab), ll, out=np.zeros_like(ll), where=ll > 0), 0.0, 1.0)
        out = np.minimum(out, np.hypot(af[:, 0] - t * ab[:, 0], af[:, 1] - t * ab[:, 1]))
    return out


@dataclass
class RawMap:
    """A scene's raw map as UniTraj's point rules see it, whatever the agents: computed once per scene
    (`raw_map`) and shared by every `unitraj_points` call on it (the split rule's growing radius).

    pts: [P, 3] float64 world points; x, y, z: [P] float64 its columns (contiguous copies);
    poly: [P] polyline of each point; k: [P] its index in that polyline; step: [P - 1] planar link
    lengths (0 across polylines); gs: [P] planar arc length from the first point (a link across
    polylines adds nothing); first, last: [L] first and last point of each polyline;
    n_full: [L] points each polyline has in UniTraj's full map (0 for the types it drops);
    interpolated: [L] bool; as_is: [P] bool, a point UniTraj keeps as it is; one_point: [P] bool, the
    point of an interpolated one-point polyline; links: [E] the links i -> i + 1 inside interpolated
    polylines; center: [2] the scene's map centre (`scene_center` of all its points).
    """

    pts: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    poly: np.ndarray
    k: np.ndarray
    step: np.ndarray
    gs: np.ndarray
    first: np.ndarray
    last: np.ndarray
    n_full: np.ndarray
    interpolated: np.ndarray
    as_is: np.ndarray
    one_point: np.ndarray
    links: np.ndarray
    center: np.ndarray


def _type_mask(types: np.ndarray, chosen: frozenset[int]) -> np.ndarray:
    """[L] bool: which of `types` (PolylineType values) are in `chosen`."""
    table = np.zeros(max(len(PolylineType), int(types.max(initial=0)) + 1), bool)
    table[list(chosen)] = True
    return table[types]


def raw_map(scene: Scene, cfg) -> RawMap:
    """The agent-independent part of UniTraj's map points on `scene` (see `RawMap`)."""
    types = scene.map_types.astype(np.int64)
    offsets = scene.map_offsets
    counts = np.diff(offsets)
    L = counts.shape[0]
    known = _type_mask(types, UNITRAJ_MAP_TYPES) & (counts > 0)
    interp = known & (_type_mask(types, _UNITRAJ_ALWAYS_INTERPOLATED)
                      | (_type_mask(types, _UNITRAJ_LANES) & (counts < cfg.max_points)))
    pts = scene.map_points.astype(np.float64)
    P = pts.shape[0]
    x, y, z = (np.ascontiguousarray(pts[:, c]) for c in range(3))
    poly_of_point = np.repeat(np.arange(L), counts)
    k_raw = np.arange(P) - offsets[:-1][poly_of_point]
    step = np.hypot(np.diff(x), np.diff(y))
    same = poly_of_point[1:] == poly_of_point[:-1]
    step[~same] = 0.0
    gs = np.concatenate([[0.0], np.cumsum(step)])
    first, last = offsets[:-1], np.maximum(offsets[1:] - 1, offsets[:-1])
    length = np.where(counts > 0, gs[last] - gs[np.minimum(first, max(P - 1, 0))], 0.0)
    n_interp = np.where(counts == 1, 1, np.ceil(length / float(cfg.point_spacing)).astype(np.int64))
    n_full = np.where(interp, n_interp, np.where(known, counts, 0))
    interp_point = interp[poly_of_point]
    return RawMap(pts=pts, x=x, y=y, z=z, poly=poly_of_point, k=k_raw, step=step, gs=gs, first=first, last=last,
                  n_full=n_full, interpolated=interp, as_is=known[poly_of_point] & ~interp_point,
                  one_point=interp_point & (counts[poly_of_point] == 1),
                  links=np.flatnonzero(same & interp_point[:-1]),
                  center=scene_center(pts[:, :2]))


def focus_distances(r: RawMap, foci: np.ndarray) -> np.ndarray:
    """[n, P] planar distance of every raw point to each of `foci` [n, 2]."""
    return np.stack([np.hypot(r.x - f[0], r.y - f[1]) for f in foci]).reshape(len(foci), r.x.shape[0])


def unitraj_points(scene: Scene, cfg, foci: np.ndarray, reach: float, raw: RawMap | None = None,
                   near: np.ndarray | None = None) -> UnitrajPoints:
    """UniTraj's map points (see the module docstring) within `reach` metres of some point of `foci`
    [n, 2] — computed only there: a link of raw points farther than `reach` from every focus is never
    interpolated. The points kept are exactly those of the full map within reach (`reach` = inf: all).
    `raw`: `raw_map(scene, cfg)`, and `near`: [P] distance of each raw point to its nearest focus,
    when the caller already has them."""
    r = raw_map(scene, cfg) if raw is None else raw
    P = r.pts.shape[0]
    sp = float(cfg.point_spacing)
    finite = np.isfinite(reach)
    links = r.links
    if finite and P:
        point_near = focus_distances(r, foci).min(0, initial=np.inf) if near is None else near
        point_ok = point_near <= reach
        # a link is no nearer than its nearer end minus its length: the exact distance only for the rest
        links = links[np.minimum(point_near[links], point_near[links + 1]) - r.step[links] <= reach]
        links = links[_segment_distance(r.pts[links, :2], r.pts[links + 1, :2], foci) <= reach]
        # raw polylines: their own points within reach; one-point interpolated polylines stay one point
        raw_sel = np.flatnonzero(point_ok & r.as_is)
        one = np.flatnonzero(point_ok & r.one_point)
    else:
        raw_sel, one = np.flatnonzero(r.as_is), np.flatnonzero(r.one_point)
    polys = [r.poly[raw_sel], r.poly[one]]
    ks = [r.k[raw_sel], np.zeros(one.shape[0], np.int64)]
    sources = [raw_sel, one]
    # the other interpolated ones: the k whose arc position falls on a link within reach
    j = np.zeros(0, np.int64)
    q = np.zeros(0)
    if links.size:
        gs, first, last = r.gs, r.first, r.last
        lp = r.poly[links]
        s0 = gs[first[lp]]
        lo = np.maximum(np.floor((gs[links] - s0) / sp).astype(np.int64) - 1, 0)
        hi = np.minimum(np.ceil((gs[links + 1] - s0) / sp).astype(np.int64) + 1, r.n_full[lp] - 1)
        # the k ranges of consecutive links overlap (by the margin): merge them, so no k repeats
        new = np.ones(links.shape[0], bool)
        new[1:] = (lp[1:] != lp[:-1]) | (lo[1:] > hi[:-1] + 1)
        lo = lo[new]
        hi = np.maximum.reduceat(hi, np.flatnonzero(new))
        lp = lp[new]
        n = np.maximum(hi - lo + 1, 0)
        cand_poly = np.repeat(lp, n)
        cand_k = np.repeat(lo, n) + (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n))
        q = gs[first[cand_poly]] + cand_k * sp
        j = np.searchsorted(gs, q, side="right") - 1
        f0, l0 = first[cand_poly], last[cand_poly]
        j = np.clip(j, f0, np.maximum(l0 - 1, f0))
        ok = np.zeros(P, bool)
        ok[links] = True
        keep = ok[j]
        j, q = j[keep], q[keep]
        polys.append(cand_poly[keep])
        ks.append(cand_k[keep])
    # each part is sorted by (polyline, k) and holds polylines of its own: a stable sort by polyline
    # merges them into (polyline, k) order
    poly = np.concatenate(polys).astype(np.int64)
    order = np.argsort(poly, kind="stable")
    n_copied = raw_sel.shape[0] + one.shape[0]
    at = np.empty(poly.shape[0], np.int64)
    at[order] = np.arange(poly.shape[0])  # where each part's point goes
    copied = np.concatenate(sources)
    if j.size:
        nxt = j + 1
        denom = r.gs[nxt] - r.gs[j]
        t = np.divide(q - r.gs[j], denom, out=np.zeros_like(q), where=denom > 0)
        u = 1 - t
    else:
        t = np.zeros(0)
    x, y = np.empty(poly.shape[0]), np.empty(poly.shape[0])
    for col, out in ((r.x, x), (r.y, y)):  # column by column: contiguous gathers
        out[at[:n_copied]] = col[copied]
        if j.size:
            out[at[n_copied:]] = col.take(j) * u + col.take(nxt) * t
    return UnitrajPoints(x=x, y=y, poly=poly[order], k=np.concatenate(ks).astype(np.int64)[order],
                         n_full=r.n_full, interpolated=r.interpolated, heights=_Heights(r.z, order, copied, j, t))


def points_ahead(origins: np.ndarray, center_offset) -> np.ndarray:
    """[n, 3] agent frames (x, y, heading) -> [n, 2] world points `center_offset` ahead (UniTraj's
    map centre; its own order of operations, which the selections' equality with UniTraj rests on)."""
    ax, ay = center_offset
    c, s = np.cos(origins[:, 2]), np.sin(origins[:, 2])
    return np.stack([origins[:, 0] + c * ax - s * ay, origins[:, 1] + s * ax + c * ay], axis=1)


def _nearest(dist: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k smallest (stable), returned in increasing index order."""
    chosen = np.argsort(dist, kind="stable")[:k]
    chosen.sort()
    return chosen


# --------------------------------------------------------------------------------------------------
# "box": UniTraj's Wayformer rule


def _thin(n: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per run of n points: the indices UniTraj keeps, `np.linspace(0, n - 1, k, dtype=int)` when
    n > k, else all. Returns (run of each kept index, index within the run)."""
    m = np.minimum(n, k)
    run = np.repeat(np.arange(n.shape[0]), m)
    i = np.arange(m.sum()) - np.repeat(np.cumsum(m) - m, m)
    long = n[run] > k
    step = np.where(long, (n[run] - 1) / max(k - 1, 1), 1.0)
    idx = np.where(long, np.floor(i * step), i).astype(np.int64)
    last = long & (i == k - 1)
    idx[last] = n[run][last] - 1  # linspace sets its end point exactly
    return run, idx


def select_box(scene: Scene, cfg, origins: np.ndarray) -> tuple[MapSegments, list[np.ndarray]]:
    """UniTraj's Wayformer map for each agent frame in `origins` [n, 3] (x, y, heading)."""
    r = float(cfg.map_range)
    focus = points_ahead(origins, cfg.center_offset)
    # only the map within reach of some agent's box is computed (the box fits in a circle of r√2)
    raw = raw_map(scene, cfg)
    up = unitraj_points(scene, cfg, focus, r * np.sqrt(2.0) + 1e-3, raw)
    keys, run_points, run_counts = [], [], []
    ax, ay = cfg.center_offset
    for origin in origins:
        local = to_agent_frame(np.stack([up.x, up.y], axis=1), origin)
        inside = (np.abs(local[:, 0] - ax) < r) & (np.abs(local[:, 1] - ay) < r)
        pos = np.flatnonzero(inside)
        if pos.size == 0:
            keys.append(np.zeros((0, 3), np.int64))
            run_points.append(np.zeros(0, np.int64))
            run_counts.append(np.zeros(0, np.int64))
            continue
        # a run starts at an inside point whose predecessor in its polyline is not inside
        new_run = np.ones(pos.shape[0], bool)
        new_run[1:] = ((up.poly[pos[1:]] != up.poly[pos[:-1]]) | (up.k[pos[1:]] != up.k[pos[:-1]] + 1))
        starts = pos[new_run]
        n = np.diff(np.append(np.flatnonzero(new_run), pos.shape[0]))
        run, idx = _thin(n, cfg.max_points)
        kept = starts[run] + idx
        # mean distance of the kept points to the point ahead (UniTraj's ranking)
        d = np.hypot(local[kept, 0] - ax, local[kept, 1] - ay)
        m = np.bincount(run, minlength=n.shape[0])
        mean_d = np.bincount(run, weights=d, minlength=n.shape[0]) / m
        chosen = _nearest(mean_d, cfg.max_polylines)
        point_idx, _ = gather_segments(np.concatenate([[0], np.cumsum(m)]), chosen)
        # a run is (polyline, its first k, its length): the same run of another agent, thinned alike
        keys.append(np.stack([up.poly[starts[chosen]], up.k[starts[chosen]], n[chosen]], axis=1))
        run_points.append(kept[point_idx])
        run_counts.append(m[chosen])
    # the scene's pieces: the distinct runs, in the order they first appear (agent by agent)
    all_keys = np.concatenate(keys)
    _, first, inverse = np.unique(all_keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    piece_of_key = np.empty(order.shape[0], np.int64)
    piece_of_key[order] = np.arange(order.shape[0])
    ids = piece_of_key[inverse.reshape(-1)]
    bounds = np.cumsum([k.shape[0] for k in keys])[:-1]
    chosen_per_agent = np.split(ids, bounds)
    counts = np.concatenate(run_counts)
    idx, offsets = gather_segments(np.concatenate([[0], np.cumsum(counts)]), first[order])
    idx = np.concatenate(run_points)[idx]
    segs = MapSegments.from_world_columns(up.x[idx], up.y[idx], up.z_at(idx), offsets,
                                          scene.map_types[all_keys[first[order], 0]].astype(np.int64), raw.center)
    return segs, chosen_per_agent


# --------------------------------------------------------------------------------------------------
# "split": UniTraj's MTR rule


def split_pieces(points: np.ndarray, offsets: np.ndarray, break_distance: float, max_points: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Cut polylines where consecutive points are more than `break_distance` apart (planar), and
    into pieces of at most `max_points`. Returns (piece offsets [G + 1], polyline of each piece [G])."""
    counts = np.diff(offsets)
    Q = int(offsets[-1])
    poly_of_point = np.repeat(np.arange(counts.shape[0]), counts)
    brk = np.ones(Q, bool)
    if Q > 1:
        gap = np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1) > break_distance
        brk[1:] = gap | (poly_of_point[1:] != poly_of_point[:-1])
    run_start = np.flatnonzero(brk)
    run_len = np.diff(np.append(run_start, Q))
    n_piece = -(-run_len // max_points)
    piece_run = np.repeat(np.arange(run_start.shape[0]), n_piece)
    rank = np.arange(piece_run.shape[0]) - np.repeat(np.cumsum(n_piece) - n_piece, n_piece)
    p_start = run_start[piece_run] + rank * max_points
    p_end = np.minimum(p_start + max_points, run_start[piece_run] + run_len[piece_run])
    piece_offsets = np.concatenate([p_start, p_end[-1:]]) if p_start.size else np.zeros(1, np.int64)
    return piece_offsets.astype(np.int64), poly_of_point[p_start] if p_start.size else np.zeros(0, np.int64)


def _raw_pieces(r: RawMap, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Split-rule piece of every point UniTraj keeps as it is (raw polylines: the rule on all their
    points, cheap without interpolation): its rank among its polyline's pieces and that piece's size,
    [P] int64 each (0 for the other points). The pieces of `split_pieces`, on the whole raw map."""
    P, M = r.x.shape[0], cfg.max_points
    rank, size = np.zeros(P, np.int64), np.zeros(P, np.int64)
    sel = np.flatnonzero(r.as_is)  # whole polylines, in order
    if not sel.size:
        return rank, size
    dx, dy = np.diff(r.x), np.diff(r.y)
    brk = np.ones(P, bool)  # a polyline's first point, or a gap (`split_pieces`' planar norm)
    brk[1:] = (np.sqrt(dx * dx + dy * dy) > cfg.break_distance) | (r.poly[1:] != r.poly[:-1])
    run_start = np.flatnonzero(brk[sel])
    run_len = np.diff(np.append(run_start, sel.shape[0]))
    run = np.repeat(np.arange(run_start.shape[0]), run_len)
    piece_in_run = (np.arange(sel.shape[0]) - run_start[run]) // M
    # pieces of the polyline's earlier runs
    n_piece = -(-run_len // M)
    before = np.cumsum(n_piece) - n_piece
    run_poly = r.poly[sel[run_start]]
    before -= before[np.searchsorted(run_poly, run_poly)]
    rank[sel] = before[run] + piece_in_run
    size[sel] = np.minimum(M, run_len[run] - piece_in_run * M)
    return rank, size


def _first_radius(r: RawMap, raw_size: np.ndarray, dist: np.ndarray, rho: float, cfg) -> float:
    """The first radius of the split rule's doubling sequence (from `rho`) worth computing, given the
    distances `dist` [n, P] of the raw points to each agent's point ahead: a radius is skipped while
    the pieces some focus would find inside it, estimated from the raw map (a raw point counts as
    1 / its piece's size, an interpolated link as its length / a piece's length), fall short of 80 %
    of `max_polylines`. The choice only saves work: any radius gives the same pieces (see
    `select_split`)."""
    per_point = np.where(r.as_is, 1.0 / np.maximum(raw_size, 1), 0.0) + r.one_point
    per_point[r.links] += r.step[r.links] / (cfg.max_points * cfg.point_spacing)  # a link at its start
    wanted = 0.8 * cfg.max_polylines
    for d in dist:
        far = float(d.max(initial=0.0))
        while rho < far and np.sum(per_point, where=d <= rho) < wanted:
            rho *= 2.0
    return rho


class _Pieces(NamedTuple):
    """The split-rule pieces of some `UnitrajPoints`, each a run of them: start [G] (first point),
    counts [G], inv [Q] (piece of each point), complete [G] (all the piece's points are there)."""

    start: np.ndarray
    counts: np.ndarray
    inv: np.ndarray
    complete: np.ndarray


def _pieces_of_points(up: UnitrajPoints, scene: Scene, raw_rank: np.ndarray, raw_size: np.ndarray, cfg
                      ) -> _Pieces:
    """Split-rule piece of every point of `up` (`raw_rank`, `raw_size`: `_raw_pieces`)."""
    P = cfg.max_points
    Q = up.x.shape[0]
    lazy = up.interpolated[up.poly]
    raw_point = scene.map_offsets[up.poly] + up.k  # meaningful where not lazy (clipped elsewhere)
    # interpolated polylines (consecutive points <= spacing <= break_distance apart): chunks of P by k
    rank = np.where(lazy, up.k // P, raw_rank.take(raw_point, mode="clip"))
    # points sorted by (polyline, k) and ranks growing with k: a piece's points are one run
    key = up.poly * (int(up.n_full.max(initial=0)) + 1) + rank
    if np.any(key[1:] < key[:-1]):
        raise AssertionError("map points out of (polyline, k) order")
    new = np.ones(Q, bool)
    new[1:] = key[1:] != key[:-1]
    start = np.flatnonzero(new)
    counts = np.diff(np.append(start, Q))
    size = np.where(lazy[start], np.minimum(P, up.n_full[up.poly[start]] - rank[start] * P),
                    raw_size.take(raw_point[start], mode="clip"))
    return _Pieces(start, counts, np.cumsum(new) - 1, counts == size)


def select_split(scene: Scene, cfg, origins: np.ndarray) -> tuple[MapSegments, list[np.ndarray]]:
    """UniTraj's MTR map for each agent frame in `origins` [n, 3]: the nearest pieces, at any range.

    Exact with a growing search radius rho: a piece's points lie within D = (max_points - 1) x
    break_distance of each other, so a piece with a point farther than rho + D from the point ahead has
    its mean farther than rho; once max_polylines complete pieces have their mean within rho, no other
    piece can be among the nearest."""
    focus = points_ahead(origins, cfg.center_offset)
    D = (cfg.max_points - 1) * max(cfg.break_distance, cfg.point_spacing)
    rho = 2.0 * float(cfg.map_range)
    lazy_ok = cfg.point_spacing <= cfg.break_distance
    raw = raw_map(scene, cfg)
    raw_rank, raw_size = _raw_pieces(raw, cfg)
    dist = focus_distances(raw, focus)
    near = dist.min(0, initial=np.inf)
    if lazy_ok:
        rho = _first_radius(raw, raw_size, dist, rho, cfg)
    while True:
        reach = rho + D if lazy_ok else np.inf
        up = unitraj_points(scene, cfg, focus, reach, raw, near)
        covers_all = up.x.shape[0] == int(up.n_full.sum())
        pieces = _pieces_of_points(up, scene, raw_rank, raw_size, cfg)
        G = pieces.start.shape[0]
        mids = np.stack([np.bincount(pieces.inv, weights=col, minlength=G)
                         / np.maximum(pieces.counts, 1) for col in (up.x, up.y)], axis=1)
        chosen, enough = [], True
        for f in focus:
            d = np.hypot(mids[:, 0] - f[0], mids[:, 1] - f[1])
            d[~pieces.complete] = np.inf  # an incomplete piece is farther than rho
            if not covers_all and np.count_nonzero(d <= rho) < cfg.max_polylines:
                enough = False
                break
            c = _nearest(d, cfg.max_polylines)
            chosen.append(c[np.isfinite(d[c])])
        if enough:
            break
        rho *= 2.0
    # one agent's pieces are sorted and unique already
    used = chosen[0] if len(chosen) == 1 else np.unique(np.concatenate(chosen)) if chosen else np.zeros(0, np.int64)
    bounds = np.concatenate([[0], np.cumsum(pieces.counts)])
    point_idx, offsets = gather_segments(bounds, used)
    types = scene.map_types[up.poly[pieces.start[used]]].astype(np.int64)
    segs = MapSegments.from_world_columns(up.x[point_idx], up.y[point_idx], up.z_at(point_idx), offsets, types,
                                          raw.center)
    return segs, [np.searchsorted(used, c) for c in chosen]
