"""The replay's stream decoders publish what the drivers published, from what the tap heard.

Each unmodified driver runs against its simulated device (the LMS2xx on a pty, CoLa A and B on
TCP), with a tap that keeps every chunk and session event in order, as a recorder's tap does
(real recorded bytes through the drivers, the replay and the fast loop:
tests/test_streams_everywhere.py). The tap's records are then fed to
the replay's decoder for that device (:mod:`augv.core.streams`, made by the replay's
:func:`augv.core.replay.recorded_decoder`), and what it publishes must be what the driver
published: the same messages, bit for bit, with the same receive times."""

from __future__ import annotations

import asyncio
import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from augv.core.protocols.scan import Scan
from augv.core.replay import recorded_decoder
from augv.core.streams.base import Event, StreamDecoder
from drivers.cola import ColaConfig, ColaDriver
from drivers.lms2xx import Lms2xxConfig, Lms2xxDriver
from drivers.sim.cola import ColaSim
from drivers.sim.lms2xx import Lms2xxSim
from tests.driver_helpers import ListTap, run_driver, wait_for
from tests.test_cola_driver import wall
from tests.test_lms2xx_driver import ramp

DATA = Path(__file__).parent / "data"


def published(dec: StreamDecoder, events: list[Event]) -> list[Any]:
    return [e for e in events if type(e) is dec.message]


def replayed(family: str, tap: ListTap, dec: StreamDecoder | None = None) -> list[Any]:
    """What the replay's decoder of ``family`` (or ``dec``) publishes from the tap's records."""
    dec = dec or recorded_decoder(family)
    out: list[Any] = []
    for rec in tap.records:
        if rec[0] == "chunk":
            out += published(dec, dec.feed(rec[2], rec[1]))
        else:
            out += published(dec, dec.session(rec[2], rec[3]))
    return out


def same_scan(a: Scan, b: Scan) -> bool:
    return (a.host_time == b.host_time and a.source == b.source
            and np.array_equal(a.angles, b.angles)
            and np.array_equal(a.ranges, b.ranges, equal_nan=True)
            and np.array_equal(a.reasons, b.reasons) and a.scan_counter == b.scan_counter
            and a.telegram_counter == b.telegram_counter and a.extra == b.extra)


def assert_same_scans(published: list[Scan], got: list[Scan]) -> None:
    assert len(got) == len(published)
    assert all(same_scan(a, b) for a, b in zip(published, got, strict=True))


def lms2xx_run(tmp_path: Path, body: Any, **sim_kwargs: Any) -> tuple[list[Scan], ListTap]:
    """The driver on an RS-422 line (500 kBd) against the simulator started with
    ``sim_kwargs``."""
    tap = ListTap()
    scans: list[Scan] = []

    async def main() -> None:
        link = tmp_path / "lms"
        sim = Lms2xxSim(link=link, ranges_fn=ramp, **sim_kwargs)
        await sim.start()
        drv = Lms2xxDriver(Lms2xxConfig(port=str(link), line="rs422"), on_message=scans.append)
        drv.tap = tap
        await run_driver(sim, drv, scans, body, 30.0)

    asyncio.run(main())
    return scans, tap


@pytest.mark.slow
def test_lms2xx_found_streaming_at_another_baud_rate(tmp_path: Path) -> None:
    """The hardest start: the scanner streams at 38400, the driver hunts from 500 k through
    garbled bytes, stops the stream, configures and switches to 500 k."""

    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 30, 15, "30 scans")
        assert sim.stats["bytes_garbled_rx"] > 0

    published, tap = lms2xx_run(tmp_path, body, baud=38400, streaming=True)
    # the tap heard the line change speed: the hunt, then the switch to the RS-422 rate
    bauds = tap.events("baud")
    assert "38400" in bauds and bauds[-1] == "500000"
    assert_same_scans(published, replayed("lms2xx", tap))


@pytest.mark.slow
def test_lms2xx_unplugged_and_plugged_back(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 10, 15, "streaming")
        await sim.unplug()
        await asyncio.sleep(0.5)
        n = len(scans)
        await sim.plug()
        await wait_for(lambda: len(scans) >= n + 10, 15, "scans after plugging back")

    published, tap = lms2xx_run(tmp_path, body, baud=500000)
    assert len(tap.events("open")) == 2
    assert_same_scans(published, replayed("lms2xx", tap))


def test_lms2xx_stream_cut_mid_telegram(tmp_path: Path) -> None:
    """One scan telegram cut in half in the stream: the driver loses that scan and only that
    one (each scan carries the scanner's real-time index: one index is missing), its framer
    counts the cut (a CRC reject when the next telegram completes the cut one's declared
    length, or ``truncated`` when the line went quiet first: an ``expire`` the tap heard), and
    the replay's decoder, fed what the tap heard, counts the same and publishes the same."""
    drivers: list[Lms2xxDriver] = []

    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        drivers.append(drv)
        await wait_for(lambda: len(scans) >= 5, 15, "streaming")
        n = len(scans)
        sim.cut_next_frame()
        await wait_for(lambda: sim.stats["frames_cut"] == 1, 5, "the cut")
        await wait_for(lambda: len(scans) >= n + 10, 5, "scans after the cut")

    published, tap = lms2xx_run(tmp_path, body, baud=500000, availability=0x02)
    (drv,) = drivers
    index = [int(s.extra["realtime_index"]) for s in published]  # type: ignore[call-overload]
    steps = [(b - a) % 256 for a, b in itertools.pairwise(index)]
    assert steps.count(2) == 1 and set(steps) == {1, 2}, steps  # one scan lost, the cut one
    cut = drv.rejects.get("crc", 0) + drv.rejects.get("truncated", 0)
    assert cut >= 1, drv.rejects
    expired = len(tap.events("expire"))
    assert drv.rejects.get("truncated", 0) == expired  # the line went quiet only if the tap says
    dec = recorded_decoder("lms2xx")
    assert_same_scans(published, replayed("lms2xx", tap, dec))
    for reason in ("crc", "truncated"):  # the replay framed the bytes as the driver did
        assert dec.rejects.get(reason, 0) == drv.rejects.get(reason, 0), reason


