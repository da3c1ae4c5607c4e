"""argparse types for what a command writes to and the link it opens: checked when the command starts.

Standard library only at import time (as every module of :mod:`host_ilc.cli`).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _checked_path(check_name: str, option: str, kind: str):
    """An argparse type that runs :mod:`host_ilc.outpath`'s ``check_name`` on the value of ``option``."""

    def parse(text: str) -> Path:
        from host_ilc import outpath

        try:
            return getattr(outpath, check_name)(text, option)
        except outpath.OutputPathError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f"{option} ")) from None

    parse.__name__ = kind
    return parse


def output_dir(option: str):
    """An argparse type: a directory to write into, checked when the command starts (before any trial)."""
    return _checked_path("check_output_dir", option, "directory")


def output_file(option: str):
    """An argparse type: a file to write, checked when the command starts (before any trial)."""
    return _checked_path("check_output_file", option, "file")


#: the baud rates a generated firmware can be made for ([board] baud in the robot configuration)
BAUD_RANGE = (1200, 250_000)


def baud_rate(text: str) -> int:
    """An argparse type: a baud rate the firmware can run at (the range ``[board] baud`` allows)."""
    lo, hi = BAUD_RANGE
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of baud, e.g. 250000") from None
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(
            f"{value} baud is outside {lo}..{hi}, the rates a generated firmware runs at; use the configuration's "
            "[board] baud (250000 by default)"
        )
    return value
