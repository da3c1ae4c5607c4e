"""``host-ilc report``: a learning run's MAER table and figures, from its run directory alone.

Figures (PNG, matplotlib), numbered by ITN as everywhere (ITN 0 plays the initial input):

- ``tracking.png``: desired against measured displacement at chosen ITNs and the best one (like the paper's
  Figures 10–12), with the error e(t) = y_d − y in a panel below and each ITN's MAER in its legend entry;
- ``maer.png``: MAER by ITN on a log axis with labelled ticks, the best ITN, the target, failed attempts, the
  true MAER (a simulation) or the denoised one (hardware), the floor on the nominal plant and, where the law
  identifies the robot (model-update), the floor on the identified plant (a line at the run's end, a mark after
  each ITN), and where the measurement's noise is known the noise floor (its standard deviation over mean
  |y_d|) and the MAER noise alone gives a perfect input (:mod:`host_ilc.learning.metrics`), as ``learn``
  prints them;
- ``voltage.png``: the voltage LUTs played at those ITNs, with v_min and v_max, and the knots held at Vmax marked.

:func:`compare_figures` overlays several runs (MAER by ITN; each run's final tracking): the question after
every change of a parameter.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.lab.rundir import RunDir, SavedTrial

#: ITNs of the paper's Table 2 (shown where the run has them).
TABLE_ITNS = (1, 5, 10, 15, 20, 30, 50)


class ReportError(HostILCError, ValueError):
    """A report that cannot be made as asked (ITNs the run does not have, runs that cannot be compared)."""


@dataclass
class RunReport:
    run: RunDir
    meta: dict
    t: np.ndarray
    y_d: np.ndarray
    trials: list[SavedTrial]

    @classmethod
    def load(cls, path) -> RunReport:
        run = RunDir.open(path)
        t, y_d = run.trajectory()
        return cls(run, run.meta, t, y_d, run.trials())

    @property
    def ok(self) -> list[SavedTrial]:
        return [tr for tr in self.trials if tr.ok]

    @property
    def name(self) -> str:
        """The trajectory's name: S, M or its file's name (not its absolute path)."""
        return Path(str(self.meta.get("settings", {}).get("trajectory", ""))).name

    @property
    def label(self) -> str:
        """The run, for a legend: its directory's name."""
        return self.run.path.resolve().name

    def maer_by_itn(self) -> dict[int, float]:
        return {tr.iteration: tr.maer for tr in self.ok}

    def true_maer_by_itn(self) -> dict[int, float]:
        """The true MAER (the simulated robot without the camera's noise) by ITN, where the run recorded it."""
        return {tr.iteration: tr.meta["true_maer"] for tr in self.ok if tr.meta.get("true_maer") is not None}

    def denoised_maer_by_itn(self) -> dict[int, float]:
        """The denoised MAER (the error below 1 Hz: what the camera's noise hides) by ITN, where recorded."""
        return {tr.iteration: tr.meta["denoised_maer"] for tr in self.ok if tr.meta.get("denoised_maer") is not None}

    def identified_floor_by_itn(self) -> dict[int, float]:
        """The floor on the plant identified after each ITN (model-update), as far as that update's solve went."""
        return {tr.iteration: tr.meta["floor_maer"] for tr in self.ok if tr.meta.get("floor_maer") is not None}

    def summary(self) -> dict:
        """The run's summary.json (rewritten after every trial), or {} where there is none yet."""
        import json

        path = self.run.path / "summary.json"
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}

    def floors(self) -> dict:
        """The floors the summary reports: ``nominal`` (the nominal plant's, before trial 1) and ``identified``
        (the identified plant's at the end of the run), each ``(MAER %, plant)`` or None."""
        s = self.summary()
        nominal = identified = None
        if s.get("floor_nominal_maer") is not None:
            nominal = (s["floor_nominal_maer"], s.get("floor_nominal_plant"))
        elif s.get("floor_maer") is not None:  # a run of an earlier version: its floor was the nominal plant's
            nominal = (s["floor_maer"], s.get("floor_plant", self.meta.get("plant")))
        if s.get("floor_source") == "identified":
            identified = (s["floor_maer"], s.get("floor_plant"))
        return {"nominal": nominal, "identified": identified}

    def best_itn(self) -> int | None:
        """The run's best ITN as its summary chose it (``best_basis``: the law's estimate, else the denoised
        MAER), else, for a run made before the summary said, the lowest measured MAER."""
        by = self.maer_by_itn()
        summary = self.summary()
        itn = summary.get("best_itn")
        if itn in by and summary.get("best_basis"):
            return itn
        return min(by, key=by.get) if by else None

    def noise(self) -> dict:
        """The noise floor and the MAER noise alone gives (percent), from run.json's ``noise_cm`` where known."""
        from host_ilc.learning.metrics import noise_figures

        return noise_figures(self.meta.get("noise_cm"), self.y_d)

    @property
    def target(self) -> float | None:
        return self.meta.get("settings", {}).get("target_maer")

    def table(self) -> dict[str, float]:
        """MAER (%) at Table 2's ITNs the run reached (ITN 0 plays the initial input)."""
        by = self.maer_by_itn()
        return {str(k): by[k] for k in TABLE_ITNS if k in by}

    def default_shown(self) -> list[int]:
        itns = sorted(self.maer_by_itn())
        if not itns:
            return []
        picks = [k for k in (0, 1, 5, 10, 20, 50) if k in itns]
        for extra in (itns[-1], self.best_itn()):
            if extra not in picks:
                picks.append(extra)
        return sorted(picks)

    def check_shown(self, shown: list[int] | None) -> list[int]:
        """``shown``, or the default; ITNs the run has no successful trial of are an error that lists those it has."""
        if shown is None:
            return self.default_shown()
        have = sorted(self.maer_by_itn())
        missing = [k for k in shown if k not in have]
        if missing:
            span = f"ITN {have[0]} to {have[-1]}" if have else "no successful ITN"
            raise ReportError(
                f"--show {','.join(map(str, shown))}: {self.run.path} has no successful ITN "
                f"{', '.join(map(str, missing))}; it has {span}. Choose ITNs from those"
            )
        return shown

    def to_dict(self) -> dict:
        settings = self.meta.get("settings", {})
        return {
            "run_dir": str(self.run.path),
            "trajectory": settings.get("trajectory"),
            "law": settings.get("law"),
            "domain": settings.get("domain"),
            "gait": (self.meta.get("gait") or {}).get("name"),
            "port": self.meta.get("port"),
            "numbering": "ITN (ITN 0 plays the initial input)",
            "trials_played": len(self.trials),
            "trials_failed": len(self.trials) - len(self.ok),
            "maer_by_itn": {str(k): v for k, v in self.maer_by_itn().items()},
            "true_maer_by_itn": {str(k): v for k, v in self.true_maer_by_itn().items()},
            "best_itn": self.best_itn(),
            **self.noise(),
            "target_maer": self.target,
            **{f"floor_{k}": v for k, v in self.floors().items()},  # floor_nominal, floor_identified
            "denoised_maer_by_itn": {str(k): v for k, v in self.denoised_maer_by_itn().items()},
            "table2": self.table(),
            "clamp_by_itn": {str(tr.iteration): tr.meta.get("clamp") for tr in self.ok if tr.meta.get("clamp")},
            "failed": [
                {"itn": tr.iteration, "attempt": tr.attempt, "dir": tr.name, "reason": tr.meta.get("reason")}
                for tr in self.trials
                if not tr.ok
            ],
        }

    def text(self) -> str:
        d = self.to_dict()
        lines = [
            f"run {d['run_dir']}: trajectory {self.name}, law {d['law']} ({d['domain']} domain), port {d['port']}",
            f"{d['trials_played']} trials played, {d['trials_failed']} failed",
        ]
        by = self.maer_by_itn()
        if by:
            lines.append("ITN     " + "".join(f"{k:>9}" for k in by))
            lines.append("MAER %  " + "".join(f"{v:>9.2f}" for v in by.values()))
            true = self.true_maer_by_itn()
            if true:
                lines.append("true %  " + "".join(f"{true[k]:>9.2f}" if k in true else " " * 9 for k in by))
            best = d["best_itn"]
            basis = {"estimate": " (on the estimate)", "denoised": " (denoised)"}.get(
                self.summary().get("best_basis"), ""
            )
            lines.append(f"final ITN {max(by)}: {by[max(by)]:.3f} %, best ITN{basis} {best}: {by[best]:.3f} %")
            if d["floor_identified"]:
                lines.append(f"floor on the plant {d['floor_identified'][1]}: {d['floor_identified'][0]:.3f} %")
            if d["floor_nominal"]:
                lines.append(f"floor on the nominal plant {d['floor_nominal'][1]}: {d['floor_nominal'][0]:.3f} %")
            if d["noise_cm"] is not None:
                lines.append(
                    f"noise σ {d['noise_cm']:g} cm: noise floor {d['noise_floor_maer']:.3f} % (σ over mean |y_d|); "
                    f"noise alone gives a MAER of about {d['noise_maer']:.3f} %"
                )
            if self.target is not None:
                hit = [k for k in sorted(by) if by[k] < self.target]
                lines.append(
                    f"target {self.target:g} %: reached at ITN {hit[0]}"
                    if hit
                    else f"target {self.target:g} %: not reached (best {by[best]:.3f} % at ITN {best})"
                )
            clamp = self.ok[-1].meta.get("clamp") if self.ok else None
            if clamp and (clamp.get("at_vmax") or clamp.get("below_zero") or clamp.get("below_vmin")):
                lines.append(
                    f"limits at ITN {self.ok[-1].iteration}, of {clamp['knots']} knots: {clamp['at_vmax']} held at "
                    f"Vmax ({clamp['v_max_kv']:.3f} kV), {clamp.get('below_zero', 0)} asked below 0 V, "
                    f"{clamp['below_vmin']} in the dead zone (0 < V < {clamp['v_min_kv']:g} kV)"
                )
        if d["table2"]:
            lines.append("Table 2 ITNs: " + "  ".join(f"ITN {k}: {v:.2f} %" for k, v in d["table2"].items()))
        for f in d["failed"]:
            lines.append(f"ITN {f['itn']} attempt {f['attempt']} failed (trials/{f['dir']}): {f['reason']}")
        return "\n".join(lines)

    # ------------------------------------------------------------ figures
    def tracking_figure(self, shown: list[int]):
        plt = _pyplot()
        by = {tr.iteration: tr for tr in self.ok}
        best = self.best_itn()
        fig, (ax, ax_e) = plt.subplots(
            2, 1, figsize=(7, 5.5), dpi=120, sharex=True, gridspec_kw={"height_ratios": [2, 1]}
        )
        ax.plot(self.t, self.y_d, "k--", lw=2, label="desired")
        for k in shown:
            tr = by[k]
            if tr.y is None:
                continue
            tag = f"ITN {k}: MAER {tr.maer:.2f} %" + (" (best)" if k == best else "")
            (line,) = ax.plot(self.t, tr.y, lw=2.0 if k == best else 1.2, label=tag)
            ax_e.plot(self.t, self.y_d - tr.y, lw=2.0 if k == best else 1.0, color=line.get_color(), label=tag)
        ax.set(ylabel="displacement (cm)", title=f"{self.name}: desired and measured, by ITN")
        ax_e.axhline(0.0, color="k", lw=0.8)
        ax_e.set(xlabel="time (s)", ylabel="error e = y_d − y (cm)")
        for a in (ax, ax_e):
            a.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        return fig

    def maer_figure(self):
        plt = _pyplot()
        fig, ax = plt.subplots(figsize=(6, 3.8), dpi=120)
        by = self.maer_by_itn()
        itns = sorted(by)
        values = [by[k] for k in itns]
        if itns:
            ax.semilogy(itns, values, "o-", ms=3, label="MAER (measured)")
            best = self.best_itn()
            basis = {"estimate": " (on the estimate)", "denoised": " (denoised)"}.get(
                self.summary().get("best_basis"), ""
            )
            ax.semilogy([best], [by[best]], "*", ms=10, color="C3", label=f"best{basis}: ITN {best}, {by[best]:.2f} %")
            true = self.true_maer_by_itn()
            if true:
                ks = sorted(true)
                ax.semilogy(ks, [true[k] for k in ks], "s--", ms=3, color="C0", alpha=0.6,
                            label="true MAER (without the camera's noise)")  # fmt: skip
                values += list(true.values())
            denoised = self.denoised_maer_by_itn()
            if denoised and not true:  # hardware: what the noise hides (a simulation draws the true MAER instead)
                ks = sorted(denoised)
                ax.semilogy(ks, [denoised[k] for k in ks], "^--", ms=3, color="C5", alpha=0.8,
                            label="denoised MAER (the error below 1 Hz)")  # fmt: skip
                values += list(denoised.values())
            ident = self.identified_floor_by_itn()
            if ident:
                ks = sorted(ident)
                ax.semilogy(ks, [ident[k] for k in ks], "_", ms=10, mew=1.5, color="C3", alpha=0.7,
                            label="identified floor ≤ (each update's solve)")  # fmt: skip
                values += list(ident.values())
        floors = self.floors()
        for (value, plant), style, what in (
            (floors["identified"] or (None, None), ("C3", "-"), "floor on the plant {}: {:.3g} %"),
            (floors["nominal"] or (None, None), ("k", "--"), "floor on the nominal plant {}: {:.3g} %"),
        ):
            if value:
                ax.axhline(value, color=style[0], lw=1.2, ls=style[1], alpha=0.8, label=what.format(plant, value))
                values.append(value)
        failed = sorted({tr.iteration for tr in self.trials if not tr.ok})
        for k in failed:
            ax.axvline(k, color="C7", lw=0.8, ls=":")
        if failed:
            ax.plot([], [], color="C7", lw=0.8, ls=":", label="a failed attempt")
        if self.target is not None:
            ax.axhline(self.target, color="C2", lw=1.2, ls="--", label=f"target {self.target:g} %")
        noise = self.noise()
        floor, alone = noise["noise_floor_maer"], noise["noise_maer"]
        if floor:
            ax.axhline(floor, color="C1", lw=1.2, ls="-.", label=f"noise floor (σ / mean |y_d|) {floor:.2g} %")
            ax.axhline(alone, color="C4", lw=1.2, ls=":", label=f"MAER of noise alone {alone:.2g} %")
        if itns:
            readable_log_axis(ax, [*values, *(v for v in (self.target, floor, alone) if v)])
            ax.xaxis.get_major_locator().set_params(integer=True)
        else:  # a run stopped in its first trial: nothing to draw on a log axis
            ax.text(0.5, 0.5, "no successful ITN yet", transform=ax.transAxes, ha="center", va="center")
        ax.set(xlabel="ITN", ylabel="MAER (%)", title=f"{self.name}: MAER by ITN")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        return fig

    def voltage_figure(self, shown: list[int]):
        plt = _pyplot()
        by = {tr.iteration: tr for tr in self.ok}
        fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
        clamp = next((tr.meta.get("clamp") for tr in self.ok if tr.meta.get("clamp")), None) or {}
        v_max, v_min = clamp.get("v_max_kv"), clamp.get("v_min_kv")
        for k in shown:
            tr = by[k]
            (line,) = ax.plot(self.t, tr.volts, lw=1.0, label=f"ITN {k}")  # the firmware interpolates between knots
            if v_max is not None:
                # a knot the clamp held is within one output code of v_max (the codes round down to it)
                at = tr.volts >= v_max - float(tr.meta.get("lut", {}).get("kv_per_code", 0.0)) - 1e-12
                if np.any(at):
                    ax.plot(self.t[at], tr.volts[at], "x", ms=4, color=line.get_color())
        if v_max is not None:
            ax.axhline(v_max, color="C3", lw=1.2, ls="--", label=f"v_max {v_max:.3f} kV (x: knots held there)")
        if v_min is not None:
            ax.axhspan(0, v_min, color="C7", alpha=0.15, label=f"below v_min {v_min:g} kV: no actuation")
        ax.set(xlabel="time (s)", ylabel="LUT voltage (kV)", title=f"{self.name}: voltage played, by ITN")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        return fig

    def figures(self, out: Path, shown: list[int] | None = None) -> list[Path]:
        """Write the PNG figures into ``out``; returns their paths. ``shown``: ITNs (checked: :meth:`check_shown`)."""
        shown = self.check_shown(shown)
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        return [
            _save(self.tracking_figure(shown), out / "tracking.png"),
            _save(self.maer_figure(), out / "maer.png"),
            _save(self.voltage_figure(shown), out / "voltage.png"),
        ]


