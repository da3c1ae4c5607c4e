"""The ``host-ilc`` command line: a thin layer over the library."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from host_ilc._version import __version__
from host_ilc.learning.analysis import analyze
from host_ilc.atomic import write_csv, write_text
from host_ilc.learning.constraints import VoltageLimits
from host_ilc.errors import HostILCError
from host_ilc.learning.laws import LAW_NAMES, make_law
from host_ilc.robot.model import StateSpace
from host_ilc.robot.params import PRESETS, DEAParams, preset_text
from host_ilc.cli.progress import ProgressLine
from host_ilc.learning.simulate import MODELS, simulate
from host_ilc.robot.trajectory import load as load_trajectory

TABLE2_ITERATIONS = (5, 10, 15, 20, 30, 50)

IDENTIFY_EPILOG = """\
identifiability: the motion depends on the force parameters only through their ratios (scaling m, zeta, k,
alpha, beta and every k_h, c_h together changes nothing), so at least one force parameter must be fixed; by
default k (measure it with a force gauge) and m (weigh the robot) are. Creep element 1 (c1/k1 = 12 ms in the
default robot) acts as a damper below 1 Hz and element 3 (300 s) as a 1 % spring over a 30 s record: their
other parameter cannot be resolved, and both are fixed by default. A free parameter the data cannot pin down
(relative uncertainty over 50 %) is an error that names it.
units: time s, displacement cm, voltage kV.
"""

LEARN_EPILOG = """\
measurement (--mocap csv:WHERE?options): WHERE is a directory (the newest *.csv appearing there after each
trial) or a file template such as takes/trial{trial:03d}.csv. Options map the columns: time= (s, default
'time'), x= (default 'x'), scale= (factor to cm: 0.1 for mm), sync= (the column recording the device's sync
output; its first rising edge is knot 0), threshold=, clock=unix (no sync column: Unix timestamps), offset=,
wait= (s to wait for the export, default 120). See docs/learn.md.

run directory: run.json, robot.toml, plant.toml, trajectory.csv, trials/NNNN/ (trial.json, input.csv,
measured.csv, aligned.csv, aligned_frames.csv), summary.json, summary.csv. host-ilc report RUN_DIR draws it.

