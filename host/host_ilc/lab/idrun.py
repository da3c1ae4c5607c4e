"""Identification runs: excitation trials on a device, stored like ``learn`` runs, and records read back.

The estimation signal and the validation signals are played one trial each
through :func:`host_ilc.lab.trial.run_trial` (upload, verify, clock sync, arm,
measure, align; the feet stay off) and saved in a run directory
(:mod:`host_ilc.lab.rundir`) whose ``run.json`` has ``"kind": "identify"`` and
whose ``trial.json`` files name each trial's ``role`` (estimation or
validation) and ``signal``.  :func:`records_from_run` reads such a run, or a
``learn`` run (every successful trial, the last one for validation), back
into :class:`~host_ilc.learning.identify.Record` objects for :func:`~host_ilc.learning.identify.fit`.
"""

from __future__ import annotations

import time

import numpy as np

from host_ilc._version import __version__
from host_ilc.lab.excitation import Excitation
from host_ilc.lab.quantise import quantise
from host_ilc.lab.rundir import RunDir
from host_ilc.lab.settle import rest
from host_ilc.lab.trial import TrialClock, run_trial
from host_ilc.learning.identify import IdentificationError, Record


def codes_for(exc: Excitation, config, v_max: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Output codes (nearest, never above ``v_max`` kV nor the firmware's Vmax code) and the kV they play."""
    return quantise(exc.volts, config, config.vmax_code * config.kv_per_code if v_max is None else v_max)


def record_signals(
    link,
    config,
    signals: list[tuple[str, Excitation]],
    source,
    run: RunDir,
    say=print,
    rest_s=0.0,
    v_max=None,
    live=None,
):
    """Play each ``(role, excitation)`` as one trial and save it; returns the trial results (failed ones raise).
    ``live``, a :class:`~host_ilc.lab.live.LiveHub`, is fed each trial as it plays; its Abort raises
    :class:`~host_ilc.lab.live.LiveAbort` (a :class:`KeyboardInterrupt`) here."""
    if live is None:
        return _play_signals(link, config, signals, source, run, say, rest_s, v_max, None)
    live.run_started(_live_header(config, signals, run, link, v_max))
    try:
        done = _play_signals(link, config, signals, source, run, say, rest_s, v_max, live)
    except KeyboardInterrupt:
        live.stopped(f"interrupted: the device aborts the trial (output 0, feet off); the trials so far are in "
                     f"{run.path}", interrupted=True)  # fmt: skip
        raise
    except IdentificationError as exc:
        live.stopped(f"stopped: {exc}")
        raise
    live.stopped(f"recorded {len(done)} trials in {run.path}; fitting the model")
    return done


def _play_signals(link, config, signals, source, run: RunDir, say, rest_s, v_max, live) -> list:
    clock = TrialClock()
    clock.resets_seen = link.resets
    done = []
    for number, (role, exc) in enumerate(signals):
        if number and rest_s > 0:

            def show(done, number=number):
                if live is not None:
                    live.status("resting", itn=number, last_itn=len(signals) - 1, attempt=0, elapsed_s=done,
                                duration_s=rest_s, eta_s=None)  # fmt: skip
                    live.check_abort()

            rest(link, rest_s, 0.2, show)
        if exc.t.size > config.lut_capacity:
            raise IdentificationError(
                f"excitation {exc.name} needs {exc.t.size} knots; the device holds {config.lut_capacity}: shorten it "
                "(--duration)"
            )
        codes, played = codes_for(exc, config, v_max)
        watch = on_playing = None
        if live is not None:
            from host_ilc.lab.live import TrialWatch

            live.check_abort()
            live.trial_started(number, 0, exc.t, played, [], label=f"{role} {exc.name}")
            watch = TrialWatch(live, source, link)

            def on_playing(elapsed, duration, number=number):
                live.status("playing", itn=number, last_itn=len(signals) - 1, attempt=0, elapsed_s=elapsed,
                            duration_s=duration, eta_s=None)  # fmt: skip
                live.check_abort()

        res = run_trial(link, number, codes, [], source, clock, on_playing=on_playing, watch=watch,
                        on_phase=None if watch is None else watch.phase)  # fmt: skip
        for note in res.notes:
            say(f"trial {number}: {note}")
        if watch is not None:
            row = {"itn": number, "attempt": 0, "status": res.status, "maer": None, "true_maer": None,
                   "reason": res.reason, "role": role, "signal": exc.name}  # fmt: skip
            watch.trial_ended(res, row)
        meta, csvs = res.files()
        meta.update(role=role, signal=exc.name, iteration=number)
        csvs["input.csv"] = {"t_s": exc.t, "v_cmd_kv": exc.volts, "code": codes, "v_played_kv": played}
        if res.y is not None:
            csvs["aligned.csv"] = {"t_s": exc.t, "y_cm": res.y}
        run.save_trial(number, meta, csvs)
        if res.status != "ok":
            raise IdentificationError(
                f"identification trial {number} ({role}, {exc.name}) failed: {res.reason}. Its data is in "
                f"{run.trials_dir / f'{number:04d}'}; fix the cause and run identify again"
            )
        say(f"trial {number}/{len(signals) - 1}  {role:<10} {exc.name}: recorded (trials/{number:04d})")
        done.append(res)
    return done


def _live_header(config, signals, run: RunDir, link, v_max) -> dict:
    """What the live view shows of an identification run (see :mod:`host_ilc.lab.live`): no desired displacement
    and no MAER, the trials by role."""
    return {
        "kind": "identify",
        "title": "identify: " + ", ".join(dict.fromkeys(exc.name for _role, exc in signals)),
        "t": None,
        "y_d": None,
        "v_min_kv": config.v_min,
        "v_max_kv": v_max if v_max is not None else config.vmax_code * config.kv_per_code,
        "trials": len(signals),
        "knot_rate_hz": config.knot_rate_hz,
        "run_dir": str(run.path),
        "port": run.meta.get("port"),
        "firmware": getattr(getattr(link, "info", None), "firmware", None),
        "rows": [],
    }


def identify_meta(port: str, signals, free, base_label: str) -> dict:
    return {
        "kind": "identify",
        "host_ilc": __version__,
        "created_unix": time.time(),
        "port": port,
        "signals": [{"role": role, "signal": exc.name} for role, exc in signals],
        "free": list(free),
        "plant": base_label,
    }


def records_from_run(run: RunDir) -> tuple[list[Record], list[Record], str]:
    """(estimation, validation, how they were chosen) from an identify or a learn run."""
    trials = [tr for tr in run.trials() if tr.ok and tr.y is not None]
    if not trials:
        raise IdentificationError(f"{run.path}: no successful trial with a measurement to identify from")
    recs = [(tr.meta.get("role"), _record(run, tr)) for tr in trials]
    if run.meta.get("kind") == "identify":
        est = [r for role, r in recs if role == "estimation"]
        val = [r for role, r in recs if role == "validation"]
        how = "roles recorded by identify"
        if not est:
            raise IdentificationError(f"{run.path}: no successful estimation trial")
    else:
        # a learn run: every trial that played some voltage (ITN 0 of a law without feedforward plays none)
        silent = [tr.number for tr in trials if not np.any(tr.volts > 0)]
        used = [(tr, r) for tr, (_role, r) in zip(trials, recs, strict=True) if tr.number not in silent]
        if len(used) < 2:
            raise IdentificationError(
                f"{run.path}: a learn run needs at least two successful trials that played a voltage (one for "
                "validation)"
            )
        est = [r for _tr, r in used[:-1]]
        val = [used[-1][1]]
        how = (
            f"a learn run: trials {', '.join(str(tr.number) for tr, _r in used[:-1])} for estimation, "
            f"{used[-1][0].number} for validation"
            + (f" (trial {', '.join(map(str, silent))} played no voltage)" if silent else "")
        )
    return est, val, how


def _record(run: RunDir, tr) -> Record:
    """Every motion-capture frame of the trial where it was kept (aligned_frames.csv), else the knot grid."""
    from host_ilc.lab.rundir import read_csv

    d = run.trials_dir / tr.name
    t_knots = read_csv(d / "input.csv")["t_s"]
    name = f"trial {tr.number:04d} ({tr.meta.get('signal', 'learn')})"
    if (d / "aligned_frames.csv").exists():
        frames = read_csv(d / "aligned_frames.csv")
        if not {"t_s", "x_cm"} <= set(frames):
            raise IdentificationError(
                f"{d / 'aligned_frames.csv'}: columns t_s,x_cm expected, found {','.join(frames) or 'none'}; the run "
                "directory is damaged"
            )
        return Record(frames["t_s"], tr.volts, frames["x_cm"], name, t_volts=t_knots)
    return Record(t_knots, tr.volts, tr.y, name)
