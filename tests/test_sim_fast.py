"""Fast mode: the devices' real bytes reach the frame through the real decoders, the command
reaches the VCU through its E2E check, a seed gives the same commands every time, and the
command line."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from augv.app.sim.setup import configure
from augv.core.frame import FrameRecord
from augv.core.protocols.can import STATE
from augv.world.fast import FastRun
from augv.world.runlog import FrameEntry, summarise
from augv.world.scenario import Scenario, load_scenario

SHORT = """
name = "short"
seed = 11
time_limit_s = {limit}
[route]
points_m = [[0.0, 0.0], [60.0, 0.0], [120.0, 0.0]]
[[roads]]
points_m = [[-10.0, 0.0], [150.0, 0.0]]
[[obstacles]]
rect_m = [30.0, -1.0, 31.0, 2.0]
height_m = 1.0
[[trenches]]
rect_m = [18.0, -20.0, 18.8, 20.0]
"""
SUMMARY_KEYS = {
    "scenario", "seed", "waypoints_reached", "waypoints_total", "arrived", "collisions",
    "min_clearance_m", "distance_m", "route_length_m", "time_s", "mean_speed_mps",
    "share_on_road", "stops", "final_stop_reason", "frame_ms",
}


def short(tmp_path: Path, limit: float = 12.0) -> Scenario:
    p = tmp_path / "short.toml"
    p.write_text(SHORT.format(limit=limit))
    return load_scenario(p)


Seen = list[tuple[FrameRecord, FrameEntry]]


def run(sc: Scenario, seed: int | None = None) -> tuple[FastRun, Seen]:
    cfg, devices = configure(sc)
    seen: Seen = []
    fr = FastRun(sc, cfg, devices, seed, on_frame=lambda r, e: seen.append((r, e)))
    fr.run()
    return fr, seen


def test_every_device_speaks_bytes_the_decoders_accept(tmp_path: Path) -> None:
    fr, seen = run(short(tmp_path))
    assert len(seen) == 120
    later = [r for r, _ in seen[10:]]
    for rec in later:
        front, terrain = rec.fusion.scans["front"], rec.fusion.scans["terrain"]
        # 37.5 Hz LMS2xx scans of 361 beams, 50 Hz CoLa scans of 541 beams, each one used
        assert front.scans in (3, 4) and front.beams == 361 * front.scans
        assert terrain.scans == 5 and terrain.beams == 541 * terrain.scans
        assert all(h.health == "OK" for k, h in rec.inputs.items() if k != "roads")
        assert rec.roads.status.value == "used" and rec.roads.points > 10
    assert sum(r.fix_outcome is not None for r in later) >= len(later) - 2  # a fix a frame
    assert sum(r.fusion.scans["front"].counts.obstacle for r in later) > 100  # it saw the box
    assert sum(r.fusion.scans["terrain"].counts.below_ground for r in later) > 10  # the trench
    # every NAV_Command passed the VCU's E2E check; the VCU's states were accepted
    assert fr.vcu.count("ok") >= 115 and fr.vcu.count("crc_error") == 0
    assert fr.receiver.counts["ok"] > 500 and fr.receiver.name == STATE
    assert seen[-1][1].mode == "DRIVE" and seen[-1][1].x_m > 20.0


def test_a_range_reaches_the_frame_as_the_world_measured_it(tmp_path: Path) -> None:
    """Through each encoder and decoder: the LMS2xx in millimetres, CoLa's DIST1 in mm."""
    fr, _ = run(short(tmp_path, limit=1.0))
    for las in fr.lasers:
        t = 0.5
        scans = las.decode(las.encode(t), t + las.latency_s)
        assert len(scans) == 1
        scan = scans[0]
        want = fr.world.ranges(las.name, scan.angles, t)
        seen = np.isfinite(want)
        assert seen.sum() > 5  # the box ahead (front), the ground (terrain)
        np.testing.assert_array_equal(np.isfinite(scan.ranges), seen)
        np.testing.assert_allclose(scan.ranges[seen], np.round(want[seen] * 1000) / 1000,
                                   atol=1e-9)
        assert scan.host_time == pytest.approx(t + las.latency_s)


