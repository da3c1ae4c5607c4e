"""``crawl --report``: the desired and walked paths per run, the feet at each step (as in the paper's Figure
6C), and the cross-track error by run (measured and true, beside one step's length)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from host_ilc.lab.crawl import CrawlDir
from host_ilc.lab.plotting import _pyplot


def draw(run_dir: str | Path) -> Path:
    """Write ``report/crawl.png`` for a crawl run directory; returns its path."""
    from host_ilc.atomic import write_bytes

    plt = _pyplot()
    cdir = CrawlDir(run_dir)
    meta = cdir.open()
    path = cdir.path_points()
    runs = [r for r in range(1, meta["settings"]["runs"] + 1) if cdir.cycles(r)]
    fig, (ax, axf, ax2) = plt.subplots(1, 3, figsize=(16, 5.2))
    ax.plot(path.points[:, 0], path.points[:, 1], "k--", lw=1.5, label="desired path")
    cmap = plt.get_cmap("viridis")
    for i, r in enumerate(runs):
        cyc = [c for c in cdir.cycles(r) if c["phase"] == "path"]
        if not cyc:
            continue
        xy = np.array([cyc[0]["before"]["x_cm"], cyc[0]["before"]["y_cm"]])[None]
        xy = np.vstack([xy, [[c["after"]["x_cm"], c["after"]["y_cm"]] for c in cyc]])
        color = cmap(i / max(len(runs) - 1, 1))
        ax.plot(xy[:, 0], xy[:, 1], "-", color=color, lw=1.2, label=f"run {r} (measured)")
        if r == runs[-1]:
            _feet(axf, cyc, path, plt)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_title(f"path {meta['path']['name']}: the body centre after each cycle, by run")
    ax.legend(fontsize=7, loc="best")
    figures = [cdir.run_result(r) for r in runs]
    done = [(r, f) for r, f in zip(runs, figures, strict=True) if f is not None]
    if done:
        step = done[0][1]["step_cm"]
        rr = [r for r, _f in done]
        ax2.semilogy(rr, [f["mean_cross_track_cm"] / step * 100 for _r, f in done], "o-", label="measured")
        if all("true_mean_cross_track_cm" in f for _r, f in done):
            ax2.semilogy(rr, [f["true_mean_cross_track_cm"] / step * 100 for _r, f in done], "x--",
                         label="true (simulated robot, no camera noise)")  # fmt: skip
        ax2.axhline(20, color="r", lw=0.8, ls=":", label="20 % of a step")
        ax2.set_xticks(rr)
        ax2.set_xlabel("run")
        ax2.set_ylabel("mean |cross-track error| (% of one step)")
        ax2.set_title(f"error by run (one step = {step * 10:.2f} mm)")
        ax2.legend(fontsize=8)
    fig.tight_layout()
    out = cdir.path / "report" / "crawl.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes(out, buf.getvalue())
    return out


def _feet(ax, cycles: list[dict], path, plt) -> None:
    """The robot at every few steps of a run: its four feet and body outline (as in the paper's Figure 6C)."""
    ax.plot(path.points[:, 0], path.points[:, 1], "k--", lw=1.0, label="desired path")
    shown = cycles[:: max(1, len(cycles) // 8)]
    colors = ("tab:red", "tab:blue", "tab:green", "tab:orange")
    for i, c in enumerate(shown):
        feet = c["after"].get("feet_cm")
        if feet is None:
            continue
        feet = np.asarray(feet)
        ring = np.vstack([feet, feet[:1]])
        ax.plot(ring[:, 0], ring[:, 1], "-", color="0.75", lw=0.6)
        for f in range(4):
            ax.plot(feet[f, 0], feet[f, 1], "o", ms=4, color=colors[f], label=f"foot {f + 1}" if i == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_title(f"the feet every {max(1, len(cycles) // 8)} cycles (last run)")
    ax.legend(fontsize=7, loc="best")


__all__ = ["draw"]
