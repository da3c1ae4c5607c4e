"""``host-ilc ports``: list this machine's serial ports and mark the ones that look like an Arduino UNO."""

from __future__ import annotations

import argparse
import json
import os

from host_ilc.cli.common import EPILOG

#: USB vendor IDs of Arduino boards (Arduino LLC and Arduino SRL): a genuine UNO's ATmega16U2 reports one of them.
ARDUINO_VIDS = {0x2341: "Arduino", 0x2A03: "Arduino (arduino.org)"}
#: (VID, PID) of the USB-serial chips of common UNO clones.
CLONE_CHIPS = {
    (0x1A86, 0x7523): "CH340",
    (0x0403, 0x6001): "FTDI FT232R",
    (0x10C4, 0xEA60): "CP210x",
}

CHECKLIST_POSIX = """\
  - the USB cable: plugged in at both ends, and one that carries data (some cables only charge);
  - the board powers up (its ON LED is lit);
  - the port appears when you plug it in: ls /dev/ttyACM* /dev/ttyUSB* (a genuine UNO is /dev/ttyACM0, a
    CH340 clone /dev/ttyUSB0; 'sudo dmesg | tail' shows what the kernel saw);
  - you may open it: the ports belong to the group dialout ('groups' lists yours; add yourself with
    'sudo usermod -aG dialout $USER', then log out and back in)."""
CHECKLIST_WINDOWS = """\
  - the USB cable: plugged in at both ends, and one that carries data (some cables only charge);
  - the board powers up (its ON LED is lit);
  - the port appears when you plug it in: Device Manager, Ports (COM & LPT): "Arduino Uno (COM3)" for a
    genuine UNO, "USB-SERIAL CH340 (COMn)" for a clone (a CH340 clone may need its driver from the chip's maker);
  - no other program has it open (the Arduino IDE's serial monitor, another host-ilc): Windows gives a
    COM port to one program at a time."""
#: What to check when no port shows up, on this platform.
CHECKLIST = CHECKLIST_WINDOWS if os.name == "nt" else CHECKLIST_POSIX

WITHOUT_A_BOARD = """\
without a board: --port 'sim://?config=robot.toml&speed=10' is the simulated device and robot, --port
'emu://?config=robot.toml' the generated firmware emulated in simavr (host-ilc learn --help)."""


def register(sub) -> None:
    ports = sub.add_parser(
        "ports",
        description="List the serial ports this machine has (pyserial's list_ports): device, description, USB "
        "VID:PID and serial number. A port with an Arduino vendor ID (2341, 2A03) is marked as an UNO; one with "
        "the USB-serial chip of a common clone (CH340 1A86:7523, FTDI 0403:6001, CP210x 10C4:EA60) as possibly "
        "an UNO clone. Use the device as --port.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ports.add_argument("--json", action="store_true", help="print one JSON list of ports instead of a table")
    ports.set_defaults(func=cmd_ports)


def uno_guess(vid: int | None, pid: int | None) -> str | None:
    """What a port's USB IDs say about it: ``"likely an UNO (Arduino)"``, ``"possibly an UNO clone (CH340)"``, or
    None (no Arduino vendor ID, no clone chip)."""
    if vid in ARDUINO_VIDS:
        return f"likely an UNO ({ARDUINO_VIDS[vid]})"
    chip = CLONE_CHIPS.get((vid, pid))
    return f"possibly an UNO clone ({chip})" if chip else None


def port_entry(info) -> dict:
    """One port as a dict (the JSON output's items), from a pyserial ``ListPortInfo``."""
    vid, pid = info.vid, info.pid
    guess = uno_guess(vid, pid)
    return {
        "device": info.device,
        "description": info.description,
        "vid_pid": f"{vid:04X}:{pid:04X}" if vid is not None and pid is not None else None,
        "serial_number": info.serial_number,
        "manufacturer": info.manufacturer,
        "likely_uno": guess is not None and guess.startswith("likely"),
        "possible_clone": guess is not None and guess.startswith("possibly"),
        "note": guess,
    }


def list_ports() -> list[dict]:
    from serial.tools import list_ports as pyserial_ports

    entries = [port_entry(p) for p in sorted(pyserial_ports.comports())]
    # the likely UNOs first, then the possible clones, then the rest (each in pyserial's order)
    return sorted(entries, key=lambda e: (not e["likely_uno"], not e["possible_clone"]))


def cmd_ports(args) -> int:
    import sys

    entries = list_ports()
    if args.json:
        print(json.dumps(entries))
        if not entries:
            print("no serial ports found; run host-ilc ports without --json for what to check", file=sys.stderr)
        return 0
    if not entries:
        print("no serial ports found. Check:\n" + CHECKLIST)
        print(WITHOUT_A_BOARD)
        return 0
    rows = [("DEVICE", "DESCRIPTION", "VID:PID", "SERIAL", "")]
    rows += [(e["device"], e["description"] or "", e["vid_pid"] or "-", e["serial_number"] or "-",
              e["note"] or "") for e in entries]  # fmt: skip
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    for row in rows:
        print(("  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths, strict=True)) + "  " + row[4]).rstrip())
    if not any(e["likely_uno"] or e["possible_clone"] for e in entries):
        print("none of these looks like an UNO (no Arduino or common clone USB IDs). Check:\n" + CHECKLIST)
    print(WITHOUT_A_BOARD)
    return 0
