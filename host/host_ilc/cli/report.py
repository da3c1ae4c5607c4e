"""``host-ilc report``: the MAER table and figures of a learning run, or several runs overlaid."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host_ilc.cli.argtypes import output_dir
from host_ilc.cli.common import EPILOG, iteration_list


def register(sub) -> None:
    rep = sub.add_parser(
        "report",
        description="Print a learning run's MAER by ITN (the paper's iteration number; ITN 0 plays the initial "
        "input), the final and best ITN, the noise floor and the paper's Table 2 ITNs, and write tracking.png "
        "(with the error e(t) below), maer.png and voltage.png into RUN_DIR/report (or --out). With two or more "
        "run directories: their MAER side by side, and compare-maer.png and compare-tracking.png overlaying "
        "them. Reads only the run directories.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    rep.add_argument("run_dir", type=Path, nargs="+", metavar="RUN_DIR", help="a learn run directory (or several)")
    rep.add_argument(
        "--show",
        type=iteration_list,
        default=None,
        metavar="ITNS",
        help="ITNs in tracking.png and voltage.png, e.g. 0,1,5,10 (default: 0, 1, 5, 10, 20, 50, the last and the "
        "best that the run has); an ITN the run has not played successfully is an error",
    )
    rep.add_argument(
        "--out",
        type=output_dir("--out"),
        default=None,
        metavar="DIR",
        help="figure directory (default: RUN_DIR/report; with several runs, ./compare)",
    )
    rep.add_argument("--no-plot", action="store_true", help="print only (figures need matplotlib)")
    rep.add_argument(
        "--html",
        action="store_true",
        help="also write report.html beside the figures: the live view's page of the run (trial by trial, MAER by "
        "ITN, failed attempts) as one self-contained file to mail or archive (no server, no network)",
    )
    rep.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    rep.set_defaults(func=cmd_report)


def cmd_report(args) -> int:
    from host_ilc.lab.report import RunReport, compare_figures, compare_text

    reports = [RunReport.load(path) for path in args.run_dir]
    if len(reports) > 1:
        if args.show is not None or args.html:
            from host_ilc.errors import HostILCError

            given = "--show picks ITNs of one run" if args.show is not None else "--html draws one run"
            raise HostILCError(f"{given}; drop it when comparing runs")
        figures = [] if args.no_plot else compare_figures(reports, args.out or Path("compare"))
        if args.json:
            print(json.dumps({"runs": [r.to_dict() for r in reports], "figures": [str(p) for p in figures]}))
        else:
            print(compare_text(reports))
            for p in figures:
                print(f"wrote {p}")
        return 0
    rep = reports[0]
    shown = rep.check_shown(args.show)  # before any figure: a bad --show is an error, not a silent drop
    figures = [] if args.no_plot else rep.figures(args.out or rep.run.path / "report", shown)
    if args.html:
        from host_ilc.lab.report_html import write_html

        figures.append(write_html(rep.run.path, args.out or rep.run.path / "report"))
    if args.json:
        print(json.dumps({**rep.to_dict(), "figures": [str(p) for p in figures]}))
    else:
        print(rep.text())
        for p in figures:
            print(f"wrote {p}")
    return 0
