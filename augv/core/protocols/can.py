"""The CAN messages of the vehicle bus as pure code: the DBC codec, the end-to-end receive
check, and the vehicle state message.

- :class:`CanCodec` encodes and decodes the messages of the DBC (``config/augv.dbc``, shipped as
  ``augv_config/augv.dbc``) through cantools. Encoding is strict: a value outside the DBC range, a
  non-finite number or an unknown choice is a :class:`CanEncodeError` at the sender, never a
  wrapped value on the bus. Protected messages get their alive counter and CRC
  (:mod:`augv.core.protocols.e2e`) here.
- :class:`ProtectedReceiver` checks each received protected message (CRC, counter, timeout) and
  counts every verdict; the host receive time is passed in, so the navigation link and the
  simulated VCU use the same checks.
- :class:`VcuState` is the decoded ``VCU_State``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cantools
from cantools.database.can import Database

from augv.core.errors import ConfigError, EncodeError
from augv.core.protocols import e2e
from augv.core.resources import shipped_path

DEFAULT_DBC_PATH = shipped_path("augv.dbc")

COMMAND = "NAV_Command"
STATE = "VCU_State"
STATUS = "NAV_Status"
PROTECTED = (COMMAND, STATE, STATUS)


class CanEncodeError(EncodeError):
    """A signal value the DBC does not allow; raised at the sender, nothing is sent."""


@dataclass(frozen=True)
class Decoded:
    name: str
    signals: dict[str, float | int | str]
    out_of_range: tuple[str, ...] = ()  # signals whose value lies outside the DBC range


class CanCodec:
    """Strict cantools encoding and decoding of the DBC's messages."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        path = Path(dbc_path) if dbc_path else DEFAULT_DBC_PATH
        try:
            self.db: Database = cantools.database.load_file(str(path), strict=True)  # type: ignore[assignment]
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such DBC file") from None
        except Exception as exc:  # cantools raises several parser error types
            raise ConfigError(f"{path}: not a valid DBC file: {exc}") from None
        self.path = path
        self._by_name = {m.name: m for m in self.db.messages}
        self._by_id = {m.frame_id: m for m in self.db.messages}
        for name in PROTECTED:
            if name not in self._by_name:
                raise ConfigError(f"{path}: message {name} is missing")

    def frame_id(self, name: str) -> int:
        return int(self._by_name[name].frame_id)

    def limits(self, name: str, signal: str) -> tuple[float, float]:
        """The DBC range of one signal."""
        sig = self._by_name[name].get_signal_by_name(signal)
        return (float(sig.minimum), float(sig.maximum))

    def encode(
        self,
        name: str,
        signals: Mapping[str, float | int | str],
        *,
        counter: int | None = None,
        data_id: int | None = None,
    ) -> bytes:
        """Encode ``signals``; for a protected message also set the counter and the CRC."""
        message = self._by_name.get(name)
        if message is None:
            raise CanEncodeError(f"no message {name!r} in {self.path}")
        data: dict[str, Any] = dict(signals)
        if name in PROTECTED:
            if counter is None or data_id is None:
                raise CanEncodeError(f"{name} is protected: counter and data ID are required")
            data["AliveCounter"] = counter
            data["CRC"] = 0
        for sig in message.signals:
            if sig.name not in data:
                raise CanEncodeError(f"{name}: signal {sig.name} missing")
            value = data[sig.name]
            if isinstance(value, str):
                if sig.choices is None:
                    raise CanEncodeError(f"{name}.{sig.name} = {value!r}: not a number")
                allowed = [str(c) for c in sig.choices.values()]
                if value not in allowed:
                    raise CanEncodeError(
                        f"{name}.{sig.name} = {value!r}: allowed is one of {allowed}"
                    )
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CanEncodeError(f"{name}.{sig.name} = {value!r}: not a number")
            if not math.isfinite(value):
                raise CanEncodeError(f"{name}.{sig.name} = {value!r}: not finite")
            if sig.choices is not None and value not in sig.choices:
                raise CanEncodeError(
                    f"{name}.{sig.name} = {value!r}: allowed is one of {list(sig.choices)}"
                )
            if sig.scale == 1 and sig.offset == 0 and value != int(value):
                # a count or a counter: rounding 3.5 to 4 would be a silent lie on the bus
                raise CanEncodeError(f"{name}.{sig.name} = {value!r}: a whole number is required")
            # The DBC range is what the receiver may rely on; no scaling slack is granted here.
            if (sig.minimum is not None and value < sig.minimum) or (
                sig.maximum is not None and value > sig.maximum
            ):
                raise CanEncodeError(
                    f"{name}.{sig.name} = {value!r}: allowed is {sig.minimum} to {sig.maximum}"
                    + (f" {sig.unit}" if sig.unit else "")
                )
        extra = set(data) - {s.name for s in message.signals}
        if extra:
            raise CanEncodeError(f"{name}: unknown signal(s) {sorted(extra)}")
        try:
            raw = bytes(message.encode(data, scaling=True, padding=False, strict=True))
        except (cantools.database.EncodeError, KeyError, ValueError) as exc:
            raise CanEncodeError(f"{name}: {exc}") from None
        if name in PROTECTED:
            assert data_id is not None
            raw = e2e.protect(raw, data_id)
        return raw

    def decode(self, frame_id: int, data: bytes) -> Decoded | None:
        """Decoded signals, or None for an unknown ID or a frame of the wrong length."""
        message = self._by_id.get(frame_id)
        if message is None or len(data) != message.length:
            return None
        try:
            values = message.decode(bytes(data), decode_choices=True, scaling=True)
        except Exception:  # cantools' decode errors vary; device bytes must never raise here
            return None
        signals: dict[str, float | int | str] = {}
        out: list[str] = []
        for sig in message.signals:
            v = values[sig.name]  # type: ignore[index]
            if isinstance(v, int | float):
                signals[sig.name] = v
                if (sig.minimum is not None and v < sig.minimum) or (
                    sig.maximum is not None and v > sig.maximum
                ):
                    out.append(sig.name)
            else:
                signals[sig.name] = str(v)
        return Decoded(str(message.name), signals, tuple(out))


