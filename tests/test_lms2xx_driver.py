"""The LMS2xx driver against the simulated scanner, end to end through real ptys."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest
from structlog.testing import capture_logs

from augv.core.protocols import lms2xx as L
from augv.core.protocols.scan import BeamReason, Scan
from drivers.lms2xx import Lms2xxConfig, Lms2xxDriver
from drivers.sim.lms2xx import Lms2xxSim
from drivers.transport import SerialTransport
from tests.driver_helpers import losses, record_backoff, run_driver, wait_for

TIMEOUT_S = 30.0


def ramp(angles: np.ndarray) -> np.ndarray:
    """1 m at the right, 7 m at the left; a no-return gap straight ahead."""
    r = 4.0 + 3.0 * angles / (np.pi / 2)
    r[np.abs(angles) < np.radians(1.1)] = np.nan
    return r


def run_with(
    tmp_path: Path,
    body: Callable[[Lms2xxSim, Lms2xxDriver, list[Scan]], Awaitable[None]],
    sim_kwargs: dict[str, object] | None = None,
    cfg_kwargs: dict[str, object] | None = None,
) -> None:
    """Start the simulator and the driver, run ``body``, stop both whatever happens. The line
    is RS-422 (500 kBd) unless ``cfg_kwargs`` says otherwise."""

    async def main() -> None:
        link = tmp_path / "lms"
        sim = Lms2xxSim(link=link, ranges_fn=ramp, **(sim_kwargs or {}))
        await sim.start()
        scans: list[Scan] = []
        cfg = Lms2xxConfig(port=str(link), **{"line": "rs422", **(cfg_kwargs or {})})
        drv = Lms2xxDriver(cfg, on_message=scans.append)
        await run_driver(sim, drv, scans, body, TIMEOUT_S)

    asyncio.run(main())


@pytest.mark.slow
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


@pytest.mark.slow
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
        assert drv.counts["timeouts"] == 0  # recovered by resync alone, no restart

    run_with(tmp_path, body, sim_kwargs={"baud": 500000})


def test_nak_is_retried(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        sim.corrupt_next_request()
        await wait_for(lambda: len(scans) >= 3, 15, "streaming after a NAK")
        assert sim.stats["naks"] == 1 and drv.counts["naks"] == 1
        assert drv.counts["timeouts"] == 0

    run_with(tmp_path, body, sim_kwargs={"baud": 500000})


@pytest.mark.slow
def test_silent_scanner_restarts_the_sequence(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 15, "streaming")
        sim.stall(True)
        await wait_for(lambda: drv.counts["stream_stalls"] >= 1, 5, "a stall")
        await wait_for(lambda: drv.health.state == "baud_search", 5, "a new baud search")
        n = len(scans)
        sim.stall(False)
        await wait_for(lambda: len(scans) >= n + 5, 15, "scans after the stall")

    with capture_logs() as logs:
        run_with(tmp_path, body, sim_kwargs={"baud": 500000})
    events = [e["event"] for e in logs]
    assert "lms2xx_timeout" in events and events.count("lms2xx_streaming") >= 2


@pytest.mark.slow
def test_unplug_and_plug_back(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 15, "streaming")
        delays = record_backoff(drv)
        await sim.unplug()
        await wait_for(lambda: losses(drv) >= 3, 10, "the loss and failed reopens")
        # every failed reopen is followed by one back-off sleep, doubling from 0.1 s: no busy
        # loop (asserted on the delays, not on counts inside a wall-clock window)
        assert len(delays) in (losses(drv), losses(drv) - 1)
        assert delays[:2] == [0.1, 0.2]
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


@pytest.mark.slow
def test_slow_mode_change_waits_for_the_reply_after_the_ack(tmp_path: Path) -> None:
    # the ACK comes at once, the 0xA0 reply 0.3 s later (a real mode change takes up to 3 s):
    # far beyond the 0.1 s ACK timeout, within the reply timeout that starts with the ACK
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 20, "streaming")
        assert drv.counts["timeouts"] == 0

    run_with(
        tmp_path,
        body,
        sim_kwargs={"mode_change_s": 0.3},
        cfg_kwargs={"ack_timeout_s": 0.1, "reply_timeout_s": 1.0},
    )


def far(angles: np.ndarray) -> np.ndarray:
    """12 m everywhere: beyond 8.191 m, the 8 m modes' limit."""
    return np.full(angles.shape, 12.0)


@pytest.mark.parametrize("mode", [L.MODE_16M_FA_FB, L.MODE_8M_FA_FB_DAZZLE])
def test_scans_are_decoded_in_the_scanners_measuring_mode(tmp_path: Path, mode: int) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        sim.ranges_fn = far
        await wait_for(lambda: len(scans) >= 3, 15, "scans")
        assert drv.measuring_mode == mode
        s = scans[-1]
        assert s.extra["measuring_mode"] == mode
        if mode == L.MODE_16M_FA_FB:
            # 12000 mm in 14 bits; read with 13 it would be 12000 & 0x1FFF = 3.808 m
            assert s.ranges == pytest.approx(np.full(361, 12.0))
        else:
            # the 8 m mode cannot say 12 m: "above the maximum", never a made-up distance
            assert np.isnan(s.ranges).all() and (s.reasons == BeamReason.MAX_EXCEEDED).all()

    run_with(tmp_path, body, sim_kwargs={"baud": 500000, "measuring_mode": mode})


