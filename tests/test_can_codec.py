"""The DBC and the strict codec: every signal over its whole range, out-of-range refused."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.frame import StopReason
from augv.core.protocols import e2e
from augv.core.protocols.can import COMMAND, PROTECTED, STATE, STATUS, CanCodec, CanEncodeError
from drivers.can_bus import CanConfig

CODEC = CanCodec()
IDS = CanConfig().data_ids()
MESSAGES = {m.name: m for m in CODEC.db.messages}


def test_dbc_describes_the_contract() -> None:
    assert (CODEC.frame_id(COMMAND), CODEC.frame_id(STATE), CODEC.frame_id(STATUS)) == (
        0x200,
        0x180,
        0x300,
    )
    cycle = {m.name: m.cycle_time for m in CODEC.db.messages}
    assert cycle == {COMMAND: 100, STATE: 20, STATUS: 1000}
    cmd = MESSAGES[COMMAND]
    reasons = {str(v) for v in cmd.get_signal_by_name("StopReason").choices.values()}
    assert {
        "STALE_GPS",
        "STALE_LASER",
        "STALE_VEHICLE_STATE",
        "NO_PATH",
        "ARRIVED",
        "OVERRUN",
        "SHUTDOWN",
        "OPERATOR",
    } <= reasons
    # the frame's reasons are exactly the DBC's value table: none the codec would refuse
    assert {r.value for r in StopReason} == reasons
    assert cmd.get_signal_by_name("Heading").unit == "deg"
    assert cmd.get_signal_by_name("Speed").unit == "m/s"
    for name in PROTECTED:
        m = MESSAGES[name]
        assert m.length == 8 and not m.is_extended_frame
        crc, ctr = m.get_signal_by_name("CRC"), m.get_signal_by_name("AliveCounter")
        assert (crc.start, crc.length, ctr.start, ctr.length) == (0, 8, 8, 4)


def test_every_dbc_range_fits_its_raw_bits() -> None:
    """A value inside the DBC range can never wrap on the bus."""
    for m in CODEC.db.messages:
        for s in m.signals:
            lo_raw = -(2 ** (s.length - 1)) if s.is_signed else 0
            hi_raw = 2 ** (s.length - 1) - 1 if s.is_signed else 2**s.length - 1
            lo = lo_raw * s.scale + s.offset
            hi = hi_raw * s.scale + s.offset
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)
            assert lo <= s.minimum and s.maximum <= hi, (m.name, s.name)


def _choices(name: str, signal: str) -> list[str]:
    return [str(v) for v in MESSAGES[name].get_signal_by_name(signal).choices.values()]


def _values(name: str) -> st.SearchStrategy[dict[str, float | str]]:
    parts: dict[str, st.SearchStrategy[float | str]] = {}
    for s in MESSAGES[name].signals:
        if s.name in ("CRC", "AliveCounter"):
            continue
        if s.choices:
            parts[s.name] = st.sampled_from(_choices(name, s.name))
        elif s.scale == 1:
            parts[s.name] = st.integers(int(s.minimum), int(s.maximum))
        else:
            parts[s.name] = st.floats(s.minimum, s.maximum, allow_nan=False)
    return st.fixed_dictionaries(parts)


def _assert_round_trip(name: str, values: dict[str, float | str], counter: int) -> None:
    data = CODEC.encode(name, values, counter=counter, data_id=IDS[name])
    assert len(data) == 8
    assert data[0] == e2e.frame_crc(IDS[name], data)
    assert e2e.counter_of(data) == counter
    decoded = CODEC.decode(CODEC.frame_id(name), data)
    assert decoded is not None and decoded.name == name and decoded.out_of_range == ()
    assert decoded.signals["AliveCounter"] == counter
    for key, v in values.items():
        got = decoded.signals[key]
        if isinstance(v, str):
            assert got == v
        else:
            scale = MESSAGES[name].get_signal_by_name(key).scale
            assert math.isclose(got, v, abs_tol=scale / 2 + 1e-9), (key, v, got)


@pytest.mark.parametrize("name", PROTECTED)
@settings(max_examples=200, deadline=None)
@given(data=st.data(), counter=st.integers(0, 15))
def test_round_trip_over_the_whole_range(name: str, data: st.DataObject, counter: int) -> None:
    _assert_round_trip(name, data.draw(_values(name)), counter)


@pytest.mark.parametrize("name", PROTECTED)
def test_round_trip_at_every_range_limit(name: str) -> None:
    for end in ("minimum", "maximum"):
        values: dict[str, float | str] = {}
        for s in MESSAGES[name].signals:
            if s.name in ("CRC", "AliveCounter"):
                continue
            choices = _choices(name, s.name) if s.choices else None
            if choices:
                values[s.name] = choices[0] if end == "minimum" else choices[-1]
            else:
                values[s.name] = getattr(s, end)
        _assert_round_trip(name, values, 0 if end == "minimum" else 15)


def _command(**over: float | str) -> dict[str, float | str]:
    base: dict[str, float | str] = {
        "Heading": 0.0,
        "Speed": 1.0,
        "Mode": "DRIVE",
        "StopReason": "NONE",
    }
    base.update(over)
    return base


@pytest.mark.parametrize(
    ("over", "needle"),
    [
        ({"Heading": 180.001}, "-180 to 180 deg"),
        ({"Heading": -180.5}, "-180 to 180 deg"),
        ({"Speed": -0.01}, "0 to 30 m/s"),
        ({"Speed": 30.01}, "0 to 30 m/s"),
        ({"Speed": math.nan}, "not finite"),
        ({"Heading": math.inf}, "not finite"),
        ({"Mode": "REVERSE"}, "'STOP', 'DRIVE'"),
        ({"Mode": 2}, "one of [0, 1]"),
        ({"StopReason": "TIRED"}, "allowed is one of"),
        ({"StopReason": 17}, "allowed is one of"),
        ({"Speed": "fast"}, "not a number"),
        ({"Speed": True}, "not a number"),
    ],
)
def test_out_of_range_is_refused_at_encode(over: dict[str, float | str], needle: str) -> None:
    with pytest.raises(CanEncodeError) as exc:
        CODEC.encode(COMMAND, _command(**over), counter=0, data_id=IDS[COMMAND])
    assert needle in str(exc.value)


def test_missing_unknown_and_unprotected_use_are_refused() -> None:
    values = _command()
    del values["Speed"]
    with pytest.raises(CanEncodeError, match="Speed missing"):
        CODEC.encode(COMMAND, values, counter=0, data_id=IDS[COMMAND])
    with pytest.raises(CanEncodeError, match="unknown signal"):
        CODEC.encode(COMMAND, _command(Speedd=1.0), counter=0, data_id=IDS[COMMAND])
    with pytest.raises(CanEncodeError, match="counter and data ID"):
        CODEC.encode(COMMAND, _command())


@pytest.mark.parametrize("name", PROTECTED)
def test_every_counter_value_rounds_trip(name: str) -> None:
    for counter in range(16):
        sample: dict[str, float | str] = {}
        for s in MESSAGES[name].signals:
            if s.name not in ("CRC", "AliveCounter"):
                sample[s.name] = _choices(name, s.name)[0] if s.choices else s.minimum
        data = CODEC.encode(name, sample, counter=counter, data_id=IDS[name])
        assert e2e.counter_of(data) == counter


def test_candump_payload_decodes() -> None:
    """``200#0011223344556677`` from a can-utils line: a NAV_Command whose speed is outside the
    contract and whose CRC is not the one for the command's data ID."""
    data = bytes.fromhex("0011223344556677")
    d = CODEC.decode(0x200, data)
    assert d is not None and d.name == COMMAND
    assert d.signals["AliveCounter"] == 1 and d.signals["Mode"] == "DRIVE"
    assert math.isclose(d.signals["Heading"], 0x3322 * 0.01)
    assert math.isclose(d.signals["Speed"], 0x5544 * 0.01)
    assert d.signals["StopReason"] == 0x66  # no name in the value table
    assert d.out_of_range == ("Speed", "StopReason")
    assert e2e.check(data, IDS[COMMAND], e2e.CheckState(), e2e.E2EParams())[0] is (
        e2e.Verdict.CRC_ERROR
    )


