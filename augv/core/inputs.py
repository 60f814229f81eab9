"""What a frame is given: the input assembly shared by the process and the replay.

Decoded messages arrive one by one, each with its host receive time; every frame tick takes a
snapshot (:class:`~augv.core.frame.FrameInputs`). :class:`InputAssembler` is that one piece, pure:

- **scans**: every scan of each scanner since the last snapshot, oldest first (at most
  ``scans_kept`` of them: the fusion takes them all, see :mod:`augv.core.fusion`);
- **fix**: the newest fix published (a refined revision replaces its first publication);
- **VCU state**: the newest ``VCU_State`` the protected receiver accepted, the DBC decoded and
  whose ``CommandEcho`` answers the commands this side sent (:class:`VcuStateInput`, which also
  counts a timeout as soon as a snapshot sees the gap);
- **roads**: the newest accepted road-centroid datagram;
- **faults**: what the caller says is faulted (in the process, the drivers' health; in a
  replay, what the recording says the run was told).

The process feeds it from its drivers' callbacks, a replay from the decoders it runs over a
recording's bytes: given the same messages in the same order and the same tick times, both
hand the frame step the same :class:`~augv.core.frame.FrameInputs`. :func:`digest` is the
compact, JSON-ready account of one snapshot a recording keeps per frame, so that a replay can
name the first frame whose reconstruction parts from the run.
"""

from __future__ import annotations

import hashlib
from collections import Counter, deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from augv.core.frame import FrameInputs, scans_given
from augv.core.protocols import e2e
from augv.core.protocols.can import COMMAND, STATE, CanCodec, ProtectedReceiver, VcuState
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.roads import RoadCentroids

SCANS_KEPT = 32  # per scanner between two frames: 75 Hz over a late frame, with room


@dataclass(frozen=True)
class LatestState:
    """What the frame knows about the vehicle: the newest accepted VCU_State."""

    state: VcuState | None
    rx_time: float | None  # host monotonic time of its reception
    valid: bool  # received, accepted and younger than the state timeout
    age_s: float | None


@dataclass(frozen=True)
class VcuFrameResult:
    """What one received frame did: the E2E verdict (None: not a VCU_State frame) and, for an
    accepted frame the DBC would not decode or flagged out of range, why it was not taken."""

    verdict: e2e.Verdict | None
    undecodable: bool = False
    out_of_range: tuple[str, ...] = ()
    echo_stale: bool = False  # accepted and decoded, but its echo answers no recent command


class VcuStateInput:
    """The newest accepted ``VCU_State``: every received frame through the E2E check (CRC over
    the data ID, alive counter, timeout), the DBC and the command echo; pure (times are given).

    **The echo.** A VCU_State carries in ``CommandEcho`` the alive counter of the last
    ``NAV_Command`` the VCU accepted. A state answers this side when its echo is the counter of
    the newest command sent before it was received, or of the one before that while the newest
    is younger than ``echo_latency_s`` (the VCU has not had it yet: its next state comes within
    a state period, 20 ms, and the bus's latency). Any other echo is stale: the state is not
    taken (counted ``echo_stale``), so a VCU that no longer hears the commands, a stuck
    transmitter that repeats its buffer with a fresh counter, or a replayed recording of states
    — whose echoes follow commands sent long ago, not these — goes STALE after
    ``[limits] vcu_timeout_s`` as a silent one does. A single lost command costs the states
    between the lost one and the next (80 ms), within that timeout. The 4-bit echo cannot tell a
    replay whose recorded echoes happen to run in step with the present commands, to within
    ``echo_latency_s``; such an alignment lasts at most to the recording's end, where the echo
    jumps. Every sent command is given to :meth:`on_sent` with its send time."""

    SENT_KEPT = 4  # commands remembered: more than a state can answer

    def __init__(
        self,
        codec: CanCodec,
        data_id: int,
        params: e2e.E2EParams,
        timeout_s: float,
        *,
        echo_latency_s: float,
    ) -> None:
        self.codec = codec
        self.frame_id = codec.frame_id(STATE)
        self.command_id = codec.frame_id(COMMAND)
        self.receiver = ProtectedReceiver(STATE, data_id, params, timeout_s)
        self.echo_latency_s = echo_latency_s
        self.sent: deque[tuple[int, float]] = deque(maxlen=self.SENT_KEPT)
        self.counts: Counter[str] = Counter()
        self.latest: VcuState | None = None
        self.latest_rx: float | None = None

    def on_sent(self, arbitration_id: int, data: bytes, t_s: float) -> None:
        """A frame this side put on the bus at host time ``t_s`` (only ``NAV_Command`` counts)."""
        if arbitration_id == self.command_id and len(data) == e2e.FRAME_LENGTH:
            self.sent.append((e2e.counter_of(data), t_s))

    def answers(self, echo: int | None, rx_s: float) -> bool:
        """Whether a state received at ``rx_s`` with ``echo`` answers the commands sent."""
        before = [(c, t) for c, t in self.sent if t <= rx_s]
        if echo is None or not before:
            return False
        newest, t_newest = before[-1]
        if echo == newest:
            return True
        return len(before) >= 2 and echo == before[-2][0] and rx_s - t_newest <= (
            self.echo_latency_s)

    def on_frame(
        self, arbitration_id: int, is_extended: bool, data: bytes, rx_s: float
    ) -> VcuFrameResult:
        """One received (non-error) frame at host time ``rx_s``."""
        if arbitration_id != self.frame_id or is_extended:
            return VcuFrameResult(None)
        verdict = self.receiver.on_frame(data, rx_s)
        if not verdict.accepted:
            return VcuFrameResult(verdict)
        decoded = self.codec.decode(arbitration_id, data)
        if decoded is None or decoded.out_of_range:
            return VcuFrameResult(verdict, True, tuple(decoded.out_of_range) if decoded else ())
        state = VcuState.from_signals(decoded.signals)
        if not self.answers(state.command_echo, rx_s):
            self.counts["echo_stale"] += 1
            return VcuFrameResult(verdict, echo_stale=True)
        self.latest = state
        self.latest_rx = rx_s
        return VcuFrameResult(verdict)

    def rejected(self) -> int:
        """The VCU_States refused so far (``NAV_Status.CanRejects``): every verdict but the
        accepted ones, the start-up and re-synchronisation frames and the timeouts, which are
        not faults of a frame."""
        not_rejects = ("ok", "ok_some_lost", "timeout", "initial", "syncing")
        return sum(v for k, v in self.receiver.counts.items() if k not in not_rejects)

    def latest_state(self, now: float) -> LatestState:
        """The newest accepted state as of ``now`` (a gap longer than the timeout is counted)."""
        self.receiver.observe(now)
        if self.latest is None or self.latest_rx is None:
            return LatestState(None, None, False, None)
        age = now - self.latest_rx
        return LatestState(self.latest, self.latest_rx, age <= self.receiver.timeout_s, age)


