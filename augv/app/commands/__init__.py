"""One module per augv subcommand; each defines ``register(subparsers)``.

``COMMANDS`` names every command, its module and its one-line help, so ``augv --help`` and
``augv COMMAND ...`` import only the module of the command that runs (a command's module
imports NumPy, Numba or the vehicle process; all of them take seconds). A test holds the table
to what each module registers.
"""

from __future__ import annotations

import re

# command -> (module in this package, one-line help as the module registers it)
COMMANDS: dict[str, tuple[str, str]] = {
    "bench": ("bench", "measure speed: medians and ratios against peers in one run"),
    "campaign": ("campaign", "run scenarios x seeds on a Dask cluster; Parquet rows and a report"),
    "can-decode": ("can_decode", "decode a CAN log (candump .log, .asc, .blf, .csv...) "
                                 "with the DBC, checking E2E"),
    "check-config": ("check_config", "validate a configuration file (exit 2 if invalid)"),
    "check-scenario": ("check_scenario", "validate a scenario file (exit 2 if invalid)"),
    "convert": ("convert", "convert an augv-raw recording into an MCAP file"),
    "decode": ("decode", "decode a recorded device stream (raw bytes) into JSON lines"),
    "figures": ("figures", "plan and draw every scenario (the paper's figures)"),
    "plan": ("plan", "plan over a saved cost grid (.npy)"),
    "record": ("record", "record timestamped raw bytes from a serial or TCP device"),
    "render": ("render", "draw a scenario's cost classes, V field and path"),
    "render-frame": ("render_frame",
                     "draw one navigation frame (augv status --json --map)"),
    "replay": ("replay", "replay a recorded run (MCAP) through the decoders and the frame step; "
                         "report whether the commands are identical"),
    "replay-serial": ("replay_serial",
                      "serve a recorded log on a pty at its recorded pace (as gpsfake does)"),
    "run": ("run", "run the vehicle process (the systemd service's command)"),
    "sim": ("sim", "drive a scenario in the simulated world (--fast: on simulated time)"),
    "sim-vcu": ("sim_vcu", "run the simulated vehicle control unit on a CAN bus"),
    "status": ("status",
               "show the running process's state once (mode, command, pose, inputs, timings)"),
    "watch": ("watch", "live terminal view of the running process: grid, path, command, inputs"),
    "worlds": ("worlds", "procedural worlds, each certified on the truth"),
}

_ROLE = re.compile(r":(?:mod|func|class|meth|attr|data|obj|exc):`(~?)([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain(text: str) -> str:
    """A docstring's reST markup as the plain text a terminal shows (``x`` -> x, :mod:`a.b` ->
    a.b, :class:`~a.B` -> B, a literal block's ``::`` -> ``:``)."""
    text = _ROLE.sub(lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2), text)
    text = _LITERAL.sub(lambda m: m.group(1), text)
    return text.replace("::\n", ":\n")