exit status: 0 done (target or trial count), 1 stopped by failures or a lost port, 2 bad input, 130 Ctrl-C.
units: time s, displacement cm, voltage kV.
"""

EPILOG = """\
units: time s, displacement cm, voltage kV, force N, mass kg (see host_ilc.robot.units).
docs: README.md, docs/model.md (the model and the default robot), docs/reproduction.md.
"""


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return value


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r} must be zero or a positive number")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def _iteration_list(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} must be comma-separated iteration numbers, e.g. 1,5,10,50"
        ) from None
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must list iteration numbers ≥ 0")
    return values


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--trajectory",
        required=True,
        metavar="{S,M,PATH.csv}",
        help="reference: the paper's S (eq. 28, 20 s) or M (eq. 29, 40 s), or a CSV file with header 't,y' (s, cm)",
    )
    p.add_argument(
        "--law",
        default="adaptive",
        choices=LAW_NAMES,
        help="learning law: adaptive (default: norm-optimal with the nominal gain corrected every trial; the most "
        "robust in bench/learning.py), d2 (the paper's eq. 17), p, pd, inverse, gradient, norm-optimal",
    )
    p.add_argument(
        "--gain",
        type=_positive_float,
        default=None,
        help="learning gain (default per law: d2 0.05 as in the paper, adaptive 0.5, model-based 1)",
    )
    p.add_argument(
        "--q-cutoff",
        type=_positive_float,
        default=None,
        metavar="HZ",
        help="zero-phase Q-filter cutoff for p, pd and model-based laws, Hz",
    )
    p.add_argument(
        "--s-rel",
        type=float,
        default=1e-3,
        help="norm-optimal/adaptive input-change weight relative to (m/k)² (default 1e-3)",
    )
    p.add_argument("--r-rel", type=float, default=0.0, help="norm-optimal input weight relative to (m/k)² (default 0)")
    p.add_argument(
        "--domain",
        choices=("u", "v2", "v"),
        default="u",
        help="what the law learns: u, the virtual acceleration (voltage by eq. 16); v2, the squared voltage; v, the "
        "voltage (v2 and v need --model voltage). Default: u",
    )
    p.add_argument(
        "--plant",
        default="default",
        metavar="{" + ",".join(PRESETS) + ",PATH.toml}",
        help="plant parameters: a preset or a TOML file (default: default; 'host-ilc plant show' prints one)",
    )
    p.add_argument(
        "--dt", type=_positive_float, default=0.01, help="sample time of the trial grid in s (default: 0.01)"
    )
    p.add_argument(
        "--duration",
        type=_positive_float,
        default=None,
        help="trial length in s (default: 20 for S, 40 for M, the file's end for CSV)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="host-ilc",
        description="Iterative learning control for DEA soft crawling robots (Chi et al.), from model to hardware.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"host-ilc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    sim = sub.add_parser(
        "simulate",
        help="learn a trajectory trial by trial on the simulated robot",
        description=(
            "Run iterations 0..N of a learning law on the simulated robot and print a Table-2-style MAER row. "
            "Iteration 0 plays u0 = 0 (the paper's zeroth iteration)."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_common(sim)
    sim.add_argument("--iterations", type=_positive_int, required=True, help="learning iterations N after the zeroth")
    sim.add_argument(
        "--model",
        choices=MODELS,
        default="linear",
        help="linear: the paper's virtual-input model (eq. 13); voltage: the nonlinear voltage-driven plant "
        "with eq. 16 (needs a plant that can be driven with voltage, e.g. the default preset). Default: linear",
    )
    sim.add_argument(
        "--mismatch",
        type=float,
        default=0.0,
        metavar="F",
        help="true robot: every parameter scaled by U[1-F, 1+F] (default 0)",
    )
    sim.add_argument(
        "--noise", type=float, default=0.0, metavar="SIGMA", help="displacement measurement noise, cm (default 0)"
    )
    sim.add_argument("--seed", type=int, default=0, help="seed of the mismatch draw and the noise (default 0)")
    sim.add_argument(
        "--target-maer", type=_positive_float, default=None, metavar="P", help="stop once the MAER is below P percent"
    )
    sim.add_argument(
        "--slew",
        type=_positive_float,
        default=None,
        metavar="KV_PER_S",
        help="voltage slew-rate limit, kV/s (voltage model)",
    )
    sim.add_argument(
        "--dead-band",
        action="store_true",
        help="project voltages between 0 and v_min onto the nearer of the two (voltage model)",
    )
    sim.add_argument("--out", type=Path, default=None, help="write per-iteration CSV, summary.json and figures here")
    sim.add_argument(
        "--show",
        type=_iteration_list,
        default=None,
        help="iterations drawn in the tracking figure (default: 1,5,10,20,50 up to N)",
    )
    sim.add_argument("--no-plot", action="store_true", help="write no figures (they need matplotlib)")
    sim.set_defaults(func=cmd_simulate)

    ana = sub.add_parser(
        "analyze",
        help="predict whether a law converges on a plant: spectral radius, 2-norm, frequency test",
        description=(
            "Analyse the lifted iteration matrix T = I - G L of a law on the sampled linear plant for the "
            "trajectory's trial length, and say in plain words whether the error will decrease monotonically, "
            "only eventually, or grow."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_common(ana)
    ana.set_defaults(func=cmd_analyze)

    info = sub.add_parser(
        "info",
        help="handshake with a device and print what it reports (and its clock offset and drift)",
        description="Open PORT (a device path such as /dev/ttyACM0, or a pyserial URL such as sim://), wait for the "
        "device's HELLO and print it. With --sync-seconds, ping for that long and print the estimated clock offset "
        "and drift.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    info.add_argument(
        "--port", required=True, help="serial port or pyserial URL, e.g. /dev/ttyACM0 or 'sim://?clock_ppm=1300'"
    )
    info.add_argument(
        "--config",
        type=Path,
        default=None,
        help="robot configuration TOML the firmware must have been generated from (checks its hash and Vmax)",
    )
    info.add_argument(
        "--baud", type=int, default=250_000, help="baud rate (default 250000, 0 %% divisor error at 16 MHz)"
    )
    info.add_argument(
        "--sync-seconds", type=_positive_float, default=None, help="ping for this long and fit offset and drift"
    )
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=cmd_info)

    simdev = sub.add_parser(
        "sim-device",
        help="serve the simulated UNO and robot on a pseudo-terminal",
        description="Run the simulated device (same protocol and behaviour as the firmware, driving the simulated "
        "robot) on a pseudo-terminal and print its path; any host-ilc command or serial terminal can then use it. "
        "Stop with Ctrl-C.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    simdev.add_argument("--options", default="", help="sim:// options, e.g. 'clock_ppm=1300&latency_ms=4&speed=10'")
    simdev.add_argument(
        "--mocap-udp", default=None, metavar="HOST:PORT", help="send motion-capture frames as UDP lines 'frame,t,x'"
    )
    simdev.add_argument(
        "--mocap-dir",
        default=None,
        type=Path,
        metavar="DIR",
        help="after each trial write its motion capture as DIR/take-NNNN.csv (columns time,x,sync), as a "
        "motion-capture system exports a take; learn reads them with --mocap csv:DIR?sync=sync",
    )
    simdev.add_argument(
        "--duration",
        type=_positive_float,
        default=None,
        help="stop after this many seconds (default: run until Ctrl-C)",
    )
    simdev.set_defaults(func=cmd_sim_device)

    lrn = sub.add_parser(
        "learn",
        help="learn the voltage trial by trial on a device (hardware in the loop)",
        description=(
            "Learn the voltage LUT that makes the robot follow the trajectory, trial after trial, on a device: a "
            "real UNO (/dev/ttyACM0), the simulated device (sim://?config=robot.toml&speed=10), the emulated "
            "firmware (emu://?config=robot.toml) or a sim-device/emulate pseudo-terminal. Each trial uploads and "
            "verifies the LUT, syncs the clocks, arms, plays, records the device's events, takes the measurement, "
            "aligns it to the knot grid, updates the law and saves the trial atomically in the run directory. "
            "Stop with Ctrl-C (the device aborts; continue with --resume)."
        ),
        epilog=LEARN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    lrn.add_argument("--port", required=True, help="serial port or URL: /dev/ttyACM0, sim://?..., emu://?...")
    lrn.add_argument("--config", type=Path, default=None, help="robot configuration TOML the firmware was made from")
    lrn.add_argument(
        "--trajectory", default=None, metavar="{S,M,PATH.csv}", help="reference: S (20 s), M (40 s) or a 't,y' CSV"
    )
    lrn.add_argument(
        "--duration", type=_positive_float, default=None, help="trial length, s (default: the trajectory's)"
    )
    lrn.add_argument(
        "--law",
        default=None,
        choices=LAW_NAMES,
        help="learning law (default norm-optimal with gain 0.7 and a 1 Hz Q-filter, learning the squared voltage: "
        "the most robust on the voltage-driven robot with noise in bench/learn_voltage.py)",
    )
    lrn.add_argument(
        "--gain", type=_positive_float, default=None, help="learning gain (default 0.7 for the default law)"
    )
    lrn.add_argument(
        "--q-cutoff", type=_positive_float, default=None, metavar="HZ", help="Q-filter cutoff, Hz (default 1)"
    )
    lrn.add_argument("--s-rel", type=float, default=None, help="norm-optimal input-change weight (default 1e-3)")
    lrn.add_argument("--r-rel", type=float, default=None, help="norm-optimal input weight (default 0)")
    lrn.add_argument(
        "--domain",
        choices=("u", "v2", "v"),
        default=None,
        help="what the law learns: v2, the squared voltage (default); v, the voltage; u, the virtual acceleration "
        "with eq. 16 (needs clean velocity: fragile with motion-capture noise)",
    )
    lrn.add_argument("--plant", default=None, help="nominal plant for the law: a preset or a TOML (default: default)")
    lrn.add_argument("--trials", type=_positive_int, default=None, help="successful trials to run (default 10)")
    lrn.add_argument("--target-maer", type=_positive_float, default=None, metavar="P", help="stop below P %% MAER")
    lrn.add_argument(
        "--rest",
        type=_nonnegative_float,
        default=None,
        metavar="S",
        help="rest between trials, s (creep recovery; default 0)",
    )
    lrn.add_argument("--prompt", action="store_true", help="ask the operator before each trial ('reset the robot')")
    lrn.add_argument(
        "--max-failures",
        type=_positive_int,
        default=None,
        help="stop after this many failed trials in a row (default 3)",
    )
    lrn.add_argument(
        "--mocap",
        default=None,
        metavar="SOURCE",
        help="where the displacement comes from: auto (default: sim for sim://, emu for emu:// ports), sim, emu, or "
        "csv:DIR?sync=COLUMN&x=COLUMN&scale=0.1 for the motion-capture system's per-trial CSV exports (see below)",
    )
    lrn.add_argument("--baud", type=int, default=None, help="baud rate (default: the configuration's)")
    lrn.add_argument(
        "--run-dir", type=Path, default=None, help="where the run is stored (default runs/learn-YYYYMMDD-HHMMSS)"
    )
    lrn.add_argument("--resume", action="store_true", help="continue the run in --run-dir after a crash, kill or stop")
    lrn.add_argument(
        "--report",
        action="store_true",
        help="at the end, write the report's figures into RUN_DIR/report (host-ilc report)",
    )
    lrn.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    lrn.set_defaults(func=cmd_learn)

    ident = sub.add_parser(
        "identify",
        help="fit the DEA model to recorded trials (system identification)",
        description=(
            "Play an excitation (the paper's 0.2-1 Hz sweep by default, then sine and triangle validation signals) "
            "one trial each on a device, store the trials like learn does, and fit the knowledge-based model's free "
            "parameters by bounded least squares from several starts. Prints the parameters with their "
            "uncertainty and the fit % (MATLAB compare's) on estimation and validation data, writes a plant TOML "
            "that simulate, analyze and learn accept, and a figure of measured against model output. With --from "
            "RUN_DIR it fits an earlier identify or learn run instead."
        ),
        epilog=IDENTIFY_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = ident.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", help="device to record on: /dev/ttyACM0, sim://?config=robot.toml, emu://?...")
    src.add_argument("--from", dest="from_run", type=Path, metavar="RUN_DIR", help="fit a recorded run instead")
    ident.add_argument("--config", type=Path, default=None, help="robot configuration TOML (with --port)")
    ident.add_argument("--signal", default="sweep", metavar="{sweep,sine,triangle,PATH.csv}",
                       help="estimation signal (default sweep: 0.2 to 1 Hz, 0.36 kV on 3 kV, 30 s); CSV header 't,v'")  # fmt: skip
    ident.add_argument("--repeats", type=_positive_int, default=3, help="estimation trials of the signal (default 3)")
    ident.add_argument("--validate", default="sine,triangle", help="validation signals, comma-separated, or 'none'")
    ident.add_argument("--duration", type=_positive_float, default=None, help="estimation signal length, s")
    ident.add_argument("--frequency", type=_positive_float, default=0.5, help="sine/triangle frequency, Hz (0.5)")
    ident.add_argument("--amplitude", type=_nonnegative_float, default=0.36, help="amplitude, kV (default 0.36)")
    ident.add_argument("--offset", type=_nonnegative_float, default=3.0, help="offset, kV (default 3.0)")
    ident.add_argument("--free", default=None, help="parameters to fit, e.g. zeta,alpha,beta,k2,c2 (the default)")
    ident.add_argument(
        "--plant",
        default=None,
        help="start values and the fixed parameters: a preset or TOML (default: default; with --from, the run's plant.toml)",
    )
    ident.add_argument(
        "--validation-duration", type=_positive_float, default=None, help="validation signal length, s (default 20)"
    )
    ident.add_argument(
        "--rest", type=_nonnegative_float, default=0.0, metavar="S", help="rest between trials, s (creep recovery)"
    )
    ident.add_argument("--starts", type=_positive_int, default=4, help="least-squares starts (default 4)")
    ident.add_argument("--mocap", default="auto", metavar="SOURCE", help="measurement source, as for learn")
    ident.add_argument("--run-dir", type=Path, default=None, help="where the trials go (default runs/identify-…)")
    ident.add_argument(
        "--out", type=Path, default=None, help="plant TOML to write (default RUN_DIR/plant-identified.toml)"
    )
    ident.add_argument("--no-plot", action="store_true", help="write no figure")
    ident.add_argument("--json", action="store_true")
    ident.set_defaults(func=cmd_identify)

    rep = sub.add_parser(
        "report",
        help="MAER table and figures of a learning run",
        description="Print a learning run's MAER by ITN (and the paper's Table 2 ITNs) and write tracking.png, "
        "maer.png and voltage.png into RUN_DIR/report (or --out). Reads only the run directory.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    rep.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    rep.add_argument("--show", type=_iteration_list, default=None, help="ITNs in the figures, e.g. 0,1,5,10")
    rep.add_argument("--out", type=Path, default=None, help="figure directory (default RUN_DIR/report)")
    rep.add_argument("--no-plot", action="store_true", help="print only (figures need matplotlib)")
    rep.add_argument("--json", action="store_true")
    rep.set_defaults(func=cmd_report)

    emu = sub.add_parser(
        "emulate",
        help="run the generated firmware cycle-accurately in simavr on a pseudo-terminal",
        description="Build the firmware for a robot configuration (as 'firmware build' does) and a small simavr "
        "harness, run the exact ELF a user would flash as an ATmega328P at 16 MHz, and print the pseudo-terminal "
        "it speaks on; every host-ilc command then works against that port as against a real UNO (opening it "
        "resets the AVR, as DTR does). The harness records the amplifier output register, the feet and sync "
        "pins, resets and the output interrupt's timing in cycles (--log). Type 'reset', 'hang' (CPU stuck with "
        "interrupts off: the watchdog must reset it), 'spin' (main loop stuck) or 'quit' on the terminal; Ctrl-C "
        "stops it. Needs gcc-avr, avr-libc, arduino-core-avr, simavr, libsimavr-dev, libelf-dev and pkg-config.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    emu.add_argument("--config", type=Path, required=True, help="robot configuration TOML (see examples/robot.toml)")
    emu.add_argument(
        "--speed",
        type=_nonnegative_float,
        default=1.0,
        help="AVR time per wall time (default 1: real time; 0: as fast as this machine can). The firmware's "
        "timeouts run in AVR time: at speed X its host-silence abort comes X times sooner, and host-ilc's "
        "heartbeats (every 0.5 s) keep a trial alive up to X = 3 with the example's 2 s",
    )
    emu.add_argument(
        "--clock-ppm",
        type=float,
        default=0.0,
        help="clock error of the emulated UNO in ppm (its clock runs 1 + ppm*1e-6 times the host's; default 0)",
    )
    emu.add_argument(
        "--log", type=Path, default=None, help="write the harness's record (outputs, pins, resets, interrupts) here"
    )
    emu.add_argument(
        "--no-reset-on-open", action="store_true", help="do not reset when the port is opened (auto-reset cut)"
    )
    emu.add_argument(
        "--duration", type=_positive_float, default=None, help="stop after this many seconds (default: until Ctrl-C)"
    )
    emu.set_defaults(func=cmd_emulate)

    fw = sub.add_parser("firmware", help="generate the UNO firmware from a robot configuration")
    fw_sub = fw.add_subparsers(dest="firmware_command", metavar="ACTION")
    fw_sub.required = True
    gen = fw_sub.add_parser(
        "generate",
        help="render templates/ into firmware/ for a robot configuration (deterministic, with hashes)",
        description="Validate the robot configuration (see examples/robot.toml) and render the firmware into DIR: "
        "config.h, protocol.h, the portable core (hilc_frame, hilc_device = protocol, hilc_playback, hilc_feet, "
        "hilc_table) and the Arduino glue (hilc_main.cpp).",
    )
    gen.add_argument("--config", required=True, type=Path, help="robot configuration TOML, e.g. examples/robot.toml")
    gen.add_argument("--out", type=Path, default=Path("firmware"), help="output directory (default: firmware)")
    gen.set_defaults(func=cmd_firmware_generate)
    bld = fw_sub.add_parser(
        "build",
        help="generate and compile the firmware with Debian's AVR toolchain and Arduino core (no PlatformIO)",
        description="Generate into DIR and compile with avr-gcc using the Arduino core's flags for the uno; checks "
        "flash and SRAM with avr-size and writes DIR/firmware.elf and DIR/firmware.hex.",
    )
    bld.add_argument("--config", required=True, type=Path, help="robot configuration TOML")
    bld.add_argument("--out", type=Path, default=Path("firmware"), help="output directory (default: firmware)")
    bld.set_defaults(func=cmd_firmware_build)
    fl = fw_sub.add_parser(
        "flash",
        help="build and upload with PlatformIO (pio run -t upload) for users whose PlatformIO has its packages",
        description="Run 'pio run -e ENV -t upload --upload-port PORT' in the project directory; platformio.ini "
        "regenerates the firmware from the env's custom_robot_config first.",
    )
    fl.add_argument("--port", required=True, help="the UNO's serial port, e.g. /dev/ttyACM0")
    fl.add_argument(
        "--config",
        type=Path,
        default=None,
        help="robot configuration TOML to generate the firmware from (default: the env's custom_robot_config)",
    )
    fl.add_argument(
        "--env",
        default="uno",
        help="PlatformIO environment in platformio.ini (default uno: examples/robot.toml; uno-mcp4725: the DAC example)",
    )
    fl.add_argument("--project", type=Path, default=Path("."), help="directory with platformio.ini (default: .)")
    fl.set_defaults(func=cmd_firmware_flash)

    proto = sub.add_parser("protocol", help="the trial protocol: render its C header, print its hash")
    proto_sub = proto.add_subparsers(dest="protocol_command", metavar="ACTION")
    proto_sub.required = True
    header = proto_sub.add_parser("header", help="render the firmware's protocol.h from the spec")
    header.add_argument("--out", type=Path, default=None, help="write here (default: print)")
    header.set_defaults(func=cmd_protocol_header)

    plant = sub.add_parser("plant", help="print or check plant parameter files")
    plant_sub = plant.add_subparsers(dest="plant_command", metavar="ACTION")
    plant_sub.required = True
    show = plant_sub.add_parser("show", help="print a preset or file as TOML (a starting point for your robot)")
    show.add_argument("plant", metavar="{" + ",".join(PRESETS) + ",PATH.toml}")
    show.set_defaults(func=cmd_plant_show)
    check = plant_sub.add_parser("check", help="validate a plant file and report its time constants and voltage range")
    check.add_argument("plant", metavar="{" + ",".join(PRESETS) + ",PATH.toml}")
    check.add_argument("--json", action="store_true")
    check.set_defaults(func=cmd_plant_check)
    return parser


def _grid(args):
    traj = load_trajectory(args.trajectory, duration=args.duration)
    t, y_d = traj.sample(args.dt)
    return traj, t, y_d


def default_shown(n: int) -> list[int]:
    return [k for k in (1, 5, 10, 20, 50) if k <= n] or [n]


def table_row(maer: list[float]) -> dict[str, float]:
    """MAER (percent) at Table 2's iterations that were run."""
    return {str(k): maer[k - 1] for k in TABLE2_ITERATIONS if k <= len(maer)}


