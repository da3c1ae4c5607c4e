"""Step-level control of a crawling robot: which step to take next, and learning from run to run.

Pure functions (arrays in, arrays out); ``host_ilc.lab.crawl`` does the I/O.  ``docs/crawling.md`` states the
rules; in short:

* **A step** (:class:`Step`) is one expand/contract cycle at a stroke level ``l`` (a LUT whose stroke is
  ``L_l`` cm) with a *blend* of two gaits of adjacent headings ``a`` and ``b``: gait ``a``'s feet hold for the
  first fraction ``λ`` of the expansion and of the contraction, gait ``b``'s for the rest.  Each phase moves
  the centre in proportion to the stroke made in it (:mod:`host_ilc.robot.planar`), so the blend moves it
  by ``L_l·(λ·f_a·ĝ_a + (1 - λ)·f_b·ĝ_b)`` in the body frame (complex numbers x + iy): any heading between
  the library's, not only its 8.  ``ĝ`` is a gait's ideal unit step (``1/√2`` long on a diagonal,
  :func:`ideal_step`), ``f`` its complex factor (:class:`StepModel`; 1 for the ideal robot: its modulus is how
  much of the stroke the gait turns into travel, which a slipping foot lowers, its argument the gait's
  heading error).
* **The pursuit** (:func:`choose`).  Every cycle, from the measured pose, every candidate step's predicted
  landing point ``p'`` is scored by ``J = (e(p') - c(σ'))² + w·(σ* - σ')²``: ``e`` the signed cross-track
  error and ``σ'`` the arc length of ``p'`` on the path, ``c`` the learned lateral offset at that station,
  ``σ* = min(σ + L_max, length)`` one full stroke of progress ahead.  The smallest ``J`` wins: with
  :data:`PROGRESS_WEIGHT` = 0.1 a cm off the path weighs as much as 3.2 cm of progress lost.  ``σ'`` is
  progress, not the nearest point (:meth:`host_ilc.lab.paths.FloorPath.follow`): a step of length ``d`` can
  only reach the stretches of the path within ``d`` (plus the distances off the path and a slack of
  :data:`FOLLOW_SLACK` strokes) of where the robot is, and stretches that are about equally near (within
  :data:`FOLLOW_TIE` strokes: a hairpin's two legs) are decided by the progress aimed for, so crossings, closed
  loops and hairpins are walked in order.
* **Learning from run to run.**  After each run, (1) :meth:`StepModel.refit` re-estimates every gait's
  factor by least squares from all the measured cycles so far (what each step really did, in the body
  frame); (2) :func:`update_offsets` corrects the lateral offsets ``c`` along the path by the run's measured
  cross-track error, ``c ← c - γ·e`` (γ = :data:`LEARNING_GAIN`), so what the step model cannot express (a
  floor that drags more in one direction, the body's turning) is learned away too.  Nothing is learned
  within a run: each run is one trial of the step-level ILC, with the camera's feedback every cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: Weight of lost progress against cross-track error in the pursuit's cost (both in cm²).
PROGRESS_WEIGHT = 0.1
#: The run-to-run gain of the lateral offsets.
LEARNING_GAIN = 0.5
#: Progress's slack, in strokes: an arc is longer than its chord (by 0.1 % for a stroke on a 1 cm circle) and a
#: step lands off its prediction by a few % of a stroke; a quarter of a stroke covers both and is still far
#: shorter than the legs of a hairpin a robot can tell apart.
FOLLOW_SLACK = 0.25
#: Stretches of the path whose distances from a point differ by less than this (strokes) are one place, and
#: progress decides between them: a hairpin back along its own leg, exactly or within a fifth of a stroke (the
#: pursuit's blends cannot aim at one of two legs closer than that: a step back read as on the other leg
#: is progress lost, and the robot dithered at the tip).  Continuity keeps the two legs apart away from the tip.
FOLLOW_TIE = 0.2


def ideal_step(heading_deg: float) -> complex:
    """The ideal robot's step per cm of stroke along body heading ``heading_deg`` (axis: 1, diagonal: 1/√2)."""
    h = round(heading_deg) % 360
    scale = 1.0 if h % 90 == 0 else 1.0 / math.sqrt(2.0)
    return scale * complex(math.cos(math.radians(h)), math.sin(math.radians(h)))


#: The blend fractions the pursuit considers (the feet switch at a knot, so finer ones would not play).
BLENDS = np.linspace(0.0, 1.0, 21)
#: Ridge weight pulling a gait's factor towards the others' mean where its cycles say little.
RIDGE = 1e-3
#: Rounds of the alternating fit of the gaits' factors and the floor map (:meth:`StepModel.refit`).
FLOOR_ROUNDS = 20
#: The smallest determinant a fitted floor map may have (below it the fit keeps the map it had).
FLOOR_MIN_DET = 1e-3


@dataclass(frozen=True)
class Step:
    """One cycle: gaits ``a`` and ``b`` blended ``lam : 1 - lam``, stroke level ``level``."""

    a: str
    b: str
    lam: float
    level: int

    def to_dict(self) -> dict:
        return {"a": self.a, "b": self.b, "lam": self.lam, "level": self.level}


