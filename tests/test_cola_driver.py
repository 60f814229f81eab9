"""The CoLa session against the simulated scanner on 127.0.0.1, CoLa A and CoLa B."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
from collections.abc import Awaitable, Callable

import numpy as np
import pytest
from structlog.testing import capture_logs

from augv.core.families import FAMILIES
from augv.core.protocols import cola as C
from augv.core.protocols import records as R
from augv.core.protocols.cola import ScanLayout, scandata
from augv.core.protocols.scan import Scan
from drivers.cola import ColaConfig, ColaDriver
from drivers.sim.cola import ColaSim
from tests.driver_helpers import losses, record_backoff, run_driver, wait_for

TIMEOUT_S = 30.0


def wall(angles: np.ndarray) -> np.ndarray:
    """A wall 2 m ahead (x = 2), nothing behind the scanner."""
    with np.errstate(divide="ignore"):
        r = 2.0 / np.cos(angles)
    r[(np.abs(angles) > np.radians(80))] = np.nan
    return r


def run_with(
    protocol: str,
    body: Callable[[ColaSim, ColaDriver, list[Scan]], Awaitable[None]],
    sim_kwargs: dict[str, object] | None = None,
    cfg_kwargs: dict[str, object] | None = None,
    setup: Callable[[ColaSim], None] | None = None,
) -> None:
    async def main() -> None:
        sim = ColaSim(protocol, ranges_fn=wall, **(sim_kwargs or {}))
        if setup is not None:
            setup(sim)
        await sim.start()
        scans: list[Scan] = []
        cfg = ColaConfig(
            host="127.0.0.1",
            port=sim.port,
            protocol=protocol,
            stream_timeout_s=0.3,
            backoff_initial_s=0.05,
            backoff_cap_s=0.4,
            **(cfg_kwargs or {}),
        )
        drv = ColaDriver(cfg, on_message=scans.append)
        await run_driver(sim, drv, scans, body, TIMEOUT_S)

    asyncio.run(main())


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["a", "b"])
def test_session_streams_scans_across_counter_wraps(protocol: str) -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 30, 10, "30 scans")
        s = scans[-1]
        assert s.n_beams == 541 and s.source == f"cola-{protocol}"
        assert math.degrees(s.angles[0]) == pytest.approx(-135.0)
        assert math.degrees(s.angles[270]) == pytest.approx(0.0)
        assert s.ranges[270] == pytest.approx(2.0, abs=0.001)  # straight ahead
        assert s.ranges[270 + 60] == pytest.approx(2.0 / math.cos(math.radians(30)), abs=0.001)
        assert np.isnan(s.ranges[0]) and s.reasons[0] == 1
        assert s.intensities is not None
        # the simulator starts at telegram counter 0xFFF0 and 200 ms before the µs wrap
        raw = [x.telegram_counter for x in scans]
        assert 0 in raw and 0xFFFF in raw
        unwrapped = [x.extra["telegram_counter_unwrapped"] for x in scans]
        assert unwrapped == list(range(unwrapped[0], unwrapped[0] + len(scans)))
        clock = [x.extra["device_time_us_unwrapped"] for x in scans]
        assert all(b > a for a, b in itertools.pairwise(clock))
        assert clock[-1] > 0xFFFFFFFF
        for name in (
            "sMN SetAccessMode",
            "sWN LMDscandatacfg",
            "sMN LMCstartmeas",
            "sMN Run",
            "sEN LMDscandata",
        ):
            assert sim.stats[name] == 1, name

    run_with(protocol, body)


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["a", "b"])
def test_server_stopped_and_back_runs_the_whole_sequence_again(protocol: str) -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        delays = record_backoff(drv)
        await wait_for(lambda: len(scans) >= 5, 10, "streaming")
        await sim.stop()
        await wait_for(lambda: losses(drv) >= 5, 5, "loss and refused reconnects")
        # every refused connect is followed by one back-off sleep (0.05 doubling to the 0.4 s
        # cap): no busy loop, asserted on the delays rather than counted in a time window
        assert len(delays) in (losses(drv), losses(drv) - 1)
        assert delays[:5] == [0.05, 0.1, 0.2, 0.4, 0.4]
        n = len(scans)
        await sim.start()
        await wait_for(lambda: len(scans) >= n + 5, 10, "scans after restart")
        assert sim.stats["sMN SetAccessMode"] == 2 and sim.stats["sEN LMDscandata"] == 2

    with capture_logs() as logs:
        run_with(protocol, body)
    events = [e["event"] for e in logs]
    assert events.count("cola_connected") == 2 and events.count("cola_streaming") == 2
    assert "cola_device_gone" in events


def test_sfa_is_surfaced_by_code_and_retried_with_backoff() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: drv.counts["device_errors"] >= 2, 5, "two refusals")
        assert drv.last_refusal is not None and drv.last_refusal.code == 5
        assert drv.last_refusal.step == "sWN LMDscandatacfg"
        assert scans == []
        del sim.errors["LMDscandatacfg"]
        await wait_for(lambda: len(scans) >= 3, 10, "scans once the device accepts")

    with capture_logs() as logs:
        run_with("b", body, setup=_with_errors)
    errs = [e for e in logs if e["event"] == "cola_refused"]
    assert errs and errs[0]["code"] == 5 and errs[0]["meaning"] == "invalid data"


def _with_errors(sim: ColaSim) -> None:
    sim.errors["LMDscandatacfg"] = 5


def test_wrong_password_is_reported_not_streamed() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: drv.counts["device_errors"] >= 1, 5, "log-in refusal")
        assert drv.last_refusal is not None and "log-in refused" in drv.last_refusal.meaning
        # the next step is never tried without access
        assert sim.stats["sWN LMDscandatacfg"] == 0 and scans == []

    run_with("a", body, cfg_kwargs={"password": 0x12345678})


@pytest.mark.slow
def test_stream_silence_reconnects_without_a_busy_loop() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        delays = record_backoff(drv)
        await wait_for(lambda: len(scans) >= 3, 10, "streaming")
        sim.scan_hz = 0.5  # a scan every 2 s: longer than the 0.3 s stream timeout
        await wait_for(lambda: drv.counts["timeouts"] >= 3, 10, "three silent streams")
        # each silent stream closes the connection and sleeps one back-off before the next
        # connect (each session's first scan resets it to the initial 0.05 s): never a spin
        assert len(delays) in (drv.counts["timeouts"], drv.counts["timeouts"] - 1)
        assert all(d >= 0.05 for d in delays)
        assert drv.health.connects <= drv.counts["timeouts"] + 1

    run_with("b", body)


def test_duplicate_telegram_is_dropped() -> None:
    layout = ScanLayout(count=11, step=10000, start_angle=400000)
    tel = C.COLA_B.scandata(layout, np.full(11, 3.0), 7, 7, 100, 200)
    (payload,) = C.FramerB().feed(tel)
    records, rejects = R.decode_cola_b(tel + tel)
    assert len(records) == 1 and rejects == {"duplicate": 1}
    sd = C.decode_telegram(C.parse_b(payload))  # type: ignore[arg-type]
    assert sd.channels16[0].values.tolist() == [3000] * 11


@pytest.mark.parametrize("protocol", ["a", "b"])
def test_encoder_round_trip_with_name_time_and_rssi(protocol: str) -> None:
    layout = ScanLayout(count=5, step=2500, start_angle=850000)
    ranges = np.array([1.0, np.nan, 2.5, 0.0, 65.0])
    dialect = C.dialect(protocol)
    tel = dialect.scandata(
        layout,
        ranges,
        0xFFFF,
        3,
        0xFFFFFFFF,
        5,
        rssi=np.array([1, 2, 3, 4, 5]),
        time_block=(2024, 2, 29, 23, 59, 58, 999),
        name="front left",
    )
    dec = FAMILIES[dialect.family].decoder()
    (rec,), rejects = dec(tel)
    assert rejects == {}
    assert rec["ranges"] == [1.0, None, 2.5, None, 65.0]
    assert rec["name"] == "front left" and rec["time"]["year"] == 2024
    assert rec["telegram_counter"] == 0xFFFF and rec["device_time_us"] == 0xFFFFFFFF
    assert rec["intensities"] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert rec["angle_min_rad"] == pytest.approx(math.radians(85 - 90))


@pytest.mark.slow
def test_booting_device_that_accepts_but_does_not_answer() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 10, "scans once booted")
        assert sim.stats["ignored_while_booting"] >= 1
        assert drv.counts["timeouts"] >= 1  # log-in unanswered: reconnect, log in again
        assert sim.stats["connections"] == drv.health.connects

    run_with("a", body, sim_kwargs={"boot_s": 0.6}, cfg_kwargs={"reply_timeout_s": 0.2})


def test_counters_are_unwrapped_per_connection() -> None:
    # a device up for > 35.8 min (µs clock past 2^31) reboots: its small new clock and counter
    # are not a wrap of the old ones (that would add 71.6 min / 65536 telegrams)
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 10, "streaming")
        assert scans[-1].device_time_us > 0x80000000
        await sim.stop()
        await wait_for(lambda: losses(drv) >= 1, 5, "the loss")
        sim.time_us, sim.telegram_counter = 0, 0  # rebooted
        n = len(scans)
        await sim.start()
        await wait_for(lambda: len(scans) >= n + 3, 10, "scans after the reboot")
        for s in scans[n:]:
            assert s.extra["device_time_us_unwrapped"] == s.device_time_us < 1_000_000
            assert s.extra["telegram_counter_unwrapped"] == s.telegram_counter < 10

    run_with("b", body, sim_kwargs={"first_time_us": 0x90000000})


@pytest.mark.parametrize("where", ["on_scan", "decoder"])
def test_an_error_in_a_telegram_or_callback_does_not_stop_the_driver(
    where: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    if where == "decoder":
        real = scandata.decode_telegram

        def flaky(tg: C.Telegram) -> C.ScanData:
            calls["n"] += 1
            if calls["n"] % 2:
                raise OverflowError("decoder bug")
            return real(tg)

        monkeypatch.setattr(scandata, "decode_telegram", flaky)  # where the decoder reads it

    async def main() -> None:
        sim = ColaSim("a", ranges_fn=wall)
        await sim.start()
        got: list[Scan] = []

        def on_scan(scan: Scan) -> None:
            got.append(scan)
            if where == "on_scan" and len(got) % 2:
                raise RuntimeError("consumer bug")

        cfg = ColaConfig(host="127.0.0.1", port=sim.port, protocol="a")
        drv = ColaDriver(cfg, on_message=on_scan)
        task = asyncio.create_task(drv.run())
        try:
            async with asyncio.timeout(TIMEOUT_S):
                await wait_for(lambda: len(got) >= 6, 10, "scans despite the errors")
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            await sim.stop()
        if where == "on_scan":
            assert drv.counts["on_message_errors"] >= 3
        else:  # counted where the decoder counts what it did not publish
            assert drv.health.rejects["decoder_error"] >= 3
        assert drv.health.connects == 1 and drv.counts["timeouts"] == 0

    with capture_logs() as logs:
        asyncio.run(main())
    event = "cola_on_message_failed" if where == "on_scan" else "cola_decoder_error"
    assert any(e["event"] == event for e in logs)


def test_a_cancellation_lost_inside_the_transport_still_stops_the_driver() -> None:
    # 3.11's asyncio.wait_for (used by TcpTransport.close) can swallow a cancellation that
    # arrives as the awaited close completes; the driver then reconnected for ever and a
    # test's `await task` hung. Model that close and cancel the driver inside it.
    async def main() -> None:
        sim = ColaSim("b", ranges_fn=wall)
        sim.errors["LMDscandatacfg"] = 5  # every session fails: the transport is closed each time
        await sim.start()
        drv = ColaDriver(
            ColaConfig(host="127.0.0.1", port=sim.port, backoff_initial_s=0.01, backoff_cap_s=0.01)
        )
        in_close = asyncio.Event()

        async def swallowing_close() -> None:
            in_close.set()
            with contextlib.suppress(asyncio.CancelledError):  # lost, as wait_for can lose it
                await asyncio.sleep(0.05)

        drv.transport.close = swallowing_close  # type: ignore[method-assign]
        task = asyncio.create_task(drv.run())
        try:
            # the bound is the test: a driver that lost the cancellation reconnects for ever
            async with asyncio.timeout(10):
                await in_close.wait()
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        finally:
            await sim.stop()
        assert task.cancelled()  # it ended because it was cancelled, not by an error
        assert drv.counts["device_errors"] >= 1  # the close it was cancelled in followed a session

    asyncio.run(main())
