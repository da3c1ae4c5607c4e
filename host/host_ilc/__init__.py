"""host-ilc: iterative learning control for DEA soft crawling robots.

Modules are small and named by concept: :mod:`~host_ilc.units` (the one place
units are converted), :mod:`~host_ilc.params` (plant parameters),
:mod:`~host_ilc.model` (state space, eq. 10–12), :mod:`~host_ilc.plant`
(nonlinear voltage-driven plant), :mod:`~host_ilc.trajectory`,
:mod:`~host_ilc.laws`, :mod:`~host_ilc.lifted`, :mod:`~host_ilc.analysis`,
:mod:`~host_ilc.simulate` and :mod:`~host_ilc.cli`.
"""

__version__ = "0.1.0"


def version_info() -> tuple[int, int, int]:
    """(major, minor, patch) of this host-ilc, as the firmware reports it in HELLO."""
    parts = (__version__.split(".") + ["0", "0"])[:3]
    return tuple(int(part) for part in parts)  # type: ignore[return-value]
