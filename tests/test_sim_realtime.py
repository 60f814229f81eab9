"""``augv sim`` in real time: the unmodified ``augv run`` drives the simulated vehicle through the
simulated devices (ptys, TCP on 127.0.0.1, CAN on loopback multicast in a private network
namespace the command enters itself). The verdicts come from the world's truth, the bus and the
process's own exit."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.test_can_netns import _unshare_problem
from tests.test_sim_fast import SUMMARY_KEYS

ROOT = Path(__file__).resolve().parent.parent


def _augv(*args: str, env: dict[str, str] | None = None, timeout: float = 300.0,
          cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "augv", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd,
                          env=env or dict(os.environ, PYTHONPATH=str(ROOT)))


def _left_behind(marker: str) -> list[str]:
    """Command lines of live processes that mention ``marker`` (the run directory)."""
    return list(_processes(marker).values())


def _processes(marker: str) -> dict[int, str]:
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if marker in cmd:
                out[int(entry.name)] = cmd
    return out


@pytest.mark.slow
def test_a_laser_cut_and_a_laser_fault_in_real_time(tmp_path: Path) -> None:
    problem = _unshare_problem()
    if problem:
        pytest.skip(problem)
    run_dir = tmp_path / "run"
    p = _augv("sim", "laser-failure", "--out", str(run_dir), "--json")
    assert p.returncode == 0, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    summary = json.loads(p.stdout.splitlines()[-1])
    assert json.loads((run_dir / "summary.json").read_text()) == summary
    # judged as the fast mode judges, with the same keys (and the process's own block)
    assert set(summary) == SUMMARY_KEYS | {"realtime"}
    # the navigation passed every waypoint and stopped; judged there by the truth: arrived, or
    # stuck short of the end (the standalone receiver's error along the last leg: the fast
    # mode's run of this scenario stops 11 m short, tests/test_scenarios_suite.py)
    assert summary["nav_arrived"] and summary["nav_waypoints"] == summary["waypoints_total"]
    assert (summary["ended"], summary["stuck_reason"]) in (("arrived", None),
                                                           ("stuck", "ARRIVED")), summary
    assert summary["arrived"] == (summary["ended"] == "arrived")
    assert summary["waypoints_reached"] >= summary["waypoints_total"] - 1
    assert len(summary["approach_m"]) == summary["waypoints_total"]
    # nothing touched, the body clear by the margin
    assert summary["collisions"] == 0 and summary["collision"] is None
    assert summary["min_clearance_m"] is None or summary["min_clearance_m"] >= 0.3
    # the front scanner's plug pulled for 5 s, the terrain scanner's status an error for 4 s:
    # the vehicle stood for both (50 + 40 frames, less the two frames a stale laser may take,
    # more the driver's reconnection after the plug is back)
    stale = summary["stops"].get("STALE_LASER", 0)
    assert 80 <= stale <= 160, summary["stops"]
    # Nothing else stops it, but for one thing the world cannot promise: the simulated VCU is a
    # Python process on a shared machine, and a stall of the whole machine past the 0.1 s
    # vcu_timeout_s (seen: 113 ms, every device's bytes pausing together in the recording) is
    # answered as on a vehicle, by a STALE_VEHICLE_STATE stop of a frame or two
    stops = dict(summary["stops"])
    assert stops.pop("STALE_VEHICLE_STATE", 0) <= 2, summary["stops"]
    assert set(stops) <= {"STALE_LASER", "ARRIVED", "STARTUP"}, summary["stops"]
    # the process ended as on SIGTERM on a vehicle: exit 0, its last command a SHUTDOWN stop
    rt = summary["realtime"]
    assert rt["process_exit"] == 0 and rt["last_command"] == ["STOP", "SHUTDOWN"]
    # 10 Hz all through: no frame missed by the watcher, and the frames made within 5 s of the
    # run's time at 10 Hz (its start and its shutdown, stretched on a loaded machine: 761
    # frames for 79.1 s was seen at a load of 10)
    assert rt["overruns"] == 0 and rt["frames_missed"] == 0
    assert rt["frames"] >= 10 * summary["time_s"] - 50
    # the run directory: the process's configuration and log, the pictures
    log = (run_dir / "augv-run.log").read_text().splitlines()
    events = [json.loads(line).get("event") for line in log if line.startswith("{")]
    assert "ready" in events and "shutdown" in events
    assert any("device_fault" in str(e) for e in events), sorted(set(map(str, events)))
    config = (run_dir / "augv.toml").read_text()
    assert 'port = "sim/gps"' in config and "udp_multicast" in config
    assert (run_dir / "laser-failure-seed6-world.png").stat().st_size > 10_000
    assert (run_dir / "laser-failure-seed6-timeline.png").stat().st_size > 10_000
    _check_recording(run_dir / "run.mcap", rt["frames"], summary)
    assert _left_behind(str(run_dir)) == []


def _check_recording(path: Path, frames_seen: int, summary: dict[str, object]) -> None:
    """The process's recording of the run with the world's truth added, read back with the
    ``mcap`` reader (the protobuf messages decoded from the file's schemas), then replayed."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        info = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        opens = [json.loads(m.data)["value"] for _, _, m in
                 reader.iter_messages(topics=["/session/lasers.front"])
                 if json.loads(m.data)["kind"] == "open"]
        truth = [(ch.topic, m.log_time, obj) for _, ch, m, obj in reader.iter_decoded_messages(
            topics=["/truth/pose", "/truth/tf", "/truth/body", "/truth/world"])]
    assert info is not None and info.statistics is not None
    counts = {c.topic: info.statistics.channel_message_counts.get(i, 0)
              for i, c in info.channels.items()}
    devices = ("gps", "lasers.front", "lasers.terrain")
    assert set(counts) == {
        *(f"/raw/{d}" for d in (*devices, "roads")),
        *(f"/session/{d}" for d in (*devices, "roads")),
        "/can", "/gps/fix", "/lasers/front/scan", "/lasers/terrain/scan", "/grid/classes",
        "/grid/cost", "/tf", "/plan", "/command", "/inputs", "/frame", "/truth/pose",
        "/truth/tf", "/truth/body", "/truth/world", "/truth/contacts"}
    # the truth beside the estimate: a true pose and footprint per frame the run logged, on the
    # process's clock (between its first and last messages), world -> local and world -> truth
    assert counts["/truth/contacts"] == 0
    counts.pop("/truth/contacts")
    poses = [(t, obj) for topic, t, obj in truth if topic == "/truth/pose"]
    assert len(poses) == counts["/truth/body"] >= 10 * float(summary["time_s"]) - 30  # type: ignore[arg-type]
    assert info.statistics.message_start_time <= poses[0][0] < poses[-1][0] \
        <= info.statistics.message_end_time
    assert all(obj.frame_id == "world" for _, obj in poses)
    links = {(obj.parent_frame_id, obj.child_frame_id) for topic, _, obj in truth
             if topic == "/truth/tf"}
    assert links == {("world", "local"), ("world", "truth")}
    # every frame the status socket showed was recorded (and the few after it, to SHUTDOWN)
    assert frames_seen <= counts["/frame"] <= frames_seen + 20
    assert all(counts[t] > 0 for t in counts), counts
    assert meta["augv"]["scenario"] == "laser-failure" and meta["augv"]["seed"] == "6"
    assert meta["recorder"]["dropped"] == "0"
    assert opens[:2] == ["1", "2"]  # the front scanner's plug pulled and put back: two sessions
    # the replay through the decoders gives the run's commands, frame by frame
    p = _augv("replay", str(path), "--json")
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    report = json.loads(p.stdout.splitlines()[-1])
    assert report["frames"] == report["identical_commands"] == counts["/frame"]


