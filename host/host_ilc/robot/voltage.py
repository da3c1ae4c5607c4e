"""Between the virtual input and the voltage (paper eq. 7, 14 and 16).

The learning happens in the virtual input ``u`` (cm/s²).  The voltage that
realises it, given the displacement ``x`` (cm) and velocity ``ẋ`` (cm/s), is
eq. 16::

    V = sqrt((u·m̃ + ζ·sign(ẋ)) / (α·x + β))

and the inverse is eq. 14: ``u = (V²·(α·x + β) − ζ·sign(ẋ)) / m̃``, with
``F_active = (α·x + β)·V² ≥ 0``.  ``m̃`` is in N·s²/cm (:mod:`host_ilc.robot.units`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host_ilc.robot.params import DEAParams


@dataclass(frozen=True)
class VoltageCommand:
    """Voltage from eq. 16, clamped, with what the clamping did.

    Attributes
    ----------
    volts : ndarray
        Voltage in kV, always within ``[0, v_max]``.
    clamped_high : int
        Samples where eq. 16 asked for more than ``v_max``.
    no_force : int
        Samples where eq. 16 asked for a negative force (numerator < 0) or
        where the actuator cannot push (α·x + β ≤ 0) although a force was
        asked for: V = 0 there.  A request for exactly zero force is met
        exactly by V = 0 and not counted.
    """

    volts: np.ndarray
    clamped_high: int
    no_force: int


def virtual_to_voltage(u: np.ndarray, x: np.ndarray, xdot: np.ndarray, p: DEAParams) -> VoltageCommand:
    """Eq. 16 with the previous trial's measured ``x`` (cm) and ``ẋ`` (cm/s), clamped to [0, v_max].

    Parameters
    ----------
    u : ndarray
        Virtual input in cm/s².
    x, xdot : ndarray
        Displacement (cm) and velocity (cm/s) measured in the previous trial
        (zeros before the first trial: the robot at rest).
    p : DEAParams
        Plant parameters.
    """
    u = np.asarray(u, dtype=float)
    num = u * p.mass_model + p.zeta * np.sign(xdot)
    den = p.alpha * np.asarray(x, dtype=float) + p.beta
    push = (num > 0) & (den > 0)
    v2 = np.zeros_like(u)
    v2[push] = num[push] / den[push]
    volts = np.sqrt(v2)
    high = volts > p.v_max
    volts = np.minimum(volts, p.v_max)
    return VoltageCommand(volts, int(np.count_nonzero(high)), int(np.count_nonzero(~push & (num != 0))))


def active_force(volts: np.ndarray, x: np.ndarray, p: DEAParams) -> np.ndarray:
    """Eq. 5: ``F_active = max((α·x + β)·V², 0)`` in N."""
    return np.maximum((p.alpha * np.asarray(x) + p.beta) * np.asarray(volts) ** 2, 0.0)


def voltage_to_virtual(volts: np.ndarray, x: np.ndarray, xdot: np.ndarray, p: DEAParams) -> np.ndarray:
    """Eq. 14: the virtual input (cm/s²) that a voltage produces at (x, ẋ)."""
    return (active_force(volts, x, p) - p.zeta * np.sign(xdot)) / p.mass_model
