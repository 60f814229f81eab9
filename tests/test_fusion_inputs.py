"""Fusion inputs: which scans are used, what is counted, bad inputs that must never raise, and
the dead-reckoning guards."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.config import GridConfig
from augv.core.costmap import Terrain
from augv.core.errors import InputError
from augv.core.fusion import (
    BeamCounts,
    FusionConfig,
    OdometryStatus,
    ScanStatus,
    StateConsumedError,
    fusion_update,
    new_fusion_state,
    sample_grid,
)
from augv.core.grid import Grid
from augv.core.mounts import default_scanners
from augv.core.protocols.scan import BeamReason, Scan
from tests.fusion_world import FRONT, Box, World, sensor_scan

CFG = FusionConfig()
SCANNERS = default_scanners()
GRID = Grid.from_config(GridConfig())
BOX_WORLD = World(boxes=[Box(9.0, 10.0, -0.5, 0.5, 1.0)])


def update(state, scans, now, speed=0.0, yaw_rate=0.0, cfg=CFG):
    return fusion_update(state, scans, speed_mps=speed, yaw_rate_rps=yaw_rate, now_s=now,
                         cfg=cfg, scanners=SCANNERS)


def box_scan(host_time: float) -> Scan:
    return sensor_scan(BOX_WORLD, FRONT, (0.0, 0.0, 0.0), host_time)


def test_scan_age_decides_whether_it_is_used() -> None:
    max_age = SCANNERS["front"].max_age_s
    state = new_fusion_state(CFG, GRID)
    state, report = update(state, {"front": box_scan(100.0 - max_age - 1e-6)}, 100.0)
    assert report.scans["front"].status is ScanStatus.STALE
    assert report.scans["front"].age_s == pytest.approx(max_age + 1e-6)
    assert report.scans["terrain"].status is ScanStatus.MISSING
    assert not (sample_grid(state, GRID) == Terrain.OBSTACLE).any(), "a stale scan is left out"
    state, report = update(state, {"front": box_scan(100.1 + 0.05)}, 100.1)
    assert report.scans["front"].status is ScanStatus.FUTURE
    assert not (sample_grid(state, GRID) == Terrain.OBSTACLE).any()
    state, report = update(state, {"front": box_scan(100.2 - max_age + 1e-6)}, 100.2)
    assert report.scans["front"].status is ScanStatus.USED, "just under max_age_s old is used"
    assert (sample_grid(state, GRID) == Terrain.OBSTACLE).sum() >= 4
    totals = state.totals["front"]
    assert (totals.stale, totals.future, totals.used) == (1, 1, 1)
    assert state.totals["terrain"].missing == 3


def test_a_scan_is_used_once() -> None:
    scan = box_scan(99.95)
    state = new_fusion_state(CFG, GRID)
    state, first = update(state, {"front": scan}, 100.0)
    state, again = update(state, {"front": scan}, 100.1)
    assert first.scans["front"].status is ScanStatus.USED
    assert again.scans["front"].status is ScanStatus.REPEATED
    assert state.totals["front"].repeated == 1


def test_scans_of_unknown_scanners_are_reported_and_ignored() -> None:
    state = new_fusion_state(CFG, GRID)
    state, report = update(state, {"rear": box_scan(99.95)}, 100.0)
    assert report.scans["rear"].status is ScanStatus.UNKNOWN
    assert not (sample_grid(state, GRID) == Terrain.OBSTACLE).any()


def _scan(angles, ranges, reasons, host_time=99.95) -> Scan:
    return Scan("test", host_time, angles, ranges, reasons)


GOOD_ANGLES = np.radians(np.linspace(-10.0, 10.0, 5))
VALID5 = np.zeros(5, np.uint8)


@pytest.mark.parametrize(
    ("scan", "needle"),
    [
        (_scan(GOOD_ANGLES, np.full(4, 5.0), VALID5), "4 ranges"),
        (_scan(GOOD_ANGLES, np.full(5, 5.0), np.zeros(6, np.uint8)), "6 reasons"),
        (_scan(GOOD_ANGLES.reshape(5, 1), np.full(5, 5.0), VALID5), "angles has shape"),
        (_scan(np.array([]), np.array([]), np.array([], np.uint8)), "0 beams"),
        (_scan(GOOD_ANGLES, np.array(["a"] * 5), VALID5), "ranges has dtype"),
        (_scan(GOOD_ANGLES, np.full(5, 5.0), np.full(5, 0.5)), "reasons has dtype"),
        (_scan(GOOD_ANGLES, None, VALID5), "ranges has shape"),
        (_scan(GOOD_ANGLES, [[1.0], [2.0, 3.0]], VALID5), "not a scan"),
        (_scan(GOOD_ANGLES, np.full(5, 5.0), VALID5, host_time=math.nan), "not finite"),
        ("not a scan", "not a scan"),
    ],
)
def test_malformed_scan_is_left_out_and_counted(scan: object, needle: str) -> None:
    state = new_fusion_state(CFG, GRID)
    state, report = update(state, {"front": scan}, 100.0)  # type: ignore[dict-item]
    assert report.scans["front"].status is ScanStatus.MALFORMED
    assert needle in report.scans["front"].reason
    assert state.totals["front"].malformed == 1
    assert (sample_grid(state, GRID) == Terrain.CROSS_COUNTRY).all()


def test_bad_beams_are_ignored_and_counted() -> None:
    angles = np.radians([-2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    ranges = np.array([math.nan, -1.0, math.inf, 1e21, 9.0, 0.2, 5.0, math.nan, math.nan, 9.0])
    reasons = np.array(
        [BeamReason.VALID] * 7 + [BeamReason.DAZZLE, BeamReason.NO_RETURN, 200], np.uint8
    )
    angles[6] = math.nan
    state = new_fusion_state(CFG, GRID)
    state, report = update(state, {"front": _scan(angles, ranges, reasons)}, 100.0)
    r = report.scans["front"]
    assert r.status is ScanStatus.USED and r.beams == 10
    # NaN, negative, inf, 1e21 with VALID; the NaN angle; reason code 200
    assert r.counts == BeamCounts(bad=6, unmeasured=1, near=1, no_return=1, obstacle=1)
    assert state.totals["front"].bad_beams == 6
    obstacle = sample_grid(state, GRID) == Terrain.OBSTACLE
    assert obstacle.sum() == 1, "only the one good return at 9 m marks"
    assert GRID.cell_of(0.8 + 9.0 * math.cos(math.radians(2.0)), 9.0 * math.sin(
        math.radians(2.0))) == tuple(np.argwhere(obstacle)[0])


finite_or_not = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -1.0, 1e21, -1e21, 5.0, 0.49, 30.0, 1e-300]),
)


@st.composite
def scans(draw) -> object:
    n = draw(st.integers(0, 40))
    m = draw(st.sampled_from([n, n, n, max(0, n - 1), n + 1]))
    angles = np.array(draw(st.lists(finite_or_not, min_size=n, max_size=n)), dtype=np.float64)
    ranges = np.array(draw(st.lists(finite_or_not, min_size=m, max_size=m)), dtype=np.float64)
    codes = np.array(draw(st.lists(st.integers(-5, 300), min_size=n, max_size=n)), np.int64)
    dtype = draw(st.sampled_from([np.int16, np.int64, np.uint8]))
    if dtype is np.uint8:
        codes = np.clip(codes, 0, 255)
    reasons = codes.astype(dtype) if draw(st.booleans()) else np.zeros(n, np.uint8)
    host = draw(st.one_of(st.floats(allow_nan=True), st.floats(99.0, 100.5)))
    return Scan("fuzz", host, angles, ranges, reasons)


@settings(max_examples=300, deadline=None)
@given(
    frames=st.lists(
        st.tuples(
            st.dictionaries(st.sampled_from(["front", "terrain", "rear"]), scans(), max_size=3),
            finite_or_not, finite_or_not, st.floats(-0.3, 0.8) | st.just(math.nan),
        ),
        min_size=1, max_size=4,
    )
)
def test_bad_inputs_never_raise(frames) -> None:
    state = new_fusion_state(CFG, GRID)
    now = 100.0
    for scans_, speed, yaw_rate, dt in frames:
        now = now + dt
        state, report = update(state, scans_, now, speed, yaw_rate)
        classes = sample_grid(state, GRID)
        assert classes.shape == GRID.shape and classes.dtype == np.uint8
        assert set(np.unique(classes)) <= {Terrain.CROSS_COUNTRY, Terrain.TRENCH,
                                          Terrain.OBSTACLE}
        for r in report.scans.values():
            if r.status is ScanStatus.USED:
                counted = sum(getattr(r.counts, f) for f in (
                    "bad", "unmeasured", "near", "no_return", "overhang", "obstacle", "ground",
                    "below_ground"))
                assert counted == r.beams
        if not math.isfinite(now):
            now = 100.0


def test_odometry_gap_clears_the_memory() -> None:
    state = new_fusion_state(CFG, GRID)
    state, report = update(state, {"front": box_scan(99.95)}, 100.0)
    assert report.odometry is OdometryStatus.FIRST
    assert (sample_grid(state, GRID) == Terrain.OBSTACLE).any()
    state, report = update(state, {}, 100.0 + CFG.max_odometry_gap_s)
    assert report.odometry is OdometryStatus.OK
    assert (sample_grid(state, GRID) == Terrain.OBSTACLE).any()
    state, report = update(state, {}, 100.0 + 2 * CFG.max_odometry_gap_s + 0.01)
    assert report.odometry is OdometryStatus.RESET and report.memory_reset
    assert (sample_grid(state, GRID) == Terrain.CROSS_COUNTRY).all()


def test_bad_speed_is_bridged_by_the_last_good_values_then_clears_the_memory() -> None:
    state = new_fusion_state(CFG, GRID)
    state, _ = update(state, {"front": box_scan(99.95)}, 100.0, speed=2.0)
    state, _ = update(state, {}, 100.1, speed=2.0)
    before = state.pose
    state, report = update(state, {}, 100.2, speed=math.nan)
    assert report.odometry is OdometryStatus.HELD
    assert state.pose.x_m == pytest.approx(before.x_m + 0.2)
    assert (sample_grid(state, GRID) == Terrain.OBSTACLE).any()
    for k in range(3, 10):
        state, report = update(state, {}, 100.0 + k / 10, speed=1e9, yaw_rate=0.0)
        if report.odometry is OdometryStatus.RESET:
            break
        assert report.odometry is OdometryStatus.HELD
    assert report.odometry is OdometryStatus.RESET
    assert 100.0 + k / 10 - 100.1 > CFG.max_odometry_gap_s
    assert (sample_grid(state, GRID) == Terrain.CROSS_COUNTRY).all()


@pytest.mark.parametrize("now", [99.0, math.nan, math.inf])
def test_time_going_back_or_not_finite_changes_nothing(now: float) -> None:
    state = new_fusion_state(CFG, GRID)
    state, _ = update(state, {"front": box_scan(99.95)}, 100.0, speed=1.0)
    before = sample_grid(state, GRID)
    state, report = update(state, {"front": box_scan(99.98)}, now, speed=1.0)
    expected = OdometryStatus.TIME_BACK if math.isfinite(now) else OdometryStatus.BAD_TIME
    assert report.odometry is expected and report.scans == {}
    assert state.time_s == 100.0
    np.testing.assert_array_equal(sample_grid(state, GRID), before)


def test_the_update_consumes_the_state() -> None:
    old = new_fusion_state(CFG, GRID)
    new, _ = update(old, {"front": box_scan(99.95)}, 100.0)
    with pytest.raises(StateConsumedError):
        sample_grid(old, GRID)
    with pytest.raises(StateConsumedError):
        update(old, {}, 100.1)
    kept = new.copy()
    newer, _ = update(new, {}, 100.1 + CFG.memory_s)  # ages everything out ... after a gap
    np.testing.assert_array_equal(sample_grid(kept, GRID) == Terrain.OBSTACLE,
                                  sample_grid(kept.copy(), GRID) == Terrain.OBSTACLE)
    assert (sample_grid(kept, GRID) == Terrain.OBSTACLE).any(), "the copy is its own"
    assert not (sample_grid(newer, GRID) == Terrain.OBSTACLE).any()


def test_a_state_for_another_map_size_is_refused() -> None:
    state = new_fusion_state(replace(CFG, map_cells=128))
    with pytest.raises(InputError, match="map"):
        update(state, {}, 100.0)
    update(state, {}, 100.0, cfg=replace(CFG, map_cells=128))  # not consumed by the refusal
