"""The generated firmware's ELF in simavr: outputs, timing, feet, watchdog, host silence, clock error.

Everything here is measured on the harness's record (AVR cycles, 16 per µs), not on wall-clock time.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import require_emulator
from host_ilc.device.emulator import F_CPU, Emulator, EmulatorError, EmulatorLog, EmulatorProbe
from host_ilc.device.link import DeviceError, DeviceReset, Link
from host_ilc.firmware.codegen import uno_port
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.protocol.spec import BootReason, DoneReason, ErrorCode

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"
WRAP = 1 << 32

pytestmark = pytest.mark.emulator


def _require_tools():
    require_emulator()


@pytest.fixture(scope="module")
def config():
    return RobotConfig.from_toml(ROBOT)


def _emulated(config):
    _require_tools()
    with Emulator(config) as e:
        yield e


@pytest.fixture(scope="module")
def emu(config):
    yield from _emulated(config)


def firmware_interpolation(codes, steps: int) -> list[int]:
    """The documented playback: a + round((b - a)·s / steps), halves away from zero, then the last knot."""
    out = []
    for a, b in zip(codes[:-1], codes[1:], strict=True):
        for s in range(steps):
            num = (int(b) - int(a)) * s
            q = (abs(num) + steps // 2) // steps
            out.append(int(a) + (q if num >= 0 else -q))
    out.append(int(codes[-1]))
    return out


def _arm_soon(link, lead_us: int) -> int:
    """Arm ``lead_us`` device µs from now; after START_IN_PAST (a loaded host took longer than the lead between
    its ping and the ARM) again with twice the lead, up to 4 s: no test depends on an idle CPU."""
    while True:
        start = (link.device_now_us() + lead_us) % WRAP
        try:
            link.arm(start)
            return start
        except DeviceError as err:
            if err.code != ErrorCode.START_IN_PAST or lead_us > 2_000_000:
                raise
            lead_us *= 2


def _wait_for(condition, what: str, timeout: float = 60.0) -> None:
    """Wait until ``condition()`` holds (however long a loaded machine takes, up to ``timeout`` s)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen within {timeout:g} s")
        time.sleep(0.01)


def _trial(emu, link, codes, feet, load=False):
    """Play ``codes`` with ``feet``; returns (start_us, done event, output writes, port changes) of the trial."""
    link.upload_lut(codes)
    link.upload_feet(feet)
    n_out, n_port = len(emu.output_writes()), len(emu.log.ports)
    start = _arm_soon(link, 150_000)
    deadline = time.monotonic() + len(codes) / link.info.knot_rate_hz + 30
    done = None
    while done is None and time.monotonic() < deadline:
        if load:  # keep the UART and its interrupts busy while the table plays
            link.status()
            link.ping()
        else:
            link.heartbeat()
            link._pump(0.05)
        for i, ev in enumerate(link.events):
            if ev.name == "TRIAL_DONE":
                done = ev
                del link.events[i]
                break
    assert done is not None, "no TRIAL_DONE"
    time.sleep(0.05)
    return start, done, emu.output_writes()[n_out:], emu.log.ports[n_port:]


def test_recorded_output_equals_the_table_sample_for_sample_at_its_times(emu, config):
    check_sample_for_sample(emu, config)


def test_the_platformio_elf_plays_the_table_sample_for_sample(pio_elves, config):
    """The ELF users flash (pio run -e uno, built offline here) plays exactly what the in-house build plays."""
    _require_tools()
    with Emulator(config, elf=pio_elves["uno"].elf) as emu:
        check_sample_for_sample(emu, config)


