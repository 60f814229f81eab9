"""A fixed stretch of the fast loop for an instruction count that does not depend on the load:

    valgrind --tool=callgrind --collect-atstart=no --toggle-collect=closure_fcn \\
        python tools/sim_callgrind.py [--seconds S] [SCENARIO]

runs ``augv sim --fast``'s loop (:class:`augv.world.fast.FastRun`, no recording) over the first
S simulated seconds of SCENARIO (loop-1km, 20 s) twice: the first run compiles or loads every
Numba kernel the stretch needs, the second is the one counted. It is called back from libc's
``bsearch`` through ctypes, so that callgrind, told to collect only inside ctypes' callback
trampoline (``closure_fcn``), counts that run's instructions and nothing of the start-up.
Callgrind's ``Collected`` line is the figure (docs/simulation.md, Speed). Under callgrind the
two runs take some ten minutes of one core for 20 s.
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import logging
import sys

from augv.app import log as log_setup
from augv.app.sim.setup import configure
from augv.world.fast import FastRun
from augv.world.runlog import RunLog
from augv.world.scenario import load_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", default="loop-1km")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds (default 20)")
    args = ap.parse_args(argv)
    log_setup.configure(level=logging.WARNING)
    full = load_scenario(args.scenario)
    sc = dataclasses.replace(full, spec=dataclasses.replace(full.spec,
                                                            time_limit_s=args.seconds))
    cfg, devices = configure(sc)
    FastRun(sc, cfg.nav, devices).run()  # every kernel of the stretch compiled or loaded
    run = FastRun(sc, cfg.nav, devices)
    logs: list[RunLog] = []

    def counted(_a: int, _b: int) -> int:
        logs.append(run.run())
        return 0

    compare = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)(counted)
    key = ctypes.c_int(1)
    one = (ctypes.c_int * 1)(1)
    libc = ctypes.CDLL(None)
    libc.bsearch.restype = ctypes.c_void_p
    libc.bsearch(ctypes.byref(key), one, 1, ctypes.sizeof(ctypes.c_int), compare)
    log = logs[0]
    print(f"{args.scenario}: {len(log.frames)} frames, {log.frames[-1].t_s:.1f} simulated s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