def _make_law(args, params):
    return make_law(
        args.law,
        args.gain,
        args.dt,
        params,
        q_cutoff_hz=args.q_cutoff,
        s_rel=args.s_rel,
        r_rel=args.r_rel,
        domain=args.domain,
    )


def cmd_simulate(args) -> int:
    import numpy as np

    from host_ilc.learning.robustness import draw_mismatch

    params = DEAParams.load(args.plant)
    traj, t, y_d = _grid(args)
    law = _make_law(args, params)
    if args.model == "voltage":
        params.check_voltage_drive()
    elif args.domain != "u":
        raise HostILCError(
            f"--domain {args.domain} needs --model voltage (the linear model's input is the virtual acceleration u)"
        )
    if args.noise < 0:
        raise HostILCError(f"--noise {args.noise} must be ≥ 0 (cm)")
    rng = np.random.default_rng(args.seed)
    truth = draw_mismatch(params, args.mismatch, rng) if args.mismatch else None
    shown = args.show or default_shown(args.iterations)
    keep = None if args.out is not None else (lambda k: k in shown)
    progress = ProgressLine(args.iterations, enabled=None if not args.json else False)
    result = simulate(
        params,
        law,
        t,
        y_d,
        args.iterations,
        model=args.model,
        keep=keep,
        progress=progress,
        true_params=truth,
        noise_cm=args.noise,
        rng=rng,
        target_maer=args.target_maer,
        limits=(
            VoltageLimits(params.v_max, params.v_min if args.dead_band else 0.0, args.slew)
            if (args.slew or args.dead_band)
            else None
        ),
    )
    progress.close()
    maer = result.maer
    row = table_row(maer)
    summary = {
        "trajectory": traj.name,
        "law": law.name,
        "gain": law.gain,
        "model": args.model,
        "plant": params.label,
        "dt": args.dt,
        "duration": traj.duration,
        "iterations": args.iterations,
        "iterations_run": len(maer),
        "maer_iteration0": result.iterations[0].maer,
        "maer": maer,
        "maer_measured": [it.maer_measured for it in result.iterations if it.index >= 1],
        "mismatch": args.mismatch,
        "noise_cm": args.noise,
        "seed": args.seed,
        "table2": row,
        "out": str(args.out) if args.out is not None else None,
    }
    if args.target_maer is not None:
        summary["trials_to_target"] = result.trials_to_target
    if len(maer) < args.iterations and result.trials_to_target is None:
        summary["stopped"] = f"the error became non-finite at iteration {len(maer)}; the law diverged"
    if args.out is not None:
        _write_simulation(args, result, summary, shown)
    if args.json:
        print(json.dumps(summary))
    else:
        robot = f"plant {params.label}" + (
            f" (true robot: ±{args.mismatch:g} draw, seed {args.seed})" if args.mismatch else ""
        )
        noise = f", noise {args.noise:g} cm" if args.noise else ""
        print(
            f"{law.name} law, gain {law.gain:g}, trajectory {traj.name}, {args.model} model, {robot}{noise}, dt {args.dt:g} s"
        )
        if len(maer) <= 20:
            print("MAER % by trial: " + "  ".join(f"{it.maer:.2f}" for it in result.iterations))
        if row:
            print("ITN    " + "".join(f"{k:>10}" for k in row))
            print("MAER % " + "".join(f"{v:>10.2f}" for v in row.values()))
        print(f"final MAER after {len(maer)} iterations: {maer[-1]:.3f} %")
        if "stopped" in summary:
            print(summary["stopped"])
        if args.out is not None:
            print(f"wrote {args.out}")
    return 0


