"""Issue 21 (11): a CoLa scanner's link after a storm of connection resets, or junk in its
framing.

Scans were back 3.4 s after a reset storm (the back-off had doubled up to 5 s while every
connection was reset) and 2.5 s after junk in the CoLa B framing (a header announcing a long
frame held every telegram behind it until the stream went silent for ``stream_timeout_s``).
The fault is of the device's link, not of the process: the real driver meets it from the
simulated scanner. How long the scans stop is measured by ``augv bench recovery`` (docs/process.md
has the figures); here: the back-off stays within its 0.5 s cap through a storm and the driver
streams again after it, and junk costs no reconnect and no telegram behind it.
"""

from __future__ import annotations

import asyncio
import struct
from typing import Any

import pytest

from augv.core.protocols import cola as C
from drivers.cola import ColaConfig, ColaDriver
from drivers.sim.cola import ColaSim
from tests.driver_helpers import losses, record_backoff, run_driver, wait_for


def _frame(kind: str, name: str, args: bytes = b"") -> bytes:
    return C.encode_b(kind, name, args)


JUNK = {
    "a header announcing 60 KiB": C.B_MAGIC + struct.pack(">I", 60_000) + b"\x00\x17" * 20,
    "a header announcing 60 KiB, then the next frame": C.B_MAGIC + struct.pack(">I", 60_000),
    "a frame cut in half": _frame("sSN", "LMDscandata", bytes(range(200)))[:100],
    "bytes holding the magic": b"\x13\x37" * 50 + C.B_MAGIC + b"\xff" * 7,
}


@pytest.mark.parametrize("junk", sorted(JUNK))
def test_junk_holds_back_no_telegram(junk: str) -> None:
    good = [_frame("sSN", "LMDscandata", bytes(range(k, k + 50))) for k in range(3)]
    framer = C.FramerB()
    # the junk between the first telegram and the next two, all in one read
    out = framer.feed(good[0] + JUNK[junk] + good[1] + good[2])
    assert out == [g[8:-1] for g in good]  # each payload, whole and in order
    assert framer.pending == 0 and framer.rejects["garbage"] > 0


def test_a_payload_that_is_no_telegram_is_given_up_at_its_third_byte() -> None:
    framer = C.FramerB()
    assert framer.feed(C.B_MAGIC + struct.pack(">I", 60_000) + b"sS") == []
    assert framer.pending > 0  # it may still be a telegram: "sS" ...
    assert framer.feed(b"\x01") == [] and framer.rejects["kind"] == 1
    assert framer.pending < 8  # ... it is not: given up, the hunt goes on


def test_the_cola_back_off_is_capped_at_half_a_second() -> None:
    cfg = ColaConfig()
    assert (cfg.backoff_initial_s, cfg.backoff_cap_s) == (0.1, 0.5)


def test_the_driver_streams_again_after_a_reset_storm(run: Any) -> None:
    async def body() -> None:
        sim = ColaSim("b", scan_hz=50.0)
        await sim.start()
        scans: list[Any] = []
        drv = ColaDriver(ColaConfig(host="127.0.0.1", port=sim.port, name="storm"),
                         on_message=scans.append)
        delays = record_backoff(drv)

        async def storm(sim: ColaSim, drv: ColaDriver, scans: list[Any]) -> None:
            await wait_for(lambda: len(scans) > 5, 20.0, "the first scans")
            sim.reset_connections = 12  # the next twelve connections are reset at once
            for w in list(sim._writers):  # and the one that streams
                w.transport.abort()
            await wait_for(lambda: sim.reset_connections == 0, 30.0, "the storm to pass")
            n = len(scans)
            await wait_for(lambda: len(scans) > n + 5, 20.0, "scans after the storm")

        await run_driver(sim, drv, scans, storm, 60.0)
        assert sim.stats["connections_reset"] == 12 and losses(drv) >= 12
        # doubling from 0.1 s, never above the cap: the storm's end is met within 0.5 s
        assert delays[:4] == [0.1, 0.2, 0.4, 0.5] and max(delays) == 0.5

    run(body(), timeout_s=90.0)


def test_junk_in_the_stream_costs_no_reconnect(run: Any) -> None:
    async def body() -> None:
        sim = ColaSim("b", scan_hz=50.0)
        await sim.start()
        scans: list[Any] = []
        drv = ColaDriver(ColaConfig(host="127.0.0.1", port=sim.port, name="junk"),
                         on_message=scans.append)

        async def junk(sim: ColaSim, drv: ColaDriver, scans: list[Any]) -> None:
            await wait_for(lambda: len(scans) > 5, 20.0, "the first scans")
            for data in JUNK.values():
                assert sim.inject(data) == 1
                n = len(scans)
                await wait_for(lambda n=n: len(scans) > n + 3, 10.0, "scans after the junk")
            await asyncio.sleep(0.1)

        await run_driver(sim, drv, scans, junk, 60.0)
        assert drv.health.connects == 1 and losses(drv) == 0 and drv.counts["timeouts"] == 0
        assert drv.rejects.get("kind", 0) >= 2 and drv.rejects.get("garbage", 0) > 0

    run(body(), timeout_s=90.0)