def test_a_measuring_mode_not_decoded_is_refused(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        sim.config[L.CONFIG_MODE_INDEX] = 0x3F  # reflectivity values, not ranges
        await wait_for(lambda: drv.counts["timeouts"] >= 1, 15, "the refusal")
        assert scans == [] and drv.measuring_mode is None

    with capture_logs() as logs:
        run_with(tmp_path, body, sim_kwargs={"baud": 500000})
    assert any(e["event"] == "lms2xx_measuring_mode_unsupported" for e in logs)


@pytest.mark.slow
def test_streams_at_9600_baud(tmp_path: Path) -> None:
    # a 361-value scan is 732 bytes: 0.76 s at 9600 baud, longer than stream_timeout_s 0.5
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 25, "3 scans at 9600")
        assert drv.transport.baudrate == 9600 and scans[-1].n_beams == 361
        assert drv.counts["stream_stalls"] == 0 and drv.counts["timeouts"] == 0
        assert drv.stream_timeout_s() == pytest.approx(2 * 732 * 10 / 9600)

    run_with(tmp_path, body, cfg_kwargs={"baudrate": 9600})


@pytest.mark.slow
def test_a_busy_event_loop_loses_no_scans(tmp_path: Path) -> None:
    # something else on the loop blocks it for 40 ms every 90 ms: longer than the 30 ms quiet
    # gap, so the read timeout fires while the scanner's bytes are already waiting
    async def blocker() -> None:
        while True:
            await asyncio.sleep(0.05)
            time.sleep(0.04)

    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 15, "streaming")
        task = asyncio.create_task(blocker())
        try:
            n = len(scans)
            await wait_for(lambda: len(scans) >= n + 120, 30, "120 scans while blocked")
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        # before the fix, timeouts fired with the bytes already waiting expired frames in
        # progress: "truncated" (and the frame lost)
        assert drv.rejects.get("truncated", 0) == 0 and drv.rejects.get("crc", 0) == 0
        assert drv.counts["timeouts"] == 0

    run_with(tmp_path, body, sim_kwargs={"baud": 500000})


def test_an_error_in_on_scan_does_not_stop_the_driver(tmp_path: Path) -> None:
    async def main() -> None:
        link = tmp_path / "lms"
        sim = Lms2xxSim(link=link, ranges_fn=ramp, baud=500000)
        await sim.start()
        got: list[Scan] = []

        def on_scan(scan: Scan) -> None:
            got.append(scan)
            if len(got) % 2:
                raise RuntimeError("consumer bug")

        drv = Lms2xxDriver(Lms2xxConfig(port=str(link), line="rs422"), on_message=on_scan)
        task = asyncio.create_task(drv.run())
        try:
            async with asyncio.timeout(TIMEOUT_S):
                await wait_for(lambda: len(got) >= 6, 15, "scans despite the errors")
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            await sim.stop()
        assert drv.counts["on_message_errors"] >= 3 and drv.counts["timeouts"] == 0
        assert drv.latest is not None

    with capture_logs() as logs:
        asyncio.run(main())
    assert any(e["event"] == "lms2xx_on_message_failed" for e in logs)


@pytest.mark.slow
def test_stop_while_streaming_with_a_slow_mode_change(tmp_path: Path) -> None:
    # the scanner is streaming; the driver's first "stop" cuts a scan short, the scanner stops
    # streaming, ACKs at once and replies after 0.3 s, past the 0.1 s ACK timeout: the ACK
    # behind the cut scan must be seen for the driver to wait for the reply
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 20, "streaming")
        assert sim.stats["stream_stopped_by_mode_change"] >= 1
        assert drv.counts["timeouts"] == 0

    with capture_logs() as logs:
        run_with(
            tmp_path,
            body,
            sim_kwargs={"baud": 500000, "streaming": True, "mode_change_s": 0.3},
            cfg_kwargs={"ack_timeout_s": 0.1, "reply_timeout_s": 1.0},
        )
    found = [e["baudrate"] for e in logs if e["event"] == "lms2xx_baud_found"]
    assert found == [500000]


def test_simulator_stops_streaming_on_a_mode_change(tmp_path: Path) -> None:
    async def main() -> None:
        link = tmp_path / "lms"
        sim = Lms2xxSim(link=link, baud=500000, streaming=True, mode_change_s=0.2)
        await sim.start()
        port = SerialTransport(str(link), 500000)
        await port.open()
        try:
            async with asyncio.timeout(TIMEOUT_S):
                got = bytearray()
                while len(got) < 3 * 732:
                    got += await port.read()
                await port.write(L.request_stop_stream())
                after = bytearray()
                loop = asyncio.get_running_loop()
                end = loop.time() + 0.6
                while loop.time() < end:
                    with contextlib.suppress(TimeoutError):
                        async with asyncio.timeout(max(0.0, end - loop.time())):
                            after += await port.read()
        finally:
            await port.close()
            await sim.stop()
        f = L.Framer()
        f.feed(bytes(got))
        f.expect_answer()  # as the driver does once the request is written
        events = f.feed(bytes(after)) + f.expire()
        kinds = [
            "ack" if isinstance(e, L.Ack) else "nak" if isinstance(e, L.Nak) else e.cmd
            for e in events
        ]
        # after the stop: an ACK, then the 0xA0 reply, and no scan after the ACK
        assert "ack" in kinds and 0xA0 in kinds
        assert kinds.index("ack") < kinds.index(0xA0)
        assert 0xB0 not in kinds[kinds.index("ack") :]
        assert not sim.streaming and sim.stats["stream_stopped_by_mode_change"] == 1

    asyncio.run(main())
