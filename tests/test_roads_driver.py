"""The road-detection module's datagrams as a device on the one lifecycle: real UDP on
127.0.0.1, the health record, the lifecycle's tap, the back-off when the port cannot be had."""

from __future__ import annotations

import asyncio
import contextlib
import socket

from structlog.testing import capture_logs

from augv.core.roads import RoadCentroids
from drivers.roads import RoadsConfig, RoadsDriver
from tests.driver_helpers import ListTap, record_backoff, wait_for
from tests.test_roads import datagram


def test_datagrams_are_published_refusals_counted_and_the_tap_hears_both() -> None:
    got: list[RoadCentroids] = []
    tap = ListTap()

    async def main() -> RoadsDriver:
        drv = RoadsDriver(RoadsConfig(port=0), on_message=got.append)
        drv.tap = tap
        task = asyncio.create_task(drv.run())
        try:
            await wait_for(lambda: drv.health.state == "listening", 5, "the port bound")
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
                for data in (datagram(seq=1), b"not json", datagram(seq=2)):
                    tx.sendto(data, ("127.0.0.1", drv.port))
            await wait_for(lambda: len(got) == 2 and drv.health.rejects, 5, "three datagrams")
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        return drv

    with capture_logs() as logs:
        drv = asyncio.run(main())
    assert [r.seq for r in got] == [1, 2]
    assert drv.latest is got[-1] and drv.health.messages == 2
    assert drv.health.rejects == {"refused": 1} and drv.health.connects == 1
    assert any(e["event"] == "road_centroids_refused" and "JSON" in e["reason"] for e in logs)
    # the tap heard the session and every datagram with the receive time it was parsed with
    chunks = [r for r in tap.records if r[0] == "chunk"]
    assert [r[2] for r in chunks] == [datagram(seq=1), b"not json", datagram(seq=2)]
    assert got[0].time_s == chunks[0][1] - 0.04  # received_s - latency_s
    assert tap.events("open") == ["1"] and "listening" in tap.events("state")
    assert tap.records[-1][2:] == ("state", "closed")


def test_a_port_taken_is_retried_with_the_back_off() -> None:
    async def main() -> RoadsDriver:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
            held.bind(("127.0.0.1", 0))
            cfg = RoadsConfig(port=held.getsockname()[1], backoff_initial_s=0.02,
                              backoff_cap_s=0.08)
            drv = RoadsDriver(cfg)
            delays = record_backoff(drv)
            task = asyncio.create_task(drv.run())
            try:
                await wait_for(lambda: drv.counts["open_failures"] >= 4, 5, "four failed opens")
            finally:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        assert delays[:4] == [0.02, 0.04, 0.08, 0.08]
        return drv

    drv = asyncio.run(main())
    assert drv.health.connects == 0 and "cannot bind" in str(drv.health.last_error)
