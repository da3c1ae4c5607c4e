"""Plant mismatch: draws of a "true" robot around a nominal model."""

from __future__ import annotations

import numpy as np

from host_ilc.errors import ParameterError
from host_ilc.robot.params import REQUIRED_KEYS, DEAParams


def draw_mismatch(params: DEAParams, fraction: float, rng: np.random.Generator, max_tries: int = 100) -> DEAParams:
    """A robot whose every parameter is the nominal one scaled by a factor drawn uniformly in [1−F, 1+F].

    The parameters are ``m, zeta, k, alpha, beta, k1..k3, c1..c3``,
    independently.  A draw that breaks the creep ordering c1/k1 < c2/k2 <
    c3/k3 is not a valid robot and is drawn again (never needed for
    F ≤ 0.3 with Table 1's time constants).

    Raises
    ------
    ParameterError
        For F outside [0, 1), or when no valid draw is found.
    """
    if not (0 <= fraction < 1):
        raise ParameterError(f"mismatch {fraction!r} must be in [0, 1), e.g. --mismatch 0.3 for ±30 %")
    for _ in range(max_tries):
        factors = rng.uniform(1 - fraction, 1 + fraction, size=len(REQUIRED_KEYS))
        try:
            return params.replace(
                **{key: getattr(params, key) * f for key, f in zip(REQUIRED_KEYS, factors, strict=True)},
                name=f"{params.label} ±{fraction:g} draw",
            )
        except ParameterError:
            continue
    raise ParameterError(f"no valid robot found within ±{fraction:g} of {params.label} in {max_tries} draws")
