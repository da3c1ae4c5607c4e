import contextlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tested_copy() -> str:
    """Where the host_ilc under test comes from; refuses an installed copy that differs from this tree.

    The README's test command installs the package (non-editable) and tests what is installed, as CI must.
    A contributor who then edits host/ and reruns pytest would silently test the stale installed copy, so an
    installed copy must match the tree file for file, unless HOST_ILC_TEST_INSTALLED=1 asks for it as it is.
    """
    import host_ilc

    used = Path(host_ilc.__file__).resolve().parent
    tree = ROOT / "host" / "host_ilc"
    if used == tree.resolve():
        return f"host_ilc {host_ilc.__version__} from this tree ({used}; an editable install)"
    if os.environ.get("HOST_ILC_TEST_INSTALLED") == "1":
        return f"host_ilc {host_ilc.__version__} installed at {used} (HOST_ILC_TEST_INSTALLED=1: not compared)"
    pairs = [(p, used / p.relative_to(tree)) for p in tree.rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    pairs += [(p, used / "firmware" / "templates" / p.name) for p in (ROOT / "templates").glob("*.j2")]
    stale = [str(mine.relative_to(ROOT)) for mine, theirs in pairs
             if not theirs.is_file() or theirs.read_bytes() != mine.read_bytes()]  # fmt: skip
    stale += [str(p.relative_to(used)) + " (gone from the tree)" for p in used.rglob("*.py")
              if "__pycache__" not in p.parts and not (tree / p.relative_to(used)).exists()
              and p.parent.name != "templates"]  # fmt: skip
    if stale:
        raise pytest.UsageError(
            f"the host_ilc under test is installed at {used} and differs from this tree ({len(stale)} files, "
            f"first {stale[0]}): these tests would test the stale copy. For development install it editable "
            "(.venv/bin/pip install -e '.[dev]'); or reinstall (.venv/bin/pip install '.[dev]'); or set "
            "HOST_ILC_TEST_INSTALLED=1 to test the installed package as it is"
        )
    return f"host_ilc {host_ilc.__version__} installed at {used}, identical to this tree"


TESTED_COPY = _tested_copy()


def pytest_report_header(config):
    return TESTED_COPY


# The simulated device runs in a thread beside the host link. With the default 5 ms GIL switch
# interval, a busy thread can hold back the device's timestamp by milliseconds, which is link
# behaviour no real UNO has; 0.1 ms keeps the simulated timing faithful for the real-time tests.
sys.setswitchinterval(1e-4)

from host_ilc.robot.params import DEAParams  # noqa: E402  (after the switch interval is set)


@pytest.fixture
def table1() -> DEAParams:
    return DEAParams.preset("paper-table1")


@pytest.fixture
def default_robot() -> DEAParams:
    return DEAParams.preset("default")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def pytest_collection_modifyitems(config, items):
    """Tests marked ``hardware`` need a real UNO: they run only when HOST_ILC_PORT names its port."""
    import os

    if os.environ.get("HOST_ILC_PORT"):
        return
    skip = pytest.mark.skip(reason="needs a real Arduino UNO: set HOST_ILC_PORT to its serial port")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


def require_emulator() -> None:
    """Skip where the emulator's tools are missing; in CI (which installs them), fail."""
    from host_ilc.device.emulator import missing_tools

    missing = missing_tools()
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the emulator tests; missing {', '.join(missing)} (.ci/run installs them)")
        pytest.skip(f"the emulator needs {', '.join(missing)}")


# ---------------------------------------------------------------- PlatformIO, offline (host_ilc.firmware.pio)
def pio_missing() -> str | None:
    """Why the offline PlatformIO build cannot run here, or None. CI installs PlatformIO (the flash extra) and
    Debian's toolchain; the platform folder comes from ../shared/platformio (or $HOST_ILC_PIO_PLATFORM)."""
    import importlib.util

    from host_ilc.firmware.pio import ARDUINO_AVR, platform_folder

    if importlib.util.find_spec("platformio") is None or importlib.util.find_spec("SCons") is None:
        return "PlatformIO and SCons are not installed (pip install '.[flash]')"
    if not (ARDUINO_AVR / "cores").exists():
        return "Debian's arduino-core-avr is not installed"
    folder = platform_folder(ROOT)
    if not (folder / "platform.json").exists():
        return f"no PlatformIO atmelavr platform at {folder} (set HOST_ILC_PIO_PLATFORM)"
    return None


def require_pio() -> None:
    """Skip where the offline PlatformIO build cannot run; in CI, fail when what CI installs is missing."""
    why = pio_missing()
    if why is None:
        return
    if os.environ.get("CI") and "platform" not in why:
        pytest.fail(f"CI must build with PlatformIO: {why}")
    pytest.skip(why)


@pytest.fixture(scope="session")
def pio_elves(tmp_path_factory):
    """``{env: ELF}`` of ``pio run -e uno`` and ``-e uno-mcp4725``, built offline once per session."""
    require_pio()
    from host_ilc.firmware.pio import ENVS, build

    root = tmp_path_factory.mktemp("pio")
    # a build directory per env: PlatformIO cleans a build directory whose project checksum changed, and the
    # checksum counts src_dir's files, which the first build's pre-build script creates on a fresh clone
    return {env: build(env, ROOT, core_dir=root / "core", build_dir=root / env, verbose=True) for env in ENVS}


@contextlib.contextmanager
def sim_device_pty(options: str, *args: str, module: str = "host_ilc.cli"):
    """``host-ilc sim-device --options OPTIONS ARGS…`` on a pseudo-terminal, as a lab's second terminal runs it:
    yields ``(port, server)`` once it has printed its port, and stops it on leaving."""
    server = subprocess.Popen(
        [sys.executable, "-m", module, "sim-device", "--options", options, *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        port = server.stdout.readline().strip()
        assert port.startswith("/dev/"), server.stderr.read()
        yield port, server
    finally:
        server.terminate()
        server.wait(timeout=10)
