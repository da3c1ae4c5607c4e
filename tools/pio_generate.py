"""PlatformIO pre-build script: render the firmware from the robot configuration.

PlatformIO runs this with SCons before compiling (platformio.ini: extra_scripts =
pre:tools/pio_generate.py). The configuration is $HOST_ILC_ROBOT_CONFIG if set (what
``host-ilc firmware flash --config`` passes), else the env's custom_robot_config.
The generator is ``host-ilc`` on PATH, else this Python's ``host_ilc`` module.
"""

import os
import shutil
import subprocess
import sys

Import("env")  # noqa: F821  (provided by PlatformIO's SCons)

config = os.environ.get("HOST_ILC_ROBOT_CONFIG") or env.GetProjectOption(  # noqa: F821
    "custom_robot_config", "examples/robot.toml"
)
exe = shutil.which("host-ilc")
generator = [exe] if exe else [sys.executable, "-m", "host_ilc"]
cmd = [*generator, "firmware", "generate", "--config", config, "--out", env.subst("$PROJECT_SRC_DIR")]  # noqa: F821
print("host-ilc:", " ".join(cmd))
try:
    rc = subprocess.call(cmd)
except OSError as exc:
    rc = None
    print(f"host-ilc: cannot run the generator: {exc}")
if rc != 0:
    sys.exit(
        "host-ilc firmware generate failed (see the message above): fix the robot configuration it names, or, if "
        "host_ilc is not found, install host-ilc where PlatformIO can run it (pip install -e . in this checkout, "
        "so that host-ilc is on PATH)"
    )
