"""Paths for ``crawl``: polylines on the floor (cm), parameterised by arc length.

Built-in paths (:data:`BUILTIN`), each starting at the origin heading along +x, in path coordinates; ``crawl``
places a path's start where the robot stands when the first run begins:

``C``       the paper's C-shaped path (Figure 6C): three quarters of a circle of radius ``size`` (default
            1 cm), walked counter-clockwise, opening to the right
``line``    a straight line ``3·size`` long
``square``  the three sides of a square of side ``1.5·size`` (left turns) and back to the start
``PATH.csv`` a table with columns ``x`` and ``y`` (cm), the first row the start

Progress along a path (:meth:`FloorPath.follow`) is an arc length that moves continuously: a robot that moved
``d`` cm from arc length ``σ`` can only have reached the stretches of the path whose arc length is within
``d + |e₀| + e₁ + slack`` of ``σ`` (``e₀``, ``e₁`` its distance from the path before and after; the triangle
inequality, with ``slack`` for chords shorter than arcs).  So a figure-8's crossing, a closed loop's start and
end, and the two legs of a hairpin are told apart by where the robot came from, not by which is nearest; two
stretches equally near (within ``tie``: a reversal, where both legs are one line or nearly) are the same place,
and progress picks the one nearer the arc length expected.  Work per point is bounded by that window (a binary search on the arc length),
not by the path's length.

Bounds: a path is at most :data:`MAX_LENGTH_CM` long and a CSV at most :data:`MAX_POINTS` rows (``crawl
--max-length`` and ``--max-points`` raise them): a path is stored densified every 0.02 cm, so a 1 km path
would be 5 million points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.textfile import read_text


class PathError(HostILCError, ValueError):
    """A path that cannot be walked: unknown, malformed, too short."""


#: The longest path ``crawl`` walks unless told otherwise (cm): 10 m, 100 lengths of the 10 cm robot, about
#: 10 000 cycles of a 0.1 cm step (17 hours at 6 s a cycle).
MAX_LENGTH_CM = 1000.0
#: The most rows a path CSV may have unless told otherwise.
MAX_POINTS = 100_000
#: The spacing (cm) a path is densified to: a few µm of chord error on the built-in curves.
SPACING_CM = 0.02
#: Points :meth:`FloorPath.follow` measures at once (its arrays are points × segments in the window).
CHUNK = 128


@dataclass(frozen=True)
class FloorPath:
    """A polyline (cm) with its cumulative arc length (computed once)."""

    name: str
    points: np.ndarray  # (n, 2)
    _s: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        pts = np.asarray(self.points, dtype=float)
        object.__setattr__(self, "points", pts)
        seg = np.hypot(*np.diff(pts, axis=0).T)
        object.__setattr__(self, "_s", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def s(self) -> np.ndarray:
        """The arc length at each point, cm (read-only view)."""
        v = self._s.view()
        v.flags.writeable = False
        return v

    @property
    def length(self) -> float:
        return float(self._s[-1])

    def shifted(self, origin) -> FloorPath:
        return FloorPath(self.name, self.points - self.points[0] + np.asarray(origin, dtype=float))

    def at(self, sigma: float) -> np.ndarray:
        """The point at arc length ``sigma`` (clipped to the path)."""
        s = self._s
        sigma = min(max(float(sigma), 0.0), float(s[-1]))
        i = int(np.clip(np.searchsorted(s, sigma, side="right") - 1, 0, s.size - 2))
        span = s[i + 1] - s[i]
        u = (sigma - s[i]) / span if span > 0 else 0.0
        return self.points[i] + u * (self.points[i + 1] - self.points[i])

    def _segments(self, lo: float, hi: float) -> slice:
        """The segments whose arc length reaches into ``[lo, hi]`` (the one nearest it if none does)."""
        s = self._s
        i0 = int(np.searchsorted(s, lo, side="right")) - 1
        i1 = int(np.searchsorted(s, hi, side="left"))
        i0 = min(max(i0, 0), s.size - 2)
        i1 = min(max(i1, i0 + 1), s.size - 1)
        return slice(i0, i1)

    def _nearest(self, pts, lo, hi):
        """Per point (m, 2) and per segment of the window ``[lo, hi]``: the nearest point's arc length (clipped
        to the window), its distance and the side (+1 left of the direction of travel)."""
        seg = self._segments(float(np.min(lo)), float(np.max(hi)))
        s0 = self._s[seg]
        a = self.points[seg]
        d = self.points[seg.start + 1 : seg.stop + 1] - a
        ln = np.hypot(d[:, 0], d[:, 1])
        ln2 = np.maximum(ln**2, 1e-18)
        rel = pts[:, None, :] - a[None]
        u = np.clip((rel * d[None]).sum(2) / ln2, 0.0, 1.0)
        sig = np.clip(s0[None] + u * ln[None], np.asarray(lo)[..., None], np.asarray(hi)[..., None])
        u = np.where(ln[None] > 0, (sig - s0[None]) / np.maximum(ln[None], 1e-300), 0.0)
        off = rel - u[..., None] * d[None]
        dist = np.hypot(off[..., 0], off[..., 1])
        cross = d[None, :, 0] * rel[..., 1] - d[None, :, 1] * rel[..., 0]
        return sig, dist, np.where(cross >= 0, 1.0, -1.0)

    def project(self, p, lo: float = 0.0, hi: float = math.inf) -> tuple[float, float]:
        """``(arc length, signed cross-track cm)`` of the nearest point to ``p`` with arc length in
        ``[lo, hi]``; the cross-track is positive to the left of the direction of travel."""
        s, e = self.project_many(np.asarray(p, dtype=float)[None], lo, hi)
        return float(s[0]), float(e[0])

    def project_many(self, pts, lo: float = 0.0, hi: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`project` for many points (m, 2) at once: arrays of arc length and signed cross-track."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        lo, hi = max(lo, 0.0), min(hi, self.length)
        if lo > hi:
            lo = hi = min(max(lo, 0.0), self.length)
        sig, dist, side = self._nearest(pts, lo, hi)
        i = np.argmin(dist, axis=1)
        rows = np.arange(pts.shape[0])
        return sig[rows, i], side[rows, i] * dist[rows, i]

    def follow(self, pts, sigma: float, moved, prefer, off0: float, slack: float, tie: float):
        """Progress along the path of points ``pts`` reached from arc length ``sigma`` (module docstring).

        Parameters
        ----------
        pts : array (m, 2) or (2,)
            Where the robot is (or would be), cm.
        sigma : float
            The arc length it came from, cm.
        moved : float or array (m,)
            How far it moved to get to each point, cm.
        prefer : float or array (m,)
            The arc length expected there (the step's prediction, or its goal), cm: it decides between
            stretches of the path nearer each other than ``tie``.
        off0 : float
            How far it was from the path's point at ``sigma`` before it moved, cm.
        slack, tie : float
            cm (module docstring).

        Returns
        -------
        (arc length, signed cross-track) : arrays (m,), cm; the cross-track is positive to the left of the
        direction of travel.
        """
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        m = pts.shape[0]
        moved = np.broadcast_to(np.abs(np.asarray(moved, dtype=float)), (m,))
        prefer = np.broadcast_to(np.asarray(prefer, dtype=float), (m,))
        sigma = min(max(float(sigma), 0.0), self.length)
        bound = moved + abs(off0) + slack
        # the point at sigma is at most moved + off0 from each point, so the winner is no farther than that,
        # and its arc length within bound + (moved + off0) of sigma
        w = float(np.max(bound + moved)) + abs(off0)
        lo, hi = max(sigma - w, 0.0), min(sigma + w, self.length)
        s_out, e_out = np.empty(m), np.empty(m)
        for c in range(0, m, CHUNK):  # a robot far off the path widens the window: bound the arrays by chunks
            sl = slice(c, min(c + CHUNK, m))
            sig, dist, side = self._nearest(pts[sl], lo, hi)
            ok = np.abs(sig - sigma) <= bound[sl, None] + dist + 1e-12
            ok[~ok.any(1)] = True
            d = np.where(ok, dist, np.inf)
            # ties only between stretches: the nearest point of each (a local minimum of the distance along the
            # path), never a neighbour of the nearest point on the same stretch
            inf = np.full((d.shape[0], 1), np.inf)
            local = (d <= np.hstack([inf, d[:, :-1]])) & (d <= np.hstack([d[:, 1:], inf]))
            near = local & (d <= d.min(1, keepdims=True) + tie)
            pick = np.argmin(np.where(near, np.abs(sig - prefer[sl, None]), np.inf), axis=1)
            rows = np.arange(pick.size)
            s_out[sl], e_out[sl] = sig[rows, pick], side[rows, pick] * dist[rows, pick]
        return s_out, e_out

    def to_columns(self) -> dict[str, np.ndarray]:
        return {"x_cm": self.points[:, 0], "y_cm": self.points[:, 1]}


def _dense(points: np.ndarray, spacing: float = SPACING_CM) -> np.ndarray:
    """The polyline with points at most ``spacing`` apart (its corners kept)."""
    d = np.diff(points, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / spacing)).astype(np.int64)
    seg = np.repeat(np.arange(d.shape[0]), n)
    frac = (np.arange(seg.size) - np.repeat(np.cumsum(n) - n, n) + 1) / np.repeat(n, n)
    return np.concatenate([points[:1], points[seg] + d[seg] * frac[:, None]])


def c_path(size: float = 1.0) -> np.ndarray:
    """Three quarters of a circle of radius ``size``, counter-clockwise from its top, opening to the right."""
    n = max(271, int(math.ceil(1.5 * math.pi * size / SPACING_CM)) + 1)
    phi = np.linspace(math.radians(45), math.radians(315), n)
    # start at angle 45° on the circle; the tangent there (CCW) points up-left, so rotate the whole C so that
    # the path sets off along +x: the robot's first steps go forwards
    pts = size * np.stack([np.cos(phi), np.sin(phi)], -1)
    pts -= pts[0]
    t0 = pts[1] - pts[0]
    a = -math.atan2(t0[1], t0[0])
    r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return pts @ r.T


#: Built-in paths: (length in units of ``size``, the polyline for a ``size``).
BUILTIN = {
    "C": (1.5 * math.pi, c_path),
    "line": (3.0, lambda size: _dense(np.array([[0.0, 0.0], [3.0 * size, 0.0]]))),
    "square": (6.0, lambda size: _dense(1.5 * size * np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float))),
}


def _check_length(what: str, length: float, max_length_cm: float) -> None:
    if length > max_length_cm:
        raise PathError(
            f"{what} is {length:.6g} cm long; crawl walks at most {max_length_cm:g} cm (about "
            f"{max_length_cm / 0.1:.0f} steps of 0.1 cm). Check the path's units (cm), or raise the limit with "
            "--max-length CM"
        )


def load(spec: str, size: float = 1.0, max_length_cm: float = MAX_LENGTH_CM, max_points: int = MAX_POINTS) -> FloorPath:
    """A built-in path by name (scaled by ``size``, cm) or a CSV of ``x,y`` points in cm, at most
    ``max_length_cm`` long and (a CSV) ``max_points`` rows."""
    if not (math.isfinite(size) and size > 0):
        raise PathError(f"--size {size!r} must be a positive number of cm")
    if spec in BUILTIN:
        per_size, make = BUILTIN[spec]
        _check_length(f"--path {spec} at --size {size:g}", per_size * size, max_length_cm)
        return FloorPath(spec, make(size))
    path = Path(spec)
    if not path.exists():
        raise PathError(
            f"--path {spec!r} is neither a built-in path ({', '.join(BUILTIN)}) nor an existing CSV file; give one "
            "of those, or a CSV with columns x,y in cm (its first row the start)"
        )
    rows = [r.strip() for r in read_text(path, PathError, "path").splitlines() if r.strip()]
    if not rows:
        raise PathError(f"{path}: empty file; give a header x,y and at least two points (cm)")
    if len(rows) - 1 > max_points:
        raise PathError(
            f"{path}: {len(rows) - 1} points; crawl reads at most {max_points} (a path is walked with 0.02 cm "
            "between points anyway: thin it out, or raise the limit with --max-points N)"
        )
    head = [h.strip().lower() for h in rows[0].split(",")]
    if "x" not in head or "y" not in head:
        raise PathError(f"{path}: line 1 is {rows[0]!r}; the header must name the columns x and y (cm)")
    ix, iy = head.index("x"), head.index("y")
    pts = []
    for n, row in enumerate(rows[1:], 2):
        cells = row.split(",")
        try:
            pts.append((float(cells[ix]), float(cells[iy])))
        except (ValueError, IndexError):
            raise PathError(f"{path}: line {n} ({row!r}) needs numbers in columns x and y (cm)") from None
        if not all(math.isfinite(v) for v in pts[-1]):
            raise PathError(f"{path}: line {n} ({row!r}) is not finite")
    pts_a = np.array(pts)
    seg = np.hypot(*np.diff(pts_a, axis=0).T) if pts_a.shape[0] > 1 else np.zeros(0)
    if pts_a.shape[0] < 2 or seg.sum() == 0:
        raise PathError(f"{path}: a path needs at least two distinct points (cm)")
    _check_length(str(path), float(seg.sum()), max_length_cm)
    keep = np.concatenate([[True], seg > 0])
    return FloorPath(path.stem, _dense(pts_a[keep]))


__all__ = ["BUILTIN", "MAX_LENGTH_CM", "MAX_POINTS", "SPACING_CM", "FloorPath", "PathError", "c_path", "load"]
