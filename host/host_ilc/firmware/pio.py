"""PlatformIO builds without PlatformIO's registry: ``pio run`` of the project's own ``platformio.ini``, offline.

Users with network access run plain ``pio run -t upload``; nothing here is on that path. Machines that reach
PyPI and Debian's archive but not PlatformIO's registry (CI, a lab PC behind a proxy) build with
:func:`build` (``host-ilc firmware build --with pio``), which prepares a private ``PLATFORMIO_CORE_DIR``:

1. PlatformIO's ``atmelavr`` platform from a local folder (default ``../shared/platformio/platform-atmelavr``,
   or ``$HOST_ILC_PIO_PLATFORM``; relative to the project), installed with ``--skip-dependencies`` (else it asks the registry);
2. ``toolchain-atmelavr`` and ``framework-arduino-avr`` as local package folders over Debian's gcc-avr,
   avr-libc and arduino-core-avr (symlinks, each with a ``package.json``), named in ``platform_packages`` of
   an overlay ini that includes the project's ``platformio.ini`` unchanged (``extra_configs``);
3. ``tool-scons`` from the SCons this Python has (PyPI's ``scons``, the ``flash`` extra), where PlatformIO
   core looks for it;
4. ``-DDECIMAL_DIG=__DECIMAL_DIG__`` (gcc-avr 5.4's float.h lacks it, the Arduino core's WString needs it),
   telemetry and upgrade checks off.

The recipe is the one measured in ``../shared/platformio/README.md``. Every step is idempotent; the core
directory can be reused between builds.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from host_ilc.errors import HostILCError

#: Where the platform folder is looked for when none is given: ``../shared/platformio/platform-atmelavr``
#: beside the project (a checkout of host-ilc, with its platformio.ini).
DEFAULT_PLATFORM = Path("..") / "shared" / "platformio" / "platform-atmelavr"
ARDUINO_AVR = Path("/usr/share/arduino/hardware/arduino/avr")
AVRDUDE = Path("/usr/bin/avrdude")
AVRDUDE_CONF = Path("/etc/avrdude.conf")
TOOLCHAIN_BIN = Path("/usr/bin")
#: What PlatformIO core 6 asks for (platformio/tool-scons @ ~4.41101.0, for SCons 4.11.1).
SCONS_PACKAGE_VERSION = "4.41101.0"
ENVS = ("uno", "uno-mcp4725")


class PioError(HostILCError, RuntimeError):
    """The offline PlatformIO build cannot be prepared or fails."""


@dataclass(frozen=True)
class PioBuild:
    """One ``pio run -e ENV`` result: the ELF and HEX it made and the time it took (s)."""

    env: str
    elf: Path
    hex: Path
    seconds: float
    log: str


def pio_executable() -> str:
    """``pio`` beside this Python (a virtual environment's), else on PATH."""
    here = Path(sys.executable).with_name("pio")
    found = str(here) if here.exists() else shutil.which("pio")
    if not found:
        raise PioError("PlatformIO is not installed: pip install 'host-ilc[flash]' (PlatformIO and SCons)")
    return found


def environment(core_dir: Path) -> dict[str, str]:
    """The process environment for an offline ``pio`` run with ``core_dir`` as its core."""
    env = dict(os.environ)
    env.update(
        PLATFORMIO_CORE_DIR=str(core_dir),
        PLATFORMIO_SETTING_ENABLE_TELEMETRY="no",
        PLATFORMIO_SETTING_CHECK_PLATFORMIO_INTERVAL="36500",
        PLATFORMIO_DISABLE_UPGRADE_CHECK="true",
        PLATFORMIO_NO_ANSI="true",
        PLATFORMIO_BUILD_FLAGS="-DDECIMAL_DIG=__DECIMAL_DIG__",
    )
    # pio_generate.py runs host-ilc: make this Python's host_ilc the one it finds
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def _package_json(folder: Path, name: str, version: str, **extra) -> None:
    data = {"name": name, "version": version, "system": "*", **extra}
    (folder / "package.json").write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


def _link_entries(src: Path, dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    for entry in sorted(src.iterdir()):
        link = dest / entry.name
        if not link.exists() and not link.is_symlink():
            link.symlink_to(entry)


def platform_folder(project: Path, platform_dir: Path | None = None) -> Path:
    """The atmelavr platform folder: ``platform_dir``, else ``$HOST_ILC_PIO_PLATFORM``, else
    :data:`DEFAULT_PLATFORM` relative to ``project``."""
    given = platform_dir or os.environ.get("HOST_ILC_PIO_PLATFORM")
    return Path(given).resolve() if given else (Path(project) / DEFAULT_PLATFORM).resolve()


def prepare(core_dir: Path, project: Path, platform_dir: Path | None = None, env_options: str = "") -> Path:
    """Make ``core_dir`` a PlatformIO core that builds ``project`` offline; returns the overlay ini for
    ``pio run -c`` (``env_options``: more lines for its ``[env]`` section)."""
    project = Path(project).resolve()
    if not (project / "platformio.ini").exists():
        raise PioError(f"{project} has no platformio.ini: give the host-ilc checkout (--project DIR)")
    platform_dir = platform_folder(project, platform_dir)
    if not (platform_dir / "platform.json").exists():
        raise PioError(
            f"{platform_dir} holds no PlatformIO platform (platform.json); give the atmelavr platform folder "
            "(../shared/platformio/platform-atmelavr, or $HOST_ILC_PIO_PLATFORM)"
        )
    missing = [str(p) for p in (ARDUINO_AVR / "cores", TOOLCHAIN_BIN / "avr-gcc") if not p.exists()]
    if missing:
        raise PioError(
            f"{', '.join(missing)} missing: install Debian's gcc-avr avr-libc arduino-core-avr "
            "(apt-get install gcc-avr avr-libc arduino-core-avr)"
        )
    core_dir = Path(core_dir).resolve()
    local = core_dir / "local"
    # 2. local toolchain and framework folders over Debian's packages
    toolchain = local / "toolchain-atmelavr"
    (toolchain / "bin").mkdir(parents=True, exist_ok=True)
    for tool in sorted(TOOLCHAIN_BIN.glob("avr-*")):
        link = toolchain / "bin" / tool.name
        if not link.exists():
            link.symlink_to(tool)
    _package_json(toolchain, "toolchain-atmelavr", "1.70300.0", description="Debian's gcc-avr and avr-libc")
    framework = local / "framework-arduino-avr"
    _link_entries(ARDUINO_AVR, framework)
    _package_json(framework, "framework-arduino-avr", "5.3.0", description="Debian's arduino-core-avr")
    # the uploader, for pio run -t upload: Debian's avrdude (optional: only uploading needs it)
    avrdude = local / "tool-avrdude"
    avrdude.mkdir(parents=True, exist_ok=True)
    for src in (AVRDUDE, AVRDUDE_CONF):
        link = avrdude / src.name
        if src.exists() and not link.exists():
            link.symlink_to(src)
    _package_json(avrdude, "tool-avrdude", "1.60300.0", description="Debian's avrdude")
    # 3. tool-scons from this Python's SCons
    spec = importlib.util.find_spec("SCons")
    if spec is None or not spec.submodule_search_locations:
        raise PioError("SCons is not installed: pip install 'host-ilc[flash]' (PlatformIO and SCons)")
    scons = core_dir / "packages" / "tool-scons"
    if not (scons / "SCons").exists():
        scons.mkdir(parents=True, exist_ok=True)
        shutil.copytree(Path(next(iter(spec.submodule_search_locations))), scons / "SCons")
    (scons / "scons.py").write_text(
        "import sys\nimport SCons.Script.Main\n\nif __name__ == '__main__':\n    sys.exit(SCons.Script.Main.main())\n",
        encoding="utf-8",
    )
    _package_json(scons, "tool-scons", SCONS_PACKAGE_VERSION)
    piopm = {"type": "tool", "name": "tool-scons", "version": SCONS_PACKAGE_VERSION,
             "spec": {"owner": "platformio", "id": None, "name": "tool-scons", "requirements": None, "uri": None}}  # fmt: skip
    (scons / ".piopm").write_text(json.dumps(piopm), encoding="utf-8")
    # 1. the platform, without its dependencies (they would come from the registry)
    if not (core_dir / "platforms" / "atmelavr").exists():
        _pio(["pkg", "install", "-g", "--skip-dependencies", "--platform", f"symlink://{platform_dir}"], core_dir)
    overlay = core_dir / ("overlay.ini" if not env_options else "overlay-upload-pty.ini")
    overlay.write_text(
        "; written by host_ilc.firmware.pio: the project's platformio.ini, unchanged, with local packages\n"
        f"[platformio]\nextra_configs = {project / 'platformio.ini'}\n\n"
        f"[env]\nplatform_packages =\n    toolchain-atmelavr@symlink://{toolchain}\n"
        f"    framework-arduino-avr@symlink://{framework}\n    tool-avrdude@symlink://{avrdude}\n{env_options}",
        encoding="utf-8",
    )
    return overlay


def _pio(args: list[str], core_dir: Path, cwd: Path | None = None, extra_env: dict | None = None) -> str:
    env = environment(core_dir)
    env.update(extra_env or {})
    done = subprocess.run([pio_executable(), *args], cwd=cwd, env=env, capture_output=True, text=True)
    log = done.stdout + done.stderr
    if done.returncode != 0:
        tail = "\n".join(log.strip().splitlines()[-25:])
        raise PioError(f"pio {' '.join(args)} failed (exit {done.returncode}):\n{tail}")
    return log


def _run(
    project: Path,
    core_dir: Path | None,
    platform_dir: Path | None,
    robot_config: Path | None,
    args: list[str],
    env_options: str = "",
    extra_env: dict | None = None,
) -> tuple[Path, str]:
    """Prepare the offline core and run ``pio run -c OVERLAY -d PROJECT ARGS``; (the project, the log)."""
    project = Path(project).resolve()
    core_dir = Path(core_dir or project / ".pio" / "offline-core")
    overlay = prepare(core_dir, project, platform_dir, env_options)
    extra = dict(extra_env or {})
    if robot_config is not None:
        extra["HOST_ILC_ROBOT_CONFIG"] = str(Path(robot_config).resolve())
    log = _pio(["run", "-c", str(overlay), "-d", str(project), *args], core_dir, cwd=project, extra_env=extra)
    return project, log


def build(
    env_name: str = "uno",
    project: Path = Path("."),
    core_dir: Path | None = None,
    platform_dir: Path | None = None,
    robot_config: Path | None = None,
    build_dir: Path | None = None,
    verbose: bool = False,
) -> PioBuild:
    """``pio run -e ENV`` of ``project``'s ``platformio.ini``, offline (see the module docstring).

    ``robot_config`` overrides the env's ``custom_robot_config`` (``$HOST_ILC_ROBOT_CONFIG``, as
    ``host-ilc firmware flash --config`` does); ``build_dir`` the ``.pio/build`` folder; ``verbose`` logs every
    compiler command (``pio run -v``).
    """
    import time

    extra = {} if build_dir is None else {"PLATFORMIO_BUILD_DIR": str(Path(build_dir).resolve())}
    t0 = time.monotonic()
    args = ["-e", env_name] + (["-v"] if verbose else [])
    project, log = _run(project, core_dir, platform_dir, robot_config, args, extra_env=extra)
    seconds = time.monotonic() - t0
    out = Path(build_dir).resolve() if build_dir is not None else project / ".pio" / "build"
    elf, hexfile = out / env_name / "firmware.elf", out / env_name / "firmware.hex"
    if not elf.exists():
        raise PioError(f"pio run -e {env_name} reported success but wrote no {elf}")
    return PioBuild(env_name, elf, hexfile, seconds, log)


#: Uploads tried when avrdude gets no sync from the bootloader: Optiboot listens for about 1 s after the reset
#: that opening the port causes, and a busy host (or a slow USB adapter) can miss that window; a new open
#: resets the board and opens a new one, as a user would retry by hand.
UPLOAD_ATTEMPTS = 3


def upload(
    port: str,
    env_name: str = "uno",
    project: Path = Path("."),
    core_dir: Path | None = None,
    platform_dir: Path | None = None,
    robot_config: Path | None = None,
) -> str:
    """``pio run -e ENV -t upload --upload-port PORT`` offline (Debian's avrdude as ``tool-avrdude``); its log.

    As ``pio run -t upload`` does on a networked machine: the pre-build script regenerates the firmware from
    the configuration, PlatformIO builds it and avrdude uploads it through the board's bootloader.
    """
    if not AVRDUDE.exists():
        raise PioError(f"{AVRDUDE} is missing: apt-get install avrdude (the uploader)")
    # A pseudo-terminal (the emulated UNO's) has no DTR line: PlatformIO's pre-upload flush toggles DTR and
    # fails there, so it is skipped; avrdude then opens the port, which resets the emulated UNO as DTR would
    # (avrdude's own DTR toggle fails on it harmlessly). A real UNO's port keeps PlatformIO's default.
    pty = Path(port).resolve().parent == Path("/dev/pts")
    args = ["-e", env_name, "-t", "upload", "--upload-port", port]
    options = "board_upload.disable_flushing = yes\n" if pty else ""
    missed = []
    for _attempt in range(UPLOAD_ATTEMPTS):
        try:
            log = _run(project, core_dir, platform_dir, robot_config, args, env_options=options)[1]
        except PioError as exc:
            if "not in sync" not in str(exc):
                raise
            missed.append(exc)  # the bootloader's window after the reset was missed: opening again resets it
            continue
        notes = [f"avrdude missed the bootloader (not in sync) {len(missed)} time(s); the next open reset it"]
        return ("\n".join(notes) + "\n" + log) if missed else log
    raise missed[-1]
