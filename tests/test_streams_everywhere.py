"""One decoder, three paths: the same recorded device bytes give the same published messages.

Real recorded bytes (tests/data: the LMS200's scan telegrams, the LMS111's CoLa B and the
TiM55x's CoLa A captures, the RX210 GPS log) are streamed by a simulated device to the
unmodified driver (on a pty, or TCP on 127.0.0.1), whose lifecycle's tap keeps every chunk and
session event as a recorder does. The same records then go through

- the replay's path: :class:`augv.core.replay.Replay` fed them as a recording's records, its
  decoders publishing into the input assembly;
- the fast loop's path: the decoder :class:`augv.world.fast.FastRun` builds for a device of that
  family (each chunk through what the fast loop calls, ``decode``; each session event to the
  same object).

Every path must publish what the driver published: the same messages in the same order, every
field equal, every array element by element (NaN where NaN) with its dtype.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from augv.app.sim.setup import configure
from augv.core import replay as replay_module
from augv.core.inputs import InputAssembler, VcuStateInput
from augv.core.protocols import cola as C
from augv.core.protocols import e2e
from augv.core.protocols.can import CanCodec
from augv.core.protocols.lms2xx import Unit
from augv.core.replay import Chunk, Replay, SessionEvent
from augv.core.streams.base import StreamDecoder
from augv.world.fast import Devices, FastRun
from augv.world.scenario import Scenario
from drivers.cola import ColaConfig, ColaDriver
from drivers.gps import GpsConfig, GpsDriver
from drivers.lms2xx import Lms2xxConfig, Lms2xxDriver
from drivers.pty import PtyDevice
from drivers.recording import wait_listener
from drivers.sim.cola import ColaSim
from drivers.sim.lms2xx import Lms2xxSim
from drivers.transport import TransportConfig
from tests.driver_helpers import ListTap, run_driver, wait_for
from tests.test_sim_fast import short

DATA = Path(__file__).parent / "data"
SICK = DATA / "sick"


def same(a: Any, b: Any, where: str = "") -> None:
    """Equal in every field; arrays element by element, NaN where NaN, the same dtype."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), where
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), where
    elif dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, float) and a != a:
        assert isinstance(b, float) and b != b, where
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


def same_messages(published: list[Any], got: list[Any]) -> None:
    assert len(got) == len(published)
    for k, (a, b) in enumerate(zip(published, got, strict=True)):
        same(a, b, f"message {k}")


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    return short(tmp_path_factory.mktemp("scenario"))


