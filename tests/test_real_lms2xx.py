"""The LMS2xx driver against a simulator taught what real LMS2xx units do and the project's
first simulator did not: slow configuration writes, the status byte, real-time indices, the
LMS-Fast models that refuse the variant command, the 0x92 reply, and an RS-232 line that dies
at 500 kBd. Each test is the unmodified driver against :class:`drivers.sim.lms2xx.Lms2xxSim`
through a real pty."""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest
from structlog.testing import capture_logs

from augv.core.config import load_section
from augv.core.errors import ConfigError
from augv.core.protocols import lms2xx as L
from augv.core.protocols.scan import Scan
from drivers.lms2xx import Lms2xxConfig, Lms2xxDriver
from drivers.sim.lms2xx import Lms2xxSim
from tests.driver_helpers import run_driver, wait_for

TIMEOUT_S = 40.0


def flat(angles: np.ndarray) -> np.ndarray:
    return np.full(angles.shape, 4.0)


def run_with(
    tmp_path: Path,
    body: Callable[[Lms2xxSim, Lms2xxDriver, list[Scan]], Awaitable[None]],
    sim_kwargs: dict[str, object] | None = None,
    cfg_kwargs: dict[str, object] | None = None,
) -> None:
    async def main() -> None:
        link = tmp_path / "lms"
        sim = Lms2xxSim(link=link, ranges_fn=flat, **(sim_kwargs or {}))
        await sim.start()
        scans: list[Scan] = []
        drv = Lms2xxDriver(
            Lms2xxConfig(port=str(link), **(cfg_kwargs or {})), on_message=scans.append
        )
        await run_driver(sim, drv, scans, body, TIMEOUT_S)

    asyncio.run(main())


# --- 6. configuration writes take their time -----------------------------------------------


def test_a_slow_configuration_write_is_waited_for_not_sent_again(tmp_path: Path) -> None:
    """Time scaled by 1/10: the flash write takes 1.2 s (a real one up to 12-15 s) against a
    0.35 s reply timeout (the old bound, 3.5 s) with 3 retries: 1.05 s of asking again would
    not reach it. The configuration timeout keeps its real default, 15 s
    (:func:`test_the_configuration_write_bound_is_the_real_15_s`)."""

    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 30, "scans after the write")
        assert sim.stats["config_writes"] == 1 and sim.stats["ignored_while_writing"] == 0
        assert drv.counts["timeouts"] == 0 and drv.health.connects == 1
        assert scans[-1].extra["unit"] == "mm"

    run_with(
        tmp_path,
        body,
        sim_kwargs={"baud": 38400, "config_write_s": 1.2},
        cfg_kwargs={"reply_timeout_s": 0.35},
    )


def test_the_configuration_write_bound_is_the_real_15_s() -> None:
    """sicktoolbox's DEFAULT_SICK_LMS_2XX_SICK_CONFIG_MESSAGE_TIMEOUT, gearbox's 15000 ms."""
    assert Lms2xxConfig().config_timeout_s == 15.0 > Lms2xxConfig().reply_timeout_s


# --- 7. the status byte --------------------------------------------------------------------


def test_an_error_status_byte_is_a_fault_and_pollution_is_shown(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 20, "streaming")
        sim.status = 0x13  # general status 3: error
        await wait_for(lambda: bool(drv.health.detail.get("fault")), 5, "the fault")
        assert "error" in str(drv.health.detail["fault"])
        n, sent = len(scans), sim.stats["scans_sent"]
        await wait_for(lambda: sim.stats["scans_sent"] >= sent + 5, 5, "5 more scans")
        assert len(scans) == n and drv.counts["scans_withheld"] >= 5
        assert drv.counts["timeouts"] == 0
        sim.status = 0x90  # pollution, general ok
        await wait_for(lambda: len(scans) >= n + 3, 5, "scans again")
        assert "fault" not in drv.health.detail
        assert "pollution" in str(drv.health.detail["warning"])
        sim.status = 0x10  # a type bit, general 0: ok
        await wait_for(lambda: drv.health.detail["device_status"] == "ok", 5, "ok again")
        assert "warning" not in drv.health.detail

    with capture_logs() as logs:
        run_with(tmp_path, body, sim_kwargs={"baud": 38400})
    events = [e["event"] for e in logs]
    assert events.count("lms2xx_device_fault") == 1 and events.count("lms2xx_device_warning") == 1


def test_status_meaning_of_the_real_replies() -> None:
    """The real LMS200's replies carry 0x10 and 0x11 (type bits, general ok / info): no fault,
    no warning."""
    data = Path(__file__).parent / "data" / "sick"
    seen = set()
    for f in sorted(data.glob("lms2xx_atlas_*.bin")):
        framer = L.Framer()
        for ev in framer.feed(f.read_bytes()) + framer.expire():
            if isinstance(ev, L.Telegram) and ev.status is not None:
                seen.add(ev.status)
    assert seen == {0x10, 0x11}
    assert {L.status_meaning(s)[0] for s in seen} == {"ok"}
    assert L.status_meaning(0x13)[0] == "fault" and L.status_meaning(0x14)[0] == "fault"
    assert L.status_meaning(0x12)[0] == "warning" and L.status_meaning(0x80)[0] == "warning"


# --- 8. real-time indices ------------------------------------------------------------------


