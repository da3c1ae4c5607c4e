"""The built-in step reference ``crawl`` learns when it is given no learn run.

One expand/contract cycle: ``y(t) = A·sin²(π·t/T)`` with ``A`` = :data:`STEP_CM` and ``T`` =
:data:`STEP_S`.  On the default plant its floor is about 39 % MAER (``host-ilc plan``): the DEA creeps
slowly and its friction holds it back on the way down (at 0 V it sticks about 0.03 cm before rest), so the
learned step expands by about 0.1 cm and comes most of the way back; what crawling needs is a repeatable
stroke, which the learned LUT gives, and ``crawl`` measures the stroke it really makes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from host_ilc.atomic import write_csv

#: The step's stroke (cm) and length (s).
STEP_CM = 0.1
STEP_S = 6.0


def step_reference(knot_rate_hz: float = 25.0) -> tuple[np.ndarray, np.ndarray]:
    """``(t s, y cm)`` of the step on the knot grid."""
    t = np.arange(int(round(STEP_S * knot_rate_hz)) + 1) / knot_rate_hz
    return t, STEP_CM * np.sin(np.pi * t / STEP_S) ** 2


def write_step_reference(path: str | Path) -> Path:
    """Write the step as a ``t,y`` CSV that ``learn --trajectory`` reads."""
    t, y = step_reference()
    write_csv(path, {"t": t, "y": y}, fmt="%.10g")
    return Path(path)
