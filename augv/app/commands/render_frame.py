"""``augv render-frame FILE --out frame.png``: draw one navigation frame.

``FILE`` holds a frame as the status socket gives it, the JSON lines of
``augv status --json --map`` (a ``POLL`` object with the frame, then the ``MAP``), or a
``FRAME`` and a ``MAP`` object: the grid classes, the path, the goal, the look-ahead point and
the commanded heading are drawn in vehicle-frame metres (:mod:`augv.app.views.frame_picture`).
"""

from __future__ import annotations

import argparse
import json

from augv.app.commands import plain
from augv.app.files import FORCE_HELP, read_input
from augv.app.vehicle.status.codec import decode_map
from augv.app.views.frame_picture import draw_frame
from augv.app.views.render import check_picture_path
from augv.core.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render-frame", help="draw one navigation frame (augv status --json --map)",
                       description=plain(__doc__).split("\n\n", 1)[1])
    p.add_argument("file", help="JSON lines: a POLL or FRAME object and a MAP object")
    p.add_argument("--out", required=True, help="picture to write (.png, .svg, .pdf, ...)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = check_picture_path(args.out, "--out", force=args.force, inputs=[("FILE", args.file)])
    text = read_input(args.file, "FILE").decode("utf-8", "replace")
    frame = map_obj = None
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except ValueError:
            raise InputError(f"{args.file} line {n}: not a JSON object") from None
        if not isinstance(obj, dict):
            raise InputError(f"{args.file} line {n}: not a JSON object")
        kind = obj.get("class")
        if kind == "POLL":
            frame = obj.get("frame")
        elif kind == "FRAME":
            frame = obj
        elif kind == "MAP":
            map_obj = obj
    if map_obj is None:
        raise InputError(f"{args.file}: no MAP object (make it with augv status --json --map)")
    draw_frame(decode_map(map_obj), frame, out)
    print(f"{out}: frame {frame.get('seq') if frame else map_obj.get('seq')}")
    return 0
