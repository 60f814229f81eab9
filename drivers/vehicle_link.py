"""The navigation side of the CAN link to the vehicle control unit (VCU).

:class:`VehicleLink` owns a :class:`~drivers.can_bus.BusSession`, checks every ``VCU_State``
(CRC over the data ID, alive counter, timeout) with the pure
:class:`~augv.core.protocols.can.ProtectedReceiver`, and sends ``NAV_Command`` and
``NAV_Status``. It has no periodic sender: the command's counter advances only in
:meth:`VehicleLink.send_command`, called once per navigation frame, so a dead planner looks dead
on the bus and the VCU stops the vehicle.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path

import can

from augv.core.frame import Command, command_frame, status_frame
from augv.core.inputs import LatestState, VcuStateInput
from augv.core.log import get_logger
from augv.core.protocols import e2e
from augv.core.protocols.can import (
    COMMAND,
    STATE,
    STATUS,
    CanCodec,
    ProtectedReceiver,
)
from drivers.can_bus import BusSession, CanConfig, open_bus
from drivers.lifecycle import Health

log = get_logger(__name__)

__all__ = ["LatestState", "VehicleLink"]


class VehicleLink:
    """The navigation side of the CAN link, for the frame loop.

    ``send_command`` once per frame; ``latest_state()`` for the vehicle state and its validity;
    ``health`` (the bus session's record, with every ``VCU_State`` verdict counted as
    ``vcu_state_<verdict>``) for the status socket. Use as ``async with VehicleLink(cfg) as link:``.
    """

    def __init__(
        self,
        cfg: CanConfig,
        codec: CanCodec | None = None,
        *,
        bus_factory: Callable[[CanConfig], can.BusABC] = open_bus,
        log_path: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cfg = cfg
        self.codec = codec or CanCodec(cfg.dbc or None)
        self._clock = clock
        self._ids = cfg.data_ids()
        # the first frame of each message carries counter 0
        self._counters = {COMMAND: e2e.COUNTER_MODULO - 1, STATUS: e2e.COUNTER_MODULO - 1}
        # the acceptance of VCU_State is the pure piece a replay runs too
        self.vcu = VcuStateInput(
            self.codec, cfg.state_data_id, cfg.e2e_params(), cfg.state_timeout_ms / 1000.0,
            echo_latency_s=cfg.echo_latency_ms / 1000.0,
        )
        self._last_verdict: e2e.Verdict | None = None
        self._echo_stale = False
        self._state_frame_id = self.codec.frame_id(STATE)
        self.session = BusSession(
            cfg,
            self._on_message,
            bus_factory=bus_factory,
            log_path=log_path,
            clock=clock,
            name="nav",
            receive_ids=(self._state_frame_id,),
        )

    @property
    def state_rx(self) -> ProtectedReceiver:
        return self.vcu.receiver

    @property
    def health(self) -> Health:
        return self.session.health

    @property
    def counts(self) -> Counter[str]:
        return self.session.counts

    async def __aenter__(self) -> VehicleLink:
        await self.session.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.session.stop()

    async def wait_open(self, timeout_s: float) -> None:
        async with asyncio.timeout(timeout_s):
            await self.session.opened.wait()

    def _on_message(self, msg: can.Message, now: float) -> None:
        got = self.vcu.on_frame(msg.arbitration_id, msg.is_extended_id, bytes(msg.data), now)
        verdict = got.verdict
        if verdict is None:
            self.counts["rx_other"] += 1
            return
        self._sync_counts()
        if verdict is not self._last_verdict:  # transitions only: a bad stream is 50 lines/s
            if verdict.accepted or verdict in (e2e.Verdict.INITIAL, e2e.Verdict.SYNCING):
                log.info("vcu_state_stream", verdict=verdict.value)
            else:
                log.warning("vcu_state_rejected", verdict=verdict.value)
            self._last_verdict = verdict
        if got.undecodable:
            self.counts["state_undecodable"] += 1
            log.warning("vcu_state_undecodable", out_of_range=list(got.out_of_range) or None)
        taken = verdict.accepted and not got.undecodable
        if taken and got.echo_stale != self._echo_stale:  # transitions only, as the verdicts
            if got.echo_stale:
                log.warning("vcu_state_echo_stale",
                            note="VCU_State's CommandEcho does not follow the commands sent")
            else:
                log.info("vcu_state_echo_follows")
            self._echo_stale = got.echo_stale
        self.counts["vcu_state_echo_stale"] = self.vcu.counts["echo_stale"]

    def _sync_counts(self) -> None:
        """The VCU_State verdicts into the one health record, as ``vcu_state_<verdict>``."""
        counts = self.counts
        for k, v in self.state_rx.counts.items():
            counts[f"vcu_state_{k}"] = v
        counts["vcu_state_lost_frames"] = self.state_rx.lost_frames

    def send_command(self, command: Command) -> tuple[Command, bool]:
        """Advance the counter and send ``command`` (:func:`augv.core.frame.command_frame`: a
        value the DBC does not allow sends ``STOP INTERNAL_ERROR`` instead). Returns the command
        that went out and whether the bus took the frame."""
        counter = e2e.next_counter(self._counters[COMMAND])
        sent, data = command_frame(self.codec, command, counter=counter,
                                   data_id=self._ids[COMMAND])
        self._counters[COMMAND] = counter
        msg = can.Message(arbitration_id=self.codec.frame_id(COMMAND), data=data,
                          is_extended_id=False)
        ok = self.session.send(msg)
        if ok and self.session.last_tx_s is not None:
            # the VCU_State echoes are judged against what went out, and when (the time the
            # recording keeps, so that a replay judges them the same)
            self.vcu.on_sent(msg.arbitration_id, data, self.session.last_tx_s)
        return sent, ok

    def send_status(self, signals: Mapping[str, float | int | str]) -> bool:
        """Send NAV_Status (:func:`augv.core.frame.status_frame`: counters saturate at 65535;
        the caller passes the signals, :func:`augv.core.frame.status_signals`). An encoding
        error raises before the counter moves; a refused frame still used its counter value."""
        counter = e2e.next_counter(self._counters[STATUS])
        data = status_frame(self.codec, signals, counter=counter, data_id=self._ids[STATUS])
        self._counters[STATUS] = counter
        msg = can.Message(arbitration_id=self.codec.frame_id(STATUS), data=data,
                          is_extended_id=False)
        return self.session.send(msg)

    def latest_state(self, now: float | None = None) -> LatestState:
        latest = self.vcu.latest_state(self._clock() if now is None else now)
        self._sync_counts()
        return latest

    def rejected_states(self) -> int:
        return self.vcu.rejected()