@dataclass
class StepModel:
    """Each gait's complex factor (see the module docstring); gaits not yet seen use ``default``.  ``floor`` is
    the floor's own 2×2 map of a step in the floor's frame (row-major ``a11, a12, a21, a22``; identity: a floor
    the same in every direction): a floor that drags more along one axis shortens the steps along it whatever
    the body's heading, which no body-frame factor can say once the body has turned."""

    factors: dict[str, complex] = field(default_factory=dict)
    default: complex = 1.0 + 0.0j
    floor: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 1.0)

    def factor(self, gait: str) -> complex:
        return self.factors.get(gait, self.default)

    def on_floor(self, z):
        """A step ``z`` (floor frame, complex cm; an array or a number) as the floor turns it."""
        a11, a12, a21, a22 = self.floor
        z = np.asarray(z, dtype=complex)
        return (a11 * z.real + a12 * z.imag) + 1j * (a21 * z.real + a22 * z.imag)

    def body_step(self, step: Step, headings: dict[str, float], stroke_cm: float) -> complex:
        """The predicted displacement of the centre in the body frame, cm (complex)."""
        za = self.factor(step.a) * ideal_step(headings[step.a])
        zb = self.factor(step.b) * ideal_step(headings[step.b])
        return stroke_cm * (step.lam * za + (1.0 - step.lam) * zb)

    @staticmethod
    def refit(cycles: list[dict], headings: dict[str, float], rounds: int = FLOOR_ROUNDS) -> StepModel:
        """Least-squares factors and floor map from measured cycles: each a dict with ``step``
        (:meth:`Step.to_dict`), ``stroke_cm``, ``heading_before`` (rad) and ``moved`` (the centre's measured
        displacement, floor frame, cm), for gaits named in ``headings``.  The two are bilinear, so they are
        fitted in turn (``rounds`` times): the factors with the floor map undone, then the floor map on the
        factors' predictions, pulled towards the identity where the cycles' directions say little."""
        model = StepModel._refit_factors(cycles, headings, (1.0, 0.0, 0.0, 1.0))
        for _ in range(rounds):
            floor = _fit_floor(cycles, headings, model)
            if floor is None:
                break
            a11, a12, a21, a22 = floor
            det = a11 * a22 - a12 * a21
            if not det > FLOOR_MIN_DET:  # a floor that blocks a direction, or mirrors: keep the last good map
                break
            # only the product of map and factors is measured: the map keeps determinant 1, the factors the scale
            c = math.sqrt(det)
            model = StepModel._refit_factors(cycles, headings, (a11 / c, a12 / c, a21 / c, a22 / c))
        return model

    @staticmethod
    def _refit_factors(cycles: list[dict], headings: dict[str, float], floor) -> StepModel:
        """The factors with the floor map ``floor`` undone from each measured step."""
        a11, a12, a21, a22 = floor
        det = a11 * a22 - a12 * a21
        inv = (a22 / det, -a12 / det, -a21 / det, a11 / det)
        names = sorted(headings)
        col = {g: i for i, g in enumerate(names)}
        rows, rhs = [], []
        for c in cycles:
            st = c["step"]
            if st["a"] not in col or st["b"] not in col:
                continue
            row = np.zeros(len(names), dtype=complex)
            row[col[st["a"]]] += c["stroke_cm"] * st["lam"] * ideal_step(headings[st["a"]])
            row[col[st["b"]]] += c["stroke_cm"] * (1.0 - st["lam"]) * ideal_step(headings[st["b"]])
            rows.append(row)
            mx, my = c["moved"]
            off = complex(inv[0] * mx + inv[1] * my, inv[2] * mx + inv[3] * my)  # the floor map undone
            rhs.append(off * complex(math.cos(-c["heading_before"]), math.sin(-c["heading_before"])))
        if not rows:
            return StepModel(floor=tuple(floor))
        a = np.array(rows)
        b = np.array(rhs)
        default = complex(np.vdot(a.sum(1), b) / max(np.vdot(a.sum(1), a.sum(1)).real, 1e-30))
        scale = math.sqrt(RIDGE) * float(np.abs(a).max())
        a = np.vstack([a, scale * np.eye(len(names))])
        b = np.concatenate([b, scale * np.full(len(names), default)])
        z, *_ = np.linalg.lstsq(a, b, rcond=None)
        seen = np.abs(np.array(rows)).sum(0) > 0
        return StepModel({g: complex(z[i]) for g, i in col.items() if seen[i]}, default, tuple(floor))

    def to_dict(self) -> dict:
        return {
            "factors": {g: [z.real, z.imag] for g, z in sorted(self.factors.items())},
            "default": [self.default.real, self.default.imag],
            "floor": list(self.floor),
        }

    @classmethod
    def from_dict(cls, d: dict) -> StepModel:
        floor = tuple(float(v) for v in d.get("floor", (1.0, 0.0, 0.0, 1.0)))
        return cls({g: complex(*v) for g, v in d["factors"].items()}, complex(*d["default"]), floor)


