"""Decode throughput of the SICK families against the devices' real scan rates.

Each row decodes real telegrams from tests/data/sick through the path a driver uses, its
family's stream decoder (framer -> CRC/checksum -> typed scan with angles, ranges in metres and
reasons -> what the driver publishes) and, for information, the JSON path of ``augv decode``.
Figures are medians over repeats, on one core.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterator

from augv.app.benchmarks import Progress, recorded_data, silent
from augv.core.families import stream_decoder
from augv.core.protocols import cola as C
from augv.core.protocols import lms2xx as L
from augv.core.protocols import records
from augv.core.protocols.scan import Scan

TARGET = "decode"

LMS2XX_RATE_HZ = 75.0  # LMS2xx at 500 kBd
LMS1XX_RATE_HZ = 50.0  # LMS111: 541 points at 50 Hz
TIM_RATE_HZ = 15.0  # TiM55x: 271 points at 15 Hz


def _median_rate(fn: Callable[[], int], repeats: int) -> float:
    fn()  # warm up
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = fn()
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def _typed(family: str, data: bytes, **options: object) -> Callable[[], int]:
    """The driver's path: a new streaming session of the family's stream decoder, the scans it
    publishes counted."""

    def run() -> int:
        dec = stream_decoder(family, **options)
        dec.session("open", "1")
        dec.session("state", "streaming")
        return sum(type(e) is Scan for e in dec.feed(data, 0.0))

    return run


def _json(
    decode: Callable[[bytes], tuple[list[dict[str, object]], dict[str, int]]], data: bytes
) -> Callable[[], int]:
    def run() -> int:
        records, _ = decode(data)
        return sum(r["type"] == "scan" for r in records)

    return run


def _lms111_as_cola_a(frame: bytes) -> bytes:
    """The real LMS111 scan's values and header re-encoded as the CoLa A telegram an LMS111 on
    port 2111 would send (no real 541-point CoLa A capture is at hand)."""
    (payload,) = C.FramerB().feed(frame)
    sd = C.decode_telegram(C.parse_b(payload))  # type: ignore[arg-type]
    d = sd.channels16[0]
    layout = C.ScanLayout(
        d.start_angle,
        d.step,
        int(d.values.shape[0]),
        sd.scan_frequency,
        sd.measurement_frequency,
        sd.serial,
    )
    t = sd.time
    tb = None if t is None else (t.year, t.month, t.day, t.hour, t.minute, t.second, t.microsecond)
    return C.COLA_A.scandata(
        layout,
        d.values / 1000.0,
        sd.telegram_counter,
        sd.scan_counter,
        sd.time_since_startup_us,
        sd.time_of_transmission_us,
        time_block=tb,
    )


def _distinct_b(frame: bytes, n: int) -> bytes:
    """``n`` copies of a CoLa B scan with successive telegram counters (XOR recomputed), so
    the duplicate filter keeps every one."""
    out = bytearray()
    for k in range(n):
        f = bytearray(frame)
        f[34:36] = (k & 0xFFFF).to_bytes(2, "big")  # payload offset 26: the telegram counter
        f[-1] = C.xor(f[8:-1])
        out += f
    return bytes(out)


def _distinct_a(frame: bytes, n: int) -> bytes:
    """``n`` copies of a CoLa A scan with successive telegram counters (token 7)."""
    toks = frame[1:-1].split(b" ")
    out = bytearray()
    for k in range(n):
        toks[7] = format(k, "X").encode()
        out += b"\x02" + b" ".join(toks) + b"\x03"
    return bytes(out)


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    repeats = 3 if quick else 15
    data = recorded_data("sick")
    lms2xx = (data / "lms2xx_atlas_b0_stream50.bin").read_bytes()
    tim = _distinct_a((data / "colaa_tim55x_sSN_271pts_dist_rssi.raw").read_bytes(), 20)
    lms111 = (data / "colab_lms111_lmdscandata_single.bin").read_bytes()
    lms111_a = _distinct_a(_lms111_as_cola_a(lms111), 50)  # one second of data
    lms111 = _distinct_b(lms111, 50)
    cases = [
        # the recording's own mode (its session's 0xF4 says mode 4)
        ("lms2xx scans (361 values)",
         _typed("lms2xx", lms2xx, measuring_mode=L.DEFAULT_MEASURING_MODE), LMS2XX_RATE_HZ),
        ("cola-a scans (TiM 271 pts + RSSI)", _typed("cola-a", tim), TIM_RATE_HZ),
        ("cola-a scans (LMS111 541 pts as CoLa A)", _typed("cola-a", lms111_a), LMS1XX_RATE_HZ),
        ("cola-b scans (LMS111 541 pts)", _typed("cola-b", lms111), LMS1XX_RATE_HZ),
        ("json: augv decode lms2xx", _json(records.decode_lms2xx, lms2xx), LMS2XX_RATE_HZ),
        ("json: augv decode cola-a", _json(records.decode_cola_a, tim), TIM_RATE_HZ),
        ("json: augv decode cola-b", _json(records.decode_cola_b, lms111), LMS1XX_RATE_HZ),
    ]
    for name, fn, device_hz in cases:
        if name.startswith("json") and quick:
            continue
        progress(f"{name}: {repeats} repeats")
        rate = _median_rate(fn, repeats)
        yield (
            {
                "name": name,
                "scans_per_s": rate,
                "device_hz": device_hz,
                "x_real_rate": rate / device_hz,
                "us_per_scan": 1e6 / rate,
            }
        )
