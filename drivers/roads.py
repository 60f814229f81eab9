"""The road-detection module's datagrams (docs/road-centroids.md): a device on the one lifecycle.

The module sends one JSON datagram an image to a UDP port of this host (``[process] road_host``
and ``road_port``). :class:`RoadsDriver` is a :class:`~drivers.lifecycle.Device` like every other:
its transport (:class:`~drivers.transport.UdpTransport`) is opened, and reopened with the
back-off when it fails; its health record counts what came; its lifecycle's tap (a recorder)
hears every datagram with its receive time. What it publishes is what the family's stream
decoder gives (:class:`augv.core.streams.roads.RoadStream`): each accepted datagram; a refused
one is counted by reason in the health (``rejects``) and logged with why.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

from augv.core.config import spec
from augv.core.log import get_logger
from augv.core.roads import RoadCentroids, RoadRejection
from augv.core.streams.roads import RoadStream
from drivers.lifecycle import Backoff, Device, check_backoff
from drivers.transport import UdpTransport

log = get_logger(__name__)


@dataclass(frozen=True)
class RoadsConfig:
    """Where the road-detection module's datagrams arrive."""

    host: str = field(default="127.0.0.1", metadata=spec(doc="address to receive on"))
    port: int = field(default=0, metadata=spec(min=0, max=65535, doc="0: a free port"))
    name: str = field(default="roads", metadata=spec(doc="name in log events"))
    backoff_initial_s: float = field(default=0.1, metadata=spec(min=0.001, max=10.0))
    backoff_cap_s: float = field(default=5.0, metadata=spec(min=0.001, max=60.0))

    family: ClassVar[str] = "roads"  # the family of its datagrams (augv.core.families)

    def check(self, where: str) -> None:
        check_backoff(where, self.backoff_initial_s, self.backoff_cap_s)


class RoadsDriver(Device[RoadCentroids]):
    """The road datagrams on one UDP port; :meth:`run` until cancelled. ``latest`` is the
    newest accepted one; ``port`` the port bound (once open)."""

    kind = "roads"

    def __init__(
        self,
        cfg: RoadsConfig,
        *,
        transport: UdpTransport | None = None,
        on_message: Callable[[RoadCentroids], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(
            cfg.name,
            transport or UdpTransport(cfg.host, cfg.port, name=cfg.name),
            backoff=Backoff.from_config(cfg),
            on_message=on_message,
            clock=clock,
        )
        self.cfg = cfg
        self.transport: UdpTransport
        self.stream: RoadStream = RoadStream()

    @property
    def port(self) -> int:
        return self.transport.port

    def _opened(self) -> None:
        log.info("road_socket_open", host=self.cfg.host, port=self.transport.port)

    async def _session(self) -> None:
        self._set_state("listening")
        while True:
            for got in await self._receive_events(65536):
                if type(got) is RoadCentroids:
                    self._publish(got, self.rx_s)
                else:
                    assert isinstance(got, RoadRejection)
                    self.health.rejects = self.stream.rejects
                    log.warning("road_centroids_refused", input="roads", reason=got.reason)
