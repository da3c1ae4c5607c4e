"""``host-ilc report``: the MAER table and figures of a learning run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host_ilc.cli.common import EPILOG, iteration_list


def register(sub) -> None:
    rep = sub.add_parser(
        "report",
        description="Print a learning run's MAER by ITN (and the paper's Table 2 ITNs) and write tracking.png, "
        "maer.png and voltage.png into RUN_DIR/report (or --out). Reads only the run directory.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    rep.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    rep.add_argument("--show", type=iteration_list, default=None, help="ITNs in the figures, e.g. 0,1,5,10")
    rep.add_argument("--out", type=Path, default=None, help="figure directory (default RUN_DIR/report)")
    rep.add_argument("--no-plot", action="store_true", help="print only (figures need matplotlib)")
    rep.add_argument("--json", action="store_true")
    rep.set_defaults(func=cmd_report)


def cmd_report(args) -> int:
    from host_ilc.lab.report import RunReport

    rep = RunReport.load(args.run_dir)
    figures = []
    if not args.no_plot:
        figures = rep.figures(args.out or rep.run.path / "report", args.show)
    if args.json:
        print(json.dumps({**rep.to_dict(), "figures": [str(p) for p in figures]}))
    else:
        print(rep.text())
        for p in figures:
            print(f"wrote {p}")
    return 0
