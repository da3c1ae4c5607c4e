"""Is a trial's measurement the DEA's displacement at all?  The checks before a measurement reaches the law.

A measurement source set up wrong gives numbers that look like a trial: a rigid body's position instead of a
displacement (``zero=`` off), millimetres read as centimetres, a foot's marker instead of the DEA's rim.  The
law would learn from them as from tracking error, and drive the robot accordingly.  :func:`implausible` says
why a trial's measurement cannot be the DEA's displacement, naming the likely cause and the fix, or None:

1. every value at the knots is finite;
2. before knot 0 the robot is near zero: a pre-roll further from zero than any stroke (:data:`LIMIT_CM`) is a
   position, not a displacement from rest (the smaller offsets of creep are :mod:`~host_ilc.lab.settle`'s);
3. ``|y|`` stays within the trajectories' limit, the largest stroke a reference may ask;
4. its scale against the model's prediction for the table played, the least-squares factor
   ``<y, ŷ> / <ŷ, ŷ>``, lies within :data:`SCALE_BAND` (only where the prediction moves by more than
   :data:`MIN_PREDICTED_CM`: a table that barely moves the model says nothing of the scale).  The band is
   wide because the prediction is the nominal plant's, not this robot's: a robot that differs from the model
   in structure (hysteresis, drift, carried creep) stays well inside it, a unit error (10×, 2.54×) or a
   marker that sees a fifth of the stroke does not.

A sign or scale is judged only on a measurement that moves: one that stays within the camera's noise of rest
while the model predicts motion (:func:`did_not_move`) is a robot that did not move (the high voltage off, the
amplifier unplugged, a dead zone or friction above the model's, the wrong body measured), not a wrong axis.
Such a trial is kept and learned from (a law raises the voltage from it); ``learn`` says so, and stops when it
repeats (:data:`STILL_STOP`).

Pure: arrays in, a reason out.  ``learn`` refuses an implausible trial (nothing is learned from it) and stops,
since replaying the same table cannot fix a setting; ``--resume`` continues once it is fixed, or with
``--accept-measurement`` learns from what the source gives.
"""

from __future__ import annotations

import math

import numpy as np

from host_ilc.robot.trajectory import DEFAULT_LIMIT_CM as LIMIT_CM

#: The measured-to-predicted scale a trial must show: 0.2× to 5×.
SCALE_BAND = (0.2, 5.0)
#: The predicted displacement's least range (cm) for the scale check: well above a camera's noise (~0.002 cm).
MIN_PREDICTED_CM = 0.02
#: Scales outside the band that are a length unit taken for another (mm and m against cm), within 15 %.
#: (Inches for cm, 2.54×, lie inside the band: this check cannot tell them from a stiffer robot.)
UNIT_FACTORS = (10.0, 0.1, 100.0, 0.01, 1000.0, 0.001)

#: A measurement within this many of the camera's σ of rest at every knot shows no motion (the largest of 500
#: knots' noise is about 3.4 σ; 5 σ is passed by chance once in some 3000 trials).
STILL_SIGMAS = 5.0
#: ... and within this, cm, whatever the noise (a noise-free or unknown camera): a micrometre, far below a stroke.
STILL_FLOOR_CM = 1e-4
#: Trials in a row that show no motion before ``learn`` stops: one may be a law's first small step, two are not.
STILL_STOP = 2

FIX_SCALE = "scale= (e.g. scale=0.1 for mm; Motive's Length Units set it in an export)"
FIX_POINT = "the points measured (natnet: x=, default the DEA's rim markers 5 and 6; csv: x=)"


