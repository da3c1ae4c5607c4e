"""``host-ilc protocol header``: render the firmware's protocol.h from the one protocol definition."""

from __future__ import annotations

import sys
from pathlib import Path

from host_ilc.atomic import write_text


def register(sub) -> None:
    proto = sub.add_parser("protocol")
    proto_sub = proto.add_subparsers(dest="protocol_command", metavar="ACTION")
    proto_sub.required = True
    header = proto_sub.add_parser("header", help="render the firmware's protocol.h from the spec")
    header.add_argument("--out", type=Path, default=None, help="write here (default: print)")
    header.set_defaults(func=cmd_protocol_header)


def cmd_protocol_header(args) -> int:
    from host_ilc.firmware.codegen import render_protocol_header

    text = render_protocol_header()
    if args.out is None:
        sys.stdout.write(text)
    else:
        write_text(args.out, text)
        print(f"wrote {args.out}")
    return 0
