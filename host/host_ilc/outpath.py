"""Output paths checked before anything is written: a directory to write into, or a file to write.

A command checks its outputs when it starts (the CLI's argparse types call these), so a run directory that is a
file, a directory nobody may write in, or an output under a file is refused in one line that names the option
and the path, before a trial is played or a fit is run, instead of a traceback after the work is done.

The check is the one the write would make: the nearest directory that exists must be a directory, and a
temporary file must be creatable in it (this is what :mod:`host_ilc.atomic` does; ``os.access`` would answer
"writable" to root in an immutable directory).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from host_ilc.errors import HostILCError


class OutputPathError(HostILCError, OSError):
    """An output path cannot be written: it, or a directory above it, is a file, or its directory is read-only."""


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (``.`` at the end for a relative path)."""
    for candidate in (path, *path.parents):
        if candidate.exists() or candidate.is_symlink():
            return candidate
    return Path(".")


def _probe_writable(directory: Path, option: str, path: Path) -> None:
    """Create and remove a temporary file in ``directory``; an :class:`OutputPathError` naming ``option`` if not."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".host-ilc-probe.", dir=directory)
    except OSError as exc:
        where = f"{path}" if directory == path else f"{path} (in {directory})"
        raise OutputPathError(
            f"{option} {where}: cannot write in {directory} ({exc.strerror or exc}); choose a directory you may "
            f"write in, or fix its permissions (ls -ld {directory}; lsattr -d {directory} for an immutable one)"
        ) from None
    os.close(fd)
    os.unlink(tmp)


def check_output_dir(path: str | Path, option: str = "--out") -> Path:
    """``path`` as a directory to write into (created later if missing), or :class:`OutputPathError`.

    Parameters
    ----------
    path : str or Path
        The directory the command will create (with its parents) or write into.
    option : str
        The option that gave it, for the message (e.g. ``--run-dir``).
    """
    path = Path(path)
    existing = _nearest_existing(path)
    if existing == path and not path.is_dir():
        raise OutputPathError(
            f"{option} {path} is a file, not a directory: give {option} a directory (a new or an existing one), "
            "or move the file away"
        )
    if not existing.is_dir():
        raise OutputPathError(
            f"{option} {path}: {existing} is a file, so nothing can be created under it; give {option} a path "
            "outside it"
        )
    _probe_writable(existing, option, path)
    return path


def check_output_file(path: str | Path, option: str = "--out") -> Path:
    """``path`` as a file to write (replaced atomically if it exists), or :class:`OutputPathError`.

    Parameters
    ----------
    path : str or Path
        The file the command will write (its directory is created if missing).
    option : str
        The option that gave it, for the message.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(
            f"{option} {path} is a directory; give {option} a file name, e.g. {path / 'out'}{path.suffix}"
        )
    existing = _nearest_existing(path.parent)
    if not existing.is_dir():
        raise OutputPathError(
            f"{option} {path}: {existing} is a file, so {path.name} cannot be written under it; give {option} a "
            "path outside it"
        )
    _probe_writable(existing, option, path)
    return path