def test_without_a_namespace_tool_it_says_so_and_points_to_the_fast_mode(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT), PATH=str(tmp_path))  # no unshare on the PATH
    p = _augv("sim", "paper-fig8", "--out", str(tmp_path / "run"), env=env, timeout=60)
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr
    assert "private network namespace" in p.stderr and "--fast" in p.stderr


@pytest.mark.slow
def test_a_killed_sim_leaves_nothing_running_and_the_process_stops_cleanly(
    tmp_path: Path,
) -> None:
    """SIGKILL (no handler can run) on ``augv sim`` while the process drives: the world inside
    the namespace and ``augv run`` end with it, the process through its SHUTDOWN path."""
    problem = _unshare_problem()
    if problem:
        pytest.skip(problem)
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "augv", "sim", "paper-fig8", "--out",
                             str(run_dir)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    log = run_dir / "augv-run.log"
    try:
        deadline = time.monotonic() + 180.0
        while time.monotonic() < deadline and b'"event": "ready"' not in (
            log.read_bytes() if log.exists() else b""
        ):
            assert proc.poll() is None, "augv sim ended before the process was ready"
            time.sleep(0.2)
        assert log.exists(), "the process never became ready"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 20.0
        while _left_behind(str(run_dir)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _left_behind(str(run_dir)) == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _processes(str(run_dir)):  # a failed run leaves nothing behind either
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    events = [json.loads(line).get("event") for line in log.read_text().splitlines()
              if line.startswith("{")]
    assert "shutdown" in events