class InputAssembler:
    """Decoded messages in, one :class:`FrameInputs` per tick out (see the module docstring)."""

    def __init__(
        self,
        scanners: Iterable[str],
        vcu: VcuStateInput,
        scans_kept: int = SCANS_KEPT,
    ) -> None:
        self.scans: dict[str, deque[Scan]] = {
            name: deque(maxlen=scans_kept) for name in sorted(scanners)
        }
        self.vcu = vcu
        self.fix: GpsFix | None = None
        self.roads: RoadCentroids | None = None

    def on_scan(self, name: str, scan: Scan) -> None:
        self.scans[name].append(scan)

    def on_fix(self, fix: GpsFix) -> None:
        self.fix = fix

    def on_roads(self, roads: RoadCentroids) -> None:
        self.roads = roads

    def snapshot(self, now: float, faults: Mapping[str, str] | None = None) -> FrameInputs:
        """The frame's inputs at ``now``; the scans handed out are not handed out again."""
        latest = self.vcu.latest_state(now)
        scans: dict[str, list[Scan]] = {}
        for name, buf in self.scans.items():
            scans[name] = list(buf)
            buf.clear()
        return FrameInputs(
            now_s=now,
            scans=scans,
            fix=self.fix,
            vcu=latest.state,
            vcu_rx_s=latest.rx_time,
            roads=self.roads,
            faults=dict(faults or {}),
        )


def ranges_digest(scan: Scan) -> str:
    """A digest of a scan's ranges: 16 hex digits of BLAKE2b over the float64 bytes (NaN where
    a beam has no range), equal exactly when the ranges are (to one chance in 2^64)."""
    data = np.ascontiguousarray(scan.ranges, np.float64).tobytes()
    return hashlib.blake2b(data, digest_size=8).hexdigest()


def digest(inputs: FrameInputs) -> dict[str, Any]:
    """The compact account of one snapshot: the tick time, each scanner's scans by receive
    time and by a digest of their ranges (:func:`ranges_digest`), the fix (receive time, UTC
    time, revision), the VCU state's receive time and alive counter, the road datagram's time
    and faults. Floats are kept whole (JSON's shortest repr reads back as the same float), so
    two digests are equal exactly when the snapshots hold the same messages."""
    fix = inputs.fix
    vcu = inputs.vcu
    roads = inputs.roads
    scans = {name: scans_given(given) for name, given in sorted(inputs.scans.items())}
    return {
        "now_s": inputs.now_s,
        "scans": {name: [float(s.host_time) for s in got] for name, got in scans.items()},
        "scan_ranges": {name: [ranges_digest(s) for s in got] for name, got in scans.items()},
        "fix": None if fix is None else {
            "host_time": fix.host_time, "time_us": fix.time_us, "revision": fix.revision,
        },
        "vcu_rx_s": inputs.vcu_rx_s,
        "vcu_counter": None if vcu is None else vcu.counter,
        "roads_s": None if roads is None else roads.time_s,
        "faults": dict(sorted(inputs.faults.items())),
    }


def digest_difference(recorded: Mapping[str, Any], replayed: Mapping[str, Any]) -> list[str]:
    """The keys in which two digests differ, each with both values, for a report."""
    out = []
    for key in sorted(set(recorded) | set(replayed)):
        a, b = recorded.get(key), replayed.get(key)
        if a != b:
            out.append(f"{key}: recorded {a!r}, replayed {b!r}")
    return out
