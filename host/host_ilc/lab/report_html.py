"""``host-ilc report RUN_DIR --html``: the live view's page for a finished run, as one self-contained HTML file.

The file holds the page (``live_page/``: its markup, style and script), the vendored uPlot (with its MIT licence)
and the run's data inline, so it opens from a mail or an archive with no server and no network: the trial shown
(chosen in a list; the last one first) with the desired and measured displacement, the voltage played and the
feet, the MAER by ITN with the predicted floor, the target and the best ITN, every failed attempt with its
reason.  The data is what the live view's snapshot holds (:class:`host_ilc.lab.live.LiveHub`), read back from
the run directory alone; motion-capture frames are kept for the last and the best trial, failed attempts and
every identify trial (the others show their displacement on the knot grid), so a 50-trial run stays a few hundred
kB.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from host_ilc.atomic import write_text
from host_ilc.lab.live import numbers, page_text
from host_ilc.lab.rundir import RunDir, read_csv


def run_data(path) -> dict:
    """The page's data for the run in ``path``: ``{"state": snapshot, "trials": [...], "shown": index}``."""
    run = RunDir.open(path)
    meta = run.meta
    kind = meta.get("kind", "learn")
    settings = meta.get("settings", {})
    summary = _summary(run)
    t = y_d = None
    if (run.path / "trajectory.csv").exists():
        t, y_d = run.trajectory()
    trials = run.trials()
    clamp = next((tr.meta.get("clamp") for tr in trials if tr.meta.get("clamp")), None) or {}
    from host_ilc.learning.metrics import noise_figures

    noise = noise_figures(meta.get("noise_cm"), y_d) if y_d is not None else {}
    gait = meta.get("gait") or {}
    name = Path(str(settings.get("trajectory", ""))).name
    header = {
        "kind": kind,
        "title": f"{kind} {name}".strip() if kind == "learn" else "identify",
        "trajectory": name or None,
        "t": None if t is None else numbers(t, 5),
        "y_d": None if y_d is None else numbers(y_d, 6),
        "floor_maer": summary.get("floor_maer"),
        "floor_plant": summary.get("floor_plant", meta.get("plant")),
        "target_maer": settings.get("target_maer"),
        **noise,
        "v_min_kv": clamp.get("v_min_kv"),
        "v_max_kv": clamp.get("v_max_kv"),
        "trials": settings.get("trials", len(trials)),
        "law": settings.get("law"),
        "domain": settings.get("domain"),
        "gait": gait.get("name"),
        "knot_rate_hz": meta.get("knot_rate_hz"),
        "run_dir": str(run.path),
        "port": meta.get("port"),
        "firmware": None,
    }
    rows, shown = [], []
    ok = [tr for tr in trials if tr.ok and tr.maer is not None]
    # the run's best as learn chose it (its summary's best_itn: the law's estimate, else the denoised MAER), else,
    # for a run made before the summary said, the lowest measured MAER
    named = [tr for tr in ok if summary.get("best_basis") and tr.iteration == summary.get("best_itn")]
    best = named[0] if named else min(ok, key=lambda tr: tr.maer) if ok else None
    last_ok = ok[-1] if ok else None
    feet = [[int(k), int(m)] for k, m in gait.get("events", [])]
    for tr in trials:
        # its attempt from 1, as trial.json, summary.csv and the live view number it (the directory's suffix is 0
        # for the attempt that succeeded, whatever came before it)
        attempt = int(tr.meta.get("attempt") or tr.attempt or 1)
        row = {
            "itn": tr.iteration,
            "attempt": attempt,
            "dir": tr.name,
            "status": tr.meta.get("status"),
            "maer": tr.maer,
            "true_maer": tr.meta.get("true_maer"),
            "reason": tr.meta.get("reason"),
            "best_itn": None if best is None else best.iteration,
            "best_basis": summary.get("best_basis") if named else None,
        }
        if kind == "identify":
            row.update(role=tr.meta.get("role"), signal=tr.meta.get("signal"))
        rows.append(row)
        d = run.trials_dir / tr.name
        knots = read_csv(d / "input.csv")["t_s"]
        item = {
            "itn": tr.iteration,
            "attempt": attempt - 1,  # as the live view's trials: the attempts before it (the page shows it + 1)
            "status": tr.meta.get("status"),
            "label": f"{tr.meta.get('role')} {tr.meta.get('signal')}" if kind == "identify" else None,
            "note": "(best)" if tr is best else "(last)" if tr is last_ok else "",
            "t": numbers(knots, 5),
            "volts": numbers(tr.volts, 5),
            "y": None if tr.y is None else numbers(tr.y, 6),
            "feet": feet,
            "duration_s": float(knots[-1]) if len(knots) else 0.0,
            "frames_t": [],
            "frames_x": [],
        }
        if (kind == "identify" or tr is best or tr is last_ok or not tr.ok) and (d / "aligned_frames.csv").exists():
            frames = read_csv(d / "aligned_frames.csv")
            if {"t_s", "x_cm"} <= set(frames):
                item["frames_t"], item["frames_x"] = numbers(frames["t_s"], 4), numbers(frames["x_cm"], 6)
        shown.append(item)
    last = trials[-1] if trials else None
    events = [] if last is None else [{k: v for k, v in e.items() if k not in ("seq", "device_us")}
                                      for e in last.meta.get("events", [])]  # fmt: skip
    stop = summary.get("stop")
    state = {
        "header": header,
        "rows": rows,
        "trial": None,
        "previous": None,
        "status": None,
        "clock": None if last is None else last.meta.get("clock"),
        "events": events,
        "banner": None,
        "stop": {
            "text": f"stopped: {stop}" if stop and stop != "running" else "the run's last saved state",
            "interrupted": False,
        },  # fmt: skip
        "abort": None,
    }
    return {"state": state, "trials": shown, "shown": max(len(shown) - 1, 0)}


