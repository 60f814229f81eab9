"""The process's one configuration: the navigation sections and the device and bus sections.

One file (``config/augv.toml`` on the vehicle) holds every section; each is a frozen dataclass
defined beside the code it configures, and :class:`AugvConfig` composes them:

- the navigation core's sections, :class:`augv.core.frame.FrameConfig`: ``[grid]``, ``[costs]``,
  ``[vehicle]``, ``[cspace]``, ``[clearance]``, ``[planner]``, ``[fusion]``, ``[roads]``,
  ``[estimator]``, ``[route]``, ``[waypoints]``, ``[guidance]``, ``[limits]``;
- ``[lasers.<name>]``: one table per scanner, :class:`LaserConfig`: where it is mounted and
  which returns it trusts (``[lasers.<name>.mount]``, ``range_min_m``, ``range_max_m``,
  ``max_age_s``: the fusion's scanner, :class:`augv.core.mounts.ScannerConfig`), its ``driver``
  and that driver's table (``[lasers.<name>.lms2xx]`` or ``[lasers.<name>.cola]``);
- ``[gps]``: :class:`drivers.gps.GpsConfig`;
- ``[can]``: :class:`drivers.can_bus.CanConfig`;
- ``[process]``: :class:`ProcessConfig`, the frame loop and the route;
- ``[status]``: :class:`StatusConfig`, the status socket.

A file may start from another: a top-level ``base = "augv.toml"`` (a path relative to the file's
own folder) reads that file first and lays this one over it, table by table and key by key, so
an overlay such as ``config/augv-sim.toml`` holds only what differs.

**Relative paths.** Every path in a configuration file that is relative is relative to the folder
of the file it is written in, whatever the working directory: ``base``, ``[process] route_file``,
a serial device's ``port`` (``[gps.transport]``, ``[lasers.<name>.lms2xx]``; a pseudo-terminal's
link such as ``sim/gps`` too), ``[can] dbc`` and ``[status] socket_path``
(:data:`PATH_KEYS`). They are made absolute as each file is read, before it is laid over its
base, so a base file's paths stay its own. Device paths such as ``/dev/ttyUSB0`` are absolute and
stay as written, as does a pyserial URL (``socket://...``).

A vehicle's configuration (``augv run``, ``augv check-config``) must name at least one scanner
(:func:`load_vehicle_config`); the library's :func:`load_config` takes any valid file.

Every key is optional except a laser's mount and driver table. A wrong key or value is a
:class:`~augv.core.errors.ConfigError` that names the file, the table, the key, the value and what
is allowed; ``augv check-config FILE`` reports it with exit status 2. The navigation core never
sees this module: the frame step takes ``AugvConfig.nav``, a
:class:`augv.core.frame.FrameConfig`, and nothing of the devices.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from augv.core.config import load_section, read_toml, spec
from augv.core.errors import ConfigError
from augv.core.frame import FrameConfig
from augv.core.mounts import MountPose, ScannerConfig
from augv.core.resources import shipped_path
from drivers.can_bus import CanConfig
from drivers.cola import ColaConfig
from drivers.gps import GpsConfig
from drivers.lms2xx import Lms2xxConfig

DEFAULT_CONFIG_PATH = shipped_path("augv.toml")

LASER_DRIVERS = ("lms2xx", "cola")



@dataclass(frozen=True)
class StatusConfig:
    """``[status]``: the status socket of the running process."""

    socket_path: str = field(
        default="",
        metadata=spec(doc="the socket's path (relative: to this file's folder, which must exist); "
                      "empty: default_socket_path() (see docs/status.md)"),
    )
    max_clients: int = field(
        default=16, metadata=spec(min=1, max=1024, doc="clients at once; more are refused")
    )
    queue_lines: int = field(
        default=32,
        metadata=spec(min=2, max=4096, doc="lines waiting for one client before it is dropped"),
    )
    max_request_bytes: int = field(
        default=4096, metadata=spec(min=64, max=65536, doc="longest request a client may send")
    )


@dataclass(frozen=True)
class LaserConfig:
    """``[lasers.<name>]``: one scanner: its mount and range window (what the fusion needs),
    the driver that speaks its protocol and that driver's own table, e.g. ``driver = "cola"``
    with ``[lasers.terrain.cola]``."""

    mount: MountPose
    driver: str = field(default="lms2xx", metadata=spec(choices=LASER_DRIVERS))
    range_min_m: float = field(default=0.5, metadata=spec(min=0.0, max=1000.0))
    range_max_m: float = field(default=20.0, metadata=spec(min=0.1, max=1000.0))
    max_age_s: float = field(
        default=0.2, metadata=spec(min=0.0, max=10.0, doc="older scans are left out")
    )
    lms2xx: Lms2xxConfig | None = None
    cola: ColaConfig | None = None

    @property
    def scanner(self) -> ScannerConfig:
        return ScannerConfig(self.mount, self.range_min_m, self.range_max_m, self.max_age_s)

    def check(self, where: str) -> None:
        self.scanner.check(where)
        if getattr(self, self.driver) is None:
            raise ConfigError(
                f"{where}: driver = {self.driver!r} needs its table [{where_table(where)}."
                f"{self.driver}] (the port or address of the scanner)"
            )
        for other in LASER_DRIVERS:
            if other != self.driver and getattr(self, other) is not None:
                raise ConfigError(
                    f"{where}: table '{other}' is given but driver = {self.driver!r}: "
                    f"allowed is the table of the driver only"
                )

    @property
    def device(self) -> Lms2xxConfig | ColaConfig:
        dev = getattr(self, self.driver)
        assert dev is not None  # check() ran when the section was loaded
        return dev  # type: ignore[no-any-return]


def where_table(where: str) -> str:
    """``file [lasers.front]`` -> ``lasers.front``."""
    return where[where.rfind("[") + 1 : -1] if where.endswith("]") else where


@dataclass(frozen=True)
class ProcessConfig:
    """``[process]``: the frame loop of ``augv run`` and what it drives to."""

    route_file: str = field(
        default="",
        metadata=spec(doc="GPX or CSV route, relative to this file's folder; empty: follow the "
                      "view straight ahead"),
    )
    frame_period_s: float = field(default=0.1, metadata=spec(min=0.01, max=1.0))
    frame_budget_s: float = field(
        default=0.08,
        metadata=spec(min=0.001, max=1.0, doc="a frame computed longer: STOP with OVERRUN"),
    )
    nav_status_period_s: float = field(default=1.0, metadata=spec(min=0.1, max=60.0))
    road_host: str = field(default="127.0.0.1", metadata=spec(doc="road-centroid datagrams"))
    road_port: int = field(
        default=0, metadata=spec(min=0, max=65535, doc="0: no road-detection input")
    )
    realtime_priority: int = field(
        default=20, metadata=spec(min=0, max=99, doc="SCHED_FIFO priority; 0: normal")
    )
    lock_memory: bool = field(default=True, metadata=spec(doc="mlockall where allowed"))
    log_format: str = field(default="json", metadata=spec(choices=("json", "console")))
    log_rate_limit_s: float = field(
        default=10.0,
        metadata=spec(min=0.0, max=3600.0, doc="a repeated warning at most this often"),
    )

    def check(self, where: str) -> None:
        if self.frame_budget_s > self.frame_period_s:
            raise ConfigError(
                f"{where}: key 'frame_budget_s' = {self.frame_budget_s!r} is invalid: allowed is "
                f"a number <= frame_period_s ({self.frame_period_s})"
            )


#: the navigation core's sections of the file: :class:`augv.core.frame.FrameConfig`'s, except
#: its scanners, which follow from the ``[lasers.<name>]`` tables
NAV_SECTIONS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(FrameConfig) if f.name != "scanners"
)


@dataclass(frozen=True)
class DeviceSections:
    """The sections of the file that are the process's own: devices, bus, frame loop, status."""

    gps: GpsConfig = field(default_factory=GpsConfig)
    lasers: dict[str, LaserConfig] = field(default_factory=dict)
    can: CanConfig = field(default_factory=CanConfig)
    process: ProcessConfig = field(default_factory=ProcessConfig)
    status: StatusConfig = field(default_factory=StatusConfig)

    def check(self, where: str) -> None:
        ports: dict[str, str] = {}
        serial = [("gps", self.gps.transport.port)] if self.gps.transport.kind == "serial" else []
        serial += [
            (f"lasers.{name}", laser.device.port)
            for name, laser in self.lasers.items()
            if isinstance(laser.device, Lms2xxConfig)
        ]
        for owner, port in serial:
            if port in ports:
                raise ConfigError(
                    f"{where}: serial port {port!r} is given to both [{ports[port]}] and "
                    f"[{owner}]: allowed is one device per port"
                )
            ports[port] = owner


