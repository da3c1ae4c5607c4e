"""Atomic file writes: a reader (or a crash) never sees a half-written file."""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy is imported where a CSV is written: importing this module stays light
    import numpy as np


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename): e.g. a figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        if hasattr(os, "fchmod"):  # POSIX (Windows has no modes to widen)
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; a run should be as readable as any file
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file, fsync, rename), UTF-8 and newlines as given."""
    write_bytes(path, text.encode("utf-8"))


def write_csv(path: str | Path, columns: dict[str, np.ndarray], fmt: str = "%.10g") -> None:
    """Write equal-length numeric columns as CSV with a header, atomically (``fmt="%.17g"`` is lossless)."""
    import numpy as np

    names = list(columns)
    data = np.column_stack([np.asarray(columns[name], dtype=float) for name in names])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt=fmt)
    write_text(path, buf.getvalue())
