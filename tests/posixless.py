"""Run host-ilc as a Windows PC would import it: the POSIX-only modules blocked, ``msvcrt`` in their place.

``python tests/posixless.py ARGS...`` is ``host-ilc ARGS...`` with :data:`BLOCKED` made unimportable
(``sys.modules[name] = None``, so ``import fcntl`` raises ``ImportError`` as on Windows) and a stand-in
``msvcrt`` whose ``locking`` has the Windows semantics host-ilc relies on (a non-blocking exclusive lock per open
file, refused with ``PermissionError`` while another holds it, freed on close or exit), built on the real
``flock`` taken before the block.  So :mod:`host_ilc.portable`'s Windows branches run here, and any module of
the package that still imports a POSIX-only module fails to import.

The third-party packages are imported before the block: they choose their own Windows backend by ``os.name``
(pyserial's ``serialwin32``), which cannot be given them on Linux; what is checked is host-ilc's own code.
``os.name`` itself stays ``posix`` (``pathlib`` would refuse ``WindowsPath`` here).
"""

from __future__ import annotations

import errno
import sys
import types

BLOCKED = ("fcntl", "termios", "tty", "pty", "resource", "grp", "pwd")
#: Imported before the block (their backend is chosen by os.name, see above).
THIRD_PARTY = ("serial", "serial.tools.list_ports", "numpy", "scipy", "scipy.signal", "jinja2", "matplotlib")


def stand_in_msvcrt() -> types.ModuleType:
    """An ``msvcrt`` with ``locking``, ``LK_NBLCK``, ``LK_UNLCK`` (as Windows has them), on this machine's flock."""
    import fcntl

    module = types.ModuleType("msvcrt")
    module.LK_UNLCK, module.LK_LOCK, module.LK_NBLCK = 0, 1, 2

    def locking(fd: int, mode: int, nbytes: int) -> None:
        if nbytes < 1:
            raise OSError(errno.EINVAL, "locking: nbytes must be at least 1")
        if mode == module.LK_UNLCK:
            fcntl.flock(fd, fcntl.LOCK_UN)
            return
        if mode != module.LK_NBLCK:
            raise OSError(errno.EINVAL, f"locking: mode {mode} is not used by host-ilc")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise PermissionError(errno.EACCES, "Permission denied") from None  # what Windows raises (EDEADLOCK too)

    module.locking = locking
    return module


def block() -> None:
    """Import the third-party packages, then make the POSIX-only modules unimportable and install ``msvcrt``."""
    import importlib

    for name in THIRD_PARTY:
        importlib.import_module(name)
    msvcrt = stand_in_msvcrt()
    for name in BLOCKED:
        sys.modules[name] = None
    sys.modules["msvcrt"] = msvcrt


def main(argv: list[str]) -> int:
    block()
    from host_ilc.cli import main as host_ilc

    return host_ilc(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
