"""``host-ilc report``: a learning run's MAER table and figures, from its run directory alone.

Figures (PNG, matplotlib): ``tracking.png`` desired against measured
displacement at chosen ITNs (like the paper's Figures 10–12), ``maer.png``
MAER against ITN, ``voltage.png`` the voltage LUTs played at those ITNs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.lab.rundir import RunDir, SavedTrial

#: ITNs of the paper's Table 2 (shown where the run has them).
TABLE_ITNS = (1, 5, 10, 15, 20, 30, 50)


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

    def maer_by_itn(self) -> dict[int, float]:
        return {tr.iteration: tr.maer for tr in self.ok}

    def table(self) -> dict[str, float]:
        """MAER (%) at Table 2's ITNs the run reached (ITN 0 plays the initial input)."""
        by = self.maer_by_itn()
        return {str(k): by[k] for k in TABLE_ITNS if k in by}

    def default_shown(self) -> list[int]:
        itns = sorted(self.maer_by_itn())
        if not itns:
            return []
        picks = [k for k in (0, 1, 5, 10, 20, 50) if k in itns]
        if itns[-1] not in picks:
            picks.append(itns[-1])
        return picks

    def to_dict(self) -> dict:
        settings = self.meta.get("settings", {})
        return {
            "run_dir": str(self.run.path),
            "trajectory": settings.get("trajectory"),
            "law": settings.get("law"),
            "domain": settings.get("domain"),
            "port": self.meta.get("port"),
            "trials_played": len(self.trials),
            "trials_failed": len(self.trials) - len(self.ok),
            "maer_by_itn": {str(k): v for k, v in self.maer_by_itn().items()},
            "table2": self.table(),
            "failed": [
                {"trial": tr.number, "itn": tr.iteration, "reason": tr.meta.get("reason")}
                for tr in self.trials
                if not tr.ok
            ],
        }

    def text(self) -> str:
        d = self.to_dict()
        lines = [
            f"run {d['run_dir']}: trajectory {d['trajectory']}, law {d['law']} ({d['domain']} domain), port {d['port']}",
            f"{d['trials_played']} trials played, {d['trials_failed']} failed",
        ]
        by = self.maer_by_itn()
        if by:
            lines.append("ITN     " + "".join(f"{k:>9}" for k in by))
            lines.append("MAER %  " + "".join(f"{v:>9.2f}" for v in by.values()))
        if d["table2"]:
            lines.append("Table 2 ITNs: " + "  ".join(f"ITN {k}: {v:.2f} %" for k, v in d["table2"].items()))
        for f in d["failed"]:
            lines.append(f"trial {f['trial']:04d} (ITN {f['itn']}) failed: {f['reason']}")
        return "\n".join(lines)

    def figures(self, out: Path, shown: list[int] | None = None) -> list[Path]:
        """Write the PNG figures into ``out``; returns their paths."""
        from host_ilc.lab.plotting import _pyplot

        plt = _pyplot()
        out.mkdir(parents=True, exist_ok=True)
        shown = shown or self.default_shown()
        by = {tr.iteration: tr for tr in self.ok}
        name = self.meta.get("settings", {}).get("trajectory", "")
        paths = []

        def save(fig, ax, file: str, **labels) -> None:
            ax.set(**labels)
            ax.grid(True, which="both", alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8)
            fig.tight_layout()
            paths.append(out / file)
            fig.savefig(paths[-1])
            plt.close(fig)

        fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
        ax.plot(self.t, self.y_d, "k--", lw=2, label="desired")
        for k in shown:
            if k in by and by[k].y is not None:
                ax.plot(self.t, by[k].y, lw=1.2, label=f"ITN {k}")
        save(
            fig,
            ax,
            "tracking.png",
            xlabel="time (s)",
            ylabel="displacement (cm)",
            title=f"{name}: desired and measured",
        )

        fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
        itns = sorted(by)
        if itns:
            ax.semilogy(itns, [by[k].maer for k in itns], "o-", ms=3)
        save(fig, ax, "maer.png", xlabel="ITN", ylabel="MAER (%)", title=f"{name}: MAER by trial")

        fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
        for k in shown:
            if k in by:
                ax.plot(self.t, by[k].volts, lw=1.0, label=f"ITN {k}")  # the firmware interpolates between knots
        save(fig, ax, "voltage.png", xlabel="time (s)", ylabel="LUT voltage (kV)", title=f"{name}: voltage played")
        return paths