def check_sample_for_sample(emu, config):
    rng = np.random.default_rng(5)
    vmax = None
    with Link.open(emu.port) as link:
        _hello_matches(link.info, config)
        vmax = link.info.vmax_code
        # steep and flat, rising and falling, the extremes included
        codes = np.concatenate([[0, vmax, vmax, 0], rng.integers(0, vmax + 1, 40), [1, 2, vmax - 1, 3]])
        feet = [(0, 0x1), (5, 0x3), (17, 0xC), (30, 0x0), (47, 0xF)]
        start, done, writes, ports = _trial(emu, link, codes, feet)
    steps = config.output_rate_hz // config.knot_rate_hz
    expected = firmware_interpolation(codes, steps)
    # the rounding is the nearest code to the straight line between knots
    exact = np.interp(np.arange(len(expected)) / steps, np.arange(codes.size), codes)
    assert np.max(np.abs(np.array(expected) - exact)) <= 0.5 + 1e-9
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == codes.size
    played = [code for _c, code in writes]
    assert played[:-1] == expected, "the output register was not written with the interpolated table"
    assert played[-1] == 0  # and zero at the end
    cycles = np.array([c for c, _code in writes])
    period = F_CPU // config.output_rate_hz
    # slot k at slot 0 + k periods (the interrupt timing test bounds the jitter)
    residual = cycles[:-1] - cycles[0] - period * np.arange(len(expected))
    assert np.all(np.abs(residual) <= 64), residual
    # slot 0 at the armed device time: within micros()' 4 µs plus the interrupt's fixed entry
    slot0_us = emu.log.device_us(int(cycles[0]))
    assert 0 <= (slot0_us - start) % WRAP <= 12, (slot0_us, start)
    # the feet switched in one port write each, in the slot of their knot, right after the output
    port, _bit = uno_port(config.foot_pins[0])
    assert all(uno_port(p)[0] == port for p in config.foot_pins)
    feet_changes = []
    last = None
    for cycle, p, value in ports:
        if p != port:
            continue
        state = emu.feet_of({port: value})
        if state != last:
            feet_changes.append((cycle, state))
            last = state
    expected_feet = [(k, s) for k, s in feet] + [(codes.size - 1, 0)]
    assert [s for _c, s in feet_changes] == [s for _k, s in expected_feet]
    for (cycle, _s), (knot, _state) in zip(feet_changes[:-1], expected_feet[:-1], strict=True):
        offset = cycle - cycles[knot * steps]
        assert 0 < offset <= 64, f"feet of knot {knot} {offset} cycles after its output write"
    # the trial end: the feet off and the output zero together, within a few µs
    assert abs(feet_changes[-1][0] - cycles[-1]) <= 64
    # the sync pin: high with slot 0, low after the configured pulse
    sport, sbit = uno_port(config.sync_pin)
    sync = [(c, (v >> sbit) & 1) for c, p, v in ports if p == sport]
    edges = [(c, level) for i, (c, level) in enumerate(sync) if i == 0 or level != sync[i - 1][1]]
    rise = next(c for c, level in edges if level == 1)
    fall = next(c for c, level in edges if level == 0 and c > rise)
    assert 0 < rise - cycles[0] <= 200
    pulse_ms = (fall - rise) / F_CPU * 1e3
    assert config.sync_pulse_ms <= pulse_ms <= config.sync_pulse_ms + 1.1  # ended by the main loop (≤ 1 ms sleeps)


def _hello_matches(info, config):
    """The ELF's HELLO carries the configuration it was generated from (item 2 of the firmware issue)."""
    from host_ilc.protocol.spec import SPEC_HASH

    assert info.config_hash == config.config_hash and info.spec_hash == SPEC_HASH
    assert (info.vmax_code, info.resolution_bits, info.lut_capacity) == (
        config.vmax_code,
        config.resolution_bits,
        config.lut_capacity,
    )
    assert (info.knot_rate_hz, info.output_rate_hz) == (config.knot_rate_hz, config.output_rate_hz)
    assert abs(info.kv_per_code - config.kv_per_code) < 1e-9
    assert info.vmax_code * config.kv_per_code <= config.v_max  # never above Vmax


