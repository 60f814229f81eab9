"""The LMS2xx driver against the simulated scanner, end to end through real ptys."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest
from structlog.testing import capture_logs

from drivers import lms2xx as L
from drivers.lms2xx_driver import Lms2xxConfig, Lms2xxDriver
from drivers.scan import Scan
from drivers.sim.lms2xx import Lms2xxSim

TIMEOUT_S = 30.0


def ramp(angles: np.ndarray) -> np.ndarray:
    """1 m at the right, 7 m at the left; a no-return gap straight ahead."""
    r = 4.0 + 3.0 * angles / (np.pi / 2)
    r[np.abs(angles) < np.radians(1.1)] = np.nan
    return r


async def wait_for(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not cond():
        if loop.time() > end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.01)


def run_with(
    tmp_path: Path,
    body: Callable[[Lms2xxSim, Lms2xxDriver, list[Scan]], Awaitable[None]],
    sim_kwargs: dict[str, object] | None = None,
    cfg_kwargs: dict[str, object] | None = None,
) -> None:
    """Start the simulator and the driver, run ``body``, stop both whatever happens."""

    async def main() -> None:
        link = tmp_path / "lms"
        sim = Lms2xxSim(link=link, ranges_fn=ramp, **(sim_kwargs or {}))
        await sim.start()
        scans: list[Scan] = []
        drv = Lms2xxDriver(Lms2xxConfig(port=str(link), **(cfg_kwargs or {})), on_scan=scans.append)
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


def test_baud_search_finds_a_scanner_left_streaming_at_38400(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 20, 15, "20 scans")
        assert sim.baud == 500000 and drv.transport.baudrate == 500000
        # the emulator really dropped what the driver sent at 500 k, 9600 and 19200
        assert sim.stats["bytes_garbled_rx"] > 0
        # variant 180/0.5 and millimetres were set: the ramp comes back to the millimetre
        s = scans[-1]
        assert s.n_beams == 361 and s.extra["unit"] == "mm"
        assert s.angles[0] == pytest.approx(-np.pi / 2) and s.angles[-1] == pytest.approx(np.pi / 2)
        assert s.ranges[0] == pytest.approx(1.0, abs=0.001)
        assert s.ranges[-1] == pytest.approx(7.0, abs=0.001)
        assert np.isnan(s.ranges[180]) and s.reasons[180] == 1

    with capture_logs() as logs:
        run_with(tmp_path, body, sim_kwargs={"baud": 38400, "streaming": True})
    found = [e for e in logs if e["event"] == "lms2xx_baud_found"]
    assert found[0]["baudrate"] == 38400
    assert [e["event"] for e in logs].count("lms2xx_streaming") == 1


def test_power_up_scanner_at_9600_in_cm_polling(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 15, "5 scans")
        assert sim.config[L.CONFIG_UNIT_INDEX] == int(L.Unit.MM)
        assert sim.variant == (100, 25) and scans[-1].n_beams == 401
        assert scans[-1].angles[0] == pytest.approx(np.radians(-50))

    run_with(
        tmp_path, body, cfg_kwargs={"angle_deg": 100, "resolution_cdeg": 25, "baudrate": 38400}
    )


def test_stream_cut_mid_frame_recovers(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 15, "streaming")
        crc_before = drv.rejects.get("crc", 0)
        n = len(scans)
        sim.cut_next_frame()
        await wait_for(lambda: drv.rejects.get("crc", 0) > crc_before, 5, "a CRC reject")
        await wait_for(lambda: len(scans) >= n + 10, 5, "scans after the cut")
        assert drv.stats["timeouts"] == 0  # recovered by resync alone, no restart

    run_with(tmp_path, body, sim_kwargs={"baud": 500000})


def test_nak_is_retried(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        sim.corrupt_next_request()
        await wait_for(lambda: len(scans) >= 3, 15, "streaming after a NAK")
        assert sim.stats["naks"] == 1 and drv.stats["naks"] == 1
        assert drv.stats["timeouts"] == 0

    run_with(tmp_path, body, sim_kwargs={"baud": 500000})


def test_silent_scanner_restarts_the_sequence(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 15, "streaming")
        sim.stall(True)
        await wait_for(lambda: drv.stats["stream_stalls"] >= 1, 5, "a stall")
        await wait_for(lambda: drv.state == "baud_search", 5, "a new baud search")
        n = len(scans)
        sim.stall(False)
        await wait_for(lambda: len(scans) >= n + 5, 15, "scans after the stall")

    with capture_logs() as logs:
        run_with(tmp_path, body, sim_kwargs={"baud": 500000})
    events = [e["event"] for e in logs]
    assert "lms2xx_timeout" in events and events.count("lms2xx_streaming") >= 2


def test_unplug_and_plug_back(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 15, "streaming")
        await sim.unplug()
        await wait_for(lambda: drv.stats["device_gone"] >= 2, 5, "the loss and a failed reopen")
        gone = drv.stats["device_gone"]
        await asyncio.sleep(1.0)
        # failed reopens are spaced by the back-off (0.1, 0.2, 0.4, 0.8 s), not a busy loop
        assert 1 <= drv.stats["device_gone"] - gone <= 4
        n = len(scans)
        await sim.plug()  # powers up at 9600 again
        await wait_for(lambda: len(scans) >= n + 5, 15, "scans after plugging back")
        assert sim.baud == 500000

    with capture_logs() as logs:
        run_with(tmp_path, body, sim_kwargs={"baud": 500000})
    events = [e["event"] for e in logs]
    assert "lms2xx_device_gone" in events
    assert events.count("lms2xx_opened") == 2
    bauds = [e["baudrate"] for e in logs if e["event"] == "lms2xx_baud_found"]
    assert bauds == [500000, 9600]


def test_slow_mode_change_waits_for_the_reply_after_the_ack(tmp_path: Path) -> None:
    # the ACK comes at once, the 0xA0 reply 0.3 s later (a real mode change takes up to 3 s):
    # far beyond the 0.1 s ACK timeout, within the reply timeout that starts with the ACK
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 20, "streaming")
        assert drv.stats["timeouts"] == 0

    run_with(
        tmp_path,
        body,
        sim_kwargs={"mode_change_s": 0.3},
        cfg_kwargs={"ack_timeout_s": 0.1, "reply_timeout_s": 1.0},
    )