def _write_simulation(args, result, summary, shown) -> None:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    for it in result.iterations:
        cols = {"t": result.t, "y_d": result.y_d, "u": it.u, "y": it.y, "e": it.e}
        if it.volts is not None:
            cols["volts"] = it.volts
        write_csv(out / f"iteration_{it.index:03d}.csv", cols)
    write_text(
        out / "maer.csv",
        "iteration,maer_percent\n" + "".join(f"{it.index},{it.maer:.10g}\n" for it in result.iterations),
    )
    if not args.no_plot:
        from host_ilc.lab.plotting import plot_maer, plot_tracking

        title = f"{summary['trajectory']}: {summary['law']} γ={summary['gain']:g}, {summary['model']} model"
        plot_tracking(result, shown, out / "tracking.png", title)
        plot_maer(result, out / "maer.png", title)
        summary["figures"] = ["tracking.png", "maer.png"]
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")


def cmd_analyze(args) -> int:
    from host_ilc.learning.analysis import robustness

    params = DEAParams.load(args.plant)
    traj, t, _ = _grid(args)
    if args.domain != "u":
        raise HostILCError(
            f"analyze works on the linear model, whose input is the virtual acceleration u; --domain {args.domain} "
            "laws are linearised differently for the voltage plant and cannot be analysed here yet"
        )
    law = _make_law(args, params)
    model = StateSpace.from_params(params).discretize(args.dt)
    toeplitz = hasattr(law, "learning_column") and getattr(law, "q_cutoff_hz", None) is None
    report = analyze(law, model, samples=t.size - 1) if toeplitz else None
    robust = robustness(lambda dt: _make_law(_with_dt(args, dt), params), params, traj.duration, args.dt)
    if args.json:
        data = report.to_dict() if report is not None else {"law": law.name, "gain": law.gain, "dt": args.dt}
        data.update(trajectory=traj.name, plant=params.label, robustness=robust)
        print(json.dumps(data))
        return 0
    print(f"{law.name} law, gain {law.gain:g} on plant {params.label}, dt {args.dt:g} s, trajectory {traj.name}")
    if report is not None:
        print(f"  samples per trial:             {report.samples}")
        print(f"  diagonal of T (1 - l0*h1):     {report.diagonal:.6g}")
        print(f"  spectral radius rho(T):        {report.spectral_radius:.6g}")
        print(f"  induced 2-norm ||T||_2:        {report.norm_2:.6g}")
        print(f"  frequency test max|T(e^jw)|:   {report.freq_max:.6g} at {report.freq_max_hz:.4g} Hz")
        print(f"  |T| at fundamental {report.fundamental_hz:.4g} Hz:    {report.factor_at_fundamental:.9g}")
        print(f"verdict: {report.verdict}")
        print(report.explanation)
    band = f" in the Q-filter's pass band (< {robust['band_hz']:g} Hz)" if robust["band_hz"] else ""
    print(
        f"robustness (lifted, {robust['samples']} samples at dt {robust['dt']:.4g} s){band}: ||I - G L||_2 = "
        f"{robust['norm_2']:.4g}, monotonic margin {robust['monotonic_margin']:+.4g}"
    )
    if robust["monotonic_margin"] <= 0:
        print("  not monotonic even on the nominal model: no mismatch is tolerated in the monotonic sense")
    else:
        print("  the error still decreases monotonically when every parameter of a group changes together by:")
        for group, lim in robust["tolerated_mismatch"].items():
            print(
                f"    {group:<14} -{100 * lim['decrease']:.0f} % .. +{100 * lim['increase']:.0f} %  (search limit 90 %)"
            )
    return 0


