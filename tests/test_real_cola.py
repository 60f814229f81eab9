"""The CoLa driver against a simulator taught what real LMS1xx/5xx/TiM units do and the
project's first simulator did not: a warm-up before measuring, the device status of every scan,
the u8 length of the name block, a port in the other dialect, sMA answers, a model that
refuses LMCstartmeas, and the telegrams of a clean stop. Each test is the unmodified driver
against :class:`drivers.sim.cola.ColaSim` over 127.0.0.1."""

from __future__ import annotations

import asyncio
import contextlib
import struct
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest
from structlog.testing import capture_logs

from augv.app.config import load_config
from augv.app.vehicle.process import Process
from augv.core.frame import InputHealth, assess_inputs, decide
from augv.core.protocols import cola as C
from augv.core.protocols.can import VcuState
from augv.core.protocols.scan import Scan
from drivers.cola import ColaConfig, ColaDriver
from drivers.sim.cola import ColaSim
from tests.driver_helpers import run_driver, wait_for

TIMEOUT_S = 30.0


def wall(angles: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        r = 2.0 / np.cos(angles)
    r[(np.abs(angles) > np.radians(80))] = np.nan
    return r


def run_with(
    protocol: str,
    body: Callable[[ColaSim, ColaDriver, list[Scan]], Awaitable[None]],
    sim_kwargs: dict[str, object] | None = None,
    cfg_kwargs: dict[str, object] | None = None,
) -> None:
    """The simulator and the driver (keys the driver had before these behaviours unless the
    test needs a new one), ``body``, both stopped whatever happens."""

    async def main() -> None:
        sim = ColaSim(protocol, ranges_fn=wall, **(sim_kwargs or {}))
        await sim.start()
        scans: list[Scan] = []
        table: dict[str, object] = {
            "host": "127.0.0.1",
            "port": sim.port,
            "protocol": protocol,
            "stream_timeout_s": 0.3,
            "reply_timeout_s": 0.5,
            "backoff_initial_s": 0.05,
            "backoff_cap_s": 0.4,
        }
        drv = ColaDriver(ColaConfig(**{**table, **(cfg_kwargs or {})}), on_message=scans.append)
        await run_driver(sim, drv, scans, body, TIMEOUT_S)

    asyncio.run(main())


async def watch_states(drv: ColaDriver, seen: set[str], until: Callable[[], bool]) -> None:
    while not until():
        seen.add(drv.health.state)
        await asyncio.sleep(0.005)


# --- 1. the measuring state ----------------------------------------------------------------


@pytest.mark.parametrize("variable", ["SCdevicestate", "STlms"])
def test_a_warming_scanner_is_polled_not_reconnected(variable: str) -> None:
    """The scanner is busy for 1.5 s after power-on (5x the stream timeout): the driver polls
    its state and streams once it is ready, on its first connection and log-in."""
    seen: set[str] = set()
    warm_at: list[float] = []

    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        loop = asyncio.get_running_loop()
        warm_at.append(sim._started_at + sim.warmup_s)
        await watch_states(drv, seen, lambda: len(scans) >= 3)
        assert loop.time() >= warm_at[0]
        assert drv.counts["timeouts"] == 0 and drv.health.connects == 1
        assert sim.stats["sMN SetAccessMode"] == 1 and sim.stats["sMN LMCstartmeas"] == 1
        assert sim.stats[f"sRN {variable}"] >= 2  # asked while busy, and once ready
        ready = "(ready)" if variable == "SCdevicestate" else "(ready for measurement)"
        assert str(drv.health.detail["device_state"]).endswith(ready)
        # nothing came before the device was warm
        assert all(s.host_time >= warm_at[0] for s in scans)

    sim_kwargs: dict[str, object] = {"warmup_s": 1.5}
    if variable == "STlms":
        sim_kwargs["knows_scdevicestate"] = False  # sFA 3: the driver asks STlms instead
    run_with("b", body, sim_kwargs=sim_kwargs)
    assert "warming_up" in seen


# --- 2. the device status ------------------------------------------------------------------


def test_an_error_status_is_a_fault_and_its_scans_are_not_handed_on() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 10, "streaming")
        assert "fault" not in drv.health.detail
        sim.device_status = (0, 1)  # device error
        await wait_for(lambda: bool(drv.health.detail.get("fault")), 5, "the fault")
        assert "device error" in str(drv.health.detail["fault"])
        n, sent = len(scans), sim.stats["scans"]
        await wait_for(lambda: sim.stats["scans"] >= sent + 10, 5, "10 more scans sent")
        assert len(scans) == n and drv.counts["scans_withheld"] >= 10
        assert drv.counts["timeouts"] == 0  # the stream is alive, only not usable
        sim.device_status = (0, 2)  # pollution warning: usable, shown
        await wait_for(lambda: len(scans) >= n + 5, 5, "scans again")
        assert "fault" not in drv.health.detail
        assert drv.health.detail["warning"] == "pollution warning"
        sim.device_status = (0, 3)  # pollution error
        await wait_for(lambda: bool(drv.health.detail.get("fault")), 5, "the pollution error")
        assert "pollution error" in str(drv.health.detail["fault"])

    with capture_logs() as logs:
        run_with("b", body)
    events = [e["event"] for e in logs]
    # logged once per change, not once per scan
    assert events.count("cola_device_fault") == 2 and events.count("cola_device_warning") == 1


