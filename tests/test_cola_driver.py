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

from drivers import cola as C
from drivers.cola_driver import ColaConfig, ColaDriver
from drivers.scan import Scan
from drivers.sim.cola import ColaSim, ScanLayout, encode_scandata

TIMEOUT_S = 30.0


def wall(angles: np.ndarray) -> np.ndarray:
    """A wall 2 m ahead (x = 2), nothing behind the scanner."""
    with np.errstate(divide="ignore"):
        r = 2.0 / np.cos(angles)
    r[(np.abs(angles) > np.radians(80))] = np.nan
    return r


async def wait_for(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not cond():
        if loop.time() > end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.01)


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
        drv = ColaDriver(cfg, on_scan=scans.append)
        task = asyncio.create_task(drv.run())
        try:
            async with asyncio.timeout(TIMEOUT_S):
                await body(sim, drv, scans)
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            await sim.stop()
        assert not drv.transport.is_open

    asyncio.run(main())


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


@pytest.mark.parametrize("protocol", ["a", "b"])
def test_server_stopped_and_back_runs_the_whole_sequence_again(protocol: str) -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 10, "streaming")
        await sim.stop()
        await wait_for(lambda: drv.stats["device_gone"] >= 2, 5, "loss and a refused reconnect")
        gone = drv.stats["device_gone"]
        await asyncio.sleep(1.0)
        # refused connects are spaced by the back-off (0.05 .. 0.4 s), not a busy loop
        assert 1 <= drv.stats["device_gone"] - gone <= 6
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
        await wait_for(lambda: drv.stats["device_errors"] >= 2, 5, "two refusals")
        assert drv.last_error is not None and drv.last_error.code == 5
        assert drv.last_error.step == "sWN LMDscandatacfg"
        assert scans == []
        del sim.errors["LMDscandatacfg"]
        await wait_for(lambda: len(scans) >= 3, 10, "scans once the device accepts")

    with capture_logs() as logs:
        run_with("b", body, setup=_with_errors)
    errs = [e for e in logs if e["event"] == "cola_device_error"]
    assert errs and errs[0]["code"] == 5 and errs[0]["meaning"] == "invalid data"


def _with_errors(sim: ColaSim) -> None:
    sim.errors["LMDscandatacfg"] = 5


def test_wrong_password_is_reported_not_streamed() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: drv.stats["device_errors"] >= 1, 5, "log-in refusal")
        assert drv.last_error is not None and "log-in refused" in drv.last_error.meaning
        # the next step is never tried without access
        assert sim.stats["sWN LMDscandatacfg"] == 0 and scans == []

    run_with("a", body, cfg_kwargs={"password": 0x12345678})


def test_stream_silence_reconnects_without_a_busy_loop() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 10, "streaming")
        sim.scan_hz = 0.5  # a scan every 2 s: longer than the 0.3 s stream timeout
        await asyncio.sleep(2.0)
        # reconnects are spaced by the back-off (0.05, 0.1, 0.2, 0.4 s cap), not a spin
        assert 1 <= drv.stats["timeouts"] <= 8
        assert drv.stats["connects"] <= drv.stats["timeouts"] + 1

    run_with("b", body)


def test_duplicate_telegram_is_dropped() -> None:
    layout = ScanLayout(count=11, step=10000, start_angle=400000)
    tel = encode_scandata("b", layout, np.full(11, 3.0), 7, 7, 100, 200)
    (payload,) = C.FramerB().feed(tel)
    records, rejects = C.decode_stream_b(tel + tel)
    assert len(records) == 1 and rejects == {"duplicate": 1}
    sd = C.decode_telegram(C.parse_b(payload))  # type: ignore[arg-type]
    assert sd.channels16[0].values.tolist() == [3000] * 11


@pytest.mark.parametrize("protocol", ["a", "b"])
def test_encoder_round_trip_with_name_time_and_rssi(protocol: str) -> None:
    layout = ScanLayout(count=5, step=2500, start_angle=850000)
    ranges = np.array([1.0, np.nan, 2.5, 0.0, 65.0])
    tel = encode_scandata(
        protocol,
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
    dec = C.decode_stream_a if protocol == "a" else C.decode_stream_b
    (rec,), rejects = dec(tel)
    assert rejects == {}
    assert rec["ranges"] == [1.0, None, 2.5, None, 65.0]
    assert rec["name"] == "front left" and rec["time"]["year"] == 2024
    assert rec["telegram_counter"] == 0xFFFF and rec["device_time_us"] == 0xFFFFFFFF
    assert rec["intensities"] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert rec["angle_min_rad"] == pytest.approx(math.radians(85 - 90))


def test_booting_device_that_accepts_but_does_not_answer() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 10, "scans once booted")
        assert sim.stats["ignored_while_booting"] >= 1
        assert drv.stats["timeouts"] >= 1  # log-in unanswered: reconnect, log in again
        assert sim.stats["connections"] == drv.stats["connects"]

    run_with("a", body, sim_kwargs={"boot_s": 0.6}, cfg_kwargs={"reply_timeout_s": 0.2})