def test_pwm_runs_in_mode_14_with_an_exact_duty(emu, config):
    """Timer1: fast PWM with TOP = ICR1 = max code - 1, the pin an output: code c is c / max of full scale."""
    with Link.open(emu.port):
        pass
    log = emu.log.update()
    boot = log.boots[-1][0]
    t1 = {name: value for c, name, value in log.timer1 if c >= boot}
    assert t1["ICR1"] == config.max_code - 1
    assert t1["TCCR1B"] == 0b0001_1001  # WGM13 WGM12, no prescaler
    assert t1["TCCR1A"] & 0b11 == 0b10  # WGM11 (with WGM13:12: mode 14)
    port, bit = uno_port(config.pwm_pin)
    assert any(p == port and (v >> bit) & 1 for c, p, v in log.ddrs if c >= boot)


def test_interrupt_jitter_and_output_rate_under_serial_load(emu, config):
    with Link.open(emu.port) as link:
        n = 3 * config.knot_rate_hz + 1  # 3 s
        codes = np.round(np.linspace(50, link.info.vmax_code, n)).astype(int)
        _start, done, writes, _ports = _trial(emu, link, codes, [(0, 0xF), (n // 2, 0x5)], load=True)
    assert done["reason"] == DoneReason.COMPLETE
    cycles = np.array([c for c, _code in writes[:-1]])
    period = F_CPU // config.output_rate_hz
    assert cycles.size == (n - 1) * (config.output_rate_hz // config.knot_rate_hz) + 1
    # from slot 1 on (slot 0 follows the timer restart that phases the trial)
    residual = cycles[1:] - cycles[1] - period * np.arange(cycles.size - 1)
    jitter = int(residual.max() - residual.min())
    assert jitter <= 64, f"output write jitter {jitter} cycles (goal 64)"
    rate = (cycles.size - 2) * F_CPU / (cycles[-1] - cycles[1])
    assert abs(rate - config.output_rate_hz) <= config.output_rate_hz * 64 / (cycles[-1] - cycles[1])
    # the serial load was real: the interrupt was entered late, and the lead absorbed it. The
    # firmware times the runs that played a slot (the one whose tick ended the trial is not timed)
    every = np.array([c for c, _code in writes])
    runs = emu.log.interrupts
    made = np.searchsorted(every, [i.exit for i in runs], "right") - np.searchsorted(every, [i.enter for i in runs])
    ints = [i for i, m in zip(runs, made, strict=True) if m and i.enter <= cycles[-1]]
    ends = [i for i in runs if i.enter <= every[-1] <= i.exit]
    assert len(ints) == cycles.size and ends == ints[-1:], "one interrupt a slot, the last one ending the trial"
    latency = [i.enter - i.pending for i in ints[:-1]]
    assert max(latency) > 64
    assert max(latency) < config.timer2_lead * config.timer2[0]
    # the firmware measured the same: no overrun, and its worst latency is the emulator's seen at its
    # first read of TCNT2 (after the prologue), in whole Timer2 counts
    assert done["overruns"] == 0
    prescaler = config.timer2[0]
    lo, hi = _cycles_before_the_count_is_read(emu.elf)
    counts = {(max(latency) + p) // prescaler for p in range(lo, hi + 1)}
    assert done["worst_latency_us"] in {c * prescaler // 16 for c in counts}, (
        done["worst_latency_us"],
        max(latency),
        lo,
        hi,
    )


# cycles of the instructions a prologue is made of (ATmega328P; the instruction set manual)
_AVR_CYCLES = {"push": 2, "in": 1, "eor": 1, "clr": 1, "lds": 2}


def _cycles_before_the_count_is_read(elf) -> tuple[int, int]:
    """Cycles from the output interrupt's entry to its read of TCNT2, from the ELF's disassembly.

    The low bound starts at the vector's body; the high one adds the interrupt response (4 cycles), the
    vector table's ``jmp`` (3) and the ``lds`` itself (2), as simavr's entry cycle may be taken before
    them and the read falls within the instruction.
    """
    out = subprocess.run(["avr-objdump", "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    body = out[out.index("<__vector_8>:") :].splitlines()[1:]
    cycles = 0
    for line in body:
        mnemonic = line.split("\t")[2].split()[0]
        if mnemonic == "lds" and "0x00B2" in line:  # TCNT2
            return cycles, cycles + 4 + 3 + 2
        assert mnemonic in _AVR_CYCLES, f"unexpected {mnemonic!r} before the read of TCNT2: {line}"
        cycles += _AVR_CYCLES[mnemonic]
    raise AssertionError("the output interrupt (__vector_8) never reads TCNT2")


def _hang_mid_trial(emu, config, code, feet, interrupts_off):
    """Play ``code`` with ``feet`` from knot 0, hang the firmware, and return (hang, boot) cycles of the
    watchdog reset that follows (checked: it is the watchdog's, within its period, named by the link)."""
    with Link.open(emu.port) as link:
        link.upload_lut(np.full(5 * config.knot_rate_hz, code))
        link.upload_feet([(0, feet)] if feet else [])
        _arm_soon(link, 100_000)
        link.wait_event("TRIAL_STARTED", timeout=30)
        if feet:
            link.wait_event("FOOT", timeout=30)
        hangs = len(emu.log.update().hangs)
        emu.hang(interrupts_off=interrupts_off)
        _wait_for(lambda: len(emu.log.update().hangs) > hangs and emu.log.boots[-1][0] > emu.log.hangs[-1][0],
                  "the watchdog reset after the hang")  # fmt: skip
        with pytest.raises(DeviceReset) as exc:
            link.status()
        assert exc.value.boot_reason == BootReason.WATCHDOG and "watchdog" in str(exc.value)
    log = emu.log.update()
    hang = log.hangs[-1][0]
    boot = next(c for c, _r in log.boots if c > hang)
    assert [r for c, r in log.boots if c == boot] == ["watchdog"]
    assert (boot - hang) / F_CPU <= config.watchdog_ms / 1e3 * 1.05
    return hang, boot


def test_watchdog_resets_a_hung_firmware_to_safe_outputs(emu, config):
    code = config.vmax_code // 2
    hang, boot = _hang_mid_trial(emu, config, code, 0xF, interrupts_off=True)
    # frozen while hung (never more than before), safe from the reset on
    timeline = emu.timeline()
    before = [s for s in timeline if s[0] <= hang][-1]
    assert before[1] == code and before[2] == 0xF
    assert all(s[1:3] == before[1:3] for s in timeline if hang < s[0] < boot)
    after = [s for s in timeline if s[0] >= boot]
    assert all(c == 0 and feet == 0 for _t, c, feet, _sync in after)


def test_watchdog_also_catches_a_stuck_main_loop(emu, config):
    """Interrupts still run (the table keeps playing), but the main loop no longer resets the watchdog."""
    hang, boot = _hang_mid_trial(emu, config, 100, 0, interrupts_off=False)
    assert any(hang < c < boot for c, _code in emu.log.outputs)  # the interrupt went on playing
    assert all(code == 0 and feet == 0 for c, code, feet, _s in emu.timeline() if c >= boot)


def test_host_silence_ends_the_trial_safely(emu, config):
    with Link.open(emu.port) as link:
        n = int((config.host_silence_s + 3) * config.knot_rate_hz)
        link.upload_lut(np.full(n, 300))
        link.upload_feet([(0, 0x5)])
        t0 = time.monotonic()  # before the arm, the last frame the host sends: the device's silence starts later
        _arm_soon(link, 100_000)
        done = link.wait_event("TRIAL_DONE", timeout=config.host_silence_s + 30, heartbeat_s=None)
        silent_for = time.monotonic() - t0
        assert done["reason"] == DoneReason.HOST_SILENT
        assert done["samples"] < n
        # it waited the whole silence (within the emulator's pacing to the wall clock, a few ms on a loaded host)
        assert silent_for >= config.host_silence_s - 0.02
        st = link.status()
        assert (st["output_code"], st["feet"]) == (0, 0)
    assert emu.timeline()[-1][1:3] == (0, 0)


def test_stack_stays_clear_of_the_static_data_under_load(emu, config):
    """The free RAM the firmware paints at boot: after uploads, garbage, refused requests and a trial with
    the serial line busy, part of it was never reached by the stack (interrupts included)."""
    with Link.open(emu.port) as link:
        link.upload_lut(np.arange(200) % link.info.vmax_code)
        link.port.write(bytes(range(1, 256)) + b"\x00" + b"\x01\x00" * 50)  # unreadable frames, each an ERROR
        link.heartbeat()
        _trial(emu, link, np.full(2 * config.knot_rate_hz, 300), [(0, 0x3)], load=True)
        free, used = emu.stack_use()
    print(f"stack: deepest use {used} B, {free} B of the painted RAM never reached")
    assert free >= 32, (free, used)
    assert used > 40  # the measurement is live (a broken paint would read 0)


def test_opening_the_port_resets_like_dtr(emu):
    with Link.open(emu.port) as link:
        assert link.info.boot_reason == BootReason.EXTERNAL
    emu.log.update()
    boots = len(emu.log.boots)
    with Link.open(emu.port):
        pass
    emu.log.update()
    assert len(emu.log.boots) == boots + 1 and emu.log.boots[-1][1] == "external"


@pytest.mark.slow
@pytest.mark.parametrize("ppm", [1500, -2021])
def test_clock_error_is_measured_by_clock_sync(config, ppm):
    """The harness's clock error shows up as the link's fitted drift, within the clock-sync goal (10 ppm).

    The harness falls behind the wall clock by a few ms now and then on a busy host; bytes from the host
    reach the UART at the AVR time of their arrival, so the firmware's stamps stay true (8 s of pings on
    this 2-core machine: errors of 0.5 to 1.9 ppm, residuals 22 µs rms).
    """
    _require_tools()

    with Emulator(config, clock_ppm=ppm) as emu, Link.open(emu.port) as link:
        fit = link.sync(8.0)
    assert abs(fit.drift_ppm - ppm) <= 10, fit.drift_ppm


def test_harness_refuses_a_file_that_is_not_an_elf(tmp_path, config):
    _require_tools()

    bad = tmp_path / "not.elf"
    bad.write_text("hello")
    with pytest.raises(EmulatorError, match="cannot read"):
        Emulator(config, elf=bad)


def test_variant_pin_10_active_low_feet_on_portc_with_an_enable_pin(tmp_path):
    """The other template branches: OC1B, feet on PORTC driven low to switch on, an enable pin."""
    _require_tools()

    text = ROBOT.read_text().replace("pin = 9 ", "pin = 10 ").replace("# enable_pin = 8", "enable_pin = 8")
    text = text.replace("pins = [2, 3, 4, 5]", "pins = [14, 15, 16, 17]").replace(
        "active_high = true", "active_high = false"
    )
    text = text.replace("pin = 7 ", "pin = 12 ")
    robot = tmp_path / "variant.toml"
    robot.write_text(text)
    config = RobotConfig.from_toml(robot)
    assert (config.pwm_pin, config.enable_pin, config.feet_active_high, config.sync_pin) == (10, 8, False, 12)
    with Emulator(config) as emu, Link.open(emu.port) as link:
        codes = np.array([0, 300, 600, 200, 50, 400])
        feet = [(0, 0x1), (2, 0xC), (4, 0x0), (5, 0xF)]
        start, done, writes, _ports = _trial(emu, link, codes, feet)
        assert done["reason"] == DoneReason.COMPLETE
        steps = config.output_rate_hz // config.knot_rate_hz
        assert [code for _c, code in writes][:-1] == firmware_interpolation(codes, steps)
        timeline = emu.timeline()
    t0, t_end = writes[0][0], writes[-1][0]
    # outside the trial (boot included) the amplifier sees 0 and every foot is off; during it, the table
    assert all(code == 0 and f == 0 for c, code, f, _s in timeline if c < t0 - 64 or c > t_end + 64)
    during = [f for c, _code, f, _s in timeline if t0 - 64 <= c <= t_end + 64]
    dedup = [f for i, f in enumerate(during) if i == 0 or f != during[i - 1]]
    assert dedup == [0x1, 0xC, 0x0, 0xF, 0x0] or dedup == [0x0, 0x1, 0xC, 0x0, 0xF, 0x0]
    # the feet pins really drive low to switch on
    on = [v for c, p, v in emu.log.ports if p == "C" and t0 <= c <= t_end]
    assert any((v & 0x0F) == 0x0E for v in on)  # foot 1 on = PC0 low, the others high


@pytest.mark.slow
def test_the_whole_m_table_plays_sample_for_sample(config):
    """1 001 knots (the M trajectory's 40 s at 25 Hz), at 4x real time: every slot, in order, on time."""
    _require_tools()
    from host_ilc.robot.trajectory import y_m

    y = y_m(np.arange(1001) / config.knot_rate_hz)  # the shape of M as a voltage table, 0..vmax
    with Emulator(config, speed=4.0) as emu, Link.open(emu.port) as link:
        vmax = link.info.vmax_code
        codes = np.round(vmax * y / y.max()).astype(int)
        assert codes.size == 1001
        start, done, writes, _ports = _trial(emu, link, codes, [(0, 0x5), (500, 0xA)])
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == codes.size and done["overruns"] == 0
    steps = config.output_rate_hz // config.knot_rate_hz
    expected = firmware_interpolation(codes, steps)
    assert [code for _c, code in writes][:-1] == expected
    cycles = np.array([c for c, _code in writes[:-1]])
    residual = cycles - cycles[0] - (F_CPU // config.output_rate_hz) * np.arange(cycles.size)
    assert np.all(np.abs(residual) <= 64)


# ---------------------------------------------------------------- the MCP4725 output
ROBOT_DAC = ROBOT.with_name("robot-mcp4725.toml")


@pytest.fixture(scope="module")
def dac_config():
    return RobotConfig.from_toml(ROBOT_DAC)


@pytest.fixture(scope="module")
def emu_dac(dac_config):
    yield from _emulated(dac_config)


def test_dac_powers_up_zeroed_and_its_eeprom_is_zeroed_once(emu_dac):
    with Link.open(emu_dac.port):
        pass
    log = emu_dac.log.update()
    assert log.dac[0] == (0, 0x800, 0)  # a fresh MCP4725: mid-scale from its EEPROM
    first_zero = next(c for c, code, _pd in log.dac if code == 0)
    assert first_zero / F_CPU < 0.002  # zeroed within 2 ms of power-on, before Serial is even up
    assert [code for _c, code in log.dac_eeprom] == [0]  # the power-up code made zero, once
    n_boots = len(log.boots)
    with Link.open(emu_dac.port):
        pass
    log.update()
    assert len(log.boots) == n_boots + 1 and [code for _c, code in log.dac_eeprom] == [0]


def test_dac_plays_every_slot_of_the_table_in_order(emu_dac, dac_config):
    rng = np.random.default_rng(9)
    with Link.open(emu_dac.port) as link:
        vmax = link.info.vmax_code
        codes = np.concatenate([[0, vmax, 0], rng.integers(0, vmax + 1, 30), [5]])
        start, done, trial, _p = _trial(emu_dac, link, codes, [(0, 0x5), (20, 0xA)])
    assert done["reason"] == DoneReason.COMPLETE
    steps = dac_config.output_rate_hz // dac_config.knot_rate_hz
    expected = firmware_interpolation(codes, steps)
    slot0 = start  # device µs of slot 0 (the trial starts at the armed time, see the PWM test)
    played = [code for _c, code in trial]
    # the last knot marks the end of the trial: its slot's code and the final zero come in one
    # interrupt, and the main loop writes the newer (zero); on the PWM it lasts ~140 cycles
    assert played[: len(expected) - 1] == expected[:-1] and played[len(expected) - 1] == 0
    # each DAC write lands within its own output slot: the main loop keeps up
    period_us = 1e6 / dac_config.output_rate_hz
    late = [
        (emu_dac.log.device_us(c) - slot0) % WRAP - k * period_us for k, (c, _code) in enumerate(trial[: len(expected)])
    ]
    print(f"DAC write after its slot: {min(late):.0f} to {max(late):.0f} us")
    assert 0 <= min(late) and max(late) < period_us, (min(late), max(late))


def test_dac_keeps_up_with_the_serial_line_busy(emu_dac, dac_config):
    """Status requests and pings back to back while the table plays: every slot still reaches the DAC."""
    with Link.open(emu_dac.port) as link:
        n = 2 * dac_config.knot_rate_hz + 1
        codes = np.round(np.linspace(100, link.info.vmax_code, n)).astype(int)
        _start, done, trial, _p = _trial(emu_dac, link, codes, [(0, 0x3)], load=True)
    assert done["reason"] == DoneReason.COMPLETE and done["overruns"] == 0
    expected = firmware_interpolation(codes, dac_config.output_rate_hz // dac_config.knot_rate_hz)
    assert [code for _c, code in trial][: len(expected) - 1] == expected[:-1]


def test_dac_holds_through_a_reset_until_the_firmware_zeroes_it(emu_dac):
    with Link.open(emu_dac.port) as link:
        link.upload_lut(np.full(100, 1000))
        link.upload_feet([])
        _arm_soon(link, 50_000)
        link.wait_event("TRIAL_STARTED", timeout=30)
        _wait_for(lambda: any(code == 1000 for _c, code, _pd in emu_dac.log.update().dac), "the DAC at 1000")
        resets = sum(reason == "external" for _c, reason in emu_dac.log.boots)
        emu_dac.reset()

        def zeroed_after_the_reset() -> bool:
            log = emu_dac.log.update()
            boots = [c for c, reason in log.boots if reason == "external"]
            return len(boots) > resets and any(c > boots[-1] and code == 0 for c, code, _pd in log.dac)

        _wait_for(zeroed_after_the_reset, "the DAC zeroed after the reset")
    log = emu_dac.log.update()
    boot = [c for c, reason in log.boots if reason == "external"][-1]
    before = [code for c, code, _pd in log.dac if c < boot][-1]
    zero = next(c for c, code, _pd in log.dac if c > boot and code == 0)
    assert before == 1000  # a separate chip: the AVR's reset does not touch it
    assert (zero - boot) / F_CPU < 0.002  # the firmware's first act
    # but the amplifier never saw it: its enable pin floated to its pull-down at the reset
    timeline = emu_dac.timeline()
    assert [s for s in timeline if s[0] <= boot][-1][1] == 0
    assert all(code == 0 for c, code, _f, _s in timeline if boot <= c <= zero)


def test_dac_amplifier_is_enabled_only_during_a_trial(emu_dac, dac_config):
    with Link.open(emu_dac.port) as link:
        emu_dac.log.update()
        n_port = len(emu_dac.log.ports)
        start, done, _w, ports = _trial(emu_dac, link, np.full(20, 700), [])
    port, bit = uno_port(dac_config.enable_pin)
    levels = [(c, (v >> bit) & 1) for c, p, v in ports if p == port]
    edges = [(c, lv) for i, (c, lv) in enumerate(levels) if i == 0 or lv != levels[i - 1][1]]
    assert [lv for _c, lv in edges] == [1, 0]  # on at the start, off at the end, nothing else
    rise_us = emu_dac.log.device_us(edges[0][0])
    assert 0 <= (rise_us - start) % WRAP <= 12
    assert n_port >= 0 and done["reason"] == DoneReason.COMPLETE


def test_a_dac_that_does_not_answer_ends_the_trial_with_a_fault(dac_config):
    _require_tools()

    with Emulator(dac_config, dac_address=dac_config.i2c_address + 1) as emu, Link.open(emu.port) as link:
        link.upload_lut(np.full(50, 500))
        link.upload_feet([(0, 0xF)])
        _arm_soon(link, 50_000)
        done = link.wait_event("TRIAL_DONE", timeout=30)
        assert done["reason"] == DoneReason.FAULT
        st = link.status()
        assert (st["output_code"], st["feet"]) == (0, 0)
    assert emu.timeline()[-1][2] == 0  # the feet are off
    assert not emu.log.dac[1:]  # nothing ever reached the (missing) DAC


def test_log_parser_reads_partial_lines_and_names_bad_records(tmp_path):
    path = tmp_path / "emu.log"
    path.write_text("# header\nB 0 power\nT 100\nO 200 5\nO 3")
    log = EmulatorLog(path).update()
    assert log.outputs == [(200, 5)] and log.timer0 == [100]
    with open(path, "a") as f:
        f.write("00 7\nP 400 D 12\n")
    log.update()
    assert log.outputs == [(200, 5), (300, 7)] and log.ports == [(400, "D", 12)]
    assert log.device_us(100 + 64 * 10 + 3) == 40
    with open(path, "a") as f:
        f.write("Z 1\n")
    with pytest.raises(EmulatorError, match="unknown record"):
        log.update()


def test_emulate_command_prints_a_port_that_host_commands_use(tmp_path):
    _require_tools()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "host_ilc",
            "emulate",
            "--config",
            str(ROBOT),
            "--duration",
            "600",  # ended by terminate() below: three host commands in turn take 20 s and more on a loaded machine
            "--log",
            str(tmp_path / "emu.log"),
        ],  # fmt: skip
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/")
        info = subprocess.run(
            [sys.executable, "-m", "host_ilc", "info", "--port", port, "--json"], capture_output=True, text=True
        )
        assert info.returncode == 0, info.stderr
        assert '"lut_capacity": 1024' in info.stdout
        # the firmware was generated from this configuration, not from the DAC example
        ok = subprocess.run(
            [sys.executable, "-m", "host_ilc", "info", "--port", port, "--config", str(ROBOT)],
            capture_output=True,
            text=True,
        )
        assert ok.returncode == 0, ok.stderr
        other = subprocess.run(
            [sys.executable, "-m", "host_ilc", "info", "--port", port, "--config", str(ROBOT_DAC)],
            capture_output=True,
            text=True,
        )
        assert other.returncode == 2 and "another robot configuration" in other.stderr
        assert "firmware flash --config" in other.stderr
    finally:
        proc.terminate()
        proc.wait(10)
    assert (tmp_path / "emu.log").read_text().startswith("# host-ilc emulator log")


def test_the_mark_barrier_puts_every_earlier_record_in_the_log(emu):
    """EmulatorProbe.outputs() waits for the harness's "mark" (was a 2 ms sleep, too short on a loaded host):
    after it, the log holds the outputs the firmware set before its last reply."""
    with Link.open(emu.port) as link:
        link.upload_lut(np.full(50, 300))
        link.upload_feet([(0, 0x5)])
        _arm_soon(link, 100_000)
        link.wait_event("FOOT", timeout=30)
        before = len(emu.log.update().marks)
        emu.barrier()
        assert len(emu.log.marks) == before + 1
        assert EmulatorProbe(emu).output_log()[-1][1:] == (300, 0x5)
        link.abort()
        assert EmulatorProbe(emu).outputs() == (0, 0)
