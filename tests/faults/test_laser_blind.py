"""A scanner that keeps sending, in time and with a right checksum, returns that are no world:
its health FAULT and STOP ``LASER_BLIND``.

The pure check (:func:`augv.core.scan_checks.assess_scan`) on scans decoded from the bytes a
blinded device sends (every beam 0 m, every beam the largest value, every beam the dazzle code;
a pitched scanner that sees no ground), honest open ground, the real captures and the scenes;
the blind rule over time; the frame; and the real ``augv run`` against simulated scanners
blinded in turn (tests/faults/harness.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from augv.app.sim.devices import open_ground_front, open_ground_terrain
from augv.core.families import stream_decoder
from augv.core.mounts import default_scanners
from augv.core.protocols import lms2xx as L
from augv.core.protocols.cola.dialect import COLA_B
from augv.core.protocols.scan import Scan
from augv.core.scan_checks import BlindState, ScanCheckConfig, assess_scan, blind_update
from drivers.sim.cola import ScanLayout

CFG = ScanCheckConfig()
SCANNERS = default_scanners()
FRONT, TERRAIN = SCANNERS["front"], SCANNERS["terrain"]
MODE = L.MODE_32M_FA  # the front scanner's mode in the fast simulation
BITS = L.range_bits(MODE) or 13
LARGEST_MM = min(L.first_error_code(BITS) - 1, round(L.MAX_RANGE_M * 1000))
DAZZLE = L.first_error_code(BITS) + L.N_ERROR_CODES - 2  # 8190: the dazzle code
SICK = Path(__file__).resolve().parent.parent / "data" / "sick"


def lms_scan(raw: np.ndarray, t: float = 1.0) -> Scan:
    """What the driver makes of 361 raw LMS2xx values (millimetres, 32 m mode)."""
    ranges, reasons, flags = L.decode_values(raw.astype(np.uint16), L.Unit.MM, MODE)
    angles = L.beam_angles(raw.shape[0])
    assert angles is not None
    return Scan("lms2xx", t, angles, ranges, reasons, beam_flags=flags)


def lms_ranges(ranges_m: np.ndarray) -> np.ndarray:
    """Raw values the simulated LMS2xx sends for these ranges (NaN: no return)."""
    no_return = (1 << BITS) - 1
    finite = np.isfinite(ranges_m) & (ranges_m > 0)
    return np.where(finite, np.round(np.nan_to_num(ranges_m) * 1000), no_return)


def cola_scan(ranges_m: np.ndarray, t: float = 1.0) -> Scan:
    """What the driver's stream decoder makes of the LMDscandata telegram the simulated LMS1xx
    sends for these ranges."""
    data = COLA_B.scandata(ScanLayout(), ranges_m, 1, 1, 1_000_000, 1_001_200, None, None,
                           "terrain")
    stream = stream_decoder("cola-b")
    stream.open()
    stream.state("streaming")
    (scan,) = [m for m in stream.messages(data, t) if isinstance(m, Scan)]
    return scan


N_LMS = 361
N_COLA = ScanLayout().angles_rad().shape[0]


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        (np.zeros(N_LMS), "at exactly 0.000 m"),
        (np.full(N_LMS, LARGEST_MM), f"at exactly {LARGEST_MM / 1000:.3f} m"),
        (np.full(N_LMS, DAZZLE), "error or dazzle codes"),
    ],
    ids=["zero", "largest", "dazzle"],
)
def test_a_blinded_lms2xx_is_implausible(raw: np.ndarray, needle: str) -> None:
    assert needle in assess_scan(lms_scan(raw), FRONT, CFG)


def test_open_ground_for_the_horizontal_scanner_is_honest() -> None:
    """Every beam "no return" (max range everywhere, nothing within reach), and a wall square
    on, and half the beams dazzled by the sun: all plausible."""
    angles = L.beam_angles(N_LMS)
    assert angles is not None
    nothing = lms_ranges(open_ground_front(angles))
    assert assess_scan(lms_scan(nothing), FRONT, CFG) == ""
    with np.errstate(divide="ignore"):
        wall = np.where(np.cos(angles) > 0.2, 10.0 / np.cos(angles), np.nan)
    assert assess_scan(lms_scan(lms_ranges(wall)), FRONT, CFG) == ""
    sun = lms_ranges(wall)
    sun[: N_LMS // 2] = DAZZLE
    assert assess_scan(lms_scan(sun), FRONT, CFG) == ""


def test_the_pitched_scanner_must_see_the_ground() -> None:
    angles = ScanLayout().angles_rad()
    ground = open_ground_terrain()(angles)
    assert assess_scan(cola_scan(ground), TERRAIN, CFG) == ""
    # an obstacle across the whole view 3 m ahead: it sees that, not the ground: plausible
    near = np.where(np.isfinite(ground), np.minimum(ground, 3.0 / np.maximum(np.cos(angles),
                                                                              0.15)), np.nan)
    assert assess_scan(cola_scan(near), TERRAIN, CFG) == ""
    # every beam 0 (CoLa's "no return") on a scanner that must see the ground
    assert "beams of ground it must see" in assess_scan(
        cola_scan(np.zeros(N_COLA)), TERRAIN, CFG)
    # every beam the largest value a u16 of millimetres carries
    assert "at exactly 65.535 m" in assess_scan(cola_scan(np.full(N_COLA, 65.535)), TERRAIN, CFG)
    # the horizontal scanner is not held to seeing ground: CoLa zeros on it are open ground
    level = FRONT
    assert assess_scan(cola_scan(np.zeros(N_COLA)), level, CFG) == ""


def test_real_captures_are_plausible_on_either_mount() -> None:
    captures = [("lms2xx_atlas_b0_stream50.bin", "lms2xx", {"measuring_mode": 4}, 50),
                ("colab_lms111_session_first120frames.bin", "cola-b", {}, 17),
                ("colaa_tim55x_sRA_271pts_dist_rssi.raw", "cola-a", {}, 1)]
    for name, family, options, count in captures:
        stream = stream_decoder(family, **options)
        stream.open()
        stream.state("streaming")
        scans = [m for m in stream.messages((SICK / name).read_bytes(), 1.0)
                 if isinstance(m, Scan)]
        assert len(scans) == count, (name, len(scans))
        for scan in scans:
            assert assess_scan(scan, FRONT, CFG) == "", name
            assert assess_scan(scan, TERRAIN, CFG) == "", name


def test_blind_after_its_time_and_seeing_again_after_its_own() -> None:
    state, seen = BlindState(), []
    t = 10.0
    for k in range(60):  # 50 Hz: 0.3 s implausible, then plausible
        why = "all zero" if k < 15 else ""
        state = blind_update(state, t + 0.02 * k, why, CFG)
        seen.append(state.blind)
    first = seen.index(True)
    assert math.isclose(0.02 * first, CFG.blind_after_s, abs_tol=1e-6)
    cleared = seen.index(False, first)
    assert math.isclose(0.02 * (cleared - 15), CFG.clear_after_s, abs_tol=1e-6)
    assert all(seen[first:cleared]) and not any(seen[cleared:])
    # a single dazzled scan between plausible ones is no blindness
    state = BlindState()
    for k, why in enumerate(["", "", "dazzle", "", ""]):
        state = blind_update(state, t + 0.02 * k, why, CFG)
        assert not state.blind


def test_the_scenes_and_a_drive_through_the_fusion_world_are_plausible() -> None:
    """Each scene of config/scenes (its obstacles and trenches as boxes and holes; circles by
    their square), seen from every half metre of the way from its start to its goal where the
    vehicle can stand: every scan of either scanner plausible."""
    from augv.core.config import load_section, read_toml
    from augv.core.scene import SCENARIO_DIR, ScenarioSpec
    from tests.fusion_world import FRONT as F
    from tests.fusion_world import TERRAIN as T
    from tests.fusion_world import Box, Trench, World, sensor_scan

    count = 0
    for path in sorted(Path(SCENARIO_DIR).glob("*.toml")):
        spec = load_section(ScenarioSpec, read_toml(path), str(path))
        boxes, trenches = [], []
        for shapes, out in ((spec.obstacle, boxes), (spec.trench, trenches)):
            for shape in shapes:
                if shape.rect_m is not None:
                    x0, y0, x1, y1 = shape.rect_m
                elif shape.circle_m is not None:
                    x, y, r = shape.circle_m
                    x0, y0, x1, y1 = x - r, y - r, x + r, y + r
                else:
                    continue
                out.append(Box(x0, x1, y0, y1, 1.5) if out is boxes else
                           Trench(x0, x1, y0, y1, 1.0))
        world = World(boxes=boxes, trenches=trenches)
        x = 0.0
        while x < (spec.goal_m or (20.0, 0.0))[0]:
            # where the vehicle can stand: its body (and its bumper's scanner) clear of boxes
            if any(b.x0 - 1.5 < x and x - 5.0 < b.x1 and b.y0 < 1.5 and b.y1 > -1.5
                   for b in boxes):
                x += 0.5
                continue
            for sensor, scanner in ((F, FRONT), (T, TERRAIN)):
                why = assess_scan(sensor_scan(world, sensor, (x, 0.0, 0.0), 1.0), scanner, CFG)
                assert why == "", (path.name, x, why)
                count += 1
            x += 0.5
    assert count > 100


# --- the real process ---------------------------------------------------------------------------


@pytest.mark.slow
def test_augv_run_stops_for_each_blinded_scanner_and_drives_on(tmp_path: Path) -> None:
    from tests.faults.harness import assert_fault, run_faults

    faults = ["front_zero", "front_largest", "front_dazzle", "terrain_zero"]
    verdict = run_faults(tmp_path, faults)
    for fault in verdict["faults"]:
        assert_fault(fault, "LASER_BLIND")
