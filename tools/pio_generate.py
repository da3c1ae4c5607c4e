"""PlatformIO pre-build script: render the firmware from the robot configuration.

PlatformIO runs this with SCons before compiling (platformio.ini: extra_scripts =
pre:tools/pio_generate.py); the configuration is the env's custom_robot_config.
"""

import subprocess
import sys

Import("env")  # noqa: F821  (provided by PlatformIO's SCons)

config = env.GetProjectOption("custom_robot_config", "examples/robot.toml")  # noqa: F821
cmd = [
    sys.executable,
    "-m",
    "host_ilc",
    "firmware",
    "generate",
    "--config",
    config,
    "--out",
    env.subst("$PROJECT_SRC_DIR"),
]  # noqa: F821
print("host-ilc:", " ".join(cmd))
if subprocess.call(cmd) != 0:
    sys.exit("host-ilc firmware generate failed (see the message above); fix the robot configuration")
