"""``host-ilc protocol header``: render the firmware's protocol.h from the one protocol definition."""

from __future__ import annotations

import sys

from host_ilc.atomic import write_text
from host_ilc.cli.argtypes import output_file


def register(sub) -> None:
    proto = sub.add_parser(
        "protocol",
        description="The trial protocol's one definition (host_ilc.protocol.spec, docs/protocol.md). header: render "
        "the firmware's protocol.h from it (firmware generate does this too); its spec hash is in the header and "
        "in every device's HELLO (host-ilc info).",
    )
    proto_sub = proto.add_subparsers(dest="protocol_command", metavar="ACTION")
    proto_sub.required = True
    header = proto_sub.add_parser("header", help="render the firmware's protocol.h from the spec")
    header.add_argument(
        "--out", type=output_file("--out"), default=None, metavar="PATH", help="write here (default: print it)"
    )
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