def _summary(run: RunDir) -> dict:
    try:
        return json.loads((run.path / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _inline_json(data) -> str:
    """JSON safe inside a ``<script>`` element (no ``</`` to end it early, no ``<!--`` to start a comment)."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return text.replace("</", "<\\/").replace("<!--", "<\\u0021--")


def html(data: dict) -> str:
    """The self-contained page for ``data`` (:func:`run_data`)."""
    page = page_text("index.html")
    styles = f"<style>\n{page_text('uPlot.min.css')}\n{page_text('style.css')}</style>"
    licence = page_text("uPlot.LICENSE").strip()
    scripts = (
        f'<script id="hilc-data" type="application/json">{_inline_json(data)}</script>\n'
        f"<!-- uPlot 1.6.32 (https://github.com/leeoniya/uPlot), vendored from the npm registry:\n{licence}\n-->\n"
        f"<script>{page_text('uPlot.iife.min.js')}</script>\n<script>{page_text('app.js')}</script>"
    )
    page = _between(page, "styles", styles)
    page = _between(page, "scripts", scripts)
    page = page.replace(
        '<a href="uPlot.LICENSE">uPlot 1.6.32</a> (MIT)', "uPlot 1.6.32 (MIT: its licence is in this file)"
    )
    return page.replace(
        "<title>host-ilc live view</title>",
        f"<title>host-ilc report: {_escape(data['state']['header']['run_dir'])}</title>",
    )


def _between(page: str, name: str, text: str) -> str:
    pattern = re.compile(rf"<!--{name}-->.*?<!--/{name}-->", re.S)
    if not pattern.search(page):
        raise ValueError(f"live_page/index.html has no <!--{name}--> section")
    return pattern.sub(lambda _m: text, page, count=1)


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def write_html(run_dir, out: Path) -> Path:
    """Write ``out/report.html`` for the run in ``run_dir`` (atomically); returns its path."""
    path = Path(out) / "report.html"
    write_text(path, html(run_data(run_dir)))
    return path
