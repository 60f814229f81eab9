"""The pose estimator on hand-made inputs: initialisation, heading from course only when moving,
fixes without a position, outages, late and repeated fixes, steps and relock, bad inputs, and
real receiver logs."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.config import load_section
from augv.core.errors import ConfigError
from augv.core.estimator import (
    EstimatorConfig,
    FixOutcome,
    PoseEstimator,
    course_to_heading,
    wrap_angle,
)
from augv.core.geodesy import LocalFrame
from augv.core.protocols.nmea import GpsFix, NmeaDecoder

FRAME = LocalFrame(1.3, 103.8)
DATA = Path(__file__).parent / "data" / "gps"


def fix(
    t: float,
    east: float | None = None,
    north: float | None = None,
    speed: float | None = None,
    course: float | None = None,
    time_us: int | None = None,
    valid: bool = True,
) -> GpsFix:
    lat = lon = None
    if east is not None and north is not None:
        la, lo, _ = FRAME.to_geodetic(east, north)
        lat, lon = float(la), float(lo)
    return GpsFix(
        host_time=t,
        time_us=(round(t * 1e6) if math.isfinite(t) else None) if time_us is None else time_us,
        date=None,
        valid=valid,
        mode=3 if valid else 1,
        lat=lat,
        lon=lon,
        hdop=1.2,
        speed_mps=speed,
        course_deg=course,
    )


def straight_east(
    est: PoseEstimator, t0: float, t1: float, speed: float, north: float = 0.0,
    gps: bool = True, offset: tuple[float, float] = (0.0, 0.0),
) -> list[FixOutcome]:
    """Exact inputs of a drive due east at ``speed`` (east = speed * t): VCU at 50 Hz, fixes at
    10 Hz (course 90: east), optionally offset."""
    outcomes = []
    for k in range(round(t0 * 50) + 1, round(t1 * 50) + 1):
        t = k / 50
        est.update_vcu(t, speed, 0.0)
        if gps and k % 5 == 0:
            f = fix(t, speed * t + offset[0], north + offset[1], speed=speed, course=90.0)
            outcomes.append(est.update_gps(f))
    return outcomes


def state(est: PoseEstimator) -> bytes:
    return est.x.tobytes() + est.P.tobytes()


def test_conventions() -> None:
    # course clockwise from north -> heading counter-clockwise from east
    assert course_to_heading(0.0) == pytest.approx(math.pi / 2)
    assert course_to_heading(90.0) == pytest.approx(0.0)
    assert course_to_heading(30.0) == pytest.approx(math.radians(60.0))
    assert course_to_heading(350.0) == pytest.approx(math.radians(100.0))
    assert course_to_heading(180.0) == pytest.approx(-math.pi / 2)
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_first_fix_initialises_and_a_moving_course_gives_the_heading() -> None:
    est = PoseEstimator(FRAME)
    assert not est.pose().initialised
    assert est.update_gps(fix(0.0, 12.0, -7.0)) is FixOutcome.INITIALISED
    p = est.pose()
    assert p.initialised and not p.heading_known
    assert (p.east_m, p.north_m) == pytest.approx((12.0, -7.0), abs=1e-6)
    # the position is as uncertain as the receiver's wander: 10 m CEP = 8.5 m per axis
    assert p.position_sigma_m == pytest.approx(math.hypot(10.0 / 1.1774, 0.5), rel=1e-3)
    est.update_vcu(0.1, 5.0, 0.0)
    est.update_gps(fix(0.1, 12.5, -7.0, speed=5.0, course=30.0))
    p = est.pose()
    assert p.heading_known
    assert math.degrees(p.heading_rad) == pytest.approx(60.0, abs=1e-6)


def test_course_counts_only_when_moving() -> None:
    rng = np.random.default_rng(1)
    est = PoseEstimator(FRAME)
    for k in range(100):  # parked: the receiver's course is noise
        t = k / 10
        est.update_vcu(t, 0.0, 0.0)
        est.update_gps(fix(t, 0.0, 0.0, speed=0.3, course=float(rng.uniform(0, 360))))
    assert not est.pose().heading_known
    est.set_heading(0.3, math.radians(1.0))
    for k in range(100, 400):
        t = k / 10
        est.update_vcu(t, 0.0, 0.0)
        est.update_gps(fix(t, 0.0, 0.0, speed=0.3, course=float(rng.uniform(0, 360))))
    assert est.pose().heading_rad == pytest.approx(0.3, abs=1e-9)
    assert est.stats["course_used"] == 0
    # the rule is what keeps it: with a course trusted at any speed the heading is lost
    loose = PoseEstimator(FRAME, EstimatorConfig(course_min_speed_mps=0.1))
    loose.set_heading(0.3, math.radians(1.0))
    for k in range(300):
        t = k / 10
        loose.update_vcu(t, 0.3, 0.0)
        loose.update_gps(fix(t, 0.0, 0.0, speed=0.3, course=float(rng.uniform(0, 360))))
    assert abs(wrap_angle(loose.pose().heading_rad - 0.3)) > math.radians(10)


def test_fixes_without_a_position_are_ignored() -> None:
    est = PoseEstimator(FRAME)
    est.update_gps(fix(0.0, 0.0, 0.0))
    before = state(est)
    nofix = [
        fix(0.0, valid=False),
        dataclasses.replace(fix(0.0, 5.0, 5.0), valid=False),
        dataclasses.replace(fix(0.0), lat=math.nan, lon=103.8),
        dataclasses.replace(fix(0.0), lat=95.0, lon=103.8),
        dataclasses.replace(fix(0.0), lat=1.3, lon=None),
    ]
    for f in nofix:
        assert est.update_gps(f) is FixOutcome.NO_POSITION
    assert state(est) == before
    assert est.stats["fix_no_position"] == len(nofix)
    fresh = PoseEstimator(FRAME)
    assert fresh.update_gps(fix(0.0, valid=False)) is FixOutcome.NO_POSITION
    assert not fresh.pose().initialised


def test_outage_grows_the_covariance_and_the_fix_after_it_is_used() -> None:
    est = PoseEstimator(FRAME)
    straight_east(est, 0.0, 20.0, 6.0)
    sigmas, sums = [], []
    for k in range(20 * 50 + 1, 50 * 50 + 1):  # 30 s without a fix
        est.update_vcu(k / 50, 6.0, 0.0)
        if k % 50 == 0:
            sigmas.append(est.pose().position_sigma_m)
            # what the next fix is expected to say: position + GPS bias
            sums.append(est.P[0, 0] + 2 * est.P[0, 5] + est.P[5, 5])
    assert all(b > a for a, b in itertools.pairwise(sums))
    assert sums[-1] > 20 * sums[0]
    assert sigmas[-1] > sigmas[0]
    assert est.pose().last_fix_s == pytest.approx(20.0)
    out = straight_east(est, 50.0, 55.0, 6.0)
    assert out[0] is FixOutcome.USED and set(out) == {FixOutcome.USED}
    assert est.pose().east_m == pytest.approx(6.0 * 55.0, abs=0.05)


def test_late_fixes_are_compensated_then_dropped() -> None:
    est = PoseEstimator(FRAME)
    est.update_gps(fix(0.0, 0.0, 0.0))
    est.update_vcu(0.02, 8.0, 0.0)
    est.update_gps(fix(0.02, 0.16, 0.0, speed=8.0, course=90.0))
    outcomes = []
    for k in range(2, 1000):
        t = k / 50
        est.update_vcu(t, 8.0, 0.0)
        if k % 5 == 0 and t > 0.3:
            tf = t - 0.3  # each fix arrives 0.3 s late: 2.4 m behind the vehicle
            outcomes.append(est.update_gps(fix(tf, 8.0 * tf, 0.0, speed=8.0, course=90.0)))
    assert set(outcomes) == {FixOutcome.USED}
    assert est.pose().east_m == pytest.approx(8.0 * 999 / 50, abs=0.05)
    assert est.update_gps(fix(est.t - 0.6, 0.0, 0.0)) is FixOutcome.LATE


def test_a_repeated_epoch_counts_once_and_its_refinement_adds_only_what_is_new() -> None:
    est = PoseEstimator(FRAME)
    est.update_gps(fix(0.0, 0.0, 0.0))
    est.update_vcu(0.1, 5.0, 0.0)
    first = fix(0.1, 0.5, 0.0)  # GGA only: no speed or course yet
    assert est.update_gps(first) is FixOutcome.USED
    before = state(est)
    assert est.update_gps(first) is FixOutcome.DUPLICATE
    assert state(est) == before
    refined = dataclasses.replace(first, speed_mps=5.0, course_deg=90.0, revision=1)
    assert est.update_gps(refined) is FixOutcome.DUPLICATE
    assert est.pose().heading_known and est.pose().heading_rad == pytest.approx(0.0)
    assert est.stats["fix_used"] == 1


def test_a_step_of_the_gps_is_absorbed_into_the_bias() -> None:
    est = PoseEstimator(FRAME)
    straight_east(est, 0.0, 30.0, 6.0)
    e0 = est.pose().east_m
    out = straight_east(est, 30.0, 36.0, 6.0, offset=(3.0, 4.0))  # a 5 m jump for 6 s
    assert out[0] is FixOutcome.ABSORBED and set(out[1:]) == {FixOutcome.USED}
    moved = abs(est.pose().east_m - (e0 + 36.0)) + abs(est.pose().north_m)
    assert moved < 0.3
    out = straight_east(est, 36.0, 40.0, 6.0)  # and back
    assert out[0] is FixOutcome.ABSORBED
    assert abs(est.pose().east_m - 6.0 * 40) < 0.3 and abs(est.pose().north_m) < 0.3


def test_a_single_wild_fix_barely_moves_the_estimate() -> None:
    est = PoseEstimator(FRAME)
    straight_east(est, 0.0, 30.0, 6.0)
    est.update_vcu(30.02, 6.0, 0.0)
    est.update_gps(fix(30.02, 6.0 * 30.02 + 30.0, 0.0, speed=6.0, course=90.0))
    straight_east(est, 30.02, 40.0, 6.0)
    p = est.pose()
    assert math.hypot(p.east_m - 240.0, p.north_m) < 0.5


def test_an_offset_too_large_for_the_wander_relocks_after_a_while() -> None:
    est = PoseEstimator(FRAME)
    straight_east(est, 0.0, 30.0, 6.0)
    out = straight_east(est, 30.0, 40.0, 6.0, offset=(0.0, 100.0))
    relock = out.index(FixOutcome.RELOCKED)
    assert set(out[:relock]) == {FixOutcome.REFUSED}
    assert relock / 10 == pytest.approx(3.0, abs=0.11)  # relock_after_s
    assert set(out[relock + 1 :]) == {FixOutcome.USED}
    assert est.pose().north_m == pytest.approx(100.0, abs=0.5)
    assert est.pose().heading_rad == pytest.approx(0.0, abs=1e-3)  # the heading is kept


def test_time_going_back_and_bad_values_are_ignored() -> None:
    est = PoseEstimator(FRAME)
    straight_east(est, 0.0, 5.0, 6.0)
    before = state(est)
    est.update_vcu(4.0, 6.0, 0.0)
    est.advance(3.0)
    est.update_vcu(math.nan, 6.0, 0.0)
    est.advance(math.inf)
    assert est.update_gps(fix(math.nan, 0.0, 0.0)) is FixOutcome.BAD_TIME
    est.set_heading(math.nan, 0.1)
    est.set_heading(0.0, -1.0)
    assert state(est) == before
    assert est.stats["time_backwards"] == 2
    est.update_vcu(5.02, math.nan, math.inf)
    est.update_vcu(5.04, 1e9, -1e9)
    p = est.pose()
    assert all(math.isfinite(v) for v in (p.east_m, p.north_m, p.heading_rad, p.speed_mps))
    assert est.stats["bad_speed"] == 2 and est.stats["bad_yaw_rate"] == 2


values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-50.0, 50.0),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324]),
)
ops = st.one_of(
    st.tuples(st.just("vcu"), st.floats(-1.0, 2.0), values, values),
    st.tuples(st.just("gps"), st.floats(-1.0, 2.0), values, values, values, values),
    st.tuples(st.just("advance"), st.floats(-1.0, 2.0)),
    st.tuples(st.just("heading"), values, values),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(ops, max_size=60))
def test_no_input_sequence_raises_or_breaks_the_state(sequence: list[tuple]) -> None:
    est = PoseEstimator(FRAME)
    t = 0.0
    for op in sequence:
        if op[0] == "heading":
            est.set_heading(op[1], op[2])
            continue
        t += op[1]  # time moves on, mostly forward, sometimes back
        if op[0] == "vcu":
            est.update_vcu(t, op[2], op[3])
        elif op[0] == "advance":
            est.advance(t)
        else:
            e, n, sp, co = op[2:]
            f = fix(t)
            if math.isfinite(e) and math.isfinite(n) and abs(e) < 1e6 and abs(n) < 1e6:
                f = fix(t, e, n)
            est.update_gps(dataclasses.replace(f, speed_mps=sp, course_deg=co))
    assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.P))
    assert np.allclose(est.P, est.P.T)
    assert np.linalg.eigvalsh(est.P).min() > -1e-6 * max(1.0, float(np.abs(est.P).max()))
    p = est.pose()
    assert -math.pi <= p.heading_rad < math.pi


@pytest.mark.parametrize("rear_axle_x_m", [-3.5, 0.0])
def test_the_front_axle_swings_out_about_the_rear_axle_in_a_turn(rear_axle_x_m: float) -> None:
    """Dead reckoning a quarter circle of the rear axle (20 m radius, 5 m/s, the VCU's speed is
    the rear axle's): the origin, the front axle 3.5 m ahead of it, moves sideways at the yaw
    rate times the wheelbase. Told where the rear axle is, the estimate ends where the front
    axle is; told nothing (0), it is off by the wheelbase along each axis."""
    wheelbase, radius, v = 3.5, 20.0, 5.0
    w = v / radius
    est = PoseEstimator(FRAME, dataclasses.replace(EstimatorConfig(), rear_axle_x_m=rear_axle_x_m))

    def front(t: float) -> tuple[float, float]:
        psi = w * t
        return (radius * math.sin(psi) + wheelbase * math.cos(psi),
                radius - radius * math.cos(psi) + wheelbase * math.sin(psi))

    est.update_gps(fix(0.0, *front(0.0)))
    est.set_heading(0.0, math.radians(0.1))
    end = round(math.pi / 2 / w * 50) / 50
    for k in range(1, round(end * 50) + 1):
        est.update_vcu(k / 50, v, math.degrees(w))
    est.advance(end)
    p = est.pose()
    assert p.heading_rad == pytest.approx(w * end, abs=1e-3)
    error = np.subtract((p.east_m, p.north_m), front(end))
    if rear_axle_x_m:
        assert np.hypot(*error) < 0.05, error
    else:
        np.testing.assert_allclose(error, (wheelbase, -wheelbase), atol=0.1)


@pytest.mark.parametrize("rear_axle_x_m", [-3.5, 0.0])
def test_the_course_on_a_turn_is_the_front_axles_direction_not_the_heading(
    rear_axle_x_m: float,
) -> None:
    """The same quarter circle with a fix every 0.1 s: the receiver at the front axle reports
    its course over ground, which on this turn points 9.9 deg out of the heading (the front
    axle's sideways speed, yaw rate times wheelbase, to its forward speed). Told where the rear
    axle is, the heading stays within half a degree; told nothing, the courses are refused
    until the heading restarts from one, out by that angle."""
    wheelbase, radius, v = 3.5, 20.0, 5.0
    w = v / radius
    slip = math.atan2(w * wheelbase, v)
    est = PoseEstimator(FRAME, dataclasses.replace(EstimatorConfig(), rear_axle_x_m=rear_axle_x_m))

    def front(t: float) -> tuple[float, float]:
        psi = w * t
        return (radius * math.sin(psi) + wheelbase * math.cos(psi),
                radius - radius * math.cos(psi) + wheelbase * math.sin(psi))

    est.update_gps(fix(0.0, *front(0.0)))
    est.set_heading(0.0, math.radians(0.5))
    errors = []
    for k in range(1, round(math.pi / 2 / w * 50) + 1):
        t = k / 50
        est.update_vcu(t, v, math.degrees(w))
        if k % 5 == 0:
            course = math.degrees(math.pi / 2 - (w * t + slip)) % 360.0
            est.update_gps(fix(t, *front(t), speed=math.hypot(v, w * wheelbase), course=course))
            if t > 2.0:
                errors.append(abs(wrap_angle(est.pose().heading_rad - w * t)))
    if rear_axle_x_m:
        assert max(errors) < math.radians(0.5)
    else:
        assert errors[-1] > 0.5 * slip


def test_config_from_toml_table() -> None:
    cfg = load_section(EstimatorConfig, {"gps_cep_m": 5.0, "antenna_x_m": -1.5}, "f [estimator]")
    assert cfg.gps_bias_sigma_m == pytest.approx(5.0 / 1.1774, rel=1e-4)
    with pytest.raises(ConfigError, match=r"'rear_axle_x_m' = 3\.5 .*from -20\.0 to 0\.0"):
        load_section(EstimatorConfig, {"rear_axle_x_m": 3.5}, "f [estimator]")
    with pytest.raises(ConfigError, match=r"'gate_chi2' = 0 .*from 1\.0 to 1000\.0"):
        load_section(EstimatorConfig, {"gate_chi2": 0}, "f [estimator]")
    with pytest.raises(ConfigError, match="unknown key 'cep'"):
        load_section(EstimatorConfig, {"cep": 10}, "f [estimator]")


def _decode_log(path: Path) -> list[GpsFix]:
    """The log's fixes stamped with the monotonic clock of a host that received them: it
    advances by the receiver's own time steps, and by a second where the receiver's time jumps
    back or stands still (spliced logs, resets); a refinement keeps its epoch's time."""
    dec = NmeaDecoder(comments=True)
    fixes = dec.feed(path.read_bytes(), 0.0) + dec.flush()
    out, host, last_us = [], 0.0, None
    for f in fixes:
        step = 1.0
        if f.revision > 0:
            step = 0.0
        elif f.time_us is not None and last_us is not None and 0 < f.time_us - last_us < 60e6:
            step = (f.time_us - last_us) / 1e6
        if f.time_us is not None:
            last_us = f.time_us
        host += step
        out.append(dataclasses.replace(f, host_time=host))
    return out


@pytest.mark.parametrize("name", sorted(p.name for p in DATA.glob("*.log")))
def test_real_receiver_logs_never_break_the_filter(name: str) -> None:
    fixes = _decode_log(DATA / name)
    valid = [f for f in fixes if f.valid]
    if not valid:
        pytest.skip(f"{name} holds no valid fix")
    est = PoseEstimator(LocalFrame(valid[0].lat, valid[0].lon))
    outcomes = [est.update_gps(f) for f in fixes]  # no VCU: the receiver's speed and course
    p = est.pose()
    assert p.initialised
    assert all(math.isfinite(v) for v in (p.east_m, p.north_m, p.heading_rad, p.speed_mps))
    assert np.all(np.isfinite(est.P))
    assert outcomes.count(FixOutcome.NO_POSITION) == len(fixes) - len(valid)
    # the receiver then reports standing at its last fix for 5 s: the estimate ends there (a
    # log that splices segments kilometres apart ends in a relock)
    last = valid[-1]
    for k in range(1, 11):
        us = (last.time_us or 0) + k * 500_000
        standing = dataclasses.replace(
            last, host_time=last.host_time + k / 2, time_us=us, speed_mps=0.0, revision=0
        )
        est.update_gps(standing)
    e, n, _ = est.frame.to_enu(last.lat, last.lon)
    p = est.pose()
    assert math.hypot(p.east_m - float(e), p.north_m - float(n)) < 5.0
