"""The simulated devices of a vehicle, as the unmodified ``augv run`` meets them.

:class:`SimDevices` runs, on one asyncio loop, the GPS receiver on a pseudo-terminal, each
LMS2xx scanner on a pseudo-terminal and each CoLa scanner on TCP at 127.0.0.1 — the simulators of
:mod:`drivers.sim`, which speak the real protocols — each fed by a function of time: the GPS
track, and per scanner what it sees (``ranges_fn(angles)``). Every device can be cut (the pty
closed, the TCP server stopped: the driver sees its device vanish) and restored, for the tests
and scenarios that do that to a running process. :meth:`SimDevices.stop` removes the links it
made (left behind, a link would point at whatever pseudo-terminal the kernel hands out next
under that number, another process's) and the folder, if it made it and nothing else is in it.
:meth:`config_tables` gives the ``[gps]``, ``[lasers.<name>.lms2xx|cola]`` device tables that
point ``augv run`` at them.

The vehicle control unit is not here: it is on the CAN bus (``augv sim-vcu``, or the world's own
simulated VCU).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from augv.core.log import get_logger
from drivers.pty import PtyDevice, is_pty_link
from drivers.sim.cola import ColaSim
from drivers.sim.gps import GpsSimConfig, GpsSimulator, SimEpoch, Track, run_on_pty
from drivers.sim.lms2xx import Lms2xxSim

log = get_logger(__name__)

RangesFn = Callable[[np.ndarray], np.ndarray]
EpochFilter = Callable[[SimEpoch], SimEpoch]

# what a scanner's status bytes say when it reports an error (CoLa: the second status byte;
# LMS2xx: the status byte's error bits), and when all is well
COLA_FAULT, COLA_OK = (0, 1), (0, 0)
LMS2XX_FAULT, LMS2XX_OK = 0x13, 0x10


class ReportedGps(GpsSimulator):
    """A receiver whose epochs pass through ``reported`` before they are sent (a simulated
    world's outages and jumps)."""

    def __init__(self, track: Track, cfg: GpsSimConfig, seed: int, reported: EpochFilter) -> None:
        super().__init__(track, cfg, seed)
        self._reported = reported

    def step(self, t: float) -> SimEpoch:
        return self._reported(super().step(t))


@dataclass
class SimLaser:
    """One simulated scanner: ``kind`` is ``lms2xx`` (a pty at ``link``) or ``cola`` (TCP)."""

    name: str
    kind: str
    ranges_fn: RangesFn
    link: Path | None = None
    sim: Lms2xxSim | ColaSim | None = None
    port: int = 0


@dataclass
class SimDevices:
    """The GPS and the scanners, started with :meth:`start`, stopped with :meth:`stop`."""

    folder: Path
    track: Track
    lasers: list[SimLaser] = field(default_factory=list)
    gps_cfg: GpsSimConfig = field(default_factory=GpsSimConfig)
    seed: int = 1
    epoch_filter: EpochFilter | None = None  # what the receiver reports of each epoch
    _gps_task: asyncio.Task[int] | None = None
    _gps_dev: PtyDevice | None = None
    _gps: GpsSimulator | None = None
    _t0: float = 0.0
    _made_folder: bool = False

    @property
    def gps_link(self) -> Path:
        return self.folder / "gps"

    async def start(self) -> None:
        self._made_folder = not self.folder.exists()
        self.folder.mkdir(parents=True, exist_ok=True)
        if self.epoch_filter is None:
            self._gps = GpsSimulator(self.track, self.gps_cfg, seed=self.seed)
        else:
            self._gps = ReportedGps(self.track, self.gps_cfg, self.seed, self.epoch_filter)
        self._t0 = asyncio.get_running_loop().time()
        await self.restore("gps")
        for laser in self.lasers:
            if laser.kind == "lms2xx":
                laser.link = self.folder / f"lms2xx-{laser.name}"
                laser.sim = Lms2xxSim(link=laser.link, ranges_fn=laser.ranges_fn)
            else:
                laser.sim = ColaSim("b", ranges_fn=laser.ranges_fn, port=laser.port)
            await laser.sim.start()
            if isinstance(laser.sim, ColaSim):
                laser.port = laser.sim.port
        log.info("sim_devices_started", folder=str(self.folder), lasers=len(self.lasers))

    def config_tables(self) -> dict[str, object]:
        """The device tables of a configuration that points ``augv run`` at these devices."""
        lasers: dict[str, object] = {}
        for laser in self.lasers:
            if laser.kind == "lms2xx":
                lasers[laser.name] = {"lms2xx": {"port": str(laser.link), "name": laser.name}}
            else:
                lasers[laser.name] = {"cola": {"host": "127.0.0.1", "port": laser.port,
                                               "protocol": "b", "name": laser.name}}
        return {
            "gps": {"transport": {"kind": "serial", "port": str(self.gps_link)}},
            "lasers": lasers,
        }

    # --- cutting and restoring devices -------------------------------------------------------

    async def cut(self, device: str) -> None:
        """Pull the plug of ``gps`` or ``lasers.<name>``."""
        if device == "gps":
            if self._gps_task is not None:
                self._gps_task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await self._gps_task
                self._gps_task = None
            if self._gps_dev is not None:
                self._gps_dev.close()
                self._gps_dev = None
        else:
            laser = self._laser(device)
            if isinstance(laser.sim, Lms2xxSim):
                await laser.sim.unplug()
            elif laser.sim is not None:
                await laser.sim.stop()
        log.info("sim_device_cut", device=device)

    async def restore(self, device: str) -> None:
        """Plug ``device`` back in (a GPS or an LMS2xx powers up afresh on a new pty behind the
        same link; a CoLa scanner listens again on the same port)."""
        if device == "gps":
            assert self._gps is not None
            self._gps_dev = PtyDevice(link=self.gps_link)
            elapsed = asyncio.get_running_loop().time() - self._t0
            self._gps_task = asyncio.create_task(
                run_on_pty(self._gps, self._gps_dev, t0=elapsed), name="sim-gps"
            )
        else:
            laser = self._laser(device)
            if isinstance(laser.sim, Lms2xxSim):
                await laser.sim.plug()
            elif laser.sim is not None:
                await laser.sim.start()
        log.info("sim_device_restored", device=device)

    @property
    def t0(self) -> float:
        """The loop time (monotonic seconds) the devices started at: their time 0."""
        return self._t0

    def fault(self, device: str, faulted: bool) -> None:
        """Make scanner ``lasers.<name>`` report an error in its status (or all well again)."""
        laser = self._laser(device)
        if isinstance(laser.sim, Lms2xxSim):
            laser.sim.status = LMS2XX_FAULT if faulted else LMS2XX_OK
        elif isinstance(laser.sim, ColaSim):
            laser.sim.device_status = COLA_FAULT if faulted else COLA_OK
        log.info("sim_device_status", device=device, faulted=faulted)

    def _laser(self, device: str) -> SimLaser:
        name = device.removeprefix("lasers.")
        for laser in self.lasers:
            if laser.name == name:
                return laser
        raise KeyError(f"no simulated laser {device!r}")

    async def stop(self) -> None:
        await self.cut("gps")
        for laser in self.lasers:
            if laser.sim is not None:
                with contextlib.suppress(Exception):
                    await laser.sim.stop()
        self._remove_links()
        log.info("sim_devices_stopped")

    def _remove_links(self) -> None:
        """The pseudo-terminal links of these devices, and their folder if this made it and it
        is empty now; anything else (a user's file at a link's path, other entries) stays."""
        links = [self.gps_link, *(laser.link for laser in self.lasers if laser.link is not None)]
        for link in links:
            if is_pty_link(link):
                with contextlib.suppress(OSError):
                    link.unlink()
        if self._made_folder:
            with contextlib.suppress(OSError):  # not empty: something else is in it
                self.folder.rmdir()
            self._made_folder = False


# --- a plain scene: what the process tests and benchmarks drive in ------------------------------


def open_ground_front(angles: np.ndarray) -> np.ndarray:
    """A near-horizontal scanner on open ground: nothing within its reach, every beam "no
    return" (as a real one sees it: not a ring of one distance, which is no world a scanner can
    see, and which augv.core.scan_checks takes for a stuck scanner)."""
    return np.full(angles.shape, np.nan)


def open_ground_terrain(pitch_deg: float = 20.0, height_m: float = 2.0) -> RangesFn:
    """A scanner pitched ``pitch_deg`` down from ``height_m`` over flat ground: every beam that
    points down meets it (no return beyond 20 m)."""

    def ranges(angles: np.ndarray) -> np.ndarray:
        down = np.cos(angles) * math.sin(math.radians(pitch_deg))
        with np.errstate(divide="ignore"):
            r = np.where(down > 1e-6, height_m / down, np.nan)
        r[r > 20.0] = np.nan
        return r

    return ranges


SIM_COLA_PORT = 2112
"""The CoLa scanner's port in ``config/augv-sim.toml`` (SICK's CoLa B port)."""


def open_ground_devices(folder: Path, track: Track, cola_port: int = 0) -> SimDevices:
    """The vehicle's two scanners (an LMS2xx ``front``, a CoLa B ``terrain``, on ``cola_port``
    or any free port) and its GPS on open ground. With ``folder`` = ``./sim`` and
    ``cola_port`` = :data:`SIM_COLA_PORT` they are where ``config/augv-sim.toml`` looks."""
    return SimDevices(folder, track, lasers=[
        SimLaser("front", "lms2xx", open_ground_front),
        SimLaser("terrain", "cola", open_ground_terrain(), port=cola_port),
    ])


def process_config(
    base: dict[str, Any],
    devices: SimDevices,
    *,
    interface: str,
    channel: str,
    route_file: Path | None = None,
    realtime_priority: int = 0,
) -> dict[str, Any]:
    """``base`` (a parsed configuration, e.g. the shipped one) with its devices pointed at the
    simulated ones and its bus at ``interface``/``channel``: the file ``augv run`` gets."""
    cfg = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    tables = devices.config_tables()
    cfg["gps"] = tables["gps"]
    lasers = dict(cfg.get("lasers", {}))
    for name, table in tables["lasers"].items():  # type: ignore[union-attr]
        keep = {k: v for k, v in lasers.get(name, {}).items() if k not in ("lms2xx", "cola")}
        lasers[name] = {**keep, **table}
        if "lms2xx" in table:
            lasers[name]["lms2xx"]["baudrate"] = 500000  # an RS-422 line
    cfg["lasers"] = lasers
    cfg["can"] = {"interface": interface, "channel": channel}
    process = dict(cfg.get("process", {}))
    process.update(realtime_priority=realtime_priority, lock_memory=realtime_priority > 0)
    if route_file is not None:
        process["route_file"] = str(route_file)
    cfg["process"] = process
    return cfg