def replay_path(sc: Scenario, device: str, family: str, tap: ListTap,
                monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """What :class:`Replay` publishes into its input assembly from the tap's records."""
    got: list[Any] = []

    class Collecting(InputAssembler):
        def on_scan(self, name: str, scan: Any) -> None:
            got.append(scan)
            super().on_scan(name, scan)

        def on_fix(self, fix: Any) -> None:
            got.append(fix)
            super().on_fix(fix)

    monkeypatch.setattr(replay_module, "InputAssembler", Collecting)
    cfg, _ = configure(sc)
    vcu = VcuStateInput(CanCodec(), 0x1180, e2e.E2EParams(), 0.1, echo_latency_s=0.05)
    rp = Replay(cfg.nav, None, vcu, {device: family})
    for seq, rec in enumerate(tap.records):
        if rec[0] == "chunk":
            rp.feed(Chunk(seq, device, rec[1], rec[2]))
        else:
            rp.feed(SessionEvent(seq, device, rec[1], rec[2], rec[3]))
    assert rp.published.get(device, 0) == len(got)
    return got


def fast_path(sc: Scenario, laser: ColaConfig | Lms2xxConfig | None, tap: ListTap) -> list[Any]:
    """What the decoder the fast loop builds for such a device publishes from the tap's
    records: ``laser`` as the front (LMS2xx) or terrain (CoLa) scanner, None for the GPS."""
    cfg, devices = configure(sc)
    lasers = dict(devices.lasers)
    if laser is not None:
        lasers["front" if isinstance(laser, Lms2xxConfig) else "terrain"] = laser
    fr = FastRun(sc, cfg.nav, Devices(lasers, devices.can, devices.vcu, devices.gps))
    if laser is None:
        decode = fr.nmea.messages
        stream: StreamDecoder = fr.nmea
    else:
        (las,) = [x for x in fr.lasers if fr.devices.lasers[x.name] is laser]
        decode = las.decode  # what the fast loop hands each chunk to
        stream = las.decode.__self__  # type: ignore[attr-defined]
    assert isinstance(stream, StreamDecoder)
    got: list[Any] = []
    for rec in tap.records:
        if rec[0] == "chunk":
            got += decode(rec[2], rec[1])
        else:
            got += [e for e in stream.session(rec[2], rec[3]) if type(e) is stream.message]
    return got


# --- the LMS200 ---------------------------------------------------------------------------------


def _lms200_telegrams() -> list[bytes]:
    data = (SICK / "lms2xx_atlas_b0_stream50.bin").read_bytes()
    return [data[k : k + 732] for k in range(0, len(data), 732)]


def test_the_lms200s_telegrams(
    scenario: Scenario, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The LMS200's 50 recorded scans, streamed at 500 kBd by a scanner set as the recording's
    (millimetres, measuring mode 4, the recording's configuration block)."""
    real = _lms200_telegrams()
    assert len(real) == 50
    tap = ListTap()
    scans: list[Any] = []
    cfg = Lms2xxConfig(port=str(tmp_path / "lms"), line="rs422", baudrate=500000)

    async def main() -> None:
        sim = Lms2xxSim(link=tmp_path / "lms", baud=500000, unit=Unit.MM, telegrams=real)
        await sim.start()
        drv = Lms2xxDriver(cfg, on_message=scans.append)
        drv.tap = tap

        async def body(sim: Lms2xxSim, drv: Lms2xxDriver, scans: list[Any]) -> None:
            await wait_for(lambda: len(scans) >= 60, 20, "60 scans")

        await run_driver(sim, drv, scans, body, 30.0)

    asyncio.run(main())
    assert len(scans) >= 60 and all(s.extra["measuring_mode"] == 4 for s in scans)
    # the real values, decoded: the recording's 243 returns beyond 8.19 m among them
    assert max(np.nanmax(s.ranges) for s in scans) > 8.2
    same_messages(scans, replay_path(scenario, "lasers.front", "lms2xx", tap, monkeypatch))
    same_messages(scans, fast_path(scenario, cfg, tap))


# --- CoLa: the LMS111 (B) and the TiM55x (A) ---------------------------------------------------


def _lms111_scans() -> list[bytes]:
    session = (SICK / "colab_lms111_session_first120frames.bin").read_bytes()
    out = []
    for payload in C.FramerB().feed(session):
        tg = C.parse_b(payload)
        if isinstance(tg, C.Telegram) and tg.kind == "sSN" and C.is_scandata(tg):
            out.append(C.encode_b("sSN", "LMDscandata", tg.args))  # framed as sent
    return out


def _tim_scans() -> list[bytes]:
    return [(SICK / f"colaa_tim55x_{k}_271pts_dist_rssi.raw").read_bytes()
            for k in ("sSN", "sRA")]


@pytest.mark.parametrize(("protocol", "captured", "n", "duplicates"), [
    ("a", _tim_scans, 2, False), ("b", _lms111_scans, 18, True)])
def test_the_cola_captures(scenario: Scenario, protocol: str, captured: Any, n: int,
                           duplicates: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """CoLa B: the LMS111's 18 streamed scans (one a TCP duplicate of the one before); CoLa A:
    the TiM55x's two scans in turn."""
    real = captured()
    assert len(real) == n
    tap = ListTap()
    scans: list[Any] = []
    box: list[ColaConfig] = []

    async def main() -> None:
        sim = ColaSim(protocol, telegrams=real)
        await sim.start()
        cfg = ColaConfig(host="127.0.0.1", port=sim.port, protocol=protocol)
        box.append(cfg)
        drv = ColaDriver(cfg, on_message=scans.append)
        drv.tap = tap

        async def body(sim: ColaSim, drv: ColaDriver, scans: list[Any]) -> None:
            await wait_for(lambda: len(scans) >= 40, 20, "40 scans")
            # the capture's duplicate was dropped each time round
            assert (drv.health.rejects.get("duplicate", 0) >= 2) is duplicates

        await run_driver(sim, drv, scans, body, 30.0)

    asyncio.run(main())
    assert all(s.source == f"cola-{protocol}" for s in scans)
    same_messages(
        scans, replay_path(scenario, "lasers.terrain", f"cola-{protocol}", tap, monkeypatch))
    same_messages(scans, fast_path(scenario, box[0], tap))


# --- the RX210 ----------------------------------------------------------------------------------


def test_the_rx210_log(
    scenario: Scenario, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The RX210's log through a pty in uneven pieces; the pty closes at the end (the driver
    gives the cycle it holds) and the driver keeps trying to reopen it."""
    raw = b"".join(line for line in (DATA / "gps" / "rx210.log").read_bytes().splitlines(True)
                   if not line.startswith(b"#"))
    tap = ListTap()
    fixes: list[Any] = []

    async def main() -> None:
        dev = PtyDevice(link=tmp_path / "gps")
        drv = GpsDriver(GpsConfig(transport=TransportConfig(port=str(tmp_path / "gps")),
                                  backoff_initial_s=0.05), on_message=fixes.append)
        drv.tap = tap
        task = asyncio.create_task(drv.run())
        try:
            assert await wait_listener(dev, timeout_s=10.0)
            for k in range(0, len(raw), 333):
                await dev.write(raw[k:k + 333], timeout_s=5.0)
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.3)
            dev.close()
            await wait_for(lambda: drv.counts["device_gone"] == 1, 10, "the device gone")
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            dev.close()

    asyncio.run(main())
    assert sum(f.valid for f in fixes) == 48
    same_messages(fixes, replay_path(scenario, "gps", "nmea", tap, monkeypatch))
    same_messages(fixes, fast_path(scenario, None, tap))
