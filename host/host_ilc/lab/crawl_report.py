"""``crawl --report``: the desired and walked paths by run, the robot drawn at scale at a few poses (as in the
paper's Figure 6C), and the cross-track error by run (measured and true, beside 20 % of one step).

The figure's rules (issue 28): the desired path is drawn last, on top of the runs, in black with a white edge so
that it shows through them; the runs are coloured by their number (a colour bar); the body (its circle through
the feet) and the four feet are drawn at scale; the legends sit outside the axes; the plan views keep an equal
aspect ratio and a square window at least :data:`MIN_SPAN_STEPS` steps wide, so a straight path or a hairpin
is not squashed; the error axis is logarithmic with plain tick labels (``2``, ``5``, ``10``, not ``2×10⁰``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from host_ilc.lab.crawl import CrawlDir
from host_ilc.lab.plotting import _pyplot

#: The smallest window a plan view shows, in steps of the learned stroke.
MIN_SPAN_STEPS = 6
#: How many poses of the last run the robot is drawn at.
POSES = 6


def draw(run_dir: str | Path) -> Path:
    """Write ``report/crawl.png`` for a crawl run directory; returns its path."""
    import io

    from host_ilc.atomic import write_bytes

    plt = _pyplot()
    fig = figure(run_dir)
    out = Path(run_dir) / "report" / "crawl.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes(out, buf.getvalue())
    return out


def figure(run_dir: str | Path):
    """The crawl's figure (a matplotlib Figure: the runs, the robot at scale, the error by run)."""
    import matplotlib.patheffects as pe
    from matplotlib import ticker

    plt = _pyplot()
    cdir = CrawlDir(run_dir)
    meta = cdir.open()
    path = cdir.path_points()
    runs = [r for r in range(1, meta["settings"]["runs"] + 1) if cdir.cycles(r)]
    step = max(meta["levels"]["strokes"])
    fig, (ax, axf, ax2) = plt.subplots(1, 3, figsize=(17, 5.4), gridspec_kw={"width_ratios": [1.15, 1.15, 0.9]})
    cmap = plt.get_cmap("viridis")
    norm = plt.Normalize(vmin=min(runs, default=1) - 0.5, vmax=max(runs, default=1) + 0.5)
    walked_all = [path.points]
    last = []
    for r in runs:
        cyc = [c for c in cdir.cycles(r) if c["phase"] == "path"]
        if not cyc:
            continue
        xy = np.vstack([[[cyc[0]["before"]["x_cm"], cyc[0]["before"]["y_cm"]]],
                        [[c["after"]["x_cm"], c["after"]["y_cm"]] for c in cyc]])  # fmt: skip
        walked_all.append(xy)
        ax.plot(xy[:, 0], xy[:, 1], "-", color=cmap(norm(r)), lw=1.3, zorder=2)
        last = cyc
    halo = [pe.Stroke(linewidth=3.2, foreground="white"), pe.Normal()]
    ax.plot(path.points[:, 0], path.points[:, 1], "--", color="k", lw=1.4, zorder=5, path_effects=halo,
            label="desired path")  # fmt: skip
    ax.plot(*path.points[0], "o", color="k", ms=5, zorder=6, label="start")
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=norm)
    bar = fig.colorbar(sm, ax=ax, fraction=0.046, pad=0.02, ticks=runs)
    bar.set_label("run (measured body centre after each cycle)")
    _square(ax, np.vstack(walked_all), MIN_SPAN_STEPS * step)
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_title(f"path {meta['path']['name']} ({path.length:.2f} cm): the runs")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=2, frameon=False)
    _robot(axf, last, path, step, plt, halo)
    ax2.set_title("error by run")
    figures = [cdir.run_result(r) for r in runs]
    done = [(r, f) for r, f in zip(runs, figures, strict=True) if f is not None]
    if done:
        rr = [r for r, _f in done]
        ax2.semilogy(rr, [f["mean_cross_track_cm"] / step * 100 for _r, f in done], "o-", label="measured")
        if all("true_mean_cross_track_cm" in f for _r, f in done):
            ax2.semilogy(rr, [f["true_mean_cross_track_cm"] / step * 100 for _r, f in done], "x--",
                         label="true (simulated robot, no camera noise)")  # fmt: skip
        ax2.axhline(20, color="r", lw=0.8, ls=":", label="20 % of a step")
        ax2.set_xticks(rr)
        plain = ticker.FuncFormatter(lambda v, _pos: f"{v:g}")
        ax2.yaxis.set_major_formatter(plain)
        ax2.yaxis.set_minor_formatter(ticker.FuncFormatter(lambda v, _pos: f"{v:g}" if f"{v:g}"[0] in "25" else ""))
        ax2.set_xlabel("run")
        ax2.set_ylabel("mean |cross-track error| (% of one step)")
        ax2.set_title(f"error by run (one step = {step * 10:.2f} mm)")
        ax2.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.12), frameon=False)
    fig.tight_layout()
    return fig


def _square(ax, pts: np.ndarray, min_span: float) -> None:
    """An equal-aspect square window around ``pts`` (cm), at least ``min_span`` wide, with a 5 % margin."""
    lo, hi = pts.min(0), pts.max(0)
    mid = 0.5 * (lo + hi)
    half = 0.5 * max(float((hi - lo).max()) * 1.1, min_span)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_aspect("equal", adjustable="box")


def _robot(ax, cycles: list[dict], path, step: float, plt, halo) -> None:
    """The robot at scale at :data:`POSES` poses of a run: its body (the circle through the feet) and its four
    feet, with the desired path on top (as in the paper's Figure 6C)."""
    from matplotlib.patches import Circle

    colors = ("tab:red", "tab:blue", "tab:green", "tab:orange")
    shown = [cycles[i] for i in np.unique(np.linspace(0, len(cycles) - 1, POSES).round().astype(int))] if cycles else []
    pts = [path.points]
    for i, c in enumerate(shown):
        feet = c["after"].get("feet_cm")
        centre = np.array([c["after"]["x_cm"], c["after"]["y_cm"]])
        if feet is None:
            continue
        feet = np.asarray(feet)
        r = float(np.mean(np.hypot(*(feet - centre).T)))
        ax.add_patch(Circle(tuple(centre), r, fill=True, alpha=0.10, color="0.4", lw=0.8, zorder=1))
        ax.add_patch(Circle(tuple(centre), r, fill=False, color="0.5", lw=0.7, zorder=1))
        for f in range(4):
            ax.plot(feet[f, 0], feet[f, 1], "o", ms=4, color=colors[f], zorder=3,
                    label=f"foot {f + 1}" if i == 0 else None)  # fmt: skip
        pts.append(feet)
    ax.plot(path.points[:, 0], path.points[:, 1], "--", color="k", lw=1.2, zorder=5, path_effects=halo,
            label="desired path")  # fmt: skip
    _square(ax, np.vstack(pts), MIN_SPAN_STEPS * step)
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_title(f"the robot at scale at {len(shown)} poses (last run)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=5, frameon=False)


__all__ = ["MIN_SPAN_STEPS", "POSES", "draw", "figure"]
