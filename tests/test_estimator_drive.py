"""The estimator on simulated drives: a kinematic vehicle on a 1 km loop at 5-8 m/s, the GPS
simulator's standalone-receiver errors (10 m CEP wander, +-5 m multipath jumps, outages) through
NMEA bytes and the real decoder, VCU speed and yaw rate with noise, scale error and bias.

Accuracy figures are printed (``pytest -s``) and recorded as test properties; the bounds are
what this noise allows: the wander itself cannot be removed, so the position error is of the
order of the CEP and judged against the receiver's own error on the same drive."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

import numpy as np
import pytest

from augv.core.estimator import EstimatorConfig, FixOutcome, PoseEstimator
from augv.core.waypoints import WaypointTracker
from drivers.sim.gps import GpsNoiseConfig, SimEpoch, _metres_per_degree
from tests.nav_drive import Truth, drive, follow_truth_route, loop_points, stats, wrap

LOOP = loop_points()
NO_JUMPS = GpsNoiseConfig(jump_rate_hz=0.0)


def jump(t0: float, duration: float, east: float, north: float) -> Callable[[SimEpoch], SimEpoch]:
    """An epoch filter that adds a step (metres) to the reported position for a while."""

    def f(ep: SimEpoch) -> SimEpoch:
        if t0 <= ep.t < t0 + duration:
            m_lat, m_lon = _metres_per_degree(ep.true_lat)
            return dataclasses.replace(
                ep, lat=ep.lat + north / m_lat, lon=ep.lon + east / m_lon, jumping=True
            )
        return ep

    return f


def test_accuracy_on_a_1_km_loop(record_property: pytest.RecordProperty) -> None:
    pos_all, head_all = [], []
    for seed in range(5):
        log, est, _ = drive(follow_truth_route(LOOP), 150.0, seed)
        pos, head = log.errors()
        raw = np.hypot(*np.array(log.gps_error).T)
        ps, hs, rs = stats(pos), stats(head), stats(raw)
        print(
            f"seed {seed}: position error m median {ps['median']:.2f} p95 {ps['p95']:.2f} "
            f"max {ps['max']:.2f} (receiver's own: median {rs['median']:.2f} p95 "
            f"{rs['p95']:.2f} max {rs['max']:.2f}); heading error deg median "
            f"{hs['median']:.2f} p95 {hs['p95']:.2f} max {hs['max']:.2f}; "
            f"driven {log.odometer_m:.0f} m"
        )
        # no worse than the receiver itself, whose wander it cannot remove
        assert ps["median"] <= 1.15 * rs["median"] + 1.0
        assert ps["max"] <= rs["max"] + 3.0
        assert est.stats["fix_used"] > 1000
        assert abs(est.pose().yaw_rate_bias_dps - 0.3) < 0.05  # the VCU's bias, learnt
        pos_all.append(pos)
        head_all.append(head)
    ps, hs = stats(np.concatenate(pos_all)), stats(np.concatenate(head_all))
    print(f"all: position {ps}, heading {hs}")
    for k, v in ps.items():
        record_property(f"position_error_{k}_m", round(v, 2))
    for k, v in hs.items():
        record_property(f"heading_error_{k}_deg", round(v, 2))
    assert ps["median"] < 15.0  # 10 m CEP
    # while moving the heading is good to a degree or two
    assert hs["median"] < 1.0 and hs["p95"] < 2.0 and hs["max"] < 5.0


@functools.cache
def _without_jumps(seed: int) -> dict[str, np.ndarray]:
    return drive(follow_truth_route(LOOP), 80.0, seed, noise=NO_JUMPS)[0].arrays()


@pytest.mark.parametrize("duration_s", [0.5, 6.0, 20.0])
def test_a_5_m_jump_moves_the_estimate_less_than_1_m(duration_s: float) -> None:
    # the same drive and the same wander with and without one jump: the difference of the
    # estimates is what the jump did
    for seed in range(3):
        b = _without_jumps(seed)
        a = 1.0 + 2.1 * seed
        step = jump(40.0, duration_s, 5.0 * math.cos(a), 5.0 * math.sin(a))
        jumped, est, _ = drive(follow_truth_route(LOOP), 80.0, seed, noise=NO_JUMPS,
                               epoch_filter=step)
        j = jumped.arrays()
        moved = np.hypot(j["e"] - b["e"], j["n"] - b["n"])
        print(f"seed {seed}, jump of {duration_s} s: the estimate moved {moved.max():.2f} m")
        assert moved.max() < 1.0
        assert est.stats["fix_absorbed"] >= 2  # the step and the step back were seen


def test_the_simulators_jumps_each_move_the_estimate_less_than_1_m() -> None:
    # jump_m = 0 draws the same random numbers: the same wander, jumps of size zero
    for seed in range(3):
        runs = [
            drive(follow_truth_route(LOOP), 150.0, seed, noise=GpsNoiseConfig(jump_m=m))[0]
            for m in (5.0, 0.0)
        ]
        a, b = runs[0].arrays(), runs[1].arrays()
        diff = np.stack([a["e"] - b["e"], a["n"] - b["n"]], axis=1)
        jumping = a["jumping"].astype(int)
        starts = np.flatnonzero(np.diff(jumping) == 1) + 1
        ends = np.flatnonzero(np.diff(jumping) == -1) + 1
        assert len(starts) >= 2
        for s in starts:
            e = ends[ends > s][0] if np.any(ends > s) else len(jumping) - 1
            after = min(e + 20, len(jumping) - 1)  # 2 s after the jump ended
            window = diff[s - 1 : after + 1] - diff[s - 1]
            moved = float(np.max(np.hypot(window[:, 0], window[:, 1])))
            print(f"seed {seed}: jump at {a['t'][s]:.1f} s for {(e - s) / 10:.1f} s "
                  f"moved the estimate {moved:.2f} m")
            assert moved < 1.0


def _nees(seeds: range, cfg: EstimatorConfig | None = None) -> tuple[float, float]:
    """Mean normalised estimation error squared (2 dof) and the share of samples inside the
    99 % ellipse, over 40 s drives."""
    nees, inside = [], []
    for seed in seeds:
        log, _, _ = drive(follow_truth_route(LOOP), 40.0, seed, est_cfg=cfg)
        a = log.arrays()
        err2 = (a["e"] - a["true_e"]) ** 2 + (a["n"] - a["true_n"]) ** 2
        x = err2 / a["sigma"] ** 2
        nees.append(x.mean())
        inside.append(np.mean(x < 9.21))
    return float(np.mean(nees)), float(np.mean(inside))


def test_the_covariance_is_honest() -> None:
    # mean 2 for an honest covariance
    nees, inside = _nees(range(100, 120))
    print(f"mean NEES {nees:.2f}, inside the 99 % ellipse {inside:.3f}")
    assert 1.0 < nees < 3.5
    assert inside > 0.9
    # the same filter told the wander decorrelates in a second (fixes nearly independent)
    # averages it away on paper: over-confident
    white, _ = _nees(range(100, 106), EstimatorConfig(gps_bias_time_constant_s=1.0))
    print(f"with a 1 s time constant: mean NEES {white:.1f}")
    assert white > 8.0


def _park_and_pivot(
    t: float, tr: Truth, est: PoseEstimator, trk: WaypointTracker | None
) -> tuple[float, float]:
    if t < 30:
        return 6.0, 0.0
    if t < 40:
        return 0.0, 0.0  # brake to a standstill
    if t < 46:
        return 0.0, math.radians(15.0)  # turn 90 degrees on the spot (tracks)
    if t < 70:
        return 0.0, 0.0
    if t < 72:
        return 1.0, 0.0  # creep
    return 6.0, 0.0


def _heading_errors(cfg: EstimatorConfig | None, seed: int) -> dict[str, float]:
    log, _, _ = drive(_park_and_pivot, 90.0, seed, est_cfg=cfg)
    a = log.arrays()
    err = np.degrees(np.abs(wrap(a["psi"] - a["true_psi"])))
    phases = {"drive": (5, 30), "stop": (30, 40), "pivot": (40, 46), "parked": (46, 70),
              "creep": (70, 72), "away": (72, 90)}
    return {k: float(err[(a["t"] >= lo) & (a["t"] < hi)].max()) for k, (lo, hi) in phases.items()}


def test_heading_holds_at_a_standstill_and_through_a_turn_on_the_spot() -> None:
    for seed in range(2):
        errs = _heading_errors(None, seed)
        print(f"seed {seed}: max heading error by phase (deg) "
              + ", ".join(f"{k} {v:.2f}" for k, v in errs.items()))
        assert max(errs.values()) < 3.0
    # the course-speed rule is what holds it: trusted at any speed, the receiver's course at a
    # standstill (noise) takes the heading away
    loose = _heading_errors(EstimatorConfig(course_min_speed_mps=0.05), 0)
    print("course trusted at any speed: " + ", ".join(f"{k} {v:.1f}" for k, v in loose.items()))
    assert max(loose["parked"], loose["creep"]) > 20.0


def test_an_outage_grows_the_covariance_and_the_estimate_recovers() -> None:
    def outage(ep: SimEpoch) -> SimEpoch:
        return dataclasses.replace(ep, has_fix=False) if 50.0 <= ep.t < 80.0 else ep

    log, est, _ = drive(follow_truth_route(LOOP), 110.0, 2, noise=NO_JUMPS, epoch_filter=outage)
    a = log.arrays()
    t, sigma = a["t"], a["sigma"]
    during = sigma[(t >= 50.5) & (t < 80.0)]
    assert np.all(np.diff(during) > 0)  # grows all through the outage
    assert during[-1] > during[0] + 0.5
    assert sigma[np.searchsorted(t, 85.0)] < during[-1]  # and shrinks when fixes return
    assert est.stats["fix_no_position"] >= 295
    assert FixOutcome.USED in log.outcomes[-200:]
    pos, _ = log.errors()
    raw = np.hypot(*np.array(log.gps_error).T)
    assert pos[t >= 80].max() < raw.max() + 3.0


def test_same_inputs_same_estimates_bit_for_bit() -> None:
    def run(seed: int) -> bytes:
        log, est, _ = drive(follow_truth_route(LOOP), 30.0, seed)
        return np.array(log.est, dtype=float).tobytes() + est.x.tobytes() + est.P.tobytes()

    assert run(4) == run(4)
    assert run(4) != run(5)