@dataclass(frozen=True)
class AugvConfig:
    """The root: the navigation core's configuration (``nav``, the only part the frame step
    sees; its scanners are the ``[lasers.<name>]`` tables' mounts and range windows) beside the
    process's own sections."""

    nav: FrameConfig = field(default_factory=FrameConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    lasers: dict[str, LaserConfig] = field(default_factory=dict)
    can: CanConfig = field(default_factory=CanConfig)
    process: ProcessConfig = field(default_factory=ProcessConfig)
    status: StatusConfig = field(default_factory=StatusConfig)

    def with_nav(self, nav: FrameConfig) -> AugvConfig:
        """The same devices with another navigation configuration (a scenario's overrides)."""
        return dataclasses.replace(self, nav=nav)


def config_from_table(table: Mapping[str, object], where: str) -> AugvConfig:
    """The configuration of a file's tables (already laid over its base): the navigation
    sections become ``nav``, the rest the process's own; every key and value checked."""
    table = dict(table)
    if "scanners" in table:
        raise ConfigError(
            f"{where}: table 'scanners' is not read here: a scanner's mount and range window go "
            "in its [lasers.<name>] table, with its driver"
        )
    device_keys = [f.name for f in dataclasses.fields(DeviceSections)]
    allowed = sorted([*NAV_SECTIONS, *device_keys])
    for key in table:
        if key not in allowed:
            raise ConfigError(f"{where}: unknown key '{key}': allowed keys are "
                              f"{', '.join(allowed)}")
    nav_table = {k: table.pop(k) for k in list(table) if k in NAV_SECTIONS}
    devices = load_section(DeviceSections, table, where)
    nav = load_section(FrameConfig, nav_table, where)
    if devices.lasers:
        scanners = {name: laser.scanner for name, laser in devices.lasers.items()}
        nav = dataclasses.replace(nav, scanners=scanners)
        nav.check(where)
    return AugvConfig(nav=nav, **{k: getattr(devices, k) for k in device_keys})


BASE_KEY = "base"

#: the keys that hold paths, as table paths ("*": any laser's name); relative ones are made
#: relative to the folder of the file they are written in (see the module docstring)
PATH_KEYS: tuple[tuple[str, ...], ...] = (
    ("process", "route_file"),
    ("gps", "transport", "port"),
    ("lasers", "*", "lms2xx", "port"),
    ("can", "dbc"),
    ("status", "socket_path"),
)


def _anchor(table: dict[str, object], keys: tuple[str, ...], folder: Path) -> None:
    """The path at ``keys`` in ``table`` made relative to ``folder``, in place; a value that is
    not a string is left for the section's own check to name."""
    head, *rest = keys
    names = list(table) if head == "*" else [head]
    for name in names:
        value = table.get(name)
        if rest:
            if isinstance(value, dict):
                _anchor(value, tuple(rest), folder)
        elif isinstance(value, str) and value and "://" not in value \
                and not os.path.isabs(value):
            # abspath, not resolve: a pty link (sim/gps) must stay the link, not its /dev/pts/N
            table[name] = os.path.abspath(folder / value)


def anchor_paths(table: dict[str, object], folder: Path) -> dict[str, object]:
    """``table`` (one file's tables) with its relative paths made relative to ``folder``."""
    for keys in PATH_KEYS:
        _anchor(table, keys, folder)
    return table


def overlay(under: dict[str, object], over: dict[str, object]) -> dict[str, object]:
    """``over`` laid on ``under``: tables merge key by key, any other value replaces."""
    out = dict(under)
    for key, value in over.items():
        below = out.get(key)
        if isinstance(value, dict) and isinstance(below, dict):
            out[key] = overlay(below, value)
        else:
            out[key] = value
    return out


def read_config_table(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, object]:
    """The file's tables, laid over those of its ``base`` file (and that file's base...)."""
    p = Path(path)
    table = anchor_paths(read_toml(p), p.parent)
    base = table.pop(BASE_KEY, None)
    if base is None:
        return table
    if not isinstance(base, str) or not base.strip():
        raise ConfigError(
            f"{p}: key {BASE_KEY!r} = {base!r}: allowed is the path of the configuration file "
            "this one is laid over, relative to this file's folder"
        )
    chain = (*_chain, p.resolve())
    below = (p.parent / base).resolve()
    if below in chain:
        raise ConfigError(
            f"{p}: key {BASE_KEY!r} = {base!r}: the files form a loop "
            f"({' -> '.join(str(c) for c in (*chain, below))})"
        )
    if below.is_dir():
        raise ConfigError(f"{p}: key {BASE_KEY!r} = {base!r}: {below} is a folder, not a file; "
                          "allowed is the path of a configuration file (e.g. base = \"augv.toml\")")
    if not below.is_file():
        raise ConfigError(f"{p}: key {BASE_KEY!r} = {base!r}: no such file {below}")
    return overlay(read_config_table(below, chain), table)


def load_config(path: str | Path | None = None) -> AugvConfig:
    """Load a configuration file (laid over its ``base``, if it names one); ``None`` means the
    shipped ``config/augv.toml``."""
    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    return config_from_table(read_config_table(p), str(p))


def load_vehicle_config(path: str | Path | None = None) -> AugvConfig:
    """:func:`load_config` for a vehicle (``augv run``, ``augv check-config``): a file that names
    no scanner, such as an empty one, is refused, saying what would do."""
    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    cfg = load_config(p)
    if not cfg.lasers:
        raise ConfigError(
            f"{p}: no laser scanner: a vehicle's configuration needs at least one [lasers.NAME] "
            f"table (its mount and driver, as in {DEFAULT_CONFIG_PATH}), or a base file that has "
            f"them to lay this one over (base = \"{DEFAULT_CONFIG_PATH}\")"
        )
    return cfg
