"""Voltage constraints: every voltage a law produces passes through :func:`VoltageLimits.project`.

Three constraints, in kV and kV/s:

* the amplifier's range ``0 ≤ V ≤ v_max`` (never above Vmax, whatever the law asks);
* the **minimum actuation voltage**: between 0 and ``v_min`` the DEA does
  not move (friction holds it), so such a voltage only heats the membrane;
  values there are projected onto the nearer of 0 and ``v_min``;
* a **slew-rate limit** ``|V[j+1] − V[j]| ≤ slew·dt`` above ``v_min``, which
  protects the membrane from steep edges.  Jumps between 0 and ``v_min``
  (crossing the dead band) are allowed; everything else is limited by
  lowering voltages only (a forward and a backward pass), so enforcing the
  slew limit can never raise a voltage.

The projection is idempotent and every output satisfies all three
constraints (property-tested with hypothesis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host_ilc.errors import LawError
from host_ilc.robot.params import DEAParams


@dataclass(frozen=True)
class VoltageLimits:
    """Limits of the voltage sent to the amplifier.

    Attributes
    ----------
    v_max : float
        Highest voltage, kV.
    v_min : float
        Minimum actuation voltage, kV (0 disables the dead band).
    slew_kv_per_s : float or None
        Largest rate of change above ``v_min``, kV/s; None for no limit.
    """

    v_max: float
    v_min: float = 0.0
    slew_kv_per_s: float | None = None

    def __post_init__(self) -> None:
        if not (self.v_max > 0 and math.isfinite(self.v_max)):
            raise LawError(f"v_max = {self.v_max!r} kV must be a positive number")
        if not (0 <= self.v_min < self.v_max):
            raise LawError(f"v_min = {self.v_min!r} kV must lie in [0, v_max = {self.v_max} kV)")
        if self.slew_kv_per_s is not None and not (self.slew_kv_per_s > 0 and math.isfinite(self.slew_kv_per_s)):
            raise LawError(f"slew limit {self.slew_kv_per_s!r} kV/s must be a positive number (or none)")

    @classmethod
    def from_params(cls, params: DEAParams, slew_kv_per_s: float | None = None) -> VoltageLimits:
        return cls(params.v_max, params.v_min, slew_kv_per_s)

    def project(self, volts: np.ndarray, dt: float) -> np.ndarray:
        """The constrained voltage sequence (kV) closest to ``volts`` under the rules above."""
        v = np.nan_to_num(np.asarray(volts, dtype=float), nan=0.0, posinf=self.v_max, neginf=0.0)
        v = np.clip(v, 0.0, self.v_max)
        if self.v_min > 0:
            dead = (v > 0) & (v < self.v_min)
            v[dead] = np.where(v[dead] >= 0.5 * self.v_min, self.v_min, 0.0)
        if self.slew_kv_per_s is not None:
            v = _limit_slew(v, self.slew_kv_per_s * dt, self.v_min)
        return v

    def violations(self, volts: np.ndarray, dt: float, tol: float = 1e-9) -> list[str]:
        """Human-readable list of violated constraints (empty when all hold)."""
        v = np.asarray(volts, dtype=float)
        out = []
        if np.any(~np.isfinite(v)):
            out.append("non-finite voltage")
        if np.any(v < -tol) or np.any(v > self.v_max + tol):
            out.append(f"voltage outside [0, {self.v_max}] kV")
        if self.v_min > 0 and np.any((v > tol) & (v < self.v_min - tol)):
            out.append(f"voltage inside the dead band (0, {self.v_min}) kV")
        if self.slew_kv_per_s is not None and v.size > 1:
            eff = np.maximum(v, self.v_min)  # 0 and v_min are one level: crossing the dead band is free
            if np.any(np.abs(np.diff(eff)) > self.slew_kv_per_s * dt + tol):
                out.append(f"slew above {self.slew_kv_per_s} kV/s")
        return out


def _limit_slew(v: np.ndarray, step: float, v_min: float) -> np.ndarray:
    """Lower values (never raise them) until |Δ max(V, v_min)| ≤ step between neighbours."""
    v = v.copy()
    eff = np.maximum(v, v_min)
    n = v.size
    for j in range(1, n):  # rising edges
        if eff[j] > eff[j - 1] + step:
            eff[j] = eff[j - 1] + step
            v[j] = eff[j]
    for j in range(n - 2, -1, -1):  # falling edges
        if eff[j] > eff[j + 1] + step:
            eff[j] = eff[j + 1] + step
            v[j] = eff[j]
    return v
