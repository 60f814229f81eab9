"""A VCU_State stream that is in sequence but not about now: replayed, or a transmitter that
repeats its buffer. ``CommandEcho`` ties each state to the commands sent; a state that answers
none is not taken, and the vehicle state goes STALE (STOP ``STALE_VEHICLE_STATE``).

The pure rule (:class:`augv.core.inputs.VcuStateInput`), the simulated VCU's echo, the fast
loop, and the real ``augv run`` fed a loop of 96 recorded VCU_State frames (six counter cycles:
the E2E check sees every wrap in sequence) while the VCU is stopped."""

from __future__ import annotations

from pathlib import Path

import pytest

from augv.core.inputs import VcuStateInput
from augv.core.protocols import e2e
from augv.core.protocols.can import COMMAND, STATE, CanCodec
from augv.world.vcu import VcuConfig, VcuSimState, vcu_step
from drivers.can_bus import CanConfig

CODEC = CanCodec()
CAN = CanConfig()
STATE_ID, COMMAND_ID = CODEC.frame_id(STATE), CODEC.frame_id(COMMAND)
LATENCY = CAN.echo_latency_ms / 1000.0


def _input() -> VcuStateInput:
    return VcuStateInput(CODEC, CAN.state_data_id, CAN.e2e_params(),
                         CAN.state_timeout_ms / 1000.0, echo_latency_s=LATENCY)


def _state(counter: int, echo: int) -> bytes:
    return CODEC.encode(STATE, {"DriveMode": "AUTO", "EmergencyStop": "OFF",
                                "Supervision": "TRACKING", "Speed": 1.0, "YawRate": 0.0,
                                "SteeringAngle": 0.0, "CommandEcho": echo},
                        counter=counter, data_id=CAN.state_data_id)


def _command(counter: int) -> bytes:
    return CODEC.encode(COMMAND, {"Mode": "STOP", "Heading": 0.0, "Speed": 0.0,
                                  "StopReason": "STARTUP"},
                        counter=counter, data_id=CAN.command_data_id)


def test_a_state_answers_the_newest_command_or_the_one_before_within_the_latency() -> None:
    v = _input()
    t = 10.0
    for k in range(5):  # synchronise the receiver (initial, syncing x3), echo what was sent
        v.on_sent(COMMAND_ID, _command(k), t - 0.1 + 0.02 * k)
        v.on_frame(STATE_ID, False, _state(k, k), t + 0.02 * k)
    assert v.latest is not None and v.latest_rx == t + 0.08
    v.on_sent(COMMAND_ID, _command(5), t + 0.09)
    # the VCU has not had command 5 yet: echo 4 is fine for echo_latency_s, then stale
    assert v.answers(4, t + 0.09 + LATENCY - 1e-6) and not v.answers(4, t + 0.09 + LATENCY + 1e-3)
    assert v.answers(5, t + 0.095) and not v.answers(3, t + 0.095) and not v.answers(6, t + 0.1)
    # a state received before command 5 was sent is judged against the commands before it
    assert v.answers(4, t + 0.085) and not v.answers(5, t + 0.085)
    got = v.on_frame(STATE_ID, False, _state(5, 2), t + 0.1)
    assert got.verdict is e2e.Verdict.OK and got.echo_stale and v.latest_rx == t + 0.08
    assert v.counts["echo_stale"] == 1
    # before any command nothing answers
    fresh = _input()
    assert not fresh.answers(15, 1.0) and not fresh.answers(0, 1.0)


def test_the_simulated_vcu_echoes_what_it_accepted() -> None:
    cfg, state = VcuConfig(), VcuSimState()
    t, echoes = 0.0, []
    for k in range(12):
        state, out = vcu_step(cfg, CAN, CODEC, state, t, [(COMMAND_ID, _command(k % 16))])
        for frame_id, data in out:
            d = CODEC.decode(frame_id, data)
            assert d is not None
            echoes.append((k, int(d.signals["CommandEcho"])))
        t += 0.1
    # initial and three syncing commands are not accepted: 15 until the fifth, then each one
    assert echoes[:4] == [(k, 15) for k in range(4)]
    assert echoes[4:] == [(k, k) for k in range(4, 12)]


def test_a_looped_recording_is_refused_by_the_fast_loop_echo_rule() -> None:
    """Frames recorded from a VCU following commands, looped back into the receiver while the
    commands go on: in sequence for the E2E check, refused by the echo."""
    cfg, sim = VcuConfig(), VcuSimState()
    v = _input()
    recorded: list[bytes] = []
    t, counter = 0.0, 0
    for tick in range(400):  # 2 s at the VCU's 5 ms tick, a command every 100 ms
        inbox = []
        if tick % 20 == 0:
            data = _command(counter)
            inbox.append((COMMAND_ID, data))
            v.on_sent(COMMAND_ID, data, t)
            counter = (counter + 1) % 16
        sim, out = vcu_step(cfg, CAN, CODEC, sim, t + 0.001, inbox)
        for frame_id, data in out:
            v.on_frame(frame_id, False, data, t + 0.002)
            recorded.append(data)
        t += 0.005
    assert v.latest_rx is not None and t - v.latest_rx < 0.03  # the live stream is taken
    loop = recorded[-96:]  # six counter cycles: seamless for the E2E check at every wrap
    taken_before = v.latest_rx
    for k in range(3 * len(loop)):
        if k % 5 == 0:
            v.on_sent(COMMAND_ID, _command(counter), t)
            counter = (counter + 1) % 16
        got = v.on_frame(STATE_ID, False, loop[k % len(loop)], t + 0.002)
        assert got.verdict is not None
        t += 0.02
    assert v.latest_rx == taken_before, "no replayed state was taken"
    assert v.counts["echo_stale"] > 200 and v.receiver.counts["ok"] > 250


# --- the real process ---------------------------------------------------------------------------


@pytest.mark.slow
def test_augv_run_refuses_a_looped_recording_of_vcu_states(tmp_path: Path) -> None:
    from tests.faults.harness import assert_fault, run_faults

    verdict = run_faults(tmp_path, ["vcu_replay"])
    (fault,) = verdict["faults"]
    assert_fault(fault, "STALE_VEHICLE_STATE")