def test_scans_with_real_time_indices_are_decoded(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 20, "scans with an index byte")
        assert drv.health.detail["realtime_indices"] is True
        idx = [s.extra["realtime_index"] for s in scans]
        assert all((b - a) % 256 >= 1 for a, b in itertools.pairwise(idx))
        assert "realtime_index_inferred" not in scans[-1].extra
        assert scans[-1].ranges == pytest.approx(np.full(361, 4.0))
        assert drv.counts["rejected_count"] == 0

    run_with(tmp_path, body, sim_kwargs={"baud": 38400, "availability": 0x02})


def test_a_bare_recording_infers_the_index_from_the_length() -> None:
    frame = L.encode(0xB0, bytes([3, 0]) + bytes(6) + b"\x07", addr=L.REPLY_ADDR, status=0x10)
    (tg,) = L.Framer().feed(frame)
    assert isinstance(tg, L.Telegram)
    # 3 values do not make a variant; the length check comes first and sees the index byte
    assert L.decode_scan(tg, 0.0, 4, realtime_indices=False) == L.Rejected("count", 0xB0)
    n = 181
    frame = L.encode(
        0xB0,
        bytes([n & 0xFF, n >> 8 | 0x40]) + bytes(2 * n) + b"\x2a",
        addr=L.REPLY_ADDR,
        status=0x10,
    )
    (tg,) = L.Framer().feed(frame)
    scan = L.decode_scan(tg, 0.0, 4)  # no 0x74 reply to go by
    assert isinstance(scan, Scan) and scan.n_beams == 181
    assert scan.extra["realtime_index"] == 0x2A and scan.extra["realtime_index_inferred"]
    assert isinstance(L.decode_scan(tg, 0.0, 4, realtime_indices=True), Scan)


# --- 9. models -----------------------------------------------------------------------------


def test_an_lms_fast_unit_is_not_asked_the_variant(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 20, "scans")
        assert drv.health.detail["model"] == "LMS291;S14;V01.00"
        assert sim.stats["incorrect_0x3B"] == 0 and drv.counts["timeouts"] == 0

    with capture_logs() as logs:
        run_with(tmp_path, body, sim_kwargs={"baud": 38400, "model": "LMS291;S14;V01.00"})
    skipped = [e for e in logs if e["event"] == "lms2xx_variant_skipped"]
    assert skipped and skipped[0]["model"] == "LMS291;S14;V01.00"
    assert any(e["event"] == "lms2xx_model" for e in logs)


# --- 10. 0x92 ------------------------------------------------------------------------------


def test_an_incorrect_command_reply_is_a_clear_error_at_once(tmp_path: Path) -> None:
    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: drv.counts["device_errors"] >= 1, 20, "the refusal")
        assert "0x3B" in str(drv.health.last_error) and "0x92" in str(drv.health.last_error)
        assert sim.stats["incorrect_0x3B"] == 1  # asked once, not three times
        assert drv.counts["timeouts"] == 0

    run_with(tmp_path, body, sim_kwargs={"baud": 38400, "incorrect_commands": {L.CMD_VARIANT}})


# --- 11. the line speed --------------------------------------------------------------------


def test_the_default_line_is_rs232_at_38400(tmp_path: Path) -> None:
    """Over RS-232 a scanner switched to 500 kBd acknowledges and goes dead until power-cycled
    (the simulator's ``line = "rs232"``): the driver's default must not ask for it."""

    async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 20, "scans")
        assert sim.baud == 38400 and drv.transport.baudrate == 38400
        assert sim.stats["line_dead"] == 0

    run_with(tmp_path, body, sim_kwargs={"line": "rs232"})


def test_500k_needs_the_rs422_line() -> None:
    """The default is 38400; 500 kBd is asked for only where the configuration says so (an
    RS-422 line, or the rate itself), and never on a line it names RS-232."""
    assert Lms2xxConfig().line_baudrate == 38400
    assert load_section(Lms2xxConfig, {"line": "rs232"}, "t").line_baudrate == 38400
    assert load_section(Lms2xxConfig, {"line": "rs422"}, "t").line_baudrate == 500000
    assert load_section(Lms2xxConfig, {"baudrate": 500000}, "t").line_baudrate == 500000
    with pytest.raises(ConfigError, match=r"500000 .*rs232.*RS-422.*line = \"rs422\""):
        load_section(
            Lms2xxConfig, {"baudrate": 500000, "line": "rs232"}, "augv.toml [lasers.front.lms2xx]"
        )
    assert load_section(Lms2xxConfig, {"baudrate": 9600}, "t").line_baudrate == 9600


def test_host_time_is_the_read_that_completed_the_scan(tmp_path: Path) -> None:
    """Every scan's host time is a clock reading taken right after a read: here the driver's
    clock counts its readings, and each scan's time is one of them (never a later one taken
    while decoding)."""
    readings: list[float] = []

    def clock() -> float:
        readings.append(float(len(readings)))
        return readings[-1]

    async def main() -> tuple[list[Scan], list[float]]:
        link = tmp_path / "lms"
        sim = Lms2xxSim(link=link, ranges_fn=flat, baud=38400)
        await sim.start()
        scans: list[Scan] = []
        drv = Lms2xxDriver(Lms2xxConfig(port=str(link)), on_message=scans.append, clock=clock)

        async def body(*_: object) -> None:
            await wait_for(lambda: len(scans) >= 3, 20, "scans")

        await run_driver(sim, drv, scans, body, TIMEOUT_S)
        return scans, readings

    scans, readings = asyncio.run(main())
    times = [s.host_time for s in scans]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert set(times) <= set(readings)
