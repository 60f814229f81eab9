"""A fast run's digest: one SHA-256 over everything a run produces but its timings.

    python tools/sim_digest.py [SCENARIO] [--seconds S] [--seed N] [--profile FILE]

Runs ``augv sim --fast`` (the :class:`augv.world.fast.FastRun` loop) on a stretch of a
scenario (loop-1km, 60 simulated seconds by default) and prints digests of what it did, part by
part: every device chunk (its receive time and bytes), every CAN frame either way, every
decoded scan and fix, every frame's inputs and record (commands, cost map, path, pose, the
safety layer's report), the truth per frame and the run log. An optimisation of the fast loop or
the frame step must leave every digest as it was on the same seed: run this on the old and the
new code and compare. ``--profile FILE`` writes a cProfile of the run (the digest's own hashing
stays out of the loop: it only copies bytes and reprs). Under ``valgrind --tool=callgrind`` the
same command gives a stable instruction count of the stretch.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import hashlib
import logging
import sys
from typing import Any

import numpy as np

from augv.app import log as log_setup
from augv.app.sim.setup import configure
from augv.core.frame import Command, FrameInputs, FrameRecord
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.world.fast import FastRun
from augv.world.runlog import Contact, summarise
from augv.world.scenario import load_scenario
from augv.world.world import Pose


def _put(h: Any, value: object) -> None:
    """Feed one value: arrays by dtype, shape and bytes, everything else by its repr (exact for
    floats)."""
    if isinstance(value, np.ndarray):
        h.update(f"{value.dtype}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, bytes | bytearray | memoryview):
        h.update(bytes(value))
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(type(value).__name__.encode())
        for f in dataclasses.fields(value):
            h.update(f.name.encode())
            _put(h, getattr(value, f.name))
    elif isinstance(value, dict):
        for k in value:
            _put(h, k)
            _put(h, value[k])
    elif isinstance(value, list | tuple):
        h.update(b"[")
        for v in value:
            _put(h, v)
        h.update(b"]")
    else:
        text = repr(value)
        if " at 0x" in text:  # an address would make the digest differ from run to run
            raise TypeError(f"no stable repr: {text}")
        h.update(text.encode())
    h.update(b";")


class Digest:
    """A :class:`augv.world.fast.Recording` that hashes what it is given, one hash a part."""

    PARTS = ("chunks", "can", "scans", "fixes", "inputs", "commands", "records", "truth")

    def __init__(self) -> None:
        self.h = {p: hashlib.sha256() for p in self.PARTS}
        self.counts = dict.fromkeys(self.PARTS, 0)

    def _add(self, part: str, *values: object) -> None:
        self.counts[part] += 1
        for v in values:
            _put(self.h[part], v)

    def chunk(self, device: str, t: float, data: bytes) -> None:
        self._add("chunks", device, t, data)

    def event(self, device: str, t: float, kind: str, value: str) -> None:
        self._add("chunks", device, t, kind, value)

    def can_frame(self, t: float, arbitration_id: int, data: bytes, direction: str) -> None:
        self._add("can", t, arbitration_id, data, direction)

    def scan(self, laser: str, scan: Scan) -> None:
        self._add("scans", laser, scan)

    def fix(self, fix: GpsFix) -> None:
        self._add("fixes", fix)

    def frame(self, seq: int, inputs: FrameInputs | None, record: FrameRecord | None,
              step_command: Command | None, sent: Command, *, tick_s: float, overrun: bool,
              compute_s: float) -> None:
        self._add("inputs", seq, tick_s, inputs)
        self._add("commands", seq, step_command, sent)
        if record is not None:
            # the stage timings are wall time: everything else
            self._add("records", dataclasses.replace(record, timings={}))

    def truth(self, t: float, pose: Pose) -> None:
        self._add("truth", t, pose)

    def contact(self, contact: Contact) -> None:
        self._add("truth", contact)


def digests(scenario: str = "loop-1km", seconds: float = 60.0, seed: int | None = None,
            profile: str | None = None) -> tuple[dict[str, str], dict[str, int]]:
    """Each part's digest (and ``whole``) of a fast run of ``seconds`` of ``scenario``, and how
    many items each part took."""
    full = load_scenario(scenario)
    sc = dataclasses.replace(full, spec=dataclasses.replace(full.spec, time_limit_s=seconds))
    cfg, devices = configure(sc)
    digest = Digest()
    run = FastRun(sc, cfg.nav, devices, seed, recording=digest)
    if profile:
        prof = cProfile.Profile()
        log = prof.runcall(run.run)
        prof.dump_stats(profile)
    else:
        log = run.run()
    for entry in log.frames:
        digest._add("truth", dataclasses.replace(entry, step_s=0.0))
    summary = summarise(log)
    summary.pop("frame_ms", None)  # wall time
    out = {part: digest.h[part].hexdigest() for part in Digest.PARTS}
    out["summary"] = hashlib.sha256(repr(summary).encode()).hexdigest()
    whole = hashlib.sha256()
    for part in Digest.PARTS:
        whole.update(out[part].encode())
    _put(whole, summary)
    out["whole"] = whole.hexdigest()
    counts = dict(digest.counts, summary=1, whole=len(log.frames))
    return out, counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", default="loop-1km")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds (default 60)")
    ap.add_argument("--seed", type=int, default=None, help="the scenario's own by default")
    ap.add_argument("--profile", default=None, help="write a cProfile of the run here")
    args = ap.parse_args(argv)
    log_setup.configure(level=logging.WARNING)
    out, counts = digests(args.scenario, args.seconds, args.seed, args.profile)
    for part, d in out.items():
        print(f"{part:9s} {counts[part]:7d} {d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
