"""What ``learn`` prints around its trials: its help's epilog, the header, the closing lines that say what the
numbers mean.

Standard library only at import time (see :mod:`host_ilc.cli.common`).
"""

from __future__ import annotations

from pathlib import Path

from host_ilc.cli.common import short_port, shorten

LEARN_EPILOG = """\
measurement (--mocap csv:WHERE?options): WHERE is a directory (the newest *.csv appearing there after each
trial) or a file template such as takes/trial{trial:03d}.csv. Options map the columns: time= (s, default
'time', else Motive's 'Time (Seconds)'), x= (default 'x'; or distance(A,B), diff(A,B,AXIS) of two markers or
rigid bodies, diff(A,B) of two columns), scale= (factor to cm: 0.1 for mm; default: the file's Length Units),
sync= (the column recording the device's sync output; its first rising edge is knot 0; not in the export: in
the take's analog file, analog=, default {stem}_*.csv), zero= (1, the default: subtract x at knot 0; 0: as
exported), threshold=, clock=unix (no sync column: Unix timestamps), offset=, wait= (s to wait for the export,
default 120). Motive's columns are NAME/KIND/AXIS (robot:EA3/Position/X); without column names, #N (#1 the
first). Before a trial reaches the law its measurement must be plausible (finite, zeroed, within 2 cm, 0.2-5x
the model's prediction): else learn refuses it and stops; fix --mocap and --resume. See docs/learn.md.

gait (--gait): which feet hold while the trial plays, chosen per run (the firmware plays what the host uploads).
default: feet 1 and 3 hold while the body expands, 2 and 4 while it contracts, switched at the trajectory's
turning points (fits any trajectory length); none: all off; all: all hold; or a TOML file with expand/contract
or [[switch]] tables at at_s (s) or fraction (of the trial). See docs/learn.md, section 'Gaits'.

numbering: trials are counted by the paper's iteration number, ITN: ITN 0 plays the initial input, ITN k the
k-th learned one; --trials 11 plays ITN 0 to 10. The console, trials/NNNN (ITN NNNN; a failed attempt at ITN 3
is trials/0003-failed1), summary.json/csv, the report and its figures all use it.

run directory: run.json, robot.toml, plant.toml, gait.toml, trajectory.csv, trials/NNNN/ (trial.json,
input.csv, measured.csv, aligned.csv, aligned_frames.csv), summary.json, summary.csv. host-ilc report RUN_DIR
draws it (learn --report and learn --resume redo RUN_DIR/report).

exit status: 0 done (target or trial count), 1 stopped by failures or a lost port, 2 bad input, 130 Ctrl-C (or
Abort on the --live page).
units: time s, displacement cm, voltage kV.
"""


#: ``learn``'s law when --law is not given (bench/learn_model_update.py decided it).
LEARN_DEFAULT_LAW = "model-update"


def stopped_badly(stop: str) -> bool:
    """Whether ``learn`` stopped for a failure (exit status 1), not at its target or trial count."""
    refused = ("the port is gone", "the measurement source's options", "the measurement is not the DEA's",
               "the robot did not move")  # fmt: skip
    return stop.startswith(refused) or "failed in a row" in stop


def check_floor(plan, force: bool, say) -> None:
    """Predict the floor before trial 1 (saying so: it takes seconds) and refuse an out-of-reach trajectory."""
    from host_ilc.lab.reach import check_reach

    name = Path(plan.settings.trajectory).name
    say(f"predicting the floor of {name} on plant {plan.params.label} …")
    check_reach(plan.floor, name, plan.params.label, force)


