"""NMEA decode throughput: the GPS driver's stream decoder (framer + pynmea2 fields + epoch
assembler), on one core.

Two inputs: the simulated receiver's 10 Hz stream (GGA, GSA, RMC, VTG, the sentences a fix is
made of) and the recorded gpsd logs of tests/data/gps (NUL bytes, garbage, GSV and proprietary
sentences included), if the tree has them. The real rate to beat is a 10 Hz receiver sending 5
sentences per fix: 10 fixes/s and 50 sentences/s; ``x_real_rate`` is the smaller of the two
ratios. Medians of repeated runs.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator

from augv.app.benchmarks import Progress, recorded_data, silent
from augv.core.streams.nmea import NmeaStream
from drivers.sim.gps import GpsSimulator, straight_line

TARGET = "decode"
REAL_FIXES_PER_S = 10.0
REAL_SENTENCES_PER_S = 50.0


def _simulated(seconds: float) -> bytes:
    sim = GpsSimulator(straight_line(1.3, 103.8, 5.0, 45.0), seed=1)
    return b"".join(sim.nmea(e) for e in sim.epochs(seconds))


def _recorded() -> bytes | None:
    logs = sorted(recorded_data("gps").glob("*.log"))
    return b"".join(p.read_bytes() for p in logs) if logs else None


def _measure(data: bytes, repeats: int) -> tuple[float, int, int]:
    times: list[float] = []
    fixes = sentences = 0
    for _ in range(repeats):
        dec = NmeaStream()
        t0 = time.perf_counter()
        # 64-byte reads, as a serial port at speed delivers them
        out = []
        for i in range(0, len(data), 64):
            out += dec.feed(data[i : i + 64], 0.0)
        out += dec.flush()
        times.append(time.perf_counter() - t0)
        fixes = len(out)
        sentences = sum(dec.decoder.stats.values())
    return statistics.median(times), fixes, sentences


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    repeats = 3 if quick else 7
    inputs: list[tuple[str, bytes]] = [("nmea sim 10 Hz", _simulated(20.0 if quick else 120.0))]
    recorded = _recorded()
    if recorded is not None:
        inputs.append(("nmea gpsd logs", recorded))
    for name, data in inputs:
        progress(f"{name}: {len(data)} bytes, {repeats} repeats")
        t, fixes, sentences = _measure(data, repeats)
        fps, sps = fixes / t, sentences / t
        yield (
            {
                "name": name,
                "bytes": len(data),
                "median_s": t,
                "fixes_per_s": fps,
                "sentences_per_s": sps,
                "MB_per_s": len(data) / t / 1e6,
                "real_rate": "10 fix/s x 5 sentences",
                "x_real_rate": min(fps / REAL_FIXES_PER_S, sps / REAL_SENTENCES_PER_S),
            }
        )