def test_the_same_scenario_and_seed_give_the_same_commands(tmp_path: Path) -> None:
    sc = short(tmp_path, limit=15.0)
    runs = [run(sc)[1] for _ in range(2)]
    commands = [[(e.mode, e.heading_deg, e.speed_cmd_mps, e.stop_reason) for _, e in r]
                for r in runs]
    assert commands[0] == commands[1]
    assert [(e.x_m, e.y_m) for _, e in runs[0]] == [(e.x_m, e.y_m) for _, e in runs[1]]
    # the seed is the GPS noise: another seed, other fixes and another estimate (on this
    # straight road the road fix takes the noise out across the road, so the commands may not
    # differ)
    other = run(sc, 12)[1]
    est = [np.array([(e.est_x_m, e.est_y_m) for _, e in r]) for r in (runs[0], other)]
    assert len(est[0]) == len(est[1]) and np.nanmax(np.abs(est[0] - est[1])) > 0.5


def test_summary_keys_and_figures(tmp_path: Path) -> None:
    fr, seen = run(short(tmp_path))
    s = summarise(fr.log)
    assert set(s) >= SUMMARY_KEYS
    assert s["time_s"] == pytest.approx(12.0) and s["waypoints_total"] == 3
    track = np.array([(e.x_m, e.y_m) for _, e in seen])
    chord = float(np.hypot(*np.diff(track, axis=0).T).sum())
    assert s["distance_m"] == pytest.approx(chord, rel=0.02)
    assert s["mean_speed_mps"] == pytest.approx(s["distance_m"] / s["time_s"], rel=1e-3)
    assert s["collisions"] == 0 and s["min_clearance_m"] > 0
    stops = s["stops"]
    assert sum(stops.values()) == sum(e.mode == "STOP" for _, e in seen)  # type: ignore[union-attr]


def _augv(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "augv", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_cli_json_one_object_per_seed(tmp_path: Path) -> None:
    p = tmp_path / "short.toml"
    p.write_text(SHORT.format(limit=4.0))
    got = _augv("sim", "--fast", str(p), "--seeds", "2", "--seed", "5", "--json")
    assert got.returncode == 0, got.stderr
    rows = [json.loads(line) for line in got.stdout.splitlines()]
    assert [r["seed"] for r in rows] == [5, 6] and all(set(r) >= SUMMARY_KEYS for r in rows)
    assert all(r["time_s"] == 4.0 and r["scenario"] == "short" for r in rows)


def test_cli_table_and_pictures(tmp_path: Path) -> None:
    p = tmp_path / "short.toml"
    p.write_text(SHORT.format(limit=4.0))
    got = _augv("sim", "--fast", str(p), "--out", str(tmp_path))
    assert got.returncode == 0, got.stderr
    assert "seed" in got.stdout and "dist/route" in got.stdout and "short" in got.stdout
    for suffix in ("world", "timeline"):
        png = tmp_path / f"short-seed11-{suffix}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--seeds", "0"], "--seeds 0"),
        (["--out", "/proc/augv-no-such"], "--out /proc/augv-no-such: cannot be made"),
        (["no-such-scenario"], "no scenario 'no-such-scenario'"),
    ],
)
def test_cli_bad_options_exit_2(args: list[str], said: str) -> None:
    got = _augv("sim", "--fast", *args)
    assert got.returncode == 2 and said in got.stderr


def test_cli_bad_scenario_file_names_the_key(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(SHORT.format(limit=4.0) + "[[obstacles]]\nrect_m = [1, 1, 2, 2]\nheight_m = -1\n")
    got = _augv("sim", "--fast", str(p))
    assert got.returncode == 2 and "[obstacles[1]]: key 'height_m' = -1" in got.stderr


def test_a_collision_is_exit_status_1(tmp_path: Path) -> None:
    """A vehicle that cannot help it: a wall appears right in front of it (it starts 2 m
    behind one it cannot see in its blind zone)."""
    p = tmp_path / "crash.toml"
    p.write_text('name = "crash"\ntime_limit_s = 6.0\n[route]\n'
                 "points_m = [[0.0, 0.0], [100.0, 0.0]]\n"
                 "[[obstacles]]\nrect_m = [2.0, -30.0, 2.5, 30.0]\nheight_m = 0.2\n")
    got = _augv("sim", "--fast", str(p), "--json")
    row = json.loads(got.stdout)
    assert row["collisions"] >= 1 and row["min_clearance_m"] == 0.0
    assert got.returncode == 1
    assert math.isfinite(row["distance_m"])
