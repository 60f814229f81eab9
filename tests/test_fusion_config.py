"""Scanner mounts against scipy's rotations, and the fusion configuration sections."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from augv.core.config import GridConfig, load_section
from augv.core.errors import ConfigError
from augv.core.fusion import FusionConfig
from augv.core.grid import Grid
from augv.core.mounts import (
    MountPose,
    ScannerConfig,
    default_scanners,
    load_scanners,
    scan_points,
)
from augv.core.protocols.scan import BeamReason, Scan

angle = st.floats(-89.0, 89.0)


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-5, 5), y=st.floats(-5, 5), z=st.floats(0.1, 5), roll=angle, pitch=angle,
    yaw=st.floats(-180, 180), seed=st.integers(0, 2**32 - 1),
)
def test_scan_points_match_scipy_rotations(x, y, z, roll, pitch, yaw, seed) -> None:
    mount = MountPose(x, y, z, roll, pitch, yaw)
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(-math.pi, math.pi, 50))
    ranges = rng.uniform(0.0, 40.0, 50)
    scan = Scan("t", 0.0, angles, ranges, np.zeros(50, np.uint8))
    # extrinsic x, then y, then z: the same fixed-axis roll, pitch, yaw
    rot = Rotation.from_euler("xyz", [roll, pitch, yaw], degrees=True)
    beams = np.stack([np.cos(angles), np.sin(angles), np.zeros(50)], axis=1) * ranges[:, None]
    expected = rot.apply(beams) + np.array([x, y, z])
    np.testing.assert_allclose(scan_points(scan, mount), expected, atol=1e-9)


def test_mount_angle_conventions() -> None:
    scan = Scan("t", 0.0, np.array([0.0]), np.array([1.0]), np.zeros(1, np.uint8))
    assert scan_points(scan, MountPose(z_m=2.0, pitch_deg=30.0))[0, 2] == pytest.approx(1.5)
    left = scan_points(scan, MountPose(z_m=1.0, yaw_deg=90.0))[0]
    np.testing.assert_allclose(left, [0.0, 1.0, 1.0], atol=1e-12)
    side = Scan("t", 0.0, np.array([math.pi / 2]), np.array([1.0]), np.zeros(1, np.uint8))
    raised = scan_points(side, MountPose(z_m=1.0, roll_deg=30.0))[0]
    assert raised[2] == pytest.approx(1.5), "a positive roll raises the left side"


def test_scan_points_are_nan_where_there_is_no_return() -> None:
    scan = Scan("t", 0.0, np.array([0.0, 0.1]), np.array([np.nan, 2.0]),
                np.array([BeamReason.NO_RETURN, BeamReason.VALID], np.uint8))
    pts = scan_points(scan, MountPose())
    assert np.isnan(pts[0]).all() and np.isfinite(pts[1]).all()


def test_default_pair_is_the_papers() -> None:
    scanners = default_scanners()
    assert set(scanners) == {"front", "terrain"}
    front, terrain = scanners["front"].mount, scanners["terrain"].mount
    assert front.pitch_deg == 0.0 and front.z_m == pytest.approx(0.5)
    # the pitched line meets flat ground ahead of the axle, inside the grid (which starts at 3 m)
    meets = terrain.x_m + terrain.z_m / math.tan(math.radians(terrain.pitch_deg))
    assert 3.0 < meets < 8.0
    assert scanners["front"].range_max_m >= math.hypot(18.0 - front.x_m, 7.5), "the far corners"


def test_sections_load_with_load_section() -> None:
    cfg = load_section(FusionConfig, {"memory_s": 5, "map_cells": 512}, "augv.toml [fusion]")
    assert cfg.memory_s == 5.0 and cfg.map_cells == 512
    sc = load_section(
        ScannerConfig, {"mount": {"z_m": 1.2, "pitch_deg": 12.5}, "range_max_m": 25},
        "augv.toml [scanners.left]",
    )
    assert sc.mount == MountPose(z_m=1.2, pitch_deg=12.5) and sc.range_max_m == 25.0


@pytest.mark.parametrize(
    ("cls", "table", "needle"),
    [
        (FusionConfig, {"memory_s": -1}, "key 'memory_s' = -1"),
        (FusionConfig, {"map_cells": 300}, "key 'map_cells' = 300 is invalid: allowed is one of"),
        (FusionConfig, {"memory": 5}, "unknown key 'memory'"),
        (FusionConfig, {"obstacle_height_m": 1.0, "clearance_height_m": 0.5},
         "key 'clearance_height_m' = 0.5"),
        (ScannerConfig, {}, "missing required key 'mount'"),
        (ScannerConfig, {"mount": {"pitch_deg": 95}}, "[s.mount]: key 'pitch_deg' = 95"),
        (ScannerConfig, {"mount": {}, "range_min_m": 5, "range_max_m": 4},
         "key 'range_max_m' = 4.0 is invalid: allowed is a number > range_min_m (5.0)"),
        (ScannerConfig, {"mount": {"z": 1}}, "unknown key 'z'"),
    ],
)
def test_bad_sections_name_the_key(cls, table, needle) -> None:
    with pytest.raises(ConfigError) as exc:
        load_section(cls, table, "f [s]")
    assert needle in str(exc.value)


def test_scanner_tables_by_name() -> None:
    assert load_scanners(None, "f") == default_scanners()
    only_terrain = load_scanners({"terrain": {"mount": {"pitch_deg": 19.2}}}, "f [scanners]")
    assert list(only_terrain) == ["terrain"], "a given table lists every scanner"
    expected = default_scanners()["terrain"].mount
    assert only_terrain["terrain"].mount == MountPose(
        expected.x_m, expected.y_m, expected.z_m, expected.roll_deg, 19.2, expected.yaw_deg
    )
    three = load_scanners(
        {"front": {}, "terrain": {}, "rear": {"mount": {"x_m": -4.0, "yaw_deg": 180}}}, "f"
    )
    assert list(three) == ["front", "rear", "terrain"]
    assert three["rear"].mount.yaw_deg == 180.0


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ({"rear": {}}, "f [scanners.rear]: missing required key 'mount'"),
        ({"front": {"range_min_m": "near"}}, "f [scanners.front]: key 'range_min_m' = 'near'"),
        ({"front": 3}, "f [scanners.front]: expected a table"),
        ({}, "expected a table of scanners"),
        ([1], "expected a table of scanners"),
    ],
)
def test_bad_scanner_tables(table, needle) -> None:
    with pytest.raises(ConfigError) as exc:
        load_scanners(table, "f [scanners]")
    assert needle in str(exc.value)


def test_setup_check_needs_a_map_that_holds_the_grid_in_any_heading() -> None:
    grid = Grid.from_config(GridConfig())
    FusionConfig().check_setup(grid, default_scanners(), "f")  # 25.4 m usable, 19.5 m needed
    with pytest.raises(ConfigError, match="key 'map_cells' = 128"):
        FusionConfig(map_cells=128).check_setup(grid, default_scanners(), "f")
    slow = {"front": ScannerConfig(mount=MountPose(), max_age_s=3.0)}
    with pytest.raises(ConfigError, match=r"'pose_history_s' = 2.0.*scanner 'front' \(3.0\)"):
        FusionConfig().check_setup(grid, slow, "f")
