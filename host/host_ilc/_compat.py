"""The module names of host-ilc 0.1, kept for one release (removed in 0.3).

0.2 laid the package out by concern (see ``docs/architecture.md``); ``host_ilc.link`` became
``host_ilc.device.link`` and so on (:data:`MOVED`). A script that imports an old name still works: it gets
a module that forwards to the new one (the same functions and classes, not copies) and a
:class:`DeprecationWarning` naming the new place. Nothing here is imported by host-ilc's own code.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings

#: old module under host_ilc (0.1) -> its module under host_ilc (0.2). Submodules follow their package
#: (host_ilc.laws.d2 -> host_ilc.learning.laws.d2).
MOVED: dict[str, str] = {
    "units": "robot.units",
    "params": "robot.params",
    "presets": "robot.presets",
    "model": "robot.model",
    "plant": "robot.plant",
    "voltage": "robot.voltage",
    "trajectory": "robot.trajectory",
    "laws": "learning.laws",
    "lifted": "learning.lifted",
    "analysis": "learning.analysis",
    "constraints": "learning.constraints",
    "filters": "learning.filters",
    "robustness": "learning.robustness",
    "simulate": "learning.simulate",
    "metrics": "learning.metrics",
    "robotconfig": "firmware.robotconfig",
    "codegen": "firmware.codegen",
    "firmware_build": "firmware.build",
    "link": "device.link",
    "clocksync": "device.clocksync",
    "simdevice": "device.simdevice",
    "emulator": "device.emulator",
    "native": "device.native",
    "trial": "lab.trial",
    "measure": "measurement.sources",
    "learn": "lab.learn",
    "rundir": "lab.rundir",
    "idrun": "lab.idrun",
    "identify": "learning.identify",
    "excitation": "lab.excitation",
    "report": "lab.report",
    "plotting": "lab.plotting",
    "progress": "cli.progress",
}


def new_name(old: str) -> str | None:
    """The 0.2 name of the 0.1 module ``old`` (``host_ilc.link`` -> ``host_ilc.device.link``), or None."""
    prefix = "host_ilc."
    if not old.startswith(prefix):
        return None
    head, dot, tail = old[len(prefix) :].partition(".")
    if head not in MOVED:
        return None
    return prefix + MOVED[head] + dot + tail


class _Forward(importlib.abc.Loader):
    """Makes the old module a forwarder to the new one, with a DeprecationWarning at the importer's line."""

    def __init__(self, new: str):
        self.new = new

    def create_module(self, spec):
        return None

    def exec_module(self, module) -> None:
        target = importlib.import_module(self.new)
        warnings.warn(
            f"{module.__name__} moved to {self.new} in host-ilc 0.2; import it from there "
            "(the old name is removed in 0.3)",
            DeprecationWarning,
            stacklevel=2,  # importlib's own frames are skipped: this points at the import statement
        )
        module.__dict__.update(
            {k: v for k, v in vars(target).items() if not k.startswith("__") or k in ("__all__", "__doc__")}
        )
        module.__getattr__ = lambda name: getattr(target, name)


class _Finder(importlib.abc.MetaPathFinder):
    """Finds the 0.1 names (after every real finder has looked: a real module always wins)."""

    def find_spec(self, fullname, path, target=None):
        new = new_name(fullname)
        if new is None:
            return None
        real = importlib.util.find_spec(new)
        if real is None:
            return None
        return importlib.machinery.ModuleSpec(
            fullname, _Forward(new), is_package=real.submodule_search_locations is not None
        )


def install() -> None:
    """Put the finder for the 0.1 names on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
