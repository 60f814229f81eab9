"""The GPS driver end to end: simulated receiver, real pty, unmodified driver; unplug, replug."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
import structlog

from augv.core.config import load_section
from augv.core.errors import ConfigError
from augv.core.protocols.nmea import GpsFix
from drivers.gps import GpsConfig, GpsDriver
from drivers.pty import PtyDevice
from drivers.sim.gps import GpsSimulator, SimEpoch, run_on_pty, straight_line
from drivers.transport import SerialTransport, TransportConfig
from tests.driver_helpers import record_backoff, running

ORIGIN = (1.3000, 103.8000)

CFG = GpsConfig(transport=TransportConfig(kind="serial"), backoff_initial_s=0.02, backoff_cap_s=0.2)


@pytest.mark.slow
def test_driver_publishes_fixes_from_the_simulated_receiver(run, tmp_path: Path) -> None:
    async def body() -> None:
        dev = PtyDevice(link=tmp_path / "gps0")
        sent: dict[int, SimEpoch] = {}
        written_at: dict[int, float] = {}
        sim = GpsSimulator(straight_line(*ORIGIN, 4.0, 10.0), seed=11)
        loop = asyncio.get_running_loop()

        def remember(e: SimEpoch) -> None:
            us = (e.utc.hour * 3600 + e.utc.minute * 60 + e.utc.second) * 1_000_000
            sent[us + e.utc.microsecond] = e
            written_at[us + e.utc.microsecond] = loop.time()  # just after the write

        transport = SerialTransport(dev.path, 9600, name="gps")
        driver = GpsDriver(CFG, transport=transport, clock=loop.time)
        try:
            async with running(driver.run()), running(run_on_pty(sim, dev, on_epoch=remember)):
                fixes = [await driver.wait_fix(5.0) for _ in range(15)]
        finally:
            dev.close()
        assert driver.health.connects == 1 and driver.health.rejects == {}
        times = [f.time_us for f in fixes]
        assert times == sorted(times) and len(set(times)) == len(times)
        hosts = [f.host_time for f in fixes]
        assert hosts == sorted(hosts)
        for f in fixes:
            e = sent[f.time_us]
            assert f.valid == e.has_fix
            if f.valid:
                assert abs(f.lat - e.lat) < 2e-7 and abs(f.lon - e.lon) < 2e-7
            # stamped with the arrival of its own bytes, which cannot precede their writing
            assert f.host_time >= written_at[f.time_us]
        # wait_fix hands out every fix in order: these are the first 15 published
        assert driver.health.messages >= 15 and fixes == list(driver._recent)[:15]

    run(body())


def test_driver_survives_unplug_and_replug(run, tmp_path: Path) -> None:
    link = tmp_path / "gps0"
    delays: list[float] = []

    async def body() -> list[dict[str, object]]:
        nonlocal delays
        sim = GpsSimulator(straight_line(*ORIGIN, 4.0, 10.0), seed=12)
        driver = GpsDriver(transport=SerialTransport(str(link), 9600, name="gps"), cfg=CFG)
        delays = record_backoff(driver)
        dev = PtyDevice(link=link)
        with structlog.testing.capture_logs() as events:
            async with running(driver.run()):
                async with running(run_on_pty(sim, dev)):
                    await driver.wait_fix(5.0)
                    first = driver.latest
                    dev.close()  # pull the plug
                    for _ in range(100):
                        if driver.health.counts["device_gone"]:
                            break
                        await asyncio.sleep(0.02)
                assert driver.health.counts["device_gone"] == 1
                await asyncio.sleep(0.4)  # unplugged for a while: retries back off
                dev = PtyDevice(link=link)  # plug back in: a new /dev/pts/N behind the link
                after = first.time_us + 9_000_000  # type: ignore[union-attr]
                try:
                    async with running(run_on_pty(sim, dev, t0=10.0)):
                        fix = await driver.wait_fix(5.0)
                        while fix.time_us is None or fix.time_us < after:
                            fix = await driver.wait_fix(5.0)  # older fixes come first, in order
                finally:
                    dev.close()
        assert driver.health.connects == 2
        assert fix.valid or fix.invalid_reason is not None
        return events

    events = run(body())
    names = [e["event"] for e in events]  # type: ignore[index]
    assert names.count("gps_connected") == 2
    assert "gps_device_gone" in names and "gps_reconnecting" in names
    # every retry waited its back-off delay, doubling from 0.02 s to the 0.2 s cap: not a busy
    # loop, whatever the machine's speed (the first delay follows the loss, one per failed open)
    retries = [e["retry_s"] for e in events if e["event"] == "gps_open_failed"]
    assert retries, names
    expected = [min(0.02 * 2**k, 0.2) for k in range(len(delays))]
    assert delays == pytest.approx(expected)
    assert retries == pytest.approx(delays[1 : 1 + len(retries)])
    gone = next(e for e in events if e["event"] == "gps_device_gone")
    assert gone["device"] == "gps"


def test_silent_device_is_logged_not_reopened(run, tmp_path: Path) -> None:
    async def body() -> list[dict[str, object]]:
        dev = PtyDevice(link=tmp_path / "gps0")
        cfg = GpsConfig(silence_s=0.1)
        driver = GpsDriver(transport=SerialTransport(dev.path, 9600), cfg=cfg)
        try:
            with structlog.testing.capture_logs() as events:
                async with running(driver.run()):
                    await asyncio.sleep(0.35)
        finally:
            dev.close()
        assert driver.health.connects == 1 and driver.health.counts["device_gone"] == 0
        return events

    names = [e["event"] for e in run(body())]  # type: ignore[index]
    assert names.count("gps_silent") == 1


def test_config_section() -> None:
    cfg = load_section(
        GpsConfig,
        {"transport": {"kind": "serial", "port": "/dev/ttyACM0", "baudrate": 38400}},
        "augv.toml [gps]",
    )
    assert cfg.transport.port == "/dev/ttyACM0" and cfg.backoff_cap_s == 5.0
    with pytest.raises(ConfigError, match="backoff_cap_s"):
        load_section(GpsConfig, {"backoff_initial_s": 2.0, "backoff_cap_s": 1.0}, "t")
    with pytest.raises(ConfigError, match=r"\[gps.transport\].*baudrate"):
        load_section(GpsConfig, {"transport": {"baudrate": 3}}, "augv.toml [gps]")


def test_documented_config_examples_load() -> None:
    import tomllib

    from drivers.sim.gps import GpsSimConfig

    doc = (Path(__file__).resolve().parent.parent / "docs" / "gps.md").read_text()
    blocks = [b.split("```")[0] for b in doc.split("```toml\n")[1:]]
    gps, sim = (tomllib.loads(b) for b in blocks[:2])
    cfg = load_section(GpsConfig, gps["gps"], "docs/gps.md [gps]")
    assert cfg == GpsConfig()  # the example shows the defaults
    scfg = load_section(GpsSimConfig, sim["sim"]["gps"], "docs/gps.md [sim.gps]")
    assert scfg.noise.jump_m == 5.0


def test_rejects_are_logged_rate_limited(run, tmp_path: Path) -> None:
    async def body() -> list[dict[str, object]]:
        dev = PtyDevice(link=tmp_path / "gps0")
        clock = iter(float(i) for i in range(1000))
        driver = GpsDriver(
            GpsConfig(reject_log_s=5.0),
            transport=SerialTransport(dev.path, 9600),
            clock=lambda: next(clock),
        )
        try:
            with structlog.testing.capture_logs() as events:
                async with running(driver.run()):
                    while not driver.health.connects:
                        await asyncio.sleep(0.01)
                    await asyncio.sleep(0.1)  # pyserial flushes input just after opening
                    for k in range(1, 4):  # three reads at clock 0, 1, 2: one event, not three
                        dev.write_nowait(b"$GPGGA,bad*00\r\n")
                        while driver.health.counts["bytes_in"] < 15 * k:
                            await asyncio.sleep(0.01)
        finally:
            dev.close()
        assert driver.health.rejects == {"bad_checksum": 3}
        return events

    events = [e for e in run(body()) if e["event"] == "gps_rejects"]  # type: ignore[union-attr]
    assert len(events) == 1 and events[0]["new"] == {"bad_checksum": 1}


def test_driver_over_tcp_chosen_by_configuration(run) -> None:
    """A serial-to-Ethernet converter: the same driver, the transport picked by its config."""
    sim = GpsSimulator(straight_line(*ORIGIN, 2.0, 0.0), seed=4)
    data = b"".join(sim.nmea(e) for e in sim.epochs(2.0))

    async def body() -> GpsDriver:
        async def handle(_r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            w.write(data)
            await w.drain()
            await asyncio.sleep(5.0)  # stay connected; the test cancels first
            w.close()

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        table = {"transport": {"kind": "tcp", "host": "127.0.0.1", "tcp_port": port}}
        driver = GpsDriver(load_section(GpsConfig, table, "t"))
        try:
            async with running(driver.run()):
                while driver.latest is None or driver.latest.time_us < 1_900_000 + 8 * 3600e6:
                    await driver.wait_fix(5.0)
        finally:
            server.close()
            await asyncio.wait_for(server.wait_closed(), 5.0)
        return driver

    driver = run(body())
    assert driver.health.connects == 1 and driver.health.rejects == {}  # type: ignore[attr-defined]
    assert driver.latest_valid is not None  # type: ignore[attr-defined]


class _IdleTransport(SerialTransport):
    """Never opened: the tests below drive the driver's publication directly."""