def test_the_first_status_byte_of_the_real_lms111_is_not_a_fault() -> None:
    """The real LMS111 capture's first seven scans after LMCstartmeas carry status (1, 0) with
    ordinary ranges, the rest (0, 0): neither is an error."""
    data = Path(__file__).parent / "data" / "sick" / "colab_lms111_session_first120frames.bin"
    statuses = []
    for payload in C.FramerB().feed(data.read_bytes()):
        tg = C.parse_b(payload)
        if isinstance(tg, C.Telegram) and C.is_scandata(tg):
            statuses.append(C.decode_telegram(tg).status)
    assert statuses[:7] == [(1, 0)] * 7 and set(statuses[7:]) == {(0, 0)}
    assert {C.status_meaning(s)[0] for s in statuses} == {"ok"}
    assert C.status_meaning((0, 1))[0] == "fault" and C.status_meaning((0, 2))[0] == "warning"
    assert C.status_meaning((0, 9)) == ("fault", "unknown device status 9")


def test_a_faulted_scanner_stops_the_frame_through_the_process(tmp_path: Path) -> None:
    """driver health -> Process.snapshot -> the frame's input health: FAULT, stop reason
    STALE_LASER (the reason the frame gives any laser that is not OK)."""
    got: dict[str, object] = {}

    async def main() -> None:
        sim = ColaSim("b", ranges_fn=wall)
        await sim.start()
        (tmp_path / "augv.toml").write_text(
            '[lasers.front]\ndriver = "cola"\n[lasers.front.mount]\nx_m = 0.8\n'
            f'[lasers.front.cola]\nhost = "127.0.0.1"\nport = {sim.port}\nname = "front"\n'
            # the one scanner is also the one the safety layer's terrain limit reads
            '[safety]\nterrain_scanner = "front"\n'
        )
        proc = Process(load_config(tmp_path / "augv.toml"), None)
        drv = proc.lasers["front"]
        task = asyncio.create_task(drv.run())
        try:
            async with asyncio.timeout(TIMEOUT_S):
                await wait_for(lambda: drv.health.messages >= 3, 10, "streaming")
                sim.device_status = (0, 1)
                await wait_for(lambda: bool(drv.health.detail.get("fault")), 5, "the fault")
                now = asyncio.get_running_loop().time()
                inputs = proc.snapshot(now)
                health = assess_inputs(inputs, proc.state, proc.frame_cfg)
                got["health"] = health["lasers.front"]
                vcu = VcuState(0.0, 0.0, 0.0, "AUTO", False, "TRACKING", 1)
                ok = InputHealth("OK", 0.0)
                got["reason"] = decide({**health, "vehicle": ok}, vcu, None, None, True)
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            await sim.stop()

    asyncio.run(main())
    health = got["health"]
    assert isinstance(health, InputHealth) and health.health == "FAULT"
    assert "device error" in health.why
    assert got["reason"] == "STALE_LASER"


# --- 3. the name block ---------------------------------------------------------------------


@pytest.mark.parametrize("protocol", ["a", "b"])
def test_a_scanner_sending_its_name_streams(protocol: str) -> None:
    """The device's saved configuration sends its name (the driver does not rewrite it): in
    CoLa B the name's length is one byte, as the telegram listing and snark read it."""

    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 5, 10, "scans with the name block")
        assert not any(k.startswith("bad_scan") for k in drv.counts)

    run_with(
        protocol,
        body,
        sim_kwargs={"device_name": "front left", "name_output": True},
        cfg_kwargs={"configure": False},
    )


def test_a_u16_name_length_still_decodes() -> None:
    """Wireshark's dissector reads the name's length as a u16: a tail that does not fit one
    byte of length is read with two."""
    layout = C.ScanLayout(count=3, step=10000, start_angle=800000)
    tel = C.COLA_B.scandata(layout, np.full(3, 2.0), 1, 1, 10, 20)
    (payload,) = C.FramerB().feed(tel)
    body = payload[len(b"sSN LMDscandata ") : -8]  # keep the absent position block
    body += struct.pack(">HH", 1, 5) + b"front" + struct.pack(">HHH", 0, 0, 0)
    sd = C.decode_telegram(C.parse_b(C.FramerB().feed(C.encode_b("sSN", "LMDscandata", body))[0]))  # type: ignore[arg-type]
    assert sd.name == "front" and sd.channels16[0].values.tolist() == [2000] * 3


# --- 4. the other dialect ------------------------------------------------------------------


