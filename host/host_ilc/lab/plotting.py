"""Figures (optional: needs matplotlib, ``pip install 'host-ilc[plot]'``)."""

from __future__ import annotations

from pathlib import Path

from host_ilc.errors import HostILCError
from host_ilc.learning.simulate import SimulationResult


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise HostILCError("figures need matplotlib: pip install 'host-ilc[plot]' (or pass --no-plot)") from None
    return plt


def plot_tracking(result: SimulationResult, shown: list[int], path: Path, title: str) -> None:
    """Desired and output displacement at chosen iterations (like the paper's Figures 10–11)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    ax.plot(result.t, result.y_d, "k--", lw=2, label="desired")
    by_index = {it.index: it for it in result.iterations}
    for k in shown:
        it = by_index.get(k)
        if it is not None and it.y.size:
            ax.plot(result.t, it.y, lw=1.2, label=f"ITN {k}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("displacement (cm)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_maer(result: SimulationResult, path: Path, title: str) -> None:
    """MAER versus iteration on a log axis."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ks = [it.index for it in result.iterations if it.index >= 1]
    ax.semilogy(ks, result.maer, "o-", ms=3)
    ax.set_xlabel("ITN")
    ax.set_ylabel("MAER (%)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_identification(result, estimation: list, validation: list, path: Path) -> None:
    """Measured against model output for every record, with its fit % (like the paper's Figure 9)."""
    from host_ilc.learning.identify import model_output

    plt = _pyplot()
    recs = [*estimation, *validation]
    fits = [*result.fit_estimation.values(), *result.fit_validation.values()]
    fig, axes = plt.subplots(len(recs), 1, figsize=(7, 2.4 * len(recs)), dpi=120, squeeze=False)
    for i, (ax, rec, fit) in enumerate(zip(axes[:, 0], recs, fits, strict=True)):
        role = "estimation" if i < len(estimation) else "validation"
        ax.plot(rec.t, rec.y, "k", lw=0.8, label="measured")
        ax.plot(rec.t, model_output(result.params, rec), "r--", lw=1.2, label=f"model, fit {fit:.1f} %")
        ax.set(ylabel="x (cm)", title=f"{role}: {rec.name}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
