"""Paths for ``crawl``: polylines on the floor (cm), parameterised by arc length.

Built-in paths (:data:`BUILTIN`), each starting at the origin heading along +x, in path coordinates; ``crawl``
places a path's start where the robot stands when the first run begins:

``C``       the paper's C-shaped path (Figure 6C): three quarters of a circle of radius ``size`` (default
            1 cm), walked counter-clockwise, opening to the right
``line``    a straight line ``3·size`` long
``square``  the three sides of a square of side ``1.5·size`` (left turns) and back to the start
``PATH.csv`` a table with columns ``x`` and ``y`` (cm), the first row the start
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.textfile import read_text


class PathError(HostILCError, ValueError):
    """A path that cannot be walked: unknown, malformed, too short."""


@dataclass(frozen=True)
class FloorPath:
    """A polyline (cm) with its cumulative arc length."""

    name: str
    points: np.ndarray  # (n, 2)

    @property
    def s(self) -> np.ndarray:
        seg = np.hypot(*np.diff(self.points, axis=0).T)
        return np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def shifted(self, origin) -> FloorPath:
        return FloorPath(self.name, self.points - self.points[0] + np.asarray(origin, dtype=float))

    def at(self, sigma: float) -> np.ndarray:
        """The point at arc length ``sigma`` (clipped to the path)."""
        s = self.s
        sigma = min(max(sigma, 0.0), s[-1])
        return np.array([np.interp(sigma, s, self.points[:, 0]), np.interp(sigma, s, self.points[:, 1])])

    def project(self, p, lo: float = 0.0, hi: float = math.inf) -> tuple[float, float]:
        """``(arc length, signed cross-track cm)`` of the nearest point to ``p`` with arc length in
        ``[lo, hi]``; the cross-track is positive to the left of the direction of travel."""
        p = np.asarray(p, dtype=float)
        s = self.s
        a, b = self.points[:-1], self.points[1:]
        d = b - a
        seg_len2 = np.maximum((d**2).sum(1), 1e-18)
        u = np.clip(((p - a) * d).sum(1) / seg_len2, 0.0, 1.0)
        sig = s[:-1] + u * np.sqrt(seg_len2)
        ok = (sig >= lo - 1e-12) & (sig <= hi + 1e-12)
        if not ok.any():
            ok = np.ones_like(ok)
        q = a + u[:, None] * d
        dist = np.where(ok, np.hypot(*(p - q).T), np.inf)
        i = int(np.argmin(dist))
        cross = d[i, 0] * (p[1] - a[i, 1]) - d[i, 1] * (p[0] - a[i, 0])
        side = 1.0 if cross >= 0 else -1.0
        return float(min(max(sig[i], lo), hi) if np.isfinite(hi) else sig[i]), side * float(dist[i])

    def project_many(self, pts, lo: float = 0.0, hi: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`project` for many points (m, 2) at once: arrays of arc length and signed cross-track."""
        pts = np.asarray(pts, dtype=float)
        s_all = self.s
        # only the segments that reach into [lo, hi] (all of them if none does)
        near = np.flatnonzero((s_all[1:] >= lo - 1e-12) & (s_all[:-1] <= hi + 1e-12))
        if near.size == 0:
            near = np.arange(s_all.size - 1)
        s = s_all[near[0] : near[-1] + 2]
        a = self.points[near[0] : near[-1] + 1]
        d = np.diff(self.points[near[0] : near[-1] + 2], axis=0)
        seg_len2 = np.maximum((d**2).sum(1), 1e-18)
        rel = pts[:, None, :] - a[None]
        u = np.clip((rel * d[None]).sum(2) / seg_len2, 0.0, 1.0)
        sig = s[:-1][None] + u * np.sqrt(seg_len2)[None]
        ok = (sig >= lo - 1e-12) & (sig <= hi + 1e-12)
        ok[~ok.any(1)] = True
        off = rel - u[..., None] * d[None]
        dist = np.where(ok, np.hypot(off[..., 0], off[..., 1]), np.inf)
        i = np.argmin(dist, axis=1)
        rows = np.arange(pts.shape[0])
        cross = d[i, 0] * rel[rows, i, 1] - d[i, 1] * rel[rows, i, 0]
        return sig[rows, i], np.where(cross >= 0, 1.0, -1.0) * dist[rows, i]

    def to_columns(self) -> dict[str, np.ndarray]:
        return {"x_cm": self.points[:, 0], "y_cm": self.points[:, 1]}


def _dense(points: np.ndarray, spacing: float = 0.02) -> np.ndarray:
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / spacing)))
        out.extend(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.array(out)


def c_path(size: float = 1.0) -> np.ndarray:
    """Three quarters of a circle of radius ``size``, counter-clockwise from its top, opening to the right."""
    phi = np.linspace(math.radians(45), math.radians(315), 271)
    # start at angle 45° on the circle; the tangent there (CCW) points up-left, so rotate the whole C so that
    # the path sets off along +x: the robot's first steps go forwards
    pts = size * np.stack([np.cos(phi), np.sin(phi)], -1)
    pts -= pts[0]
    t0 = pts[1] - pts[0]
    a = -math.atan2(t0[1], t0[0])
    r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return pts @ r.T


BUILTIN = {
    "C": lambda size: c_path(size),
    "line": lambda size: _dense(np.array([[0.0, 0.0], [3.0 * size, 0.0]])),
    "square": lambda size: _dense(1.5 * size * np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])),
}


def load(spec: str, size: float = 1.0) -> FloorPath:
    """A built-in path by name (scaled by ``size``, cm) or a CSV of ``x,y`` points in cm."""
    if not (math.isfinite(size) and size > 0):
        raise PathError(f"--size {size!r} must be a positive number of cm")
    if spec in BUILTIN:
        return FloorPath(spec, BUILTIN[spec](size))
    path = Path(spec)
    if not path.exists():
        raise PathError(
            f"--path {spec!r} is neither a built-in path ({', '.join(BUILTIN)}) nor an existing CSV file; give one "
            "of those, or a CSV with columns x,y in cm (its first row the start)"
        )
    rows = [r.strip() for r in read_text(path, PathError, "path").splitlines() if r.strip()]
    if not rows:
        raise PathError(f"{path}: empty file; give a header x,y and at least two points (cm)")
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
    if pts_a.shape[0] < 2 or np.hypot(*(pts_a[-1] - pts_a[0])) + np.hypot(*np.diff(pts_a, axis=0).T).sum() == 0:
        raise PathError(f"{path}: a path needs at least two distinct points (cm)")
    keep = np.concatenate([[True], np.hypot(*np.diff(pts_a, axis=0).T) > 0])
    return FloorPath(path.stem, _dense(pts_a[keep]))


__all__ = ["BUILTIN", "FloorPath", "PathError", "c_path", "load"]
