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
from augv.core.frame import Command, FrameInputs, FrameRecord
from augv.core.protocols import cola as C
from augv.core.protocols import lms2xx as L
from augv.core.protocols.can import STATE
from augv.core.timestamps import whole_ns
from augv.world.fast import LMS2XX_MODE, FastRun, Recording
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
# every key of a summary, the fast and the real-time mode's alike (real time adds "realtime")
SUMMARY_KEYS = {
    "scenario", "seed", "ended", "stuck_reason", "waypoints_reached", "waypoints_total",
    "arrived", "nav_waypoints", "nav_arrived", "worst_approach_m", "approach_m", "collisions",
    "collision", "min_clearance_m", "distance_m", "route_length_m", "time_s", "mean_speed_mps",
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
    fr = FastRun(sc, cfg.nav, devices, seed, on_frame=lambda r, e: seen.append((r, e)))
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


class FramesGiven(Recording):
    """A fast run's recording that keeps what each frame was given (and nothing else)."""

    def __init__(self) -> None:
        self.inputs: list[FrameInputs] = []

    def frame(self, seq: int, inputs: FrameInputs | None, record: FrameRecord | None,
              step_command: Command | None, sent: Command, *, tick_s: float, overrun: bool,
              compute_s: float) -> None:
        assert inputs is not None
        self.inputs.append(inputs)


def test_a_range_reaches_the_frame_as_the_world_measured_it(tmp_path: Path) -> None:
    """Every scan a frame is given holds the ranges the world measured for it, to the
    millimetre both devices send (NaN beyond what the device reports: the LMS2xx's 32 m mode),
    measured at its receive time less the device's latency; and every scan measured and
    received by the last frame reaches exactly one frame, in order."""
    sc = short(tmp_path, limit=2.0)
    cfg, devices = configure(sc)
    given = FramesGiven()
    fr = FastRun(sc, cfg.nav, devices, recording=given)
    measured: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {}
    world_ranges = fr.world.ranges

    def measure(name: str, angles: np.ndarray, t: float) -> np.ndarray:
        got = world_ranges(name, angles, t)
        measured.setdefault(name, []).append((t, angles.copy(), got.copy()))
        return got

    fr.world.ranges = measure  # type: ignore[method-assign]
    fr.run()
    last_tick = given.inputs[-1].now_s
    reach = {"front": L.max_range_m(L.Unit.MM, LMS2XX_MODE), "terrain": C.MAX_RANGE_M}
    assert {las.name: devices.lasers[las.name].unit for las in fr.lasers if las.kind == "lms2xx"
            } == {"front": "mm"}
    for las in fr.lasers:
        scans = [s for inputs in given.inputs for s in inputs.scans[las.name]]
        due = [m for m in measured[las.name] if whole_ns(m[0] + las.latency_s) <= last_tick]
        assert len(scans) == len(due) > 40, las.name
        for scan, (t, angles, want) in zip(scans, due, strict=True):
            assert scan.host_time == whole_ns(t + las.latency_s)
            np.testing.assert_allclose(scan.angles, angles, rtol=0, atol=1e-12)
            mm = np.round(want * 1000) / 1000
            expected = np.where(np.isfinite(want) & (mm <= reach[las.name]), mm, np.nan)
            assert np.isfinite(expected).sum() > 5  # the box ahead (front), the ground (terrain)
            np.testing.assert_allclose(scan.ranges, expected, rtol=0, atol=1e-9)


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
    assert set(s) == SUMMARY_KEYS
    assert s["time_s"] == pytest.approx(12.0) and s["waypoints_total"] == 3
    assert s["ended"] == "time_limit" and s["stuck_reason"] is None and s["collision"] is None
    # the truth's least distance to each waypoint it made active (the last one it has not by
    # the time limit: none), from the track the run logged: sampled at the frames, so no nearer
    # than the judge's, which follows every plant state (but for the frames' own pose, carried
    # on from the newest state, less than 20 ms before)
    active = s["waypoints_reached"] + 1  # type: ignore[operator]
    assert active == 2 and s["approach_m"][active:] == [None]  # type: ignore[index]
    track = np.array([(e.x_m, e.y_m) for _, e in seen])
    route = fr.scenario.route_xy()[:active]
    sampled = np.hypot(*(track[:, None, :] - route[None, :, :]).transpose(2, 0, 1)).min(axis=0)
    approach = np.array(s["approach_m"][:active])  # type: ignore[index]
    assert np.all(approach <= sampled + 0.1)
    assert np.all(approach >= sampled - 0.5)  # 10 Hz frames: at most half a frame's travel
    assert s["worst_approach_m"] == max(approach)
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
    assert [r["seed"] for r in rows] == [5, 6] and all(set(r) == SUMMARY_KEYS for r in rows)
    assert all(r["time_s"] == 4.0 and r["scenario"] == "short" for r in rows)


def test_cli_table_and_pictures(tmp_path: Path) -> None:
    p = tmp_path / "short.toml"
    p.write_text(SHORT.format(limit=4.0))
    got = _augv("sim", "--fast", str(p), "--out", str(tmp_path))
    assert got.returncode == 0, got.stderr
    assert "seed" in got.stdout and "dist/route" in got.stdout and "short" in got.stdout
    # the ending, the truth's waypoints and the worst approach to one
    assert "time_limit" in got.stdout and "worst approach" in got.stdout
    assert "waypoints" in got.stdout and "nav says" in got.stdout
    for suffix in ("world", "timeline"):
        png = tmp_path / f"short-seed11-{suffix}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--seeds", "0"], "--seeds 0"),
        (["--out", "/proc/augv-no-such"], "--out /proc/augv-no-such: cannot be created"),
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
    assert row["collisions"] == 1 and row["min_clearance_m"] == 0.0
    assert row["ended"] == "collision" and row["collision"]["part"] == "front"
    assert got.returncode == 1
    # the run ended at the contact: the front axle at the wall's face, not through it
    assert math.isfinite(row["distance_m"]) and row["distance_m"] < 2.1
    assert row["collision"]["x_m"] == pytest.approx(2.0, abs=0.05)