def readable_log_axis(ax, values=()) -> None:
    """Label a log MAER axis at 1-2-5 steps of every decade, so 5 % and 8 % do not look alike (matplotlib's
    default labels only the decades). Less than a decade tall, the axis keeps matplotlib's linear ticks."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    plain = FuncFormatter(lambda v, _pos: f"{v:g}")
    ax.yaxis.set_major_formatter(plain)
    positive = [v for v in values if v and v > 0]
    if positive and max(positive) / min(positive) < 10:
        ax.yaxis.set_minor_formatter(plain)  # matplotlib labels the minor ticks of a short axis: plainly
        return
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_minor_locator(LogLocator(base=10, subs=tuple(range(1, 10))))
    ax.yaxis.set_minor_formatter(NullFormatter())


def compare_figures(reports: list[RunReport], out: Path) -> list[Path]:
    """Overlay runs: ``compare-maer.png`` (MAER by ITN) and ``compare-tracking.png`` (each run's final ITN)."""
    if len(reports) < 2:
        raise ReportError("comparing needs two or more run directories")
    plt = _pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.5, 4), dpi=120)
    values = []
    for rep in reports:
        by = rep.maer_by_itn()
        if by:
            itns = sorted(by)
            ax.semilogy(itns, [by[k] for k in itns], "o-", ms=3, label=f"{rep.label} ({rep.meta['settings']['law']})")
            values += list(by.values())
    if values:
        readable_log_axis(ax, values)
        ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set(xlabel="ITN", ylabel="MAER (%)", title="MAER by ITN, by run")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths = [_save(fig, out / "compare-maer.png")]

    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    names = {rep.name for rep in reports}
    for rep in reports:
        if len(names) > 1:
            ax.plot(rep.t, rep.y_d, "--", lw=1.5, label=f"{rep.label}: desired ({rep.name})")
        ok = rep.ok
        if ok and ok[-1].y is not None:
            ax.plot(rep.t, ok[-1].y, lw=1.2, label=f"{rep.label}: ITN {ok[-1].iteration}, MAER {ok[-1].maer:.2f} %")
    if len(names) == 1:
        ax.plot(reports[0].t, reports[0].y_d, "k--", lw=2, label=f"desired ({names.pop()})")
    ax.set(xlabel="time (s)", ylabel="displacement (cm)", title="final ITN of each run")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(_save(fig, out / "compare-tracking.png"))
    return paths


def compare_text(reports: list[RunReport]) -> str:
    """MAER by ITN of several runs side by side."""
    itns = sorted({k for rep in reports for k in rep.maer_by_itn()})
    width = max(12, *(len(rep.label) + 2 for rep in reports))
    lines = ["ITN   " + "".join(f"{rep.label:>{width}}" for rep in reports)]
    for k in itns:
        cells = []
        for rep in reports:
            v = rep.maer_by_itn().get(k)
            cells.append(f"{'' if v is None else f'{v:.3f} %':>{width}}")
        lines.append(f"{k:<6}" + "".join(cells))
    lines.append(
        "best  "
        + "".join(
            f"{'' if rep.best_itn() is None else f'{rep.maer_by_itn()[rep.best_itn()]:.3f} %':>{width}}"
            for rep in reports
        )
    )
    return "\n".join(lines)


def _pyplot():
    from host_ilc.lab.plotting import _pyplot as pyplot

    return pyplot()


def _save(fig, path: Path) -> Path:
    fig.savefig(path)
    _pyplot().close(fig)
    return path
