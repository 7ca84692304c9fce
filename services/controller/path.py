"""The path as the controller sees it: a polyline with arc lengths, its corners, the carrot.

The planner's paths are a few straight segments ([n, 2] world x, y). `PolylinePath` keeps their
arc-length bookkeeping, projects the robot on them (forward only), finds the corners (vertices
of the Douglas-Peucker simplified path that turn sharply) and `lookahead_point` puts the pure
pursuit carrot on them. Plain numpy.
"""

from __future__ import annotations

import math

import numpy as np

_EPS = 1e-9


def _turn(d_in: np.ndarray, d_out: np.ndarray) -> float:
    """Unsigned angle (rad) between two direction vectors."""
    return abs(math.atan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], float(d_in @ d_out)))


class PolylinePath:
    """A path as a polyline with arc-length bookkeeping.

    Consecutive duplicate points are dropped. Segment i runs from `points[i]` to
    `points[i + 1]`; `cum[i]` is the arc length at `points[i]`.
    """

    def __init__(self, poses: np.ndarray) -> None:
        pts = np.asarray(poses, dtype=float).reshape(-1, 2)
        if len(pts) == 0:
            raise ValueError("a path needs at least one pose")
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.hypot(*(np.diff(pts, axis=0).T)) > 1e-6
        self.points = pts[keep]
        self.seg = np.diff(self.points, axis=0)
        self.seg_len = np.hypot(self.seg[:, 0], self.seg[:, 1]) if len(self.seg) else np.zeros(0)
        self.cum = np.concatenate(([0.0], np.cumsum(self.seg_len)))
        self.length = float(self.cum[-1])

    def simplified(self, tolerance_m: float) -> np.ndarray:
        """Indices of the vertices kept by Ramer-Douglas-Peucker with `tolerance_m`.

        (Ramer 1972; Douglas & Peucker 1973.) A vertex survives when it lies farther than the
        tolerance from the chord of the span being simplified, so a staircase of grid steps
        collapses to its diagonal while a real bend keeps its vertex.
        """
        n = len(self.points)
        keep = np.zeros(n, dtype=bool)
        keep[0] = keep[-1] = True
        stack = [(0, n - 1)]
        while stack:
            i0, i1 = stack.pop()
            if i1 <= i0 + 1:
                continue
            a, b = self.points[i0], self.points[i1]
            d = b - a
            inner = self.points[i0 + 1:i1] - a
            chord = math.hypot(d[0], d[1])
            if chord < _EPS:
                dist = np.hypot(inner[:, 0], inner[:, 1])
            else:
                dist = np.abs(d[0] * inner[:, 1] - d[1] * inner[:, 0]) / chord
            k = int(np.argmax(dist))
            if dist[k] > tolerance_m:
                mid = i0 + 1 + k
                keep[mid] = True
                stack += [(i0, mid), (mid, i1)]
        return np.flatnonzero(keep)

    def corners(self, angle_rad: float, tolerance_m: float) -> np.ndarray:
        """Arc lengths of the corners, ascending.

        A corner is a vertex of the simplified path (`simplified`) where that path turns by more
        than `angle_rad` and the path itself bends sharply (by more than half of it between its
        own two segments): a smooth curve sampled densely has no corners, pure pursuit with
        curvature regulation follows it; a staircase has none either, its steps simplify away.
        """
        idx = self.simplified(tolerance_m)
        out = []
        for prev, i, nxt in zip(idx, idx[1:], idx[2:]):
            if (_turn(self.points[i] - self.points[prev], self.points[nxt] - self.points[i])
                    > angle_rad and _turn(self.seg[i - 1], self.seg[i]) > 0.5 * angle_rad):
                out.append(float(self.cum[i]))
        return np.array(out)

    @property
    def goal(self) -> np.ndarray:
        return self.points[-1]

    @property
    def n_segments(self) -> int:
        return len(self.seg)

    def final_direction(self) -> np.ndarray | None:
        """Unit direction of the last segment (None for a single-point path)."""
        if self.n_segments == 0:
            return None
        return self.seg[-1] / self.seg_len[-1]

    def point_at(self, s: float) -> tuple[np.ndarray, int]:
        """The point at arc length s (clamped) and its segment index."""
        if self.n_segments == 0:
            return self.points[0].copy(), 0
        s = min(max(s, 0.0), self.length)
        i = int(np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, self.n_segments - 1))
        t = (s - self.cum[i]) / self.seg_len[i]
        return self.points[i] + t * self.seg[i], i

    def project(self, p: np.ndarray, s_from: float, window_m: float) -> tuple[float, np.ndarray]:
        """Closest point of the path to p with arc length in [s_from, s_from + window_m].

        Searching forward only (from the progress already made) keeps a path that passes near
        itself from pulling the robot back to an earlier part. Returns (s, point).
        """
        if self.n_segments == 0:
            return 0.0, self.points[0].copy()
        _, i0 = self.point_at(s_from)
        i1 = int(np.searchsorted(self.cum, s_from + window_m, side="right"))
        i1 = min(max(i1, i0 + 1), self.n_segments)
        a, d, ln = self.points[i0:i1], self.seg[i0:i1], self.seg_len[i0:i1]
        t = np.einsum("ij,ij->i", p - a, d) / (ln * ln)
        t_min = np.zeros_like(t)
        t_min[0] = (s_from - self.cum[i0]) / ln[0]  # not behind s_from on its own segment
        t = np.clip(t, np.clip(t_min, 0.0, 1.0), 1.0)
        q = a + t[:, None] * d
        k = int(np.argmin(np.hypot(q[:, 0] - p[0], q[:, 1] - p[1])))
        return float(self.cum[i0 + k] + t[k] * ln[k]), q[k]


def lookahead_point(path: PolylinePath, p: np.ndarray, lookahead_m: float, s: float,
                    s_end: float | None = None) -> np.ndarray:
    """The carrot: where the circle |x - p| = L leaves the path between arc lengths s and s_end.

    On segment a -> b with a inside the circle and b outside, the crossing is a + t (b - a) with
    t the larger root of |a - p + t (b - a)|^2 = L^2. When the robot is farther than L from the
    path the carrot is its projection (it heads back to the path); when the path up to `s_end`
    (default: its end) lies inside the circle the carrot is the point at `s_end` (the next
    corner, or the goal).
    """
    end = path.length if s_end is None else min(max(s_end, s), path.length)
    q, i = path.point_at(s)
    if float(np.hypot(*(q - p))) >= lookahead_m:
        return q
    end_point, i_end = path.point_at(end)
    a = q
    for j in range(i, i_end + 1 if path.n_segments else 0):
        b = end_point if j == i_end else path.points[j + 1]
        if float(np.hypot(*(b - p))) >= lookahead_m:
            d = b - a
            f = a - p
            qa = float(d @ d)
            qb = 2.0 * float(f @ d)
            qc = float(f @ f) - lookahead_m * lookahead_m
            disc = max(qb * qb - 4.0 * qa * qc, 0.0)
            t = (-qb + math.sqrt(disc)) / (2.0 * qa) if qa > _EPS else 1.0
            return a + min(max(t, 0.0), 1.0) * d
        a = b
    return end_point