def test_the_frame_inputs_are_the_process_s_own_assembly(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Every frame of the fast loop is given the snapshot of augv run's InputAssembler (the
    same class, fed what was received by the tick), not inputs of its own making."""
    from augv.core.inputs import InputAssembler

    made: list[FrameInputs] = []
    real = InputAssembler.snapshot

    def snapshot(self: InputAssembler, now: float, faults: object = None) -> FrameInputs:
        got = real(self, now, faults)  # type: ignore[arg-type]
        made.append(got)
        return got

    monkeypatch.setattr(InputAssembler, "snapshot", snapshot)
    sc = short(tmp_path, limit=3.0)
    cfg, devices = configure(sc)
    given = FramesGiven()
    FastRun(sc, cfg.nav, devices, recording=given).run()
    frames = given.inputs
    assert len(frames) >= 25 and [id(g) for g in frames] == [id(m) for m in made]
    assert any(g.vcu is not None for g in frames) and any(g.scans.get("front") for g in frames)


# The digests of the first 60 simulated seconds of loop-1km on its own seed, recorded by
# `python tools/sim_digest.py --seconds 60` on main at 870e8aa. They were first recorded at
# 920a62f, before the fast loop's and the devices' byte paths were made faster, and held
# through that work; recorded again where behaviour changed on purpose: NAV_Diag (60 more CAN
# frames a minute, the frame record's lateness) left every other part as it was, the road fix
# corrects the estimate and so changes the commands and all that follows them. Every device
# chunk, every CAN frame, every scan and fix decoded, every frame's inputs, commands and record
# (but its stage timings), the truth. A change meant to make the loop faster must leave each of
# them as it was; one that changes behaviour on purpose records them again (and says why in its
# commit). They hold on this project's machine kind with the pinned numpy and Numba (a
# different CPU's vector paths may round a sum differently).
LOOP_1KM_60S = {
    "chunks": "bea1f2a3ee8fc92cd871c220bd2f2d5c58ee5a4cc38dc405adc67c252c4ba0c8",
    "can": "0c3fee67552ff93e12658f161db706b60588ed14317400de09ae305912206b2b",
    "scans": "b95f2ed88fb254f7f280ec1d8d25dfafd20bcd0a400cce1517d37a64aba496aa",
    "fixes": "ee4a0857f3cbb3e789e9ed809e353c4588c47eac6a206fbc76d341e2d1bfa2b5",
    "inputs": "fdc0367553fce4a61ac2ab810d7eca802d4458c3f4246b86c2258b47dd6d110c",
    "commands": "7b3fc4eefd5f82bfa19e9d9075b72743692742c5ef91859872b7111ca3a1cb66",
    "records": "dd7cc464e784a2f0d093ee9b82903b370346ffc95b4728105e3888c4d82065c4",
    "truth": "3e7acadc5c22385fb0ba610b4051db5e82a8036945ce2f4dc7d343bf09eb29a6",
    "summary": "70d307127d78af3aae78efc9f79e3bed91f77d44473774acb2d141a4f3b2cdb5",
}


def test_a_loop_1km_stretch_runs_bit_for_bit_as_before() -> None:
    """60 s of loop-1km (600 frames, 3660 CAN frames, 5250 scans) give the same bytes,
    commands, records and truth as the fast loop did before it was made faster."""
    from tools.sim_digest import digests

    got, counts = digests("loop-1km", 60.0)
    assert counts["commands"] == 600 and counts["can"] == 3660 and counts["scans"] == 5250
    differ = sorted(part for part, want in LOOP_1KM_60S.items() if got[part] != want)
    assert not differ, f"differ from the recorded run: {differ}"
