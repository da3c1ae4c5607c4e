"""host-ilc: iterative learning control for DEA soft crawling robots (after Chi et al.).

The package is laid out by concern, and data flows one way through it::

    robot configuration -> firmware generator -> the UNO's firmware
    trajectory + law -> LUT -> link -> device -> measurement -> law

Rooms, lowest first (a room imports only the rooms before it; ``tests/test_layers.py`` keeps it so):

- :mod:`host_ilc.errors`, :mod:`host_ilc.atomic`, :mod:`host_ilc.outpath`, :mod:`host_ilc.textfile`, :mod:`host_ilc.cache`,
  :mod:`host_ilc.portable`: the base (domain exceptions, atomic file writes, output paths checked at start, reading the
  user's text files, where host-side builds are cached, what differs between Linux and Windows);
- :mod:`host_ilc.protocol`: the trial protocol, defined once (rendered into the firmware's C);
- :mod:`host_ilc.robot`: units, plant parameters, the DEA model, the voltage-driven plant, trajectories;
- :mod:`host_ilc.learning`: the learning laws and what serves them (lifted forms, analysis, filters, ...);
- :mod:`host_ilc.firmware`: the robot configuration, code generation from ``templates/``, the build;
- :mod:`host_ilc.device`: the link to a device, clock sync, and the devices that stand in for a UNO
  (simulated, native C core, emulated ELF);
- :mod:`host_ilc.lab`: the experiment at the robot (one trial, measurement, learn, identify, runs, reports);
- :mod:`host_ilc.cli`: the ``host-ilc`` command line, one module per command.

``docs/architecture.md`` describes the same picture in words. Importing :mod:`host_ilc` is light: the
names a script needs are listed below and imported on first use.

=====================  ======================================================================
name                   what it is
=====================  ======================================================================
``DEAParams``          plant parameters (:mod:`host_ilc.robot.params`)
``StateSpace``         the linear model, eq. 6–12 (:mod:`host_ilc.robot.model`)
``VoltagePlant``       the nonlinear voltage-driven plant (:mod:`host_ilc.robot.plant`)
``load_trajectory``    the paper's S or M, or a ``t,y`` CSV (:mod:`host_ilc.robot.trajectory`)
``make_law``           a learning law by name (:mod:`host_ilc.learning.laws`)
``simulate``           learning on the simulated robot (:mod:`host_ilc.learning.simulate`)
``analyze``            convergence analysis of a law (:mod:`host_ilc.learning.analysis`)
``maer``               the paper's metric, e_max / y_d,max (:mod:`host_ilc.learning.metrics`)
``RobotConfig``        the robot configuration the firmware is made from (:mod:`host_ilc.firmware.robotconfig`)
``Link``               the protocol link to a device or URL (:mod:`host_ilc.device.link`)
``learn``              the trial-by-trial loop on a device (:mod:`host_ilc.lab.learn`)
``LearnSettings``      learn's settings (:mod:`host_ilc.lab.learn`)
``Plan``               a learning run's grid, law and LUT plan (:mod:`host_ilc.lab.learn`)
``run_meta``           a run's metadata for ``RunDir.create`` (:mod:`host_ilc.lab.learn`)
``open_source``        a measurement source by ``--mocap`` spec (:mod:`host_ilc.measurement.sources`)
``RunDir``             a run directory (:mod:`host_ilc.lab.rundir`)
``RunReport``          a run's MAER table and figures (:mod:`host_ilc.lab.report`)
``HostILCError``       the base of every error that is the user's to fix (:mod:`host_ilc.errors`)
=====================  ======================================================================

The module names of 0.1 (``host_ilc.link``, ``host_ilc.params``, ...) still import, with a
``DeprecationWarning``, until 0.3 (``CHANGELOG.md``).
"""

from host_ilc import _compat
from host_ilc._version import __version__, version_info

#: name -> the module it lives in (imported on first access).
_EXPORTS = {
    "DEAParams": "host_ilc.robot.params",
    "StateSpace": "host_ilc.robot.model",
    "VoltagePlant": "host_ilc.robot.plant",
    "make_law": "host_ilc.learning.laws",
    "simulate": "host_ilc.learning.simulate",
    "analyze": "host_ilc.learning.analysis",
    "maer": "host_ilc.learning.metrics",
    "RobotConfig": "host_ilc.firmware.robotconfig",
    "Link": "host_ilc.device.link",
    "learn": "host_ilc.lab.learn",
    "LearnSettings": "host_ilc.lab.learn",
    "Plan": "host_ilc.lab.learn",
    "run_meta": "host_ilc.lab.learn",
    "open_source": "host_ilc.measurement.sources",
    "RunDir": "host_ilc.lab.rundir",
    "RunReport": "host_ilc.lab.report",
    "HostILCError": "host_ilc.errors",
}
_RENAMED = {"load_trajectory": ("host_ilc.robot.trajectory", "load")}

__all__ = ["__version__", "version_info", *_EXPORTS, *_RENAMED]


def __getattr__(name: str):
    import importlib

    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    elif name in _RENAMED:
        module, attr = _RENAMED[name]
        value = getattr(importlib.import_module(module), attr)
    else:
        raise AttributeError(f"module 'host_ilc' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


_compat.install()
