"""The simulated VCU's pure step, driven with deterministic time."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.protocols import e2e
from augv.core.protocols.can import COMMAND, STATE, CanCodec, VcuState
from augv.world.vcu import Frame, VcuConfig, VcuSimState, press_estop, release_estop, vcu_step
from drivers.can_bus import CanConfig

CODEC = CanCodec()
CAN = CanConfig(interface="virtual", channel="test")
CFG = VcuConfig(
    command_timeout_ms=300,
    safe_stop_decel_mps2=2.0,
    estop_decel_mps2=6.0,
    max_accel_mps2=1.0,
    resume_after_valid=3,
    state_period_ms=20,
)
TICK = 0.005
CMD_ID = CODEC.frame_id(COMMAND)


class Nav:
    """A navigation side that builds NAV_Command frames like VehicleLink does."""

    def __init__(self) -> None:
        self.counter = 15

    def frame(self, speed: float = 4.0, heading: float = 0.0, mode: str = "DRIVE") -> Frame:
        self.counter = e2e.next_counter(self.counter)
        data = CODEC.encode(
            COMMAND,
            {
                "Heading": heading,
                "Speed": speed,
                "Mode": mode,
                "StopReason": "NONE" if mode == "DRIVE" else "OPERATOR",
            },
            counter=self.counter,
            data_id=CAN.command_data_id,
        )
        return (CMD_ID, data)


class Bench:
    """Steps the VCU every 5 ms; a command source is asked for frames every 100 ms."""

    def __init__(self, cfg: VcuConfig = CFG) -> None:
        self.cfg = cfg
        self.state = VcuSimState(drive_mode=cfg.drive_mode)
        self.t = 0.0
        self.sent: list[tuple[float, Frame]] = []
        self._next_cmd = 0.0

    def run(self, seconds: float, source: Callable[[], list[Frame]] | None = None) -> None:
        end = self.t + seconds
        while self.t < end - 1e-9:
            frames: list[Frame] = []
            if source is not None and self.t >= self._next_cmd - 1e-9:
                frames = source()
                self._next_cmd = self.t + 0.1
            elif source is None:
                self._next_cmd = self.t
            self.state, out = vcu_step(self.cfg, CAN, CODEC, self.state, self.t, frames)
            self.sent.extend((self.t, f) for f in out)
            self.t = round(self.t + TICK, 9)

    def reported(self) -> VcuState:
        frame_id, data = self.sent[-1][1]
        decoded = CODEC.decode(frame_id, data)
        assert decoded is not None
        return VcuState.from_signals(decoded.signals)

    @property
    def speed(self) -> float:
        return self.state.vehicle.speed_mps


def driving_bench(speed: float = 4.0) -> tuple[Bench, Nav]:
    bench, nav = Bench(), Nav()
    bench.run(6.0, lambda: [nav.frame(speed)])
    assert bench.state.supervision == "TRACKING"
    return bench, nav


def test_reports_vcu_state_at_50_hz_with_valid_protection() -> None:
    bench = Bench()
    bench.run(1.0)
    frames = [f for _, f in bench.sent]
    assert len(frames) == 50
    assert {fid for fid, _ in frames} == {CODEC.frame_id(STATE)}
    times = [t for t, _ in bench.sent]
    assert all(math.isclose(b - a, 0.02, abs_tol=1e-9) for a, b in itertools.pairwise(times))
    check = e2e.CheckState()
    verdicts = []
    for _, data in frames:
        v, check = e2e.check(data, CAN.state_data_id, check, CAN.e2e_params())
        verdicts.append(v)
    sync = CAN.sync_frames
    assert verdicts[0] is e2e.Verdict.INITIAL
    assert set(verdicts[1 : 1 + sync]) == {e2e.Verdict.SYNCING}
    assert set(verdicts[1 + sync :]) == {e2e.Verdict.OK}
    s = bench.reported()
    assert (s.supervision, s.drive_mode, s.emergency_stop, s.speed_mps) == (
        "NO_COMMAND",
        "AUTO",
        False,
        0.0,
    )


def test_starts_only_after_enough_valid_commands_then_tracks_speed() -> None:
    bench, nav = Bench(), Nav()
    bench.run(0.1, lambda: [nav.frame()])  # initial frame: counter reference only
    bench.run(0.1 * CAN.sync_frames, lambda: [nav.frame()])  # in sequence, not yet trusted
    assert bench.state.supervision == "NO_COMMAND" and bench.speed == 0.0
    bench.run(0.1, lambda: [nav.frame()])
    assert bench.state.supervision == "RESUMING" and bench.speed == 0.0
    bench.run(0.1 * (CFG.resume_after_valid - 1), lambda: [nav.frame()])
    assert bench.state.supervision == "TRACKING"
    bench.run(2.0, lambda: [nav.frame()])
    assert 1.5 < bench.speed <= 2.2, "accelerating at about max_accel 1 m/s^2"
    bench.run(4.0, lambda: [nav.frame()])
    assert math.isclose(bench.speed, 4.0)
    assert math.isclose(bench.reported().speed_mps, 4.0)


def test_stops_after_300_ms_of_silence_at_the_safe_stop_deceleration() -> None:
    bench, _ = driving_bench()
    last_cmd = bench._next_cmd - 0.1
    bench.run(last_cmd + 0.3 - bench.t)  # up to exactly 300 ms after the last valid command
    assert bench.state.supervision == "TRACKING"
    assert math.isclose(bench.speed, 4.0)
    bench.run(0.01)
    assert bench.state.supervision == "SAFE_STOP"
    assert bench.state.count("safe_stops") == 1
    v0 = bench.speed
    bench.run(1.0)
    assert math.isclose(v0 - bench.speed, 2.0, abs_tol=0.011)
    bench.run(2.0)
    assert bench.speed == 0.0 and bench.reported().supervision == "SAFE_STOP"


def _corrupt(frame: Frame) -> Frame:
    frame_id, data = frame
    return frame_id, bytes((data[0], data[1], data[2] ^ 0x04)) + data[3:]


def test_stops_under_a_stream_of_bad_crc_frames() -> None:
    bench, nav = driving_bench()
    bench.run(0.5, lambda: [_corrupt(nav.frame())])
    assert bench.state.supervision == "SAFE_STOP"
    assert bench.state.count("crc_error") == 5
    bench.run(3.0, lambda: [_corrupt(nav.frame())])
    assert bench.speed == 0.0


def test_wrong_data_id_is_a_crc_error_and_stops() -> None:
    bench, nav = driving_bench()

    def masquerade() -> list[Frame]:
        fid, data = nav.frame()
        return [(fid, e2e.protect(data, CAN.status_data_id))]

    bench.run(0.5, masquerade)
    assert bench.state.supervision == "SAFE_STOP"
    assert bench.state.count("crc_error") == 5


def test_stops_when_the_counter_freezes() -> None:
    bench, nav = driving_bench()
    stuck = nav.frame()
    bench.run(3.0, lambda: [stuck])
    assert bench.state.supervision == "SAFE_STOP"
    # the first stuck frame still carries a new counter; then one repeat, then frozen
    assert bench.state.count("repeated") == 1 and bench.state.count("frozen") == 28
    assert bench.speed == 0.0


@pytest.mark.parametrize("fault", ["silence", "bad_crc", "frozen", "wrong_sequence"])
def test_drives_again_once_valid_commands_return(fault: str) -> None:
    bench, nav = driving_bench()
    stuck = nav.frame()

    def faulty() -> list[Frame]:
        if fault == "bad_crc":
            return [_corrupt(nav.frame())]
        if fault == "frozen":
            return [stuck]
        if fault == "wrong_sequence":
            nav.counter = (nav.counter + 4) % 16
            return [nav.frame()]
        return []

    bench.run(4.0, faulty)
    assert bench.state.supervision == "SAFE_STOP" and bench.speed == 0.0
    # A jump of the counter re-synchronises, and the frames after a re-synchronisation are not
    # trusted at once. With "wrong_sequence" the last faulty frame was the jump; after the
    # corrupt run (about 40 frames the VCU never saw) the first good frame is the jump.
    needed = {
        "silence": CFG.resume_after_valid,
        "frozen": CFG.resume_after_valid,
        "wrong_sequence": CAN.sync_frames + CFG.resume_after_valid,
        "bad_crc": 1 + CAN.sync_frames + CFG.resume_after_valid,
    }[fault]
    bench.run(0.1 * (needed - 1), lambda: [nav.frame()])
    assert bench.state.supervision in ("SAFE_STOP", "RESUMING")
    bench.run(0.1, lambda: [nav.frame()])
    assert bench.state.supervision == "TRACKING"
    bench.run(2.0, lambda: [nav.frame()])
    assert bench.speed > 1.0


def test_a_bad_frame_restarts_the_resume_count() -> None:
    bench, nav = driving_bench()
    bench.run(3.0)
    seq = iter([nav.frame(), nav.frame(), _corrupt(nav.frame()), nav.frame(), nav.frame()])
    bench.run(0.5, lambda: [next(seq)])
    assert bench.state.supervision == "RESUMING"
    assert bench.speed == 0.0
    bench.run(0.1, lambda: [nav.frame()])
    assert bench.state.supervision == "TRACKING"


def test_stop_command_brakes_while_tracking() -> None:
    bench, nav = driving_bench()
    bench.run(5.0, lambda: [nav.frame(mode="STOP", speed=0.0)])
    assert bench.state.supervision == "TRACKING" and bench.speed == 0.0


def test_emergency_stop_latches_ignores_commands_and_needs_a_fresh_stream() -> None:
    bench, nav = driving_bench()
    bench.state = press_estop(bench.state)
    bench.run(0.5, lambda: [nav.frame()])
    assert math.isclose(bench.speed, 4.0 - 6.0 * 0.5, abs_tol=0.01)
    assert bench.reported().emergency_stop
    bench.run(2.0, lambda: [nav.frame()])
    assert bench.speed == 0.0 and bench.state.count("ignored") >= 20
    bench.state = release_estop(bench.state)
    assert bench.state.supervision == "SAFE_STOP"
    bench.run(0.1, lambda: [nav.frame()])
    assert not bench.reported().emergency_stop
    bench.run(2.0, lambda: [nav.frame()])
    assert bench.state.supervision == "TRACKING" and bench.speed > 1.0


def test_heading_command_turns_the_vehicle_to_the_left() -> None:
    bench, nav = driving_bench()
    bench.run(3.0, lambda: [nav.frame(heading=25.0)])
    s = bench.reported()
    assert s.steering_deg > 5.0 and s.yaw_rate_dps > 5.0
    assert bench.state.vehicle.yaw_rad > 0.3


def test_manual_mode_ignores_commands() -> None:
    bench, nav = Bench(VcuConfig(drive_mode="MANUAL")), Nav()
    bench.run(3.0, lambda: [nav.frame()])
    assert bench.speed == 0.0 and bench.reported().drive_mode == "MANUAL"
    # 30 commands: the first sets the counter reference, the next sync_frames are syncing
    assert bench.state.count("ignored") == 30 - 1 - CAN.sync_frames


def test_the_step_is_deterministic() -> None:
    def session() -> list[tuple[float, Frame]]:
        bench, nav = Bench(), Nav()
        bench.run(2.0, lambda: [nav.frame(heading=10.0)])
        bench.run(0.5)
        bench.run(1.0, lambda: [nav.frame(speed=2.0)])
        return bench.sent

    assert session() == session()


def test_a_late_step_never_bursts_state_frames() -> None:
    state, out = vcu_step(CFG, CAN, CODEC, VcuSimState(), 10.0, [])
    assert len(out) == 1
    state, out = vcu_step(CFG, CAN, CODEC, state, 10.5, [])  # 25 periods late
    assert len(out) == 1
    state, out = vcu_step(CFG, CAN, CODEC, state, 10.51, [])
    assert out == []
    state, out = vcu_step(CFG, CAN, CODEC, state, 10.52, [])
    assert len(out) == 1


@settings(max_examples=120, deadline=None)
@given(
    slots=st.lists(
        st.sampled_from(
            ["valid", "valid", "valid", "corrupt", "repeat", "none", "jump", "masquerade"]
        ),
        min_size=10,
        max_size=40,
    )
)
@pytest.mark.slow
def test_safety_invariant_without_fresh_valid_commands(slots: list[str]) -> None:
    """Whatever arrives: if no intact frame with a new counter was sent in the last 300 ms, the
    VCU is not tracking and the vehicle does not speed up. (One-sided: the VCU may be stricter.)
    """
    cfg = VcuConfig(max_accel_mps2=3.0, resume_after_valid=2)
    nav = Nav()
    state = VcuSimState()
    last: Frame | None = None
    last_fresh: float | None = None
    t, dt = 0.0, 0.01
    prev_speed = 0.0
    for slot in slots:
        frames: list[Frame] = []
        if slot in ("valid", "jump"):
            if slot == "jump":
                nav.counter = (nav.counter + 5) % 16
            last = nav.frame(speed=8.0)
            frames, last_fresh = [last], t
        elif slot == "corrupt":
            frames = [_corrupt(nav.frame(speed=8.0))]
        elif slot == "masquerade":
            fid, data = nav.frame(speed=8.0)
            frames = [(fid, e2e.protect(data, CAN.state_data_id))]
        elif slot == "repeat" and last is not None:
            frames = [last]
        for k in range(10):
            state, _ = vcu_step(cfg, CAN, CODEC, state, t, frames if k == 0 else [])
            silent = last_fresh is None or t - last_fresh > 0.3 + 1e-9
            if silent:
                assert state.supervision != "TRACKING", (slot, t, last_fresh)
                assert state.vehicle.speed_mps <= prev_speed + 1e-12
            prev_speed = state.vehicle.speed_mps
            t = round(t + dt, 9)


@pytest.mark.parametrize("ring", [2, 3, 4])
def test_a_sender_replaying_a_ring_of_old_commands_is_stopped(ring: int) -> None:
    bench, nav = driving_bench()
    frames = itertools.cycle([nav.frame() for _ in range(ring)])
    bench.run(10.0, lambda: [next(frames)])
    assert bench.state.supervision == "SAFE_STOP" and bench.speed == 0.0
    assert bench.state.count("wrong_sequence") >= 10


def test_emergency_stop_reports_safe_stop_at_once() -> None:
    bench, nav = driving_bench()
    bench.state = press_estop(bench.state)
    bench.run(0.02, lambda: [nav.frame()])
    s = bench.reported()
    assert s.emergency_stop and s.supervision == "SAFE_STOP"