def _with_dt(args, dt):
    copy = argparse.Namespace(**vars(args))
    copy.dt = dt
    return copy


def cmd_plant_show(args) -> int:
    if args.plant in PRESETS:
        sys.stdout.write(preset_text(args.plant))
    else:
        sys.stdout.write(DEAParams.from_toml(args.plant).to_toml())
    return 0


def cmd_plant_check(args) -> int:
    params = DEAParams.load(args.plant)
    taus = params.time_constants()
    try:
        params.check_voltage_drive()
        drive = None
    except HostILCError as exc:
        drive = str(exc)
    ss = StateSpace.from_params(params)
    info = {
        "plant": params.label,
        "time_constants_s": list(taus),
        "static_gain_s2": ss.static_gain(),
        "pull_in_kV": params.pull_in_voltage(),
        "voltage_drive": "ok" if drive is None else drive,
    }
    if args.json:
        print(json.dumps({k: (v if not (isinstance(v, float) and math.isinf(v)) else "inf") for k, v in info.items()}))
        return 0
    print(f"{params.label}: valid")
    print("  creep time constants c_h/k_h: " + ", ".join(f"{tau:.4g} s" for tau in taus))
    print(f"  static gain from u to x (m/k): {info['static_gain_s2']:.4g} s^2")
    print(f"  voltage drive in [{params.v_min:g}, {params.v_max:g}] kV: " + ("ok" if drive is None else "NOT POSSIBLE"))
    if drive is not None:
        print("  " + drive)
    return 0


