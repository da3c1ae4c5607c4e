"""``--live``: the options that serve a run's live view (``learn``, ``identify``; ``crawl`` can add them the same
way), and the context that serves it while the run goes on (:mod:`host_ilc.lab.live`).

Standard library only at import time (see :mod:`host_ilc.cli.common`).
"""

from __future__ import annotations

import contextlib
import sys

DEFAULT_ADDRESS = "127.0.0.1:8765"  # host_ilc.lab.live.DEFAULT_ADDRESS (not imported: the parser stays light)


def add_live_options(parser) -> None:
    """``--live [HOST:PORT]`` and ``--live-allow-remote``."""
    parser.add_argument(
        "--live",
        nargs="?",
        const=DEFAULT_ADDRESS,
        default=None,
        metavar="HOST:PORT",
        help=f"serve a live view of the run on a local web page (the trial as it plays, the MAER by ITN, an Abort "
        f"button that does what Ctrl-C does); the terminal prints its URL with the run's token (default: off; "
        f"--live alone serves {DEFAULT_ADDRESS}; port 0 takes a free one)",
    )
    parser.add_argument(
        "--live-allow-remote",
        action="store_true",
        help="let --live listen on an address other than the loopback (a warning says what that exposes)",
    )


@contextlib.contextmanager
def live_view(args, say):
    """The hub to feed while the run goes on, served at ``args.live``; None without ``--live``."""
    if getattr(args, "live", None) is None:
        yield None
        return
    from host_ilc.lab.live import LiveHub, LiveServer, parse_address

    host, port = parse_address(args.live)
    hub = LiveHub()
    server = LiveServer(hub, host, port, allow_remote=args.live_allow_remote)
    if server.warning:
        print(server.warning, file=sys.stderr, flush=True)
    say(f"live view: {server.url}")
    say("  (its Abort button does what Ctrl-C does here)")
    try:
        yield hub
    finally:
        server.close()


def abortable_ask(hub, stdin=None, stderr=None):
    """``ask`` (the operator's Enter before a trial, ``--prompt``): the question on stderr (stdout is ``--json``'s
    alone), the answer a line of stdin, polled so that the live view's Abort (``hub``, may be None) ends the
    wait as Ctrl-C does. A stdin that closes while it waits ends the run as Ctrl-C would (it can be resumed)."""

    def prompt(text: str) -> str:
        out = stderr or sys.stderr
        print(text, end="", file=out, flush=True)
        line = _read_line(stdin or sys.stdin, hub)
        if line == "":
            print(file=out, flush=True)
            raise KeyboardInterrupt("stdin closed while waiting for Enter")
        return line

    return prompt


def _read_line(stdin, hub) -> str:
    """The next line on ``stdin`` ("" at its end), polled so that the live view's Abort (``hub``, may be None)
    ends the wait as Ctrl-C does (:func:`host_ilc.portable.read_line`: a Windows console too)."""
    from host_ilc.portable import read_line

    while True:
        if hub is not None:
            hub.check_abort()
        line = read_line(stdin, 0.2)
        if line is not None:
            return line


def hand(source, link, hub, settings: dict | None = None, stdin=None):
    """Who puts the robot back before a run (``--start hand``): the person at the robot, asked on the terminal
    (on stderr: stdout may be ``--json``'s); None for a pose source with a simulated hand of its own
    (``sim://``, ``emu://``: ``crawl`` uses its ``place``) or without a terminal, which a crawl whose
    ``settings`` need it (``start`` hand, more than one run) refuses before it plays anything."""
    from host_ilc.errors import HostILCError

    stdin = stdin or sys.stdin
    if hasattr(source, "place"):
        return None  # crawl() puts it back with source.place
    if not stdin.isatty():
        if settings and settings.get("start") == "hand" and settings.get("runs", 1) > 1:
            raise HostILCError(
                "--start hand (the default) has someone put the robot back at its start before each run, asked on "
                "the terminal, and stdin is not a terminal: run crawl in a terminal, or give --start walk "
                "(walked back, the heading as the last run left it)"
            )
        return None

    def person(p) -> None:
        text = f"run {p.run}: put the robot back at its start: {p.describe()}"
        if hub is not None:  # the page says what the terminal waits for
            hub.banner("info", f"{text}; the terminal waits for Enter")
        print(f"{text}. Press Enter when it is there ", end="", file=sys.stderr, flush=True)
        try:
            if _read_line(stdin, hub) == "":
                from host_ilc.lab.crawl_start import StartError

                raise StartError(
                    f"run {p.run}: stdin closed while waiting for the robot to be put back at its start; "
                    "continue with --resume (in a terminal), or with --resume --start walk"
                )
        finally:
            if hub is not None:
                hub.banner(None)

    return person
