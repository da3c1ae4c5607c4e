"""The plant's integration loop compiled with the host's C compiler, loaded through :mod:`ctypes`.

:meth:`host_ilc.robot.plant.VoltagePlant.run` is a scalar loop over every internal step (40 000 for the M
trajectory at the output rate).  In CPython that costs about 3 µs a step, and the solver, the refit of
``model-update`` and the simulated device play the plant many times a trial.  ``plant_kernel.c`` is the same
loop in C, operation for operation, compiled without floating-point contraction so that it gives the same
doubles (``tests/test_plant_kernel.py`` checks bit for bit).

Built once per source and compiler into the host-ilc cache (:func:`host_ilc.cache.cache_dir`, kind
``plant``), atomically.  Where no C compiler is found or the build fails, :func:`load` returns None and the
plant runs its Python loop (same results, slower).  ``HOST_ILC_PLANT_KERNEL=python`` asks for the Python loop.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path

from host_ilc.cache import cache_dir

#: The compiler flags: optimised, but no contraction of a·b + c into a fused multiply-add and no fast-math, so
#: that the results equal the Python loop's.
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared")

_lib: ctypes.CDLL | None = None
_tried = False
#: Why the compiled kernel is not in use (None while it is, or before the first plant run).
unavailable: str | None = None


def source() -> bytes:
    return resources.files("host_ilc.robot").joinpath("plant_kernel.c").read_bytes()


def build(root: Path | None = None) -> Path:
    """Compile the kernel (once per source, compiler and flags) and return the shared library's path."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise OSError("no C compiler (cc, gcc or clang) on PATH")
    src = source()
    key = hashlib.sha256(src + cc.encode() + " ".join(CFLAGS).encode()).hexdigest()[:16]
    out = cache_dir("plant", root) / key / "libhilc_plant.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        c_file = Path(tmp) / "plant_kernel.c"
        c_file.write_bytes(src)
        lib = Path(tmp) / out.name
        proc = subprocess.run([cc, *CFLAGS, "-o", str(lib), str(c_file)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise OSError(f"{cc} failed: {proc.stderr.strip()[:300]}")
        os.replace(lib, out)  # atomic: a second process building at the same time replaces it with the same bytes
    return out


def load() -> ctypes.CDLL | None:
    """The loaded kernel, built on first use; None where it cannot be had (the Python loop runs instead)."""
    global _lib, _tried, unavailable
    if _tried:
        return _lib
    _tried = True
    if os.environ.get("HOST_ILC_PLANT_KERNEL", "").lower() == "python":
        unavailable = "HOST_ILC_PLANT_KERNEL=python"
        return None
    try:
        lib = ctypes.CDLL(str(build()))
    except (OSError, subprocess.SubprocessError) as exc:
        unavailable = str(exc)
        return None
    dp = ctypes.POINTER(ctypes.c_double)
    lib.hilc_plant_run.argtypes = [
        dp, ctypes.c_long, ctypes.c_int, dp, dp, dp, dp, dp, ctypes.POINTER(ctypes.c_int), dp, dp, dp,
        ctypes.POINTER(ctypes.c_ubyte),
    ]  # fmt: skip
    lib.hilc_plant_run.restype = None
    _lib = lib
    return lib