def cmd_info(args) -> int:
    from host_ilc.device.link import Link

    with Link.open(args.port, baud=args.baud) as dev:
        if args.config is not None:
            from host_ilc.firmware.robotconfig import RobotConfig

            dev.check_config(RobotConfig.from_toml(args.config))
        info = dev.info.to_dict()
        fit = dev.sync(args.sync_seconds) if args.sync_seconds else None
    if fit is not None:
        info.update(
            offset_s=fit.offset_s, drift_ppm=fit.drift_ppm, sync_samples=fit.samples_used, rtt_min_s=fit.rtt_min_s
        )
    if args.json:
        print(json.dumps(info))
        return 0
    width = max(len(k) for k in info)
    for key, value in info.items():
        print(f"{key:<{width}}  {value}")
    return 0


def cmd_sim_device(args) -> int:
    from host_ilc.device.simdevice.protocol_sim import parse_url
    from host_ilc.device.simdevice.pty import PtyServer
    from host_ilc.device.simdevice.transport import SimTransport

    config, link = parse_url("sim://?" + args.options.lstrip("?"))
    udp = None
    if args.mocap_udp:
        host, _, port = args.mocap_udp.rpartition(":")
        if not host or not port.isdigit():
            raise HostILCError(f"--mocap-udp {args.mocap_udp!r} must be HOST:PORT, e.g. 127.0.0.1:5005")
        udp = (host, int(port))
    server = PtyServer(SimTransport(config, **link), mocap_udp=udp, mocap_dir=args.mocap_dir)
    print(server.path, flush=True)
    try:
        server.serve(args.duration)
    except KeyboardInterrupt:
        pass
    return 0


def cmd_emulate(args) -> int:
    import select
    import time

    from host_ilc.device.emulator import Emulator
    from host_ilc.firmware.robotconfig import RobotConfig

    config = RobotConfig.from_toml(args.config)
    with Emulator(
        config, speed=args.speed, clock_ppm=args.clock_ppm, reset_on_open=not args.no_reset_on_open, log=args.log
    ) as emu:
        print(emu.port, flush=True)
        print(
            f"emulated UNO running {emu.elf} on {emu.port} (speed {args.speed:g}, clock {args.clock_ppm:+g} ppm)"
            + (f"; recording to {args.log}" if args.log else ""),
            file=sys.stderr,
            flush=True,
        )
        deadline = None if args.duration is None else time.monotonic() + args.duration
        interactive = sys.stdin is not None and sys.stdin.isatty()
        try:
            while emu.running and (deadline is None or time.monotonic() < deadline):
                if interactive and select.select([sys.stdin], [], [], 0.2)[0]:
                    line = sys.stdin.readline()
                    if not line:
                        interactive = False
                        continue
                    cmd = line.strip()
                    if cmd in ("reset", "hang", "spin", "quit"):
                        emu.command(cmd)
                    elif cmd:
                        print("commands: reset, hang, spin, quit", file=sys.stderr, flush=True)
                else:
                    time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        summary = emu.stop()
    if summary:
        print(summary, file=sys.stderr)
    return 0


