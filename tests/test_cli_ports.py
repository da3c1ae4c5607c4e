"""``host-ilc ports``: the serial ports, with the likely UNOs and possible clones marked (pyserial faked)."""

from __future__ import annotations

import json

import pytest
from serial.tools import list_ports, list_ports_common

from host_ilc.cli import main


def fake_port(device, vid=None, pid=None, serial_number=None, product=None, manufacturer=None):
    info = list_ports_common.ListPortInfo(device, skip_link_detection=True)
    info.vid, info.pid, info.serial_number, info.product, info.manufacturer = (
        vid, pid, serial_number, product, manufacturer
    )  # fmt: skip
    if vid is not None:
        info.apply_usb_info()
    return info


PORTS = [
    fake_port("/dev/ttyS0"),
    fake_port("/dev/ttyUSB0", 0x1A86, 0x7523, product="USB2.0-Serial"),
    fake_port("/dev/ttyACM0", 0x2341, 0x0043, "75833353035351E0A1A1", "Arduino Uno", "Arduino (www.arduino.cc)"),
    fake_port("/dev/ttyACM1", 0x2A03, 0x0043, "85430353531351B0E1D1", "Arduino Uno"),
    fake_port("/dev/ttyUSB1", 0x0403, 0x6001, "A50285BI", "FT232R USB UART"),
    fake_port("/dev/ttyUSB2", 0x10C4, 0xEA60, "0001", "CP2102 USB to UART Bridge Controller"),
    fake_port("/dev/ttyUSB3", 0x0403, 0x6015, "DN0001", "FT231X"),  # an FTDI chip no UNO clone uses
]


@pytest.fixture
def ports(monkeypatch):
    found = list(PORTS)
    monkeypatch.setattr(list_ports, "comports", lambda *args, **kwargs: list(found))
    return found


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_marks_the_unos_and_the_possible_clones(ports, capsys):
    code, out, _ = run(capsys, "ports", "--json")
    assert code == 0
    entries = {e["device"]: e for e in json.loads(out)}
    assert set(entries) == {p.device for p in PORTS}
    assert {d for d, e in entries.items() if e["likely_uno"]} == {"/dev/ttyACM0", "/dev/ttyACM1"}
    assert {d for d, e in entries.items() if e["possible_clone"]} == {"/dev/ttyUSB0", "/dev/ttyUSB1", "/dev/ttyUSB2"}
    uno = entries["/dev/ttyACM0"]
    assert uno["vid_pid"] == "2341:0043" and uno["serial_number"] == "75833353035351E0A1A1"
    assert uno["description"] == "Arduino Uno" and "likely an UNO" in uno["note"]
    assert "CH340" in entries["/dev/ttyUSB0"]["note"] and "possibly an UNO clone" in entries["/dev/ttyUSB0"]["note"]
    assert "CP210x" in entries["/dev/ttyUSB2"]["note"]
    plain = entries["/dev/ttyS0"]
    assert plain["vid_pid"] is None and plain["note"] is None and not plain["likely_uno"]
    assert entries["/dev/ttyUSB3"]["note"] is None  # FTDI's vendor, another chip
    order = [e["device"] for e in json.loads(out)]
    assert order[:2] == ["/dev/ttyACM0", "/dev/ttyACM1"]  # the likely UNOs first


def test_text_table_has_every_column_and_the_marks(ports, capsys):
    code, out, _ = run(capsys, "ports")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split() == ["DEVICE", "DESCRIPTION", "VID:PID", "SERIAL"]
    acm0 = next(line for line in lines if line.startswith("/dev/ttyACM0"))
    assert "2341:0043" in acm0 and "75833353035351E0A1A1" in acm0 and "likely an UNO" in acm0
    usb0 = next(line for line in lines if line.startswith("/dev/ttyUSB0"))
    assert "1A86:7523" in usb0 and "possibly an UNO clone (CH340)" in usb0
    assert "sim://" in out and "emu://" in out
    assert "Check:" not in out  # an UNO was found: no checklist


def test_no_ports_says_so_with_the_checklist_and_the_urls(monkeypatch, capsys):
    monkeypatch.setattr(list_ports, "comports", lambda *args, **kwargs: [])
    code, out, _ = run(capsys, "ports")
    assert code == 0
    assert out.startswith("no serial ports found")
    for fragment in ("cable", "dialout", "ls /dev/ttyACM*", "sim://?config=", "emu://?config="):
        assert fragment in out
    code, out, err = run(capsys, "ports", "--json")
    assert code == 0 and json.loads(out) == [] and "no serial ports found" in err


def test_ports_but_no_uno_gives_the_checklist(monkeypatch, capsys):
    monkeypatch.setattr(list_ports, "comports", lambda *args, **kwargs: [fake_port("/dev/ttyS0")])
    code, out, _ = run(capsys, "ports")
    assert code == 0 and "none of these looks like an UNO" in out and "dialout" in out


def test_com_ports_are_listed_and_marked_as_on_windows(monkeypatch, capsys):
    """What pyserial's list_ports_windows gives on the lab's Windows PC: COM ports, the same USB IDs."""
    found = [fake_port("COM1"), fake_port("COM3", 0x2341, 0x0043, "75833353035351E0A1A1", "Arduino Uno"),
             fake_port("COM4", 0x1A86, 0x7523, product="USB-SERIAL CH340")]  # fmt: skip
    monkeypatch.setattr(list_ports, "comports", lambda *args, **kwargs: list(found))
    code, out, _ = run(capsys, "ports", "--json")
    assert code == 0
    entries = {e["device"]: e for e in json.loads(out)}
    assert set(entries) == {"COM1", "COM3", "COM4"}
    assert entries["COM3"]["likely_uno"] and entries["COM3"]["note"] == "likely an UNO (Arduino)"
    assert entries["COM4"]["possible_clone"] and entries["COM4"]["note"] == "possibly an UNO clone (CH340)"
    assert not entries["COM1"]["likely_uno"] and entries["COM1"]["note"] is None