def header(plan, port: str, firmware: str, run_path) -> list[str]:
    """The run's header: short lines (an 80-column terminal does not wrap them)."""
    s = plan.settings
    name = Path(s.trajectory).name
    return [
        f"trajectory {name}: {plan.t[-1]:g} s, {plan.t.size} knots at {plan.config.knot_rate_hz} Hz",
        f"law {s.law} ({s.domain} domain), gait {plan.gait.name}, ITN 0 to {s.trials - 1}",
        f"device {short_port(port)}, firmware {firmware}",
        *floor_lines(plan),
        "each ITN: MAER"
        + (" (true: without the camera's noise)" if port.startswith("sim:") else " (denoised: the error below 1 Hz)")
        + "; the LUT's knots",
        f"  at Vmax, asked below 0 V, and in the dead zone (<Vmin: 0 < V < {plan.config.v_min:g} kV)",
        f"run in {shorten(str(run_path), 70)}",
    ]


def floor_lines(plan) -> list[str]:
    """The predicted floor on the nominal plant and its two largest limits, in short lines."""
    floor = plan.floor
    lines = [
        f"predicted floor {floor.maer:.2f} % MAER on plant {shorten(plan.params.label, 24)}: the best any LUT does",
        "  there (only as true as the plant: fit yours with host-ilc identify)",
    ]
    for s in sorted(floor.stretches, key=lambda s: -s.max_error_cm)[:2]:
        lines.append(f"  {s.start_s:5.1f}–{s.end_s:5.1f} s  {s.max_error_cm:.4f} cm  {s.brief}")
    return lines


def print_outcome(out: dict, as_json: bool) -> None:
    """A finished run on stdout: its summary as one JSON object, or why it stopped, what the numbers mean and
    the figures written."""
    import json

    if as_json:
        print(json.dumps(out))
        return
    print(f"stopped: {out['stop']}")
    for line in [*closing_lines(out), *(f"wrote {p}" for p in out.get("figures", []))]:
        print(line)


def closing_lines(out: dict) -> list[str]:
    """What the final numbers mean: the final and the best ITN, the noise floor, and what clamping says."""
    if out["final_maer"] is None:
        return ["no trial succeeded"]
    basis = {"estimate": "on the estimate", "denoised": "by the denoised MAER"}.get(
        out.get("best_basis"), "by the measured MAER"
    )
    lines = [
        f"final MAER {out['final_maer']:.3f} % (ITN {out['final_itn']}); best ITN {out['best_itn']} {basis} "
        f"(measured {out['best_maer']:.3f} %)"
    ]
    if out.get("final_true_maer") is not None:
        lines.append(
            f"true MAER (without the camera's noise): final {out['final_true_maer']:.3f} %, at ITN "
            f"{out['best_itn']} (the best {basis}) {out['best_true_maer']:.3f} %"
        )
    if out.get("final_denoised_maer") is not None:
        sigma = out.get("noise_sigma_estimated_cm")
        lines.append(
            f"denoised MAER (the error below 1 Hz): final {out['final_denoised_maer']:.3f} %, best ITN "
            f"{out['best_denoised_maer']:.3f} %"
            + (f"; noise σ estimated from the frames {sigma:.2g} cm" if sigma else "")
        )
    lines += floor_summary(out)
    floor, alone = out.get("noise_floor_maer"), out.get("noise_maer")
    if out.get("noise_cm") == 0:
        lines.append("noise: none (a noise-free simulated camera): the measured MAER is the true one")
    elif floor is not None:
        lines.append(
            f"noise: σ {out['noise_cm']:g} cm is {floor:.2f} % of mean |y_d| (the noise floor); noise alone gives a "
            f"perfect input a MAER of about {alone:.2f} %: MAERs near it differ by noise, so the final ITN need not "
            "be the best"
        )
    else:
        lines.append("noise floor unknown: give --mocap-noise CM (the motion capture's noise) to see it")
    clamp = out.get("final_clamp") or {}
    if clamp.get("at_vmax"):
        lines.append(
            f"ITN {out['final_itn']} held {clamp['at_vmax']} of {clamp['knots']} knots at Vmax "
            f"({clamp['v_max_kv']:.3f} kV): the trajectory asks for more than the robot gives at Vmax; lower its "
            "amplitude or slow it down"
        )
    if clamp.get("below_zero"):
        lines.append(
            f"ITN {out['final_itn']}: the law asked for less than 0 V at {clamp['below_zero']} of {clamp['knots']} "
            "knots, played at 0 V (the DEA only pushes: there the robot can only relax towards its rest)"
        )
    if clamp.get("below_vmin"):
        lines.append(
            f"ITN {out['final_itn']} played {clamp['below_vmin']} of {clamp['knots']} knots between 0 and v_min "
            f"({clamp['v_min_kv']:g} kV), where the DEA does not actuate"
        )
    wrapped = [part for line in lines for part in _wrap(line)]
    return [*wrapped, f"report: host-ilc report {out['run_dir']}"]  # not wrapped: a path to copy


