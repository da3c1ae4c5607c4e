"""Where host-ilc caches what it compiles on the host: the one rule for the native core, the emulator's harness,
the emulated firmware and the plant's compiled kernel.

``$HOST_ILC_CACHE`` if set, else ``host-ilc-cache`` in the system's temporary directory (``$TMPDIR``); each
build in ``<root>/<kind>/<key>``, the key a hash of everything the build is made from.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir(kind: str, root: Path | None = None) -> Path:
    """The cache folder for builds of ``kind`` (``native``, ``harness``, ``firmware``, ``plant``); ``root`` overrides."""
    base = (
        root
        if root is not None
        else Path(os.environ.get("HOST_ILC_CACHE") or Path(tempfile.gettempdir()) / "host-ilc-cache")
    )
    return base / kind