class _signals_interrupt:
    """While a device is driven, SIGTERM and SIGHUP (kill, a closed terminal) act like Ctrl-C: the trial is
    aborted at once (output 0, feet off) instead of waiting for the firmware's host-silence timeout."""

    SIGNALS = ("SIGTERM", "SIGHUP")

    def __enter__(self):
        import signal

        def interrupt(signum, _frame):
            raise KeyboardInterrupt(f"signal {signum}")

        self._old = {}
        for name in self.SIGNALS:
            sig = getattr(signal, name, None)
            if sig is not None:
                self._old[sig] = signal.signal(sig, interrupt)
        return self

    def __exit__(self, *exc):
        import signal

        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def cmd_learn(args) -> int:
    import time as _time

    from host_ilc.lab.learn import LearnSettings, Plan, learn, replay, run_meta
    from host_ilc.device.link import Link
    from host_ilc.lab.measure import open_source
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.rundir import RunDir

    frozen_keys = ("config", "trajectory", "law", "gain", "q_cutoff", "s_rel", "r_rel", "domain", "duration", "plant")
    if args.resume:
        if args.run_dir is None:
            raise HostILCError("--resume needs --run-dir DIR, the run to continue")
        given = [k for k in frozen_keys if getattr(args, k) is not None]
        if given:
            raise HostILCError(
                f"--resume continues with the run's frozen settings; drop --{given[0].replace('_', '-')} "
                f"(they are in {args.run_dir}/run.json)"
            )
        run = RunDir.open(args.run_dir)
        run.lock()
        removed = run.clean_partial()
        meta = run.meta
        try:
            settings = LearnSettings(**meta["settings"])
        except (KeyError, TypeError) as exc:
            raise HostILCError(
                f"{run.path}/run.json: its settings cannot be read by this host-ilc ({exc}); start a new run"
            ) from None
        config = RobotConfig.from_toml(run.path / "robot.toml")
        params = DEAParams.from_toml(run.path / "plant.toml")
        frozen = run.trajectory()
    else:
        if args.config is None or args.trajectory is None:
            raise HostILCError("learn needs --config robot.toml and --trajectory {S,M,PATH.csv} (or --resume)")
        config = RobotConfig.from_toml(args.config)
        params = DEAParams.load(args.plant or "default")
        trajectory = args.trajectory if args.trajectory in ("S", "M") else str(Path(args.trajectory).resolve())
        settings = LearnSettings(trajectory=trajectory, duration_s=args.duration)
        frozen = None
        for key, attr in (("law", "law"), ("gain", "gain"), ("q_cutoff", "q_cutoff_hz"), ("s_rel", "s_rel"),
                          ("r_rel", "r_rel"), ("domain", "domain")):  # fmt: skip
            if getattr(args, key) is not None:
                setattr(settings, attr, getattr(args, key))
        if args.law is not None and args.law != "norm-optimal":
            # another law: its own defaults, not the norm-optimal ones
            settings.gain = args.gain
            settings.q_cutoff_hz = args.q_cutoff
        removed = []
    for key, attr in (("trials", "trials"), ("target_maer", "target_maer"), ("rest", "rest_s"),
                      ("max_failures", "max_failures"), ("mocap", "mocap")):  # fmt: skip
        if getattr(args, key) is not None:
            setattr(settings, attr, getattr(args, key))
    if args.prompt:
        settings.prompt = True
    if settings.prompt and not sys.stdin.isatty():
        raise HostILCError("--prompt asks the operator before each trial and needs a terminal on stdin")
    plan = Plan.build(settings, config, params, frozen)
    source = open_source(settings.mocap, args.port)
    say = (
        (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else (lambda line: print(line, flush=True))
    )
    live = ProgressLine(0, enabled=None if not args.json else False)

    def playing(elapsed, duration):
        if live.enabled:
            live.stream.write(f"\r  playing {min(elapsed, duration):6.1f} / {duration:.1f} s ")
            live.stream.flush()

    def report_line(line):
        if live.enabled:
            live.stream.write("\r" + " " * 40 + "\r")
        say(line)

    with Link.open(args.port, baud=args.baud or config.baud) as link:
        link.check_config(config)
        if args.resume:
            prog = replay(plan, run)
            say(
                f"resuming {run.path}: {len(prog.rows)} trials saved, next ITN {prog.iteration}"
                + (f" (removed the partial {', '.join(removed)})" if removed else "")
            )
        else:
            run_dir = args.run_dir or Path("runs") / _time.strftime("learn-%Y%m%d-%H%M%S")
            robot_text = Path(args.config).read_text(encoding="utf-8")
            run = RunDir.create(run_dir, run_meta(plan, args.port, source.name, sys.argv[1:]), robot_text,
                                params.to_toml(), plan.t, plan.y_d)  # fmt: skip
            prog = None
            say(
                f"learning {settings.trajectory} ({plan.t.size} knots at {config.knot_rate_hz} Hz) with {settings.law} "
                f"in the {settings.domain} domain on {args.port} (firmware {link.info.firmware}); run in {run.path}"
            )
        try:
            with _signals_interrupt():
                out = learn(link, source, plan, run, prog, say=report_line, playing=playing)
        except KeyboardInterrupt:
            if live.enabled:
                live.stream.write("\n")
            print(
                f"interrupted: the device aborts the trial (output 0, feet off); the saved trials are in {run.path}. "
                f"Continue with: host-ilc learn --resume --run-dir {run.path} --port ...",
                file=sys.stderr,
                flush=True,
            )
            raise
        finally:
            run.unlock()
    out["run_dir"] = str(run.path)
    if args.report:
        from host_ilc.lab.report import RunReport

        out["figures"] = [str(p) for p in RunReport.load(run.path).figures(run.path / "report")]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"stopped: {out['stop']}")
        if out["final_maer"] is not None:
            print(
                f"final MAER {out['final_maer']:.3f} %, best {out['best_maer']:.3f} %; report: host-ilc report {run.path}"
            )
        for p in out.get("figures", []):
            print(f"wrote {p}")
    stopped_badly = out["stop"].startswith(("the port is gone",)) or "failed in a row" in out["stop"]
    return 1 if stopped_badly else 0


