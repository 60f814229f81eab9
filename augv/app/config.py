"""The process's one configuration: the navigation sections and the device and bus sections.

One file (``config/augv.toml`` on the vehicle) holds every section; each is a frozen dataclass
defined beside the code it configures, and :class:`AugvConfig` composes them:

- the navigation core's sections, :class:`augv.core.config.NavConfig`: ``[grid]``, ``[costs]``,
  ``[vehicle]``, ``[cspace]``, ``[planner]``;
- ``[gps]``: :class:`drivers.gps.GpsConfig`;
- ``[lasers.<name>]``: one table per scanner, :class:`LaserConfig`, naming its ``driver`` and
  holding that driver's table (``[lasers.<name>.lms2xx]`` or ``[lasers.<name>.cola]``);
- ``[can]``: :class:`drivers.can_bus.CanConfig`.

Every key is optional except a laser's driver table. A wrong key or value is a
:class:`~augv.core.errors.ConfigError` that names the file, the table, the key, the value and what
is allowed; ``augv check-config FILE`` reports it with exit status 2. The navigation core never
sees this module: the frame code takes the :class:`NavConfig` part.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from augv.core.config import NavConfig, load_section, read_toml, spec
from augv.core.errors import ConfigError
from augv.core.resources import shipped_path
from drivers.can_bus import CanConfig
from drivers.cola import ColaConfig
from drivers.gps import GpsConfig
from drivers.lms2xx import Lms2xxConfig

DEFAULT_CONFIG_PATH = shipped_path("augv.toml")

LASER_DRIVERS = ("lms2xx", "cola")


@dataclass(frozen=True)
class LaserConfig:
    """``[lasers.<name>]``: one scanner, the driver that speaks its protocol, and that driver's
    own table, e.g. ``driver = "cola"`` with ``[lasers.terrain.cola]``."""

    driver: str = field(default="lms2xx", metadata=spec(choices=LASER_DRIVERS))
    lms2xx: Lms2xxConfig | None = None
    cola: ColaConfig | None = None

    def check(self, where: str) -> None:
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
class AugvConfig(NavConfig):
    """The root: the navigation sections (inherited) and the devices."""

    gps: GpsConfig = field(default_factory=GpsConfig)
    lasers: dict[str, LaserConfig] = field(default_factory=dict)
    can: CanConfig = field(default_factory=CanConfig)

    def check(self, where: str) -> None:
        super().check(where)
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


def load_config(path: str | Path | None = None) -> AugvConfig:
    """Load a configuration file; ``None`` means the shipped ``config/augv.toml``."""
    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    return load_section(AugvConfig, read_toml(p), str(p))