@pytest.mark.parametrize("protocol", ["a", "b"])
def test_cola_sessions_with_a_reconnect(protocol: str) -> None:
    tap = ListTap()
    scans: list[Scan] = []

    async def main() -> None:
        sim = ColaSim(protocol, ranges_fn=wall)
        await sim.start()
        cfg = ColaConfig(host="127.0.0.1", port=sim.port, protocol=protocol,
                         stream_timeout_s=0.3, backoff_initial_s=0.05, backoff_cap_s=0.4)
        drv = ColaDriver(cfg, on_message=scans.append)
        drv.tap = tap

        async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
            await wait_for(lambda: len(scans) >= 10, 10, "10 scans")
            await sim.stop()
            await asyncio.sleep(0.2)
            await sim.start()
            n = len(scans)
            await wait_for(lambda: len(scans) >= n + 10, 10, "scans after the reconnect")

        await run_driver(sim, drv, scans, body, 30.0)

    asyncio.run(main())
    assert len(tap.events("open")) >= 2
    got = replayed(f"cola-{protocol}", tap)
    assert_same_scans(scans, got)
    # the counters are unwrapped per session, as the driver does
    assert [s.extra["telegram_counter_unwrapped"] for s in got] == [
        s.extra["telegram_counter_unwrapped"] for s in scans]


def _telegrams(n: int, status: int = 0x10) -> list[bytes]:
    """``n`` scan telegrams as the simulated LMS2xx streams them, in the 32 m mode."""
    from augv.core.protocols import lms2xx as L

    sim = Lms2xxSim(ranges_fn=ramp, measuring_mode=L.MODE_32M_FA, status=status)
    return [sim.scan_telegram() for _ in range(n)]


def test_lms2xx_stream_set_to_a_mode_follows_baud_changes_and_withholds_faults() -> None:
    """A scanner set to its measuring mode (no configuration reply in the bytes) streams once
    its session says ``streaming``; a change of line speed drops the telegram half read at the
    old one (the driver flushes its input); a scan whose status byte is an error is withheld."""
    from augv.core.protocols import lms2xx as L

    dec = recorded_decoder("lms2xx", options={"measuring_mode": str(L.MODE_32M_FA)})
    a, b, c = _telegrams(3)
    out: list[Scan] = published(dec, dec.feed(a, 1.0))
    assert out == []  # not streaming yet
    dec.session("state", "streaming")
    out += published(dec, dec.feed(a, 2.0))
    assert [s.host_time for s in out] == [2.0]
    out += published(dec, dec.feed(b[: len(b) // 2], 3.0))
    dec.session("baud", "38400")
    out += published(dec, dec.feed(b[len(b) // 2:] + c, 4.0))
    assert [s.host_time for s in out] == [2.0, 4.0]  # b's halves are not joined across it
    assert np.array_equal(out[1].ranges, out[0].ranges, equal_nan=True)
    (faulty,) = _telegrams(1, status=0x13)  # general status 3: an error
    out += published(dec, dec.feed(faulty + a, 5.0))
    assert [s.host_time for s in out] == [2.0, 4.0, 5.0]
    # without a mode, from the bytes or the channel, nothing is decoded
    dec = recorded_decoder("lms2xx")
    dec.session("state", "streaming")
    assert published(dec, dec.feed(a + b, 1.0)) == []


def test_lms2xx_stream_gives_up_on_a_cut_telegram_where_the_driver_did() -> None:
    """A scan telegram cut short (the scanner stopped streaming mid-telegram during the baud
    search), then the real configuration reply: the driver gave up on the cut telegram when the
    line went quiet, which its tap records as an ``expire`` event, and so does the decoder,
    which then reads the reply. Without the event the cut telegram's declared length swallows
    the reply, and the stream never learns its measuring mode."""
    from augv.core.streams.lms2xx import Lms2xxStream
    from tests.test_lms2xx_decode import _config_reply

    cut = _telegrams(1)[0][:19]
    reply = _config_reply(4)
    for expired in (True, False):
        dec = recorded_decoder("lms2xx")
        assert isinstance(dec, Lms2xxStream)
        out: list[Scan] = published(dec, dec.feed(cut, 1.0))
        if expired:
            out += published(dec, dec.session("expire", "quiet line"))
        out += published(dec, dec.feed(reply, 1.1))
        assert dec.measuring_mode == (4 if expired else None)
        dec.session("state", "streaming")
        out += published(dec, dec.feed(b"".join(_telegrams(2)), 2.0))
        assert len(out) == (2 if expired else 0)