def _fit_floor(cycles: list[dict], headings: dict[str, float], model: StepModel):
    """The floor map that best turns ``model``'s predicted steps (floor frame, no floor map) into the measured
    ones: least squares, with a ridge of :data:`RIDGE` towards the identity; None without cycles."""
    w, m = [], []
    for c in cycles:
        st = c["step"]
        if st["a"] not in headings or st["b"] not in headings:
            continue
        z = model.body_step(Step(st["a"], st["b"], st["lam"], st["level"]), headings, c["stroke_cm"])
        z *= complex(math.cos(c["heading_before"]), math.sin(c["heading_before"]))
        w.append((z.real, z.imag))
        m.append(c["moved"])
    if not w:
        return None
    w, m = np.array(w, dtype=float), np.array(m, dtype=float)
    scale = math.sqrt(RIDGE) * float(np.abs(w).max() or 1.0)
    a = np.vstack([w, scale * np.eye(2)])
    out = []
    for k in range(2):  # each row of the map: m_k = A[k] · w
        b = np.concatenate([m[:, k], scale * np.eye(2)[k]])
        row, *_ = np.linalg.lstsq(a, b, rcond=None)
        out += [float(row[0]), float(row[1])]
    return tuple(out)


@dataclass(frozen=True)
class Choice:
    """The step the pursuit chose, its predicted landing point (cm), arc length, cross-track and cost."""

    step: Step
    predicted: tuple[float, float]
    sigma: float
    cross_track: float
    cost: float


def offset_at(grid: np.ndarray, offsets: np.ndarray, sigma):
    return np.interp(sigma, grid, offsets) if grid.size else np.zeros_like(np.asarray(sigma, dtype=float))


def adjacent_pairs(headings: dict[str, float]) -> list[tuple[str, str]]:
    """Gaits in heading order, each with the next (circularly): the pairs a blend may join."""
    order = sorted(headings, key=lambda g: headings[g] % 360)
    return [(order[i], order[(i + 1) % len(order)]) for i in range(len(order))]


def choose(
    path,
    xy: np.ndarray,
    body_heading: float,
    sigma: float,
    headings: dict[str, float],
    strokes: list[float],
    model: StepModel,
    grid: np.ndarray,
    offsets: np.ndarray,
    weight: float = PROGRESS_WEIGHT,
    blends: np.ndarray = BLENDS,
) -> Choice:
    """The step (gaits from ``headings``, name → body heading in degrees; levels by their strokes, cm)
    whose predicted landing point scores the lowest cost (module docstring) from position ``xy`` (cm) at
    arc length ``sigma`` with the body at heading ``body_heading`` (rad)."""
    reach = max(strokes)
    goal = min(sigma + reach, path.length)
    steps, vecs = [], []
    turn = complex(math.cos(body_heading), math.sin(body_heading))
    for a, b in adjacent_pairs(headings):
        za = model.factor(a) * ideal_step(headings[a])
        zb = model.factor(b) * ideal_step(headings[b])
        for level, stroke in enumerate(strokes):
            z = stroke * (blends * za + (1.0 - blends) * zb) * turn
            vecs.append(z)
            steps += [Step(a, b, float(lam), level) for lam in blends]
    z = model.on_floor(np.concatenate(vecs))
    xy = np.asarray(xy, dtype=float)
    pts = xy + np.stack([z.real, z.imag], -1)
    off0 = float(np.hypot(*(xy - path.at(sigma))))
    s, e = path.follow(pts, sigma, np.abs(z), goal, off0, FOLLOW_SLACK * reach, FOLLOW_TIE * reach)
    cost = (e - offset_at(grid, offsets, s)) ** 2 + weight * (goal - s) ** 2
    i = int(np.argmin(cost))
    return Choice(steps[i], (float(pts[i, 0]), float(pts[i, 1])), float(s[i]), float(e[i]), float(cost[i]))


def update_offsets(grid: np.ndarray, offsets: np.ndarray, sigmas, errors, gain: float = LEARNING_GAIN) -> np.ndarray:
    """The lateral offsets after a run: ``c ← c - γ·e``, the run's cross-track errors ``errors`` (cm, at arc
    lengths ``sigmas``) interpolated onto ``grid`` and smoothed over three stations."""
    sigmas = np.asarray(sigmas, dtype=float)
    errors = np.asarray(errors, dtype=float)
    if sigmas.size == 0:
        return offsets.copy()
    order = np.argsort(sigmas)
    e = np.interp(grid, sigmas[order], errors[order])
    if e.size >= 3:
        e = np.convolve(np.pad(e, 1, mode="edge"), np.ones(3) / 3, mode="valid")
    return offsets - gain * e


__all__ = [
    "BLENDS",
    "FOLLOW_SLACK",
    "FOLLOW_TIE",
    "LEARNING_GAIN",
    "Step",
    "adjacent_pairs",
    "PROGRESS_WEIGHT",
    "Choice",
    "StepModel",
    "choose",
    "ideal_step",
    "offset_at",
    "update_offsets",
]
