"""Domain exceptions.

Every exception host-ilc raises on bad input subclasses a builtin (mostly
:class:`ValueError`) so that callers may catch either.  Messages name the
offending item (file, key, time, sample) and say how to fix it; the CLI
prints them without a traceback.
"""

from __future__ import annotations


class HostILCError(Exception):
    """Base class of every host-ilc error that is the user's to fix."""


class ParameterError(HostILCError, ValueError):
    """A plant parameter is missing, malformed or physically inconsistent."""


class VoltageDriveError(ParameterError):
    """A parameter set cannot be driven with voltage (no stable operating point)."""


class TrajectoryError(HostILCError, ValueError):
    """A reference trajectory is malformed or outside the robot's limits."""


class LawError(HostILCError, ValueError):
    """A learning-law setting (gain, filter, weight) is invalid."""


class AnalysisError(HostILCError, ValueError):
    """An analysis request cannot be carried out as asked."""