def floor_summary(out: dict) -> list[str]:
    """The final ITN over the floor, naming the MAER (true in a simulation, denoised on hardware) and the plant
    the floor is on (the identified one where the law identifies it), with the nominal plant's floor beside it."""
    floor = out.get("floor_maer")
    if floor is None:
        return []
    if out.get("floor_source") == "identified":
        where = f"the floor on the plant {out['floor_plant']}: {floor:.3f} %"
        nominal = f"; the nominal plant {out['floor_nominal_plant']}'s floor: {out['floor_nominal_maer']:.3f} %"
    else:
        where = f"the predicted floor on the {out['floor_plant']} plant: {floor:.3f} %"
        nominal = ""
    if out.get("final_over_floor") is None:
        return [where[0].upper() + where[1:] + nominal]
    which = {"true": "true MAER (without the camera's noise)", "denoised": "denoised MAER (the error below 1 Hz)"}
    return [
        f"final / floor: {out['final_over_floor']:.2f}× (the final {which[out['over_floor_of']]} over {where}{nominal})"
    ]


def _wrap(line: str, width: int = 79) -> list[str]:
    """A long line as lines of at most ``width`` columns, continued with an indent."""
    import textwrap

    return textwrap.wrap(line, width, subsequent_indent="  ", break_on_hyphens=False, break_long_words=False)


def port_noise_cm(port: str) -> float | None:
    """The motion-capture noise a ``sim://`` port simulates (its ``mocap_noise_cm``, default 0), else None."""
    from urllib.parse import parse_qs, urlsplit

    if not port.startswith("sim://"):
        return None
    values = parse_qs(urlsplit(port).query).get("mocap_noise_cm")
    try:
        return float(values[-1]) if values else 0.0
    except ValueError:
        return None  # the port itself reports the bad option


def absolute_port(port: str) -> str:
    """``port`` with the file paths in a ``sim://``/``emu://``/``native://`` query made absolute (``config=``,
    ``elf=``, ``plant=``), so the run's ``run.json`` names a port that ``--resume`` can open from anywhere."""
    from urllib.parse import parse_qsl, quote, urlsplit

    parts = urlsplit(port)
    if parts.scheme not in ("sim", "emu", "native") or not parts.query:
        return port
    pairs = []
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        if key in ("config", "elf", "plant") and value and Path(value).exists():
            value = str(Path(value).resolve())
        pairs.append(f"{key}={quote(value, safe='/:.,-_')}")
    return f"{parts.scheme}://{parts.netloc}{parts.path}?{'&'.join(pairs)}"


def resume_line(path, prog, trials: int, removed: list[str]) -> str:
    """What a resumed run has and what comes next (or that it is complete)."""
    failed = sum(1 for r in prog.rows if r["status"] != "ok")
    saved = f"ITN 0 to {prog.iteration - 1} saved" if prog.iteration else "no ITN saved yet"
    more = f" ({failed} failed attempts)" if failed else ""
    if prog.iteration >= trials:
        nxt = f"; the run is complete (--trials {trials}): give a larger --trials to go on"
    else:
        nxt = f"; next ITN {prog.iteration}, last ITN {trials - 1}"
    partial = f" (removed the partial {', '.join(removed)})" if removed else ""
    return f"resuming {path}: {saved}{more}{nxt}{partial}"