def cmd_identify(args) -> int:
    import time as _time

    from host_ilc.lab import excitation
    from host_ilc.lab.identify import fit, parse_free
    from host_ilc.lab.idrun import identify_meta, record_signals, records_from_run
    from host_ilc.lab.rundir import RunDir

    free = parse_free(args.free)
    say = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else print
    if args.from_run is not None:
        from host_ilc.firmware.robotconfig import RobotConfig

        run = RunDir.open(args.from_run)
        own = run.path / "plant.toml"
        base = DEAParams.load(args.plant) if args.plant is not None or not own.exists() else DEAParams.from_toml(own)
        v_top = None
        if (run.path / "robot.toml").exists():
            robot = RobotConfig.from_toml(run.path / "robot.toml")
            v_top = robot.vmax_code * robot.kv_per_code
        est, val, how = records_from_run(run)
        say(f"fitting {run.path}: {how}; start and fixed values from {base.label}")
    else:
        from host_ilc.device.link import Link
        from host_ilc.lab.measure import open_source
        from host_ilc.firmware.robotconfig import RobotConfig

        if args.config is None:
            raise HostILCError(
                "identify --port needs --config robot.toml (the configuration the firmware was made from)"
            )
        base = DEAParams.load(args.plant or "default")
        config = RobotConfig.from_toml(args.config)
        dt = 1.0 / config.knot_rate_hz
        v_max = v_top = min(base.v_max, config.vmax_code * config.kv_per_code)
        shape = dict(v_max=v_max, frequency_hz=args.frequency, amplitude_kv=args.amplitude, offset_kv=args.offset)
        signals = [("estimation", excitation.make(args.signal, dt, args.duration, **shape))] * args.repeats
        if args.validate != "none":
            for spec in (v.strip() for v in args.validate.split(",") if v.strip()):
                signals.append(("validation", excitation.make(spec, dt, args.validation_duration, **shape)))
        for role, exc in signals:  # before anything is played or stored
            if exc.t.size > config.lut_capacity:
                option = "--duration" if role == "estimation" else "--validation-duration"
                raise HostILCError(
                    f"the {role} signal {exc.name} needs {exc.t.size} knots at {config.knot_rate_hz} Hz; the device "
                    f"holds {config.lut_capacity} ([playback] lut_capacity): shorten it ({option} "
                    f"{(config.lut_capacity - 1) / config.knot_rate_hz:.3g} at most)"
                )
        source = open_source(args.mocap, args.port)
        run_dir = args.run_dir or Path("runs") / _time.strftime("identify-%Y%m%d-%H%M%S")
        with Link.open(args.port, baud=config.baud) as link:
            link.check_config(config)
            run = RunDir.create(run_dir, identify_meta(args.port, signals, free, base.label),
                                Path(args.config).read_text(encoding="utf-8"), base.to_toml(), None, None)  # fmt: skip
            try:
                with _signals_interrupt():
                    record_signals(link, config, signals, source, run, say=say, rest_s=args.rest, v_max=v_max)
            finally:
                run.unlock()
        est, val, _how = records_from_run(run)
    result = fit(est, base, free, validation=val, starts=args.starts, v_max=v_top)
    out = args.out or run.path / "plant-identified.toml"
    write_text(out, result.params.to_toml())
    summary = {**result.to_dict(), "run_dir": str(run.path), "plant_toml": str(out)}
    if not args.no_plot:
        from host_ilc.lab.plotting import plot_identification

        figure = run.path / "identify.png" if args.out is None else Path(out).with_suffix(".png")
        plot_identification(result, est, val, figure)
        summary["figure"] = str(figure)
    if not result.converged:
        say("warning: the least-squares fit stopped at its evaluation limit before converging; try more --starts")
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{'parameter':<10} {'start':>12} {'identified':>12} {'± (1σ)':>8}")
    for k in result.free:
        print(f"{k:<10} {getattr(base, k):>12.6g} {getattr(result.params, k):>12.6g} {100 * result.rel_std[k]:>7.1f}%")
    for name, value in result.fit_estimation.items():
        print(f"fit {value:6.2f} %  estimation  {name}")
    for name, value in result.fit_validation.items():
        print(f"fit {value:6.2f} %  validation  {name}")
    print(f"wrote {out}" + (f" and {summary['figure']}" if "figure" in summary else ""))
    return 0


def cmd_report(args) -> int:
    from host_ilc.lab.report import RunReport

    rep = RunReport.load(args.run_dir)
    figures = []
    if not args.no_plot:
        figures = rep.figures(args.out or rep.run.path / "report", args.show)
    if args.json:
        print(json.dumps({**rep.to_dict(), "figures": [str(p) for p in figures]}))
    else:
        print(rep.text())
        for p in figures:
            print(f"wrote {p}")
    return 0


def cmd_firmware_generate(args) -> int:
    from host_ilc.firmware.codegen import generate_firmware
    from host_ilc.firmware.robotconfig import RobotConfig

    config = RobotConfig.from_toml(args.config)
    paths = generate_firmware(config, args.out)
    budget = config.ram_budget()
    print(f"config hash {config.config_hash:08x}; SRAM estimate {budget['total']} of 2048 B (table {budget['lut']} B)")
    for path in paths:
        print(f"wrote {path}")
    return 0


def cmd_firmware_build(args) -> int:
    from host_ilc.firmware.build import FLASH_BYTES, build
    from host_ilc.firmware.robotconfig import SRAM_BYTES, RobotConfig

    result = build(RobotConfig.from_toml(args.config), args.out)
    print(f"flash {result.flash_bytes} of {FLASH_BYTES} B, static RAM {result.sram_bytes} of {SRAM_BYTES} B")
    print(f"wrote {result.elf} and {result.hex}")
    return 0


def cmd_firmware_flash(args) -> int:
    import shutil
    import subprocess

    pio = shutil.which("pio") or shutil.which("platformio")
    if pio is None:
        raise HostILCError(
            "flashing needs PlatformIO (pip install platformio; its atmelavr platform is downloaded on first use). "
            "Without it: host-ilc firmware build, then avrdude -p m328p -c arduino -P PORT -b 115200 -U flash:w:firmware/firmware.hex"
        )
    if not (args.project / "platformio.ini").exists():
        raise HostILCError(f"{args.project}/platformio.ini not found; run from the host-ilc checkout or pass --project")
    env = dict(os.environ)
    if args.config is not None:
        from host_ilc.firmware.robotconfig import RobotConfig

        config = RobotConfig.from_toml(args.config)  # checked here first: a clear error before PlatformIO runs
        env["HOST_ILC_ROBOT_CONFIG"] = str(Path(args.config).resolve())
        print(f"flashing firmware for {args.config} (config hash {config.config_hash:08x}, Vmax {config.v_max} kV)")
    return subprocess.call(
        [pio, "run", "-d", str(args.project), "-e", args.env, "-t", "upload", "--upload-port", args.port], env=env
    )


def cmd_protocol_header(args) -> int:
    from host_ilc.firmware.codegen import render_protocol_header

    text = render_protocol_header()
    if args.out is None:
        sys.stdout.write(text)
    else:
        write_text(args.out, text)
        print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except HostILCError as exc:
        print(f"host-ilc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("host-ilc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
