"""Learning laws: pure functions of arrays (no I/O).

Every law implements :class:`~host_ilc.laws.base.LearningLaw`: given the
input played in trial k and the error measured in it, return the input of
trial k+1.  Laws also expose their lifted learning operator so that
:mod:`host_ilc.analysis` can predict convergence before a single trial runs.
"""

from .base import LearningLaw
from .d2 import D2Law, second_difference

LAWS = {"d2": D2Law}

__all__ = ["LAWS", "D2Law", "LearningLaw", "make_law", "second_difference"]


def make_law(name: str, gain: float, dt: float) -> LearningLaw:
    """Build a law by its CLI name."""
    from ..errors import LawError

    try:
        cls = LAWS[name]
    except KeyError:
        raise LawError(f"unknown law {name!r}; choose one of: {', '.join(sorted(LAWS))}.") from None
    return cls(gain=gain, dt=dt)
