"""The GPS driver against a receiver at another line speed than configured, and against the
sentence lengths real receivers send. The simulated receiver runs at 4800 baud on a pty and
reads the termios speed the unmodified driver set on its end: at any other speed its bytes
arrive as noise, as on a real UART."""

from __future__ import annotations

import asyncio
import functools
from pathlib import Path

import structlog

from augv.core.protocols.nmea import NmeaDecoder
from drivers.gps import GpsConfig, GpsDriver
from drivers.pty import PtyDevice
from drivers.sim.gps import GpsSimConfig, GpsSimulator, run_on_pty, straight_line
from drivers.transport import SerialTransport, TransportConfig
from tests.driver_helpers import running

ORIGIN = (1.3000, 103.8000)
# a 4800 baud line carries 480 bytes/s: one cycle of four sentences a second
SLOW = GpsSimConfig(rate_hz=1.0)


def test_a_receiver_at_4800_baud_is_found_by_hunting(run, tmp_path: Path) -> None:
    """Configured 9600 (the default), the receiver at 4800: after gpsd's 3 s without a valid
    sentence the driver tries 4800, finds it, logs it, and fixes flow."""

    async def body() -> tuple[GpsDriver, list[dict[str, object]], int | None]:
        dev = PtyDevice(link=tmp_path / "gps0")
        sim = GpsSimulator(straight_line(*ORIGIN, 2.0, 0.0), SLOW, seed=3)
        cfg = GpsConfig(transport=TransportConfig(kind="serial"), backoff_initial_s=0.02)
        driver = GpsDriver(cfg, transport=SerialTransport(dev.path, 9600, name="gps"))
        try:
            with structlog.testing.capture_logs() as events:
                async with running(driver.run()), running(run_on_pty(sim, dev, baud=4800)):
                    fix = await driver.wait_fix(15.0)
                    while not fix.valid:
                        fix = await driver.wait_fix(5.0)
                    baud = driver.transport.baudrate  # type: ignore[attr-defined]
        finally:
            dev.close()
        return driver, events, baud

    driver, events, baud = run(body())
    assert baud == 4800 and driver.health.connects == 1
    found = [e for e in events if e["event"] == "gps_baud_found"]
    assert [e["baudrate"] for e in found] == [4800]
    assert driver.health.detail["baudrate"] == 4800 and driver.counts["baud_changes"] == 1


def test_a_fixed_rate_is_kept(run, tmp_path: Path) -> None:
    async def body() -> GpsDriver:
        dev = PtyDevice(link=tmp_path / "gps0")
        sim = GpsSimulator(straight_line(*ORIGIN, 2.0, 0.0), SLOW, seed=3)
        cfg = GpsConfig(baud_hunt=False, hunt_after_s=0.2)
        driver = GpsDriver(cfg, transport=SerialTransport(dev.path, 9600, name="gps"))
        try:
            async with running(driver.run()), running(run_on_pty(sim, dev, baud=4800)):
                await asyncio.sleep(1.0)  # five hunt periods: a hunting driver would move
        finally:
            dev.close()
        return driver

    driver = run(body())
    assert driver.transport.baudrate == 9600  # type: ignore[attr-defined]
    assert driver.counts["baud_changes"] == 0 and driver.latest is None


def _sentence(body: str) -> bytes:
    cs = functools.reduce(lambda a, ch: a ^ ord(ch), body, 0)
    return f"${body}*{cs:02X}\r\n".encode()


def test_sentences_up_to_gpsds_nmea_max_are_taken() -> None:
    """gpsd.h: a 119-character $INFO (Inertial Sense GRX-1), 100- and 103-character Skytraq
    PSTI sentences. A 125-character proprietary sentence passes the framer by default; one past
    130 characters is too long."""
    assert GpsConfig().max_sentence == 130
    ok = _sentence("PSTI,030," + "1" * (125 - len("$PSTI,030,*HH")))
    assert len(ok.strip()) == 125
    dec = NmeaDecoder()
    dec.feed(ok, 0.0)
    assert dec.rejects == {} and dec.stats == {"ignored": 1}  # framed, of a kind not used
    long = _sentence("PSTI,030," + "1" * (131 - len("$PSTI,030,*HH")))
    dec.feed(long, 0.0)
    assert dec.rejects == {"too_long": 1} and dec.stats == {"ignored": 1}
