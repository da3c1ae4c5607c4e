"""The ``host-ilc`` command line: a thin layer over the library, one module per command.

:mod:`~host_ilc.cli.main` holds the top-level parser and the list of commands; each command module
(``simulate``, ``analyze``, ``info``, ``ports``, ``plan``, ``sim_device``, ``learn``, ``crawl``, ``identify``, ``report``, ``emulate``,
``firmware``, ``config``, ``protocol``, ``plant``) holds that command's parser and handler; :mod:`~host_ilc.cli.common`
what they share; :mod:`~host_ilc.cli.argtypes` the argument types of output paths and baud rates, checked at start;
:mod:`~host_ilc.cli.progress` the terminal's progress and status lines;
:mod:`~host_ilc.cli.console` what ``learn`` prints around its trials; :mod:`~host_ilc.cli.live` the ``--live``
options and the live view served while a command runs.

May import every room of host_ilc; nothing imports it. Command modules import only the standard library at
module level, and the library where a command runs.
"""

from host_ilc.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