def _fix(t: int, revision: int = 0, host: float = 0.0) -> GpsFix:
    return GpsFix(
        host_time=host,
        time_us=t,
        date=None,
        valid=True,
        mode=2,
        lat=1.0,
        lon=2.0,
        revision=revision,
    )


def test_wait_fix_skips_none_of_two_fixes_from_one_read(run) -> None:
    async def body() -> list[GpsFix]:
        driver = GpsDriver(transport=_IdleTransport("/nonexistent"), cfg=CFG)
        got = []
        waiter = asyncio.ensure_future(driver.wait_fix(5.0))
        await asyncio.sleep(0)
        driver._fix(_fix(1))  # one read completing two epochs
        driver._fix(_fix(2))
        got.append(await waiter)
        got.append(await driver.wait_fix(5.0))
        with pytest.raises(TimeoutError):
            await driver.wait_fix(0.05)
        return got

    assert [f.time_us for f in run(body())] == [1, 2]  # type: ignore[union-attr]


def test_on_fix_errors_are_logged_and_counted_not_fatal(run, tmp_path: Path) -> None:
    def broken(_fix: GpsFix) -> None:
        raise RuntimeError("consumer bug")

    async def body() -> tuple[GpsDriver, list[dict[str, object]]]:
        dev = PtyDevice(link=tmp_path / "gps0")
        sim = GpsSimulator(straight_line(*ORIGIN, 4.0, 10.0), seed=13)
        driver = GpsDriver(transport=SerialTransport(dev.path, 9600), cfg=CFG, on_message=broken)
        try:
            with structlog.testing.capture_logs() as events:
                async with running(driver.run()) as task, running(run_on_pty(sim, dev)):
                    for _ in range(5):
                        await driver.wait_fix(5.0)
                    assert not task.done()
        finally:
            dev.close()
        return driver, events

    driver, events = run(body())  # type: ignore[misc]
    assert driver.counts["on_message_errors"] >= 5 and driver.counts["device_gone"] == 0
    failed = [e for e in events if e["event"] == "gps_on_message_failed"]
    assert failed and "consumer bug" in str(failed[0]["error"])


