"""The planar crawling model: how the DEA's stroke and the feet that hold move the robot on the floor.

Pure functions (arrays in, arrays out), beside the 1D DEA model; ``docs/crawling.md`` derives and discusses
them.  Units: cm, rad (degrees only in parameter names that say so), and the DEA displacement ``x`` of the
1D model (cm): the change in distance between two opposite feet (the paper's feature points, Figure 6A and
the identification set-up of Figure 8, which films EA1 against EA3).

Geometry and assumptions
------------------------
* The body is the circular DEA; its centre ``c`` and heading ``θ`` (the body's x axis, which points at foot 1)
  are the robot's pose.  Foot ``i`` (1-4) sits at body angle ``(i - 1)·90°`` counter-clockwise (feet 1 and 3,
  and 2 and 4, are opposite pairs), at radius ``r = R + x/2`` from the centre: the membrane expands
  isotropically, so a stroke ``x`` moves every free foot radially by ``x/2``.
* A foot that holds (electroadhesion on) stays where it is on the floor; the omnidirectional wheels let the
  rest of the robot roll.  With the set ``A`` of feet holding, a radial change ``dr`` moves the centre by

      dc = -dr · R(b) · m_A,      m_A = Σ_{i∈A} (1 - s_i) u_i / |A|

  (``u_i`` the feet's unit vectors in the body frame): the least-squares motion that keeps the holding feet
  in place, each weighted by how well it holds (``s_i``, the slip fraction: 0 holds, 1 slides freely) and
  turned by the heading bias ``b``.  One holding foot: the centre moves by ``dr`` away from it.  Two opposite
  feet: they block each other, no motion.  Two adjacent feet: ``|m_A| = 1/√2``, along their bisector.  No foot:
  the body expands about its centre.
* One expand/contract cycle with stroke ``S`` (``x`` rises by ``S`` then falls back) holding ``E`` while
  expanding and ``C`` while contracting moves the centre by ``(S/2)·R(b)·(m_C - m_E)``.  Holding the foot
  opposite the heading while expanding and the foot at the heading while contracting moves it by ``S``
  along one of the 4 axes; holding the adjacent pair behind while expanding and the pair ahead while
  contracting moves it by ``S/√2`` along one of the 4 diagonals (:func:`heading_gait`, :func:`step_vector`).
* Imperfections, each a parameter with a default and an off-switch (0): partial adhesion ``slip`` per foot;
  a heading bias ``heading_bias_deg`` (unequal feet push the centre off the ideal direction); a turning rate
  ``yaw_deg_per_cm`` (the body yaws as it travels); floor friction that differs by direction (``floor_drag``:
  the fraction of each step lost along the floor's x and y).
* Not modelled: the feet's own dynamics (adhesion is on or off at the knot the firmware switches it), the
  blocked force's effect on the stroke (the stroke is the 1D plant's, whatever holds), lift-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

#: The feet's unit vectors in the body frame (rows: feet 1-4), counter-clockwise from the body's x axis.
FOOT_UNIT = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
#: The eight step headings (body frame, degrees): 0 towards foot 1, 90 towards foot 2, ...
HEADINGS_DEG = tuple(range(0, 360, 45))
#: Marker ids (labeled markers of the robot's rigid body's model) on the DEA's rim at the junctions of feet 1
#: and 3: their distance is ``2R + x`` whatever the feet hold, the DEA's displacement (:func:`dea_rim`). Feet 1-4
#: are markers 1-4. What a NatNet source measures by default and what the simulated stream carries.
DEA_RIM_MARKERS = (5, 6)


def dea_rim(cx: float, cy: float, heading: float, radius_cm: float, x: float) -> tuple[tuple[float, float], ...]:
    """The floor positions (cm) of the DEA's rim beside feet 1 and 3 (:data:`DEA_RIM_MARKERS`): the centre plus
    and minus ``(R + x/2)`` along the heading, for a body of rest radius ``radius_cm`` and stroke ``x`` cm."""
    r = radius_cm + x / 2.0
    c, s = math.cos(heading), math.sin(heading)
    return (cx + r * c, cy + r * s), (cx - r * c, cy - r * s)


@dataclass(frozen=True)
class PlanarParams:
    """Geometry and imperfections of the planar robot (see the module docstring).

    The defaults are a plausible imperfect robot (what ``sim://`` walks); :meth:`ideal` switches every
    imperfection off.

    Attributes
    ----------
    radius_cm : float
        Body centre to each foot's junction at rest, cm.
    slip : tuple of 4 floats
        Fraction of a holding foot's grip lost (0 holds, 1 slides), feet 1-4.
    heading_bias_deg : float
        Every step's direction is turned by this, degrees counter-clockwise.
    yaw_deg_per_cm : float
        The body turns by this per cm the centre travels, degrees counter-clockwise.
    floor_drag : tuple of 2 floats
        Fraction of the centre's motion along the floor's x and y axes that the floor takes away.
    """

    radius_cm: float = 5.0
    slip: tuple[float, float, float, float] = (0.05, 0.05, 0.30, 0.05)
    heading_bias_deg: float = 6.0
    yaw_deg_per_cm: float = 1.5
    floor_drag: tuple[float, float] = (0.0, 0.08)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_cm) and self.radius_cm > 0):
            raise ValueError(f"radius_cm = {self.radius_cm!r} must be a positive number of cm")
        if len(self.slip) != 4 or any(not 0 <= s <= 1 for s in self.slip):
            raise ValueError(f"slip = {self.slip!r} must be four fractions in 0..1 (feet 1-4)")
        if len(self.floor_drag) != 2 or any(not 0 <= d < 1 for d in self.floor_drag):
            raise ValueError(f"floor_drag = {self.floor_drag!r} must be two fractions in 0..1 (floor x, y)")
        for name in ("heading_bias_deg", "yaw_deg_per_cm"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be a finite number")

    @classmethod
    def ideal(cls, radius_cm: float = 5.0) -> PlanarParams:
        """Every foot holds, no bias, no turning, the same floor in every direction."""
        return cls(radius_cm, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, (0.0, 0.0))

    def with_(self, **changes) -> PlanarParams:
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return {
            "radius_cm": self.radius_cm,
            "slip": list(self.slip),
            "heading_bias_deg": self.heading_bias_deg,
            "yaw_deg_per_cm": self.yaw_deg_per_cm,
            "floor_drag": list(self.floor_drag),
        }


def rot(theta) -> np.ndarray:
    """Rotation matrices for angle(s) ``theta`` (rad): shape (2, 2) or (..., 2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def hold_vectors(params: PlanarParams) -> np.ndarray:
    """``R(b)·m_A`` for every feet bitmask 0..15 (rows), body frame: the centre moves by ``-dr`` times it."""
    w = 1.0 - np.asarray(params.slip, dtype=float)
    out = np.zeros((16, 2))
    for mask in range(1, 16):
        feet = [i for i in range(4) if mask & (1 << i)]
        out[mask] = (w[feet, None] * FOOT_UNIT[feet]).sum(0) / len(feet)
    return out @ rot(math.radians(params.heading_bias_deg)).T


def heading_gait(heading_deg: int) -> tuple[int, int]:
    """``(expand mask, contract mask)`` of the gait that steps along body heading ``heading_deg`` (a multiple
    of 45): on an axis, the foot behind holds while expanding and the foot ahead while contracting; on a
    diagonal, the adjacent pair behind, then the pair ahead."""
    if heading_deg % 45:
        raise ValueError(f"heading {heading_deg}° is not one of the 8 step headings (multiples of 45°)")
    h = heading_deg % 360
    if h % 90 == 0:
        ahead = h // 90  # foot index 0..3
        return 1 << ((ahead + 2) % 4), 1 << ahead
    a, b = (h - 45) // 90, (h + 45) // 90 % 4
    ahead = (1 << a) | (1 << b)
    behind = (1 << ((a + 2) % 4)) | (1 << ((b + 2) % 4))
    return behind, ahead


def step_vector(expand: int, contract: int, stroke_cm: float, params: PlanarParams) -> np.ndarray:
    """The centre's motion (body frame, cm) for one cycle of stroke ``stroke_cm`` with these masks, before
    the body's yaw and the floor's drag (exact when both are off)."""
    m = hold_vectors(params)
    return 0.5 * stroke_cm * (m[contract] - m[expand])


@dataclass(frozen=True)
class PlanarTrack:
    """The robot's planar motion at each sample: centre (cm), heading (rad) and the feet (n, 4, 2) cm."""

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    feet: np.ndarray

    @property
    def final(self) -> tuple[float, float, float]:
        return float(self.x[-1]), float(self.y[-1]), float(self.heading[-1])


def integrate(
    stroke: np.ndarray,
    masks: np.ndarray,
    params: PlanarParams,
    pose0: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> PlanarTrack:
    """Integrate the planar pose over one playback.

    Parameters
    ----------
    stroke : ndarray, shape (n,)
        The DEA displacement ``x`` at each sample, cm (the 1D plant's output).
    masks : ndarray of int, shape (n,)
        The feet bitmask holding at each sample (bit ``i`` = foot ``i + 1``); sample ``k``'s mask holds over
        the interval from sample ``k`` to ``k + 1``.
    params : PlanarParams
    pose0 : (x cm, y cm, heading rad)
        The pose at sample 0 (the robot relaxed, its feet at radius ``R + stroke[0]/2``).
    """
    stroke = np.asarray(stroke, dtype=float)
    masks = np.asarray(masks, dtype=int)
    n = stroke.size
    if masks.shape != (n,):
        raise ValueError(f"masks has shape {masks.shape}; it needs one bitmask per sample ({n})")
    dr = 0.5 * np.diff(stroke)
    dc_body = -dr[:, None] * hold_vectors(params)[masks[:-1] & 0xF]
    travel = np.hypot(dc_body[:, 0], dc_body[:, 1])
    heading = pose0[2] + np.concatenate([[0.0], np.cumsum(math.radians(params.yaw_deg_per_cm) * travel)])
    dc = np.einsum("kij,kj->ki", rot(heading[:-1]), dc_body)
    dc *= 1.0 - np.asarray(params.floor_drag)
    cx = pose0[0] + np.concatenate([[0.0], np.cumsum(dc[:, 0])])
    cy = pose0[1] + np.concatenate([[0.0], np.cumsum(dc[:, 1])])
    r = params.radius_cm + 0.5 * stroke
    # where each foot would be if free: the centre plus the radius along the foot's direction
    free = np.stack([cx, cy], -1)[:, None, :] + r[:, None, None] * np.einsum("kij,fj->kfi", rot(heading), FOOT_UNIT)
    feet = free.copy()
    slip = np.asarray(params.slip, dtype=float)
    for i in range(4):
        held = np.concatenate([[False], (masks & (1 << i)) != 0, [False]]).astype(int)
        starts = np.flatnonzero(np.diff(held) == 1)
        ends = np.flatnonzero(np.diff(held) == -1)  # exclusive
        for k, end in zip(starts, ends, strict=True):
            # held from sample k on: it stays where it was at k, but for the fraction that slips; the sample
            # after the hold ends follows the body again
            feet[k:end, i] = free[k, i] + slip[i] * (free[k:end, i] - free[k, i])
    return PlanarTrack(cx, cy, heading, feet)


def masks_at(n: int, events: list[tuple[int, int]], per_knot: float) -> np.ndarray:
    """The feet bitmask at each of ``n`` samples from ``(knot, mask)`` events, ``per_knot`` samples a knot
    (feet off before the first event, as the firmware does)."""
    out = np.zeros(n, dtype=int)
    for knot, mask in events:
        out[int(round(knot * per_knot)) :] = mask
    return out


#: The simulated hand that puts the robot back at its start between crawl runs (``sim://``, ``emu://``): its
#: error, one standard deviation, in the centre's position (cm, each axis) and the heading (degrees).  A person
#: setting a 10 cm robot down by eye on marks on the floor, not on a jig.
HAND_SIGMA_CM = 0.05
HAND_SIGMA_DEG = 0.7


def by_hand(target, rng: np.random.Generator, sigma_cm: float = HAND_SIGMA_CM,
            sigma_deg: float = HAND_SIGMA_DEG) -> tuple[float, float, float]:  # fmt: skip
    """Where a hand that aims at ``target`` = ``(x cm, y cm, heading rad)`` sets the robot down: the target with
    the hand's error (``sigma_cm`` on each axis of the centre, ``sigma_deg`` on the heading), from ``rng``."""
    x, y, heading = (float(v) for v in target)
    dx, dy, dth = rng.standard_normal(3)
    return x + sigma_cm * dx, y + sigma_cm * dy, heading + np.radians(sigma_deg) * dth


__all__ = [
    "FOOT_UNIT",
    "HAND_SIGMA_CM",
    "HAND_SIGMA_DEG",
    "by_hand",
    "HEADINGS_DEG",
    "PlanarParams",
    "PlanarTrack",
    "heading_gait",
    "hold_vectors",
    "integrate",
    "masks_at",
    "rot",
    "step_vector",
]