# --- receive checks (pure) ---------------------------------------------------------------------


@dataclass
class ProtectedReceiver:
    """Checks one protected message stream and counts every verdict and every timeout.

    A timeout is counted once per gap, as soon as the gap is seen: by any frame (accepted or not)
    or by :meth:`fresh`, arriving more than ``timeout_s`` after the last accepted frame. So a
    sender that dies for good is counted as soon as anyone asks.
    """

    name: str
    data_id: int
    params: e2e.E2EParams
    timeout_s: float
    state: e2e.CheckState = field(default_factory=e2e.CheckState)
    counts: Counter[str] = field(default_factory=Counter)
    last_accepted_s: float | None = None
    lost_frames: int = 0
    gap_counted: bool = False

    def observe(self, now: float) -> None:
        """Count the current gap as a timeout if it is longer than ``timeout_s``."""
        last = self.last_accepted_s
        if last is not None and not self.gap_counted and now - last > self.timeout_s:
            self.counts["timeout"] += 1
            self.gap_counted = True

    def on_frame(self, data: bytes, now: float) -> e2e.Verdict:
        self.observe(now)
        before = self.state.counter
        verdict, self.state = e2e.check(data, self.data_id, self.state, self.params)
        self.counts[verdict.value] += 1
        if verdict is e2e.Verdict.OK_SOME_LOST and before is not None:
            self.lost_frames += (self.state.counter - before) % e2e.COUNTER_MODULO - 1  # type: ignore[operator]
        if verdict.accepted:
            self.last_accepted_s = now
            self.gap_counted = False
        return verdict

    def fresh(self, now: float) -> bool:
        self.observe(now)
        return self.last_accepted_s is not None and now - self.last_accepted_s <= self.timeout_s


@dataclass(frozen=True)
class VcuState:
    speed_mps: float
    yaw_rate_dps: float
    steering_deg: float
    drive_mode: str  # MANUAL / AUTO
    emergency_stop: bool
    supervision: str  # NO_COMMAND / TRACKING / SAFE_STOP / RESUMING
    counter: int
    command_echo: int | None = None  # AliveCounter of the last NAV_Command the VCU accepted

    @classmethod
    def from_signals(cls, s: Mapping[str, float | int | str]) -> VcuState:
        return cls(
            speed_mps=float(s["Speed"]),
            yaw_rate_dps=float(s["YawRate"]),
            steering_deg=float(s["SteeringAngle"]),
            drive_mode=str(s["DriveMode"]),
            emergency_stop=str(s["EmergencyStop"]) == "ACTIVE",
            supervision=str(s["Supervision"]),
            counter=int(s["AliveCounter"]),
            command_echo=int(s["CommandEcho"]) if "CommandEcho" in s else None,
        )