def test_dead_tcp_connection_is_reopened_after_silence(run) -> None:
    """A converter that stays connected but sends nothing (its far side died): the driver
    closes and reconnects after reopen_after_silent_s, and says so."""
    sim = GpsSimulator(straight_line(*ORIGIN, 2.0, 0.0), seed=4)
    data = b"".join(sim.nmea(e) for e in sim.epochs(0.5))
    accepted = 0

    async def body() -> tuple[GpsDriver, list[dict[str, object]]]:
        async def handle(_r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            nonlocal accepted
            accepted += 1
            w.write(data)
            await w.drain()
            await asyncio.sleep(10.0)  # connected and mute; the test ends first
            w.close()

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        table = {
            "transport": {"kind": "tcp", "host": "127.0.0.1", "tcp_port": port},
            "silence_s": 0.1,
            "reopen_after_silent_s": 0.3,
            "backoff_initial_s": 0.02,
        }
        driver = GpsDriver(load_section(GpsConfig, table, "t"))
        try:
            with structlog.testing.capture_logs() as events:
                async with running(driver.run()):
                    while driver.health.connects < 2:
                        await asyncio.sleep(0.02)
        finally:
            server.close()
            await asyncio.wait_for(server.wait_closed(), 5.0)
        return driver, events

    driver, events = run(body())  # type: ignore[misc]
    assert driver.health.counts["device_gone"] >= 1 and accepted >= 2
    gone = [e for e in events if e["event"] == "gps_device_gone"]
    assert gone and "silent for" in str(gone[0]["error"])


def test_reopen_after_silence_must_exceed_silence() -> None:
    with pytest.raises(ConfigError, match="reopen_after_silent_s"):
        load_section(GpsConfig, {"silence_s": 2.0, "reopen_after_silent_s": 1.0}, "t")
    assert load_section(GpsConfig, {"reopen_after_silent_s": 0.0}, "t").reopen_after_silent_s == 0