@pytest.mark.parametrize(("configured", "speaks"), [("b", "a"), ("a", "b")])
def test_a_device_in_the_other_dialect_is_named(configured: str, speaks: str) -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: drv.counts["device_errors"] >= 2, 10, "two sessions")
        assert drv.health.detail["dialect"] == speaks
        assert drv.last_refusal is not None
        assert f"speaks CoLa {speaks.upper()} on this port" in drv.last_refusal.meaning
        assert f'protocol = "{speaks}"' in drv.last_refusal.meaning
        assert scans == []

    async def run() -> None:
        sim = ColaSim(speaks, ranges_fn=wall)
        await sim.start()
        cfg = ColaConfig(
            host="127.0.0.1",
            port=sim.port,
            protocol=configured,
            reply_timeout_s=0.3,
            backoff_initial_s=0.05,
            backoff_cap_s=0.1,
        )
        scans: list[Scan] = []
        drv = ColaDriver(cfg, on_message=scans.append)
        await run_driver(sim, drv, scans, body, TIMEOUT_S)

    with capture_logs() as logs:
        asyncio.run(run())
    assert any(e["event"] == "cola_wrong_dialect" and e["speaks"] == speaks for e in logs)


def test_switch_dialect_has_the_device_speak_the_configured_one() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 10, "scans in CoLa B")
        assert sim.protocol == "b" and sim.stats["dialect_switches"] == 1
        assert ("a", "sWN EIHstCola") in sim.dialect_log  # asked in the device's own dialect
        assert drv.health.detail["dialect_switched_from"] == "a"
        assert scans[-1].source == "cola-b"

    _switch_run(body)


def _switch_run(body: Callable[[ColaSim, ColaDriver, list[Scan]], Awaitable[None]]) -> None:
    async def main() -> None:
        sim = ColaSim("a", ranges_fn=wall)
        await sim.start()
        cfg = ColaConfig(
            host="127.0.0.1",
            port=sim.port,
            protocol="b",
            switch_dialect=True,
            reply_timeout_s=0.3,
            stream_timeout_s=0.3,
        )
        scans: list[Scan] = []
        drv = ColaDriver(cfg, on_message=scans.append)
        await run_driver(sim, drv, scans, body, TIMEOUT_S)

    asyncio.run(main())


# --- 5. sMA, a model refusing LMCstartmeas, a clean stop -----------------------------------


def test_methods_acknowledged_with_sma_are_taken() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 10, "scans")
        assert drv.counts["timeouts"] == 0 and sim.stats["sMN LMCstartmeas"] == 1
        assert drv.counts["method_accepted"] >= 3  # SetAccessMode, LMCstartmeas, Run

    run_with("b", body, sim_kwargs={"method_answer": "sMA"})


def test_a_tim240_refusing_lmcstartmeas_is_reported_with_the_way_out() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: drv.counts["device_errors"] >= 1, 10, "the refusal")
        assert drv.last_refusal is not None and drv.last_refusal.step == "sMN LMCstartmeas"
        assert drv.last_refusal.code == 2
        assert "TiM240" in drv.last_refusal.meaning
        assert "start_measurement = false" in drv.last_refusal.meaning
        assert drv.health.detail["model"] == "TiM240"

    with capture_logs() as logs:
        run_with("b", body, sim_kwargs={"model": "TiM240"})
    refused = [e for e in logs if e["event"] == "cola_refused"]
    assert refused and refused[0]["model"] == "TiM240" and refused[0]["code"] == 2


def test_a_tim240_streams_without_lmcstartmeas() -> None:
    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 10, "scans")
        assert sim.stats["sMN LMCstartmeas"] == 0 and drv.counts["device_errors"] == 0

    run_with("b", body, sim_kwargs={"model": "TiM240"}, cfg_kwargs={"start_measurement": False})


@pytest.mark.parametrize("protocol", ["a", "b"])
def test_a_clean_stop_ends_the_stream_and_the_measurement(protocol: str) -> None:
    log: list[tuple[str, str]] = []

    async def body(sim: ColaSim, drv: ColaDriver, scans: list[Scan]) -> None:
        await wait_for(lambda: len(scans) >= 3, 10, "scans")
        log.extend(sim.dialect_log)  # run_driver cancels the driver after this body

    async def main() -> ColaSim:
        sim = ColaSim(protocol, ranges_fn=wall)
        await sim.start()
        cfg = ColaConfig(host="127.0.0.1", port=sim.port, protocol=protocol)
        scans: list[Scan] = []
        drv = ColaDriver(cfg, on_message=scans.append)
        task = asyncio.create_task(drv.run())
        try:
            async with asyncio.timeout(TIMEOUT_S):
                await body(sim, drv, scans)
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            await asyncio.sleep(0.1)  # the simulator reads what was sent before the close
            await sim.stop()
        assert task.cancelled() and not drv.transport.is_open
        return sim

    sim = asyncio.run(main())
    requests = [r for _, r in sim.dialect_log]
    tail = requests[len(log) :]
    assert tail[:3] == ["sEN LMDscandata", "sMN SetAccessMode", "sMN LMCstopmeas"]
    assert sim.stats["sEN LMDscandata"] == 2 and sim.stats["sMN LMCstopmeas"] == 1
