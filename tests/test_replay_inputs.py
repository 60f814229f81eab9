"""The input assembly the process and the replay share (:mod:`augv.core.inputs`).

Against a plain oracle: a random interleaving of scans, fixes and ticks, where a tick's frame
must get every scan of each scanner that came since the last tick, oldest first and at most the
last 32 of them, and the newest fix; and ``VCU_State`` frames through the protected receiver,
where the state handed out must be the newest one the E2E check accepted. The digest must read
back equal through JSON and name the input that differs."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.inputs import SCANS_KEPT, InputAssembler, VcuStateInput, digest, digest_difference
from augv.core.protocols import e2e
from augv.core.protocols.can import COMMAND, STATE, CanCodec
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan

LASERS = ("front", "terrain")


def _scan(t: float) -> Scan:
    return Scan("lms2xx", t, np.zeros(3), np.ones(3), np.zeros(3, np.uint8))


def _fix(t: float) -> GpsFix:
    return GpsFix(host_time=t, time_us=round(t * 1e6), date=None, valid=True, mode=3,
                  lat=1.3, lon=103.8)


def _vcu() -> VcuStateInput:
    return VcuStateInput(CanCodec(), 0x1180, e2e.E2EParams(), 0.1, echo_latency_s=0.05)


events = st.lists(st.one_of(
    st.tuples(st.just("scan"), st.sampled_from(LASERS)),
    st.tuples(st.just("fix"), st.just("")),
    st.tuples(st.just("tick"), st.just("")),
), max_size=200)


@settings(max_examples=150, deadline=None)
@given(events)
def test_each_frame_gets_the_scans_since_the_last_and_the_newest_fix(evs: list) -> None:
    a = InputAssembler(LASERS, _vcu())
    since: dict[str, list[float]] = {n: [] for n in LASERS}
    newest_fix: float | None = None
    for k, (kind, name) in enumerate(evs):
        t = 0.001 * k
        if kind == "scan":
            a.on_scan(name, _scan(t))
            since[name].append(t)
        elif kind == "fix":
            a.on_fix(_fix(t))
            newest_fix = t
        else:
            got = a.snapshot(t, {"lasers.front": "x"} if k % 7 == 0 else None)
            for n in LASERS:
                assert [s.host_time for s in got.scans[n]] == since[n][-SCANS_KEPT:]
                since[n] = []
            assert (got.fix.host_time if got.fix else None) == newest_fix
            assert got.now_s == t and got.vcu is None and got.vcu_rx_s is None
            assert dict(got.faults) == ({"lasers.front": "x"} if k % 7 == 0 else {})


def test_the_newest_accepted_vcu_state_and_only_that() -> None:
    codec = CanCodec()
    vcu = _vcu()
    a = InputAssembler(LASERS, vcu)
    fid = codec.frame_id(STATE)
    signals = {"Speed": 2.0, "YawRate": 1.0, "SteeringAngle": 0.0, "DriveMode": "AUTO",
               "EmergencyStop": "OFF", "Supervision": "TRACKING", "CommandEcho": 3}
    t = 10.0
    # the command the states answer (tests/faults/test_vcu_replay.py holds the echo's rules)
    command = bytes((0, 3, 0, 0, 0, 0, 0, 0))
    vcu.on_sent(codec.frame_id(COMMAND), command, t - 0.01)
    accepted: list[tuple[int, float]] = []
    for counter in range(6):
        data = codec.encode(STATE, {**signals, "Speed": float(counter)}, counter=counter,
                            data_id=0x1180)
        got = vcu.on_frame(fid, False, data, t)
        if got.verdict is not None and got.verdict.accepted:
            accepted.append((counter, t))
        t += 0.02
    # a frame with a broken CRC is refused and changes nothing
    bad = bytearray(codec.encode(STATE, signals, counter=6, data_id=0x1180))
    bad[0] ^= 0xFF
    assert not vcu.on_frame(fid, False, bytes(bad), t).verdict.accepted  # type: ignore[union-attr]
    # another frame id is not a VCU_State at all
    assert vcu.on_frame(fid + 1, False, bytes(8), t).verdict is None
    snap = a.snapshot(t + 0.01)
    assert accepted, "the receiver accepts a stream in sequence once synchronised"
    counter, rx = accepted[-1]
    assert snap.vcu is not None and snap.vcu.speed_mps == float(counter) and snap.vcu_rx_s == rx


def test_the_digest_reads_back_equal_and_says_what_differs() -> None:
    a = InputAssembler(LASERS, _vcu())
    a.on_scan("front", _scan(0.1 + 0.2))  # a float whose decimal form is long
    a.on_fix(_fix(1 / 3))
    d = digest(a.snapshot(2 / 3))
    back = json.loads(json.dumps(d))
    assert back == d and back["scans"]["front"] == [0.1 + 0.2]
    other = dict(d, fix={**d["fix"], "host_time": 0.3333})
    (diff,) = digest_difference(d, other)
    assert diff.startswith("fix:")


def test_scans_with_other_ranges_are_other_inputs() -> None:
    """Two snapshots whose scans came at the same times but measured other ranges are not the
    same inputs: the digest keeps a digest of each scan's range bytes, and a NaN (a beam
    without a range) differs from a range too."""
    ranges = np.array([1.0, 2.0, np.nan])

    def snapshot_of(r: np.ndarray) -> dict[str, object]:
        a = InputAssembler(LASERS, _vcu())
        a.on_scan("front", Scan("lms2xx", 0.3, np.zeros(3), r, np.zeros(3, np.uint8)))
        return digest(a.snapshot(0.4))

    same = snapshot_of(ranges.copy())
    assert digest_difference(snapshot_of(ranges), same) == []
    assert json.loads(json.dumps(same)) == same
    for other in ([1.0, 2.001, np.nan], [1.0, 2.0, 3.0], [1.0, np.nan, np.nan]):
        d = snapshot_of(np.array(other))
        assert d["scans"] == same["scans"]  # the same receive times
        (diff,) = digest_difference(same, d)
        assert diff.startswith("scan_ranges:"), other
