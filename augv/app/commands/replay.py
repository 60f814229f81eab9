"""``augv replay FILE.mcap [--json] [--frames]``: replay a recorded run, frame by frame.

The recording's device bytes go through the decoders at their recorded receive times, the input
assembly takes each frame's snapshot at its recorded tick time, and the frame step runs with the
run's own configuration and route (both attached to the file). Each frame's command is compared
with the one the run's step returned, and what the frame was given with what the run's frame
was given. The report says how many frames agree and, for the first that does not, in what.
Exit status 0 when every frame's command is identical, 1 when one differs, 2 when the file is
not a run recording.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Any

from augv.app import log
from augv.app.commands import plain
from augv.app.recording.replay import ReplayReport, replay_file
from augv.core.errors import InputError
from augv.core.replay import FrameCheck


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="replay a recorded run (MCAP) through the decoders and "
                       "the frame step; report whether the commands are identical",
                       description=plain(__doc__).splitlines()[0])
    p.add_argument("file", help="a run recording (augv run --record, augv sim)")
    p.add_argument("--json", action="store_true", help="the report as one JSON line")
    p.add_argument("--frames", action="store_true",
                   help="one line per frame (JSON lines with --json)")
    p.set_defaults(func=run)


def _frame_line(check: FrameCheck, as_json: bool) -> str:
    c = check.replayed
    if as_json:
        obj: dict[str, Any] = {
            "frame": check.frame, "tick_s": check.tick_s, "same_command": check.commands_equal,
            "same_inputs": check.inputs_equal, "recorded": check.recorded,
            "replayed": None if c is None else {
                "mode": c.mode, "heading_deg": c.heading_deg, "speed_mps": c.speed_mps,
                "stop_reason": c.stop_reason},
        }
        if check.differences:
            obj["differences"] = check.differences
        return json.dumps(obj)
    mark = "=" if check.commands_equal else "!"
    got = "raised" if c is None else f"{c.mode} {c.stop_reason} {c.speed_mps:.2f} m/s " \
        f"{c.heading_deg:+.3f} deg"
    extra = "" if check.inputs_equal else "  inputs differ: " + "; ".join(check.differences)
    return f"{mark} frame {check.frame} t={check.tick_s:.3f}: {got}{extra}"


def _summary(r: ReplayReport) -> str:
    lines = [f"{r.path}: {r.frames} frames replayed; commands identical in "
             f"{r.identical_commands}, inputs identical in {r.identical_inputs}"
             + (f"; {r.overruns} frames overran in the run (their STOP OVERRUN is the run's, "
                "the step's own command is compared)" if r.overruns else "")]
    if r.recorder.get("dropped", "0") not in ("", "0"):
        lines.append(f"warning: the recorder dropped items ({r.recorder.get('drops')}): "
                     "the reconstruction cannot be exact")
    d = r.first_difference
    if d is not None:
        lines.append(f"first different command: frame {d['frame']} (t={d['tick_s']:.3f}): "
                     f"recorded {d['recorded']}, replayed {d['replayed']}")
        for diff in d["differences"]:
            lines.append(f"  inputs: {diff}")
    elif r.first_input_difference is not None:
        d = r.first_input_difference
        lines.append(f"first frame given other inputs: {d['frame']} (t={d['tick_s']:.3f}), "
                     "with the same command: " + "; ".join(d["differences"]))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    # the frames' own events (estimator, waypoints) were the run's: only warnings are news here
    log.configure(level=logging.WARNING)
    out = sys.stdout

    def on_frame(check: FrameCheck) -> None:
        out.write(_frame_line(check, args.json) + "\n")

    report = replay_file(args.file, on_frame if args.frames else None)
    if report.frames == 0:
        raise InputError(f"{args.file}: no frames recorded: nothing to replay")
    out.write((json.dumps(report.as_json()) if args.json else _summary(report)) + "\n")
    return 0 if report.identical else 1