def did_not_move(y: np.ndarray, predicted: np.ndarray | None, noise_cm: float | None) -> str | None:
    """Why the trial shows a robot that did not move where the model predicts it would, or None.

    ``y`` and ``predicted`` in cm at the knots; ``noise_cm`` the camera's σ (cm; None or 0: unknown or none).
    Still: every ``|y|`` within :data:`STILL_SIGMAS` σ (plus :data:`STILL_FLOOR_CM`) of rest while the prediction
    moves by at least :data:`MIN_PREDICTED_CM`."""
    if predicted is None:
        return None
    y = np.asarray(y, dtype=float)
    p = np.asarray(predicted, dtype=float)
    if p.shape != y.shape or not np.all(np.isfinite(p)) or np.ptp(p) < MIN_PREDICTED_CM or not np.all(np.isfinite(y)):
        return None
    sigma = noise_cm if noise_cm is not None and math.isfinite(noise_cm) and noise_cm > 0 else 0.0
    bound = STILL_SIGMAS * sigma + STILL_FLOOR_CM
    if float(np.max(np.abs(y))) > bound:
        return None
    return (
        f"the robot did not move: the measurement stays within {bound:.4f} cm of rest (the camera's noise, "
        f"σ {sigma:.4f} cm) where the model predicts {np.ptp(p):.4f} cm for the table played. The high voltage off, "
        "the amplifier unplugged or not enabled, a dead zone or friction above the model's, or the wrong body "
        "measured; the trial is kept (a law raises the voltage from it)"
    )


def implausible(
    y: np.ndarray,
    dt: float,
    predicted: np.ndarray | None = None,
    preroll_cm: float | None = None,
    limit_cm: float = LIMIT_CM,
    noise_cm: float | None = None,
) -> str | None:
    """Why ``y`` (cm at the knots, ``dt`` s apart) cannot be the DEA's displacement, or None.

    ``predicted`` is the model's displacement (cm) for the table played, at the same knots; ``preroll_cm`` the
    mean displacement filmed before knot 0 (None: no frames there); ``noise_cm`` the camera's σ (cm), below which
    a measurement is a robot that did not move (:func:`did_not_move`), never a wrong sign or scale."""
    y = np.asarray(y, dtype=float)
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        k = int(bad[0])
        return (
            f"the measurement is not a number at {bad.size} knot(s), the first knot {k} (t = {k * dt:.2f} s): the "
            "source gave NaN or infinity there. Keep the markers tracked through the trial, and check the source"
        )
    if preroll_cm is not None and math.isfinite(preroll_cm) and abs(preroll_cm) > limit_cm:
        return (
            f"before knot 0 the measurement reads {preroll_cm:+.3f} cm, further from zero than any stroke "
            f"({limit_cm:g} cm): it is a position, not the DEA's displacement from rest. Give zero=1 (subtract the "
            "value at knot 0), or measure the DEA itself: " + FIX_POINT
        )
    k = int(np.argmax(np.abs(y)))
    if abs(y[k]) > limit_cm:
        return (
            f"the measured displacement reaches {y[k]:+.3f} cm at knot {k} (t = {k * dt:.2f} s), beyond the "
            f"{limit_cm:g} cm any trajectory may ask of the DEA: check the units ({FIX_SCALE}), zero=, and " + FIX_POINT
        )
    if predicted is None:
        return None
    p = np.asarray(predicted, dtype=float)
    if p.shape != y.shape or not np.all(np.isfinite(p)) or np.ptp(p) < MIN_PREDICTED_CM:
        return None
    if did_not_move(y, p, noise_cm) is not None:
        return None  # no motion to judge a sign or a scale by
    scale = float(np.dot(y, p) / np.dot(p, p))
    lo, hi = SCALE_BAND
    if lo <= scale <= hi:
        return None
    head = (
        f"the measurement is {scale:+.3g}× what the model predicts for the table played (a plausible robot: "
        f"{lo:g}× to {hi:g}×; measured range {np.ptp(y):.4f} cm, predicted {np.ptp(p):.4f} cm): "
    )
    if scale < 0:
        return head + (
            "it moves the other way. An axis's sign (scale=-..., or diff(B,A,AXIS) for diff(A,B,AXIS)), or the "
            "wrong points: " + FIX_POINT
        )
    for factor in UNIT_FACTORS:
        if abs(math.log(scale / factor)) < math.log(1.15):
            return head + f"a unit error (a factor of {factor:.3g}: mm or m taken for cm?): {FIX_SCALE}"
    if scale < lo:
        return head + (
            "too little of the stroke is seen: a foot's or the body's marker instead of the DEA's rim (a holding "
            f"foot passes on only part of it), or the wrong rigid body: {FIX_POINT}"
        )
    return head + f"check the units ({FIX_SCALE}) and {FIX_POINT}"


__all__ = ["LIMIT_CM", "MIN_PREDICTED_CM", "SCALE_BAND", "STILL_STOP", "did_not_move", "implausible"]
