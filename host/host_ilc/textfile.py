"""Reading the user's text files (robot configurations, plants, trajectories): UTF-8, with errors that name
the file and say how to fix it, never a traceback (a binary or UTF-16 file, a TOML nested too deeply)."""

from __future__ import annotations

import tomllib
from pathlib import Path


def read_text(path: str | Path, error: type[Exception], what: str) -> str:
    """The UTF-8 text of ``path`` (a BOM is dropped); ``error`` (a host-ilc error class) if it is not text.

    ``FileNotFoundError`` and other ``OSError`` pass through: the caller knows what a missing file means.
    """
    path = Path(path)
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
            hint = "it is UTF-16 (a BOM says so): save it as UTF-8"
        elif b"\x00" in data[:4096]:
            hint = "it looks like a binary file, not text: give the text file"
        else:
            hint = "save it as UTF-8"
        raise error(
            f"{path}: the {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); {hint}"
        ) from None


def parse_toml(text: str, path: str | Path, error: type[Exception], what: str) -> dict:
    """``text`` parsed as TOML; ``error`` naming ``path`` for a syntax error or absurd nesting."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML ({exc}); fix the syntax at the line given") from None
    except RecursionError:
        raise error(
            f"{path}: arrays or tables nested too deeply to read; a {what} is only a few levels deep (see the "
            "examples), so this is not one"
        ) from None
