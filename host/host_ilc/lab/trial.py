"""One trial over a :class:`~host_ilc.device.link.Link`: upload, clock sync, arm, play, record, measure.

:func:`run_trial` never raises for what can go wrong on the desk (a reset,
an unplugged cable, a corrupted line, a missing export): it returns a
:class:`TrialResult` with ``status="failed"``, the reason, and whatever was
recorded, after asking the device to abort (outputs zero, feet off).  The
firmware makes the outputs safe on its own as well (host silence, watchdog).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from host_ilc.device.clocksync import ClockSync, ClockSyncError
from host_ilc.device.link import DeviceError, DeviceReset, DeviceTimeout, LinkError, PortError
from host_ilc.measurement.base import (
    Measurement,
    MeasurementError,
    MeasurementSettingError,
    MeasurementSource,
    TrialTiming,
    align,
    frames_on_trial_time,
    unix_minus_monotonic,
)
from host_ilc.protocol.spec import DoneReason, ErrorCode

#: The longest lead an ARM is retried with after START_IN_PAST, s: a host stalled longer fails the trial.
ARM_MAX_LEAD_S = 2.0


def arm_ahead(link, fit, lead_s: float, max_lead_s: float = ARM_MAX_LEAD_S, notes: list | None = None):
    """Arm the verified table ``lead_s`` host seconds ahead; returns ``(start_host_s, start_us)`` as armed.

    Every send of ARM is stamped when it is written (:meth:`Link.arm` with a callable), so a lost ARM frame
    costs its resend, not the trial. If the device still gets ARM after its start (START_IN_PAST: a host
    stalled between stamping and writing, or a line slower than the lead), it is armed again with twice the
    lead, up to ``max_lead_s``; each retry is said in ``notes``. Only a START_IN_PAST at ``max_lead_s`` is
    raised (as the :class:`DeviceError` it is).

    Parameters
    ----------
    fit : ClockFit
        The clock fit that maps host time to device µs.
    lead_s, max_lead_s : float
        The first lead and the longest, host s.
    """
    lead = lead_s
    while True:
        stamp: dict = {}

        def start_us(lead=lead, stamp=stamp) -> int:
            stamp["host"] = time.monotonic() + lead
            stamp["us"] = int(fit.host_to_device_us(stamp["host"]))
            return stamp["us"]

        try:
            link.arm(start_us)
            return stamp["host"], stamp["us"]
        except DeviceError as exc:
            if exc.code != ErrorCode.START_IN_PAST or lead >= max_lead_s:
                if exc.code == ErrorCode.START_IN_PAST:
                    raise DeviceError(exc.request, exc.code, exc.detail, hint=(
                        f"ARM reached the device after its start even with a {lead * 1000:.0f} ms lead (the "
                        f"longest tried): the host stalled longer than that, or the line is that slow"
                    )) from None  # fmt: skip
                raise
            lead = min(2 * lead, max_lead_s)
            if notes is not None:
                notes.append(
                    f"ARM reached the device after its start (a lost frame or a stalled host): armed again with "
                    f"a {lead * 1000:.0f} ms lead"
                )


@dataclass
class TrialResult:
    """What one trial played and recorded (times: host ``time.monotonic()`` s, device µs)."""

    trial: int
    status: str  # "ok" or "failed"
    reason: str | None = None
    fault: str | None = None  # the exception class of a failure
    port_lost: bool = False
    setting_error: bool = False  # the measurement source's options do not fit the export (no retry can help)
    implausible: bool = False  # the measurement cannot be the DEA's displacement (lab.plausible: no retry can help)
    timing: TrialTiming | None = None
    events: list[dict] = field(default_factory=list)
    done: dict | None = None
    measurement: Measurement | None = None
    y: np.ndarray | None = None
    y_true: np.ndarray | None = None  # the true displacement at the knots, where the source knows it (cm)
    alignment: str | None = None
    frames: tuple[np.ndarray, np.ndarray] | None = None  # (trial time s, x cm) of every frame inside the trial
    clock: dict | None = None
    durations: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # what went wrong and was recovered (e.g. ARM retried)

    def files(self) -> tuple[dict, dict[str, dict[str, np.ndarray]]]:
        """What every stored trial records about its playback: ``trial.json`` fields and the measurement's CSVs
        (``measured.csv`` as the source gave it, ``aligned_frames.csv`` in trial time).  The caller adds its
        input and the knot-grid result."""
        meta = {
            "trial": self.trial,
            "status": self.status,
            "reason": self.reason,
            "fault": self.fault,
            "alignment": self.alignment,
            "start_us": self.timing.start_us if self.timing else None,
            "knot0_host_s": float(self.timing.knot_host[0]) if self.timing else None,
            "done": self.done,
            "clock": self.clock,
            "durations": self.durations,
            "events": self.events,
            "notes": self.notes,
        }
        csvs: dict[str, dict[str, np.ndarray]] = {}
        m = self.measurement
        if m is not None:
            meta["measurement"] = {
                "origin": m.origin,
                "sync_t_s": m.sync_t,
                "timebase": m.timebase,
                "frames": int(m.t.size),
            }
            csvs["measured.csv"] = {"t_source_s": m.t, "x_cm": m.x}
        if self.frames is not None:
            csvs["aligned_frames.csv"] = {"t_s": self.frames[0], "x_cm": self.frames[1]}
        return meta, csvs


class TrialClock:
    """The clock sync of one device boot, kept across trials (pings during trials add to it)."""

    def __init__(self) -> None:
        # wide drift guard: a simulated device's speed factor looks like a drift of (speed − 1)
        self.sync = ClockSync(max_drift_ppm=1e9, window_s=120.0)
        self.resets_seen = 0
        self.last_ping_s: float | None = None  # host time of the latest reply
        #: Host time the latest trial played through this clock ended (its last knot, or where the device ended
        #: it), and the rest the robot had before the trial just played (s, host; None for a session's first)
        self.last_end_host: float | None = None
        self.rested_s: float | None = None

    def ping(self, link) -> None:
        s = link.ping()
        self.sync.add(s.t_send, s.device_us, s.t_recv)
        self.last_ping_s = s.t_recv

    def keep_fresh(self, link, max_age_s: float) -> None:
        """Ping once only if the latest ping is older than ``max_age_s`` (host s), the device rebooted, or the
        sync has fewer than 3 points: between a crawl's cycles, where the pings during the cycle already keep
        the fit, so the round trip (and :meth:`refresh`'s pacing) stays off the critical path."""
        stale = self.last_ping_s is None or time.monotonic() - self.last_ping_s > max_age_s
        if stale or link.resets != self.resets_seen or self.sync.n_samples < 3:
            self.refresh(link, 1)

    def refresh(self, link, pings: int, rate_hz: float = 100.0) -> None:
        if link.resets != self.resets_seen:  # the device rebooted: its clock started again
            self.sync.reset()
            self.resets_seen = link.resets
        need = max(pings, 3 - self.sync.n_samples)
        period = 1.0 / rate_hz
        for _ in range(need):
            t = time.monotonic()
            self.ping(link)
            rest = period - (time.monotonic() - t)
            if rest > 0:
                time.sleep(rest)


def _event_dict(frame) -> dict:
    return {"name": frame.name, "seq": frame.seq, "device_us": frame.device_time_us, **dict(frame.fields)}


def run_trial(
    link,
    trial: int,
    codes: np.ndarray,
    feet: list[tuple[int, int]],
    source: MeasurementSource,
    clock: TrialClock,
    lead_s: float = 0.08,
    sync_pings: int = 6,
    beat_s: float = 0.25,
    end_pings: int = 3,
    on_playing=None,
    watch=None,
    max_lead_s: float = ARM_MAX_LEAD_S,
    on_phase=None,
) -> TrialResult:
    """Play ``codes`` (the LUT, output codes) with the foot sequence ``feet`` and measure the trial.

    Parameters
    ----------
    lead_s : float
        Host seconds between arming and knot 0 (covers the ARM round trip; a resent ARM is stamped anew).
    max_lead_s : float
        After START_IN_PAST the trial is armed again with twice the lead, up to this (:func:`arm_ahead`).
    sync_pings : int
        Pings before arming (the clock sync keeps earlier trials' pings too).
    beat_s : float
        Ping period while the trial plays (heartbeat and clock sync in one).
    end_pings : int
        Pings after a complete trial's TRIAL_DONE, so that the clock fit that places its knots spans the
        whole trial: the last knot's host time is then interpolated between pings, not extrapolated past
        the last one (a rate error of ε moves the last knot by ε times the trial, into the fall of the
        displacement once the output is zeroed).
    on_playing : callable, optional
        ``on_playing(elapsed_device_s, duration_device_s)`` while the trial plays (progress display); what it
        raises (a :class:`KeyboardInterrupt`: Ctrl-C, the live view's Abort) ends the trial as Ctrl-C does.
    watch : callable, optional
        ``watch(timing, fit)`` each beat while the trial plays, with the trial's planned
        :class:`~host_ilc.measurement.base.TrialTiming` and the clock fit it was armed with (a live view reads the
        frames so far: :func:`host_ilc.lab.live.trial_watch`).
    on_phase : callable, optional
        ``on_phase(name)`` as the trial's state changes on the device, each confirmed by the device's reply:
        ``"armed"`` once ARM is acknowledged with the table's knot count (the tables and feet are uploaded and
        verified by then), ``"playing"`` once TRIAL_STARTED came (a live view's page says so, not before).

    A :class:`KeyboardInterrupt` (Ctrl-C, the live view's Abort) aborts the trial on the device at once (output 0,
    feet off) before it is raised on: the caller need not close the link for the robot to stop.
    """
    result = TrialResult(trial, "failed")
    info = link.info
    stamp = time.monotonic()

    def lap(name: str) -> None:
        nonlocal stamp
        now = time.monotonic()
        result.durations[name] = result.durations.get(name, 0.0) + now - stamp
        stamp = now

    try:
        link.events.clear()
        link.upload_lut(codes)
        link.upload_feet(feet)
        lap("upload_s")
        clock.refresh(link, sync_pings)
        fit = clock.sync.fit()
        lap("sync_s")
        source.before_trial(trial)
        start_host, start_us = arm_ahead(link, fit, lead_s, max_lead_s, result.notes)
        if on_phase is not None:
            on_phase("armed")
        per_knot = np.arange(len(codes)) / info.knot_rate_hz  # device s after knot 0
        knot_host = start_host + per_knot / fit.rate
        result.timing = TrialTiming(trial, start_us, info.knot_rate_hz, knot_host, unix_minus_monotonic())
        lap("arm_s")
        duration_host = float(knot_host[-1] - knot_host[0])
        started = link.wait_event("TRIAL_STARTED", timeout=lead_s + 2.0, beat=lambda: clock.ping(link))
        result.events.append(_event_dict(started))
        clock.rested_s = None if clock.last_end_host is None else float(knot_host[0] - clock.last_end_host)
        clock.last_end_host = float(knot_host[-1])  # until TRIAL_DONE says otherwise
        if on_phase is not None:
            on_phase("playing")
        deadline = knot_host[-1] + 2.0
        while True:
            if on_playing is not None:
                on_playing((time.monotonic() - knot_host[0]) * fit.rate, duration_host * fit.rate)
            if watch is not None:
                watch(result.timing, fit)
            left = deadline - time.monotonic()
            if left <= 0:
                raise DeviceTimeout(f"no TRIAL_DONE within 2 s of the end of trial {trial}")
            try:
                done = link.wait_event("TRIAL_DONE", timeout=min(beat_s, left), heartbeat_s=None)
                break
            except DeviceTimeout:
                clock.ping(link)  # the heartbeat, and a point for the clock sync
                if hasattr(source, "while_playing"):
                    source.while_playing(link)  # e.g. read the emulator's record as it grows
        lap("play_s")
        result.events += [_event_dict(f) for f in link.events] + [_event_dict(done)]
        link.events.clear()
        result.done = dict(done.fields)
        if done["reason"] != DoneReason.COMPLETE:
            clock.last_end_host = time.monotonic()  # ended early: the robot rests from about now
        if done["reason"] == DoneReason.COMPLETE:
            for _ in range(end_pings):
                clock.ping(link)
            lap("sync_s")
        # the pings during and after the trial sharpen the fit: place the knots with it
        after = clock.sync.fit()
        result.clock = _fit_dict(after)
        t0 = float(after.device_us_to_host(int(started["start_us"]), near_host_s=start_host))
        result.timing = TrialTiming(
            trial,
            int(started["start_us"]),
            info.knot_rate_hz,
            t0 + per_knot / after.rate,
            result.timing.unix_minus_monotonic_s,
        )
        if done["reason"] != DoneReason.COMPLETE:
            code = done["reason"]
            why = DoneReason(code).name if code in DoneReason._value2member_map_ else f"reason {code}"
            result.reason = f"the device ended the trial early: {why} after {done['samples']} knots"
            result.fault = "TrialIncomplete"
            return result
        try:
            result.measurement = source.collect(result.timing, link)
            result.y, result.alignment = align(result.measurement, result.timing)
            result.frames = frames_on_trial_time(result.measurement, result.timing, result.alignment)
            result.y_true = result.measurement.truth_at_knots
        except (MeasurementError, KeyboardInterrupt):
            raise
        except Exception as exc:  # a source's own bug or a file it could not parse: the trial fails, the run goes on
            raise MeasurementError(
                f"the measurement source {source.name!r} failed: {type(exc).__name__}: {exc}"
            ) from exc
        lap("measure_s")
        result.status = "ok"
        return result
    except KeyboardInterrupt:
        # Ctrl-C or Abort: the robot stops now, not when the caller gets round to closing the link
        abort_quietly(link)
        raise
    except (LinkError, MeasurementError, ClockSyncError, OSError) as exc:
        result.reason = str(exc)
        result.fault = type(exc).__name__
        result.port_lost = isinstance(exc, PortError)
        result.setting_error = isinstance(exc, MeasurementSettingError)
        result.events += [_event_dict(f) for f in link.events]  # what the device reported before the failure
        link.events.clear()
        if not result.port_lost:
            abort_quietly(link)
        return result


def abort_quietly(link) -> None:
    """Abort whatever the device plays (output 0, feet off), best effort: a device that cannot answer is
    silent-safe on its own (its host-silence limit and watchdog)."""
    try:
        link.abort()
    except (DeviceReset, DeviceError, DeviceTimeout, LinkError, OSError):
        pass


def _fit_dict(fit) -> dict:
    return {
        "host_epoch_s": fit.host_epoch_s,
        "offset_s": fit.offset_s,
        "drift_ppm": fit.drift_ppm,
        "residual_rms_s": fit.residual_rms_s,
        "samples_used": fit.samples_used,
        "rtt_min_s": fit.rtt_min_s,
        "span_s": fit.span_s,
        "method": fit.method,
    }
