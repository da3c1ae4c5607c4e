"""The ``host-ilc`` entry point: the top-level parser and the dispatch to one module per command.

Each command lives in its own module of :mod:`host_ilc.cli` with ``HELP`` (its line in ``host-ilc --help``),
``register(sub)`` (its parser, with ``set_defaults(func=...)``) and its handler. Adding a command touches that
one module and the :data:`COMMANDS` list below.

Only the parser of the command being run is built: ``host-ilc --version`` and ``host-ilc --help`` import no
numpy, scipy or matplotlib (the command modules are standard library at import time; what a command needs from
the library it imports when it runs).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from host_ilc._version import __version__
from host_ilc.cli.common import EPILOG
from host_ilc.errors import HostILCError

#: (command, its module under host_ilc.cli, its line in ``host-ilc --help``), in the order the help lists them.
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("simulate", "simulate", "learn a trajectory trial by trial on the simulated robot"),
    ("analyze", "analyze", "predict whether a law converges on a plant: spectral radius, 2-norm, frequency test"),
    ("info", "info", "handshake with a device and print what it reports (and its clock offset and drift)"),
    ("ports", "ports", "list the serial ports, marking the likely UNOs and possible clones"),
    ("sim-device", "sim_device", "serve the simulated UNO and robot on a pseudo-terminal"),
    ("plan", "plan", "the best LUT for a trajectory on a plant: the floor no learning can beat, and why"),
    ("learn", "learn", "learn the voltage trial by trial on a device (hardware in the loop)"),
    ("crawl", "crawl", "walk a path on the floor with the learned step, learning it from run to run"),
    ("identify", "identify", "fit the DEA model to recorded trials (system identification)"),
    ("report", "report", "MAER table and figures of a learning run"),
    ("emulate", "emulate", "run the generated firmware cycle-accurately in simavr on a pseudo-terminal"),
    ("firmware", "firmware", "the UNO firmware from a robot configuration: generate, build, flash"),
    ("config", "config", "robot configurations: init (write a commented starting configuration)"),
    ("protocol", "protocol", "the trial protocol: header (render the firmware's protocol.h)"),
    ("plant", "plant", "plant parameter files: show (print one as TOML), check (validate one)"),
)
_HELP = {name: help_line for name, _module, help_line in COMMANDS}


class Parser(argparse.ArgumentParser):
    """The parser of ``host-ilc`` and of every command (sub-parsers take their parent's class).

    A usage error prints its one-line message first (``host-ilc learn: error: ...``), a near name for a
    mistyped choice, and where the options are listed, instead of the usage block with the message under it;
    the exit status stays 2.
    """

    def error(self, message: str):
        hint = _near_choice(message) or _near_option(message, list(self._option_string_actions))
        where = "the commands" if " " not in self.prog else "the actions" if self._subparsers else "the options"
        self.exit(2, f"{self.prog}: error: {message}{hint}\n({self.prog} --help for {where})\n")


def _near_choice(message: str) -> str:
    """``; did you mean 'learn'?`` for argparse's "invalid choice: 'lern' (choose from ...)", else ``""``."""
    import difflib
    import re

    match = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)$", message)
    if match is None:
        return ""
    choices = re.findall(r"'([^']*)'", match.group(2))
    near = difflib.get_close_matches(match.group(1), choices, n=1, cutoff=0.6)
    return f"; did you mean {near[0]!r}?" if near else ""


def _near_option(message: str, options: list[str]) -> str:
    """``; did you mean --trials?`` for argparse's "unrecognized arguments: --trails 3" where a long option of
    the command is near the first unknown one, else ``""``."""
    import difflib
    import re

    match = re.match(r"unrecognized arguments: (.*)$", message)
    if match is None:
        return ""
    for word in match.group(1).split():
        if word.startswith("--"):
            name = word.split("=", 1)[0]
            near = difflib.get_close_matches(name, [o for o in options if o.startswith("--")], n=1, cutoff=0.6)
            return f"; did you mean {near[0]}?" if near else ""
    return ""


class _Subcommands:
    """``add_parser`` for a command module's ``register``: the help line comes from :data:`COMMANDS`."""

    def __init__(self, sub):
        self._sub = sub

    def add_parser(self, name, **kwargs):
        kwargs.setdefault("help", _HELP[name])
        return self._sub.add_parser(name, **kwargs)


#: ``build_parser(ALL)``: every command's options (the default).
ALL = "*"


def build_parser(command: str | None = ALL) -> argparse.ArgumentParser:
    """The ``host-ilc`` parser with every command's options, or only ``command``'s (None: none of them).

    The commands not built are still listed, with their help line, so ``--help`` and the error for an unknown
    command read the same either way.
    """
    parser = Parser(
        prog="host-ilc",
        description="Iterative learning control for DEA soft crawling robots (Chi et al.), from model to hardware.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"host-ilc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, module, help_line in COMMANDS:
        if command in (ALL, name):
            importlib.import_module(f"host_ilc.cli.{module}").register(_Subcommands(sub))
        else:
            sub.add_parser(name, help=help_line)
    return parser


def _command_in(argv: list[str]) -> str | None:
    """The command ``argv`` names (its first word that is not an option), if it is one of :data:`COMMANDS`."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in _HELP else None
    return None


def main(argv: list[str] | None = None) -> int:
    """Run ``host-ilc`` with ``argv`` (default: the process's); returns the exit status (2: bad input)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_in(argv)
    parser = build_parser(command)
    args, extra = parser.parse_known_args(argv)
    if extra:  # name the command whose options they are not: "host-ilc learn: error: unrecognized arguments"
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[args.command]
        sub.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return args.func(args)
    except HostILCError as exc:
        print(f"host-ilc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("host-ilc: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a file or directory the checks at the start could not foresee (e.g. a full disk)
        print(f"host-ilc: error: {_os_error_line(exc)}", file=sys.stderr)
        return 2


def _os_error_line(exc: OSError) -> str:
    """One line for an :class:`OSError` the command did not turn into its own message: the path and the cause."""
    import errno

    where = " -> ".join(str(name) for name in (exc.filename, exc.filename2) if name is not None)
    cause = exc.strerror or str(exc)
    advice = {
        errno.EACCES: "fix the permissions or choose another path",
        errno.EPERM: "fix the permissions (or the immutable flag: lsattr) or choose another path",
        errno.ENOTDIR: "a part of the path is a file: choose a path outside it",
        errno.EEXIST: "a file is in the way: choose another path or move it",
        errno.ENOSPC: "free some disk space; a run continues with --resume",
        errno.EROFS: "the file system is read-only: choose another path",
    }.get(exc.errno, "check the path and try again")
    return f"{where + ': ' if where else ''}{cause} ({type(exc).__name__}); {advice}"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