@settings(max_examples=300, deadline=None)
@given(frame_id=st.sampled_from([0x180, 0x200, 0x300, 0x123]), data=st.binary(max_size=8))
def test_decode_never_raises(frame_id: int, data: bytes) -> None:
    d = CODEC.decode(frame_id, data)
    if frame_id == 0x123 or len(data) != 8:
        assert d is None
    else:
        assert d is not None


def test_whole_number_signals_refuse_fractions() -> None:
    codec = CanCodec()
    good = {"GpsFixQuality": 1, "GpsHealth": "OK", "Laser1Health": "OK", "Laser2Health": "OK",
            "VehicleStateHealth": "OK", "RoadHealth": "OK", "FrameOverruns": 2, "CanRejects": 0}
    codec.encode("NAV_Status", good, counter=3, data_id=0x1300)
    with pytest.raises(CanEncodeError, match="whole number"):
        codec.encode("NAV_Status", {**good, "FrameOverruns": 1.5}, counter=3, data_id=0x1300)
    with pytest.raises(CanEncodeError, match="whole number"):
        codec.encode("NAV_Status", good, counter=3.5, data_id=0x1300)  # type: ignore[arg-type]


def test_vcu_state_uses_all_64_bits_and_echoes_the_command_counter() -> None:
    """SteeringAngle in 12 bits at 0.025 deg (the +-45 deg contract inside +-51.2), the 4-bit
    CommandEcho in the bits that freed; the example frame of docs/can.md."""
    m = MESSAGES[STATE]
    layout = {s.name: (s.start, s.length, s.scale) for s in m.signals}
    assert layout["SteeringAngle"] == (48, 12, 0.025) and layout["CommandEcho"] == (60, 4, 1)
    assert sum(s.length for s in m.signals) == 64
    steer = m.get_signal_by_name("SteeringAngle")
    assert (steer.minimum, steer.maximum) == (-45, 45) and steer.is_signed
    signals = {"DriveMode": "AUTO", "EmergencyStop": "OFF", "Supervision": "TRACKING",
               "Speed": 2.5, "YawRate": -3.2, "SteeringAngle": -4.0, "CommandEcho": 7}
    data = CODEC.encode(STATE, signals, counter=1, data_id=IDS[STATE])
    assert data.hex(" ").upper() == "67 51 FA 00 C0 FE 60 7F"
    for echo in range(16):
        for angle in (-45.0, -0.025, 0.0, 12.35, 45.0):
            got = CODEC.decode(CODEC.frame_id(STATE), CODEC.encode(
                STATE, {**signals, "CommandEcho": echo, "SteeringAngle": angle}, counter=3,
                data_id=IDS[STATE]))
            assert got is not None and got.signals["CommandEcho"] == echo
            assert math.isclose(got.signals["SteeringAngle"], angle, abs_tol=1e-9)
    with pytest.raises(CanEncodeError, match="CommandEcho"):
        CODEC.encode(STATE, {**signals, "CommandEcho": 16}, counter=1, data_id=IDS[STATE])
