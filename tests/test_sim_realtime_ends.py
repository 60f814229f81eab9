"""The real-time ``augv sim`` ends truthfully whatever the machine does: under a CPU taken by
busy loops, with its own watcher dropped by the status server, and on Ctrl-C. Its end is judged
from the process (its commands on the bus, its exit) and the world's truth, never from one
client's status stream; the summary is what happened. Every process a test starts is ended by
it."""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.test_can_netns import _unshare_problem
from tests.test_sim_realtime import _processes

ROOT = Path(__file__).resolve().parent.parent

# A straight 40 m road with nothing on it: tens of seconds of driving, a 40 s limit.
SHORT = """\
name = "short-straight"
description = "A straight 40 m road, nothing on it."
seed = 3
time_limit_s = 40.0

[origin]
lat_deg = 1.3
lon_deg = 103.8

[start]
x_m = 0.0
y_m = 0.0
yaw_deg = 0.0

[route]
points_m = [[0.0, 0.0], [20.0, 0.0], [40.0, 0.0]]

[[roads]]
name = "road"
points_m = [[-20.0, 0.0], [80.0, 0.0]]
width_m = 7.0

[gps.noise]
cep_m = 0.3
jump_rate_hz = 0.0
outage_rate_hz = 0.0
"""


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    problem = _unshare_problem()
    if problem:
        pytest.skip(problem)
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    return path


def _start(scenario: Path, run_dir: Path, *extra: str) -> subprocess.Popen[str]:
    """``augv sim`` in a session of its own: a signal to its group is a Ctrl-C at a terminal."""
    return subprocess.Popen(
        [sys.executable, "-m", "augv", "sim", str(scenario), "--out", str(run_dir), "--json",
         *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)), start_new_session=True)


@contextlib.contextmanager
def _ended_at_exit(proc: subprocess.Popen[str], run_dir: Path) -> Iterator[None]:
    try:
        yield
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for pid in _processes(str(run_dir)):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def _events(run_dir: Path) -> list[dict[str, object]]:
    log = run_dir / "augv-run.log"
    if not log.exists():
        return []
    out = []
    for line in log.read_text().splitlines():
        with contextlib.suppress(ValueError):
            if line.startswith("{"):
                out.append(json.loads(line))
    return out


def _wait_event(proc: subprocess.Popen[str], run_dir: Path, event: str,
                within_s: float = 600.0) -> dict[str, object]:
    deadline = time.monotonic() + within_s  # a bound on a cold warm-up, not a timing
    while time.monotonic() < deadline:
        found = [e for e in _events(run_dir) if e.get("event") == event]
        if found:
            return found[0]
        assert proc.poll() is None, f"augv sim ended before {event}"
        time.sleep(0.2)
    raise AssertionError(f"no {event} in the process's log")


def _recorded_frames(path: Path) -> int:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        info = make_reader(fh).get_summary()
    assert info is not None and info.statistics is not None
    topics = {i: c.topic for i, c in info.channels.items()}
    return sum(n for i, n in info.statistics.channel_message_counts.items()
               if topics[i] == "/frame")


def _check_truthful(run_dir: Path, stdout: str) -> dict[str, object]:
    """The summary printed is the one written, its frames are the run's, and the recording
    agrees with it; the pictures are there."""
    summary = json.loads(stdout.splitlines()[-1])
    assert json.loads((run_dir / "summary.json").read_text()) == summary
    rt = summary["realtime"]
    recorded = _recorded_frames(run_dir / "run.mcap")
    # every command the judge heard on the bus is a frame the process recorded (the few
    # recorded after the end: its SHUTDOWN and the frames until the signal reached it)
    assert 0 < rt["commands"] <= recorded <= rt["commands"] + 30, (rt, recorded)
    # the log holds the frames the stream showed up to the end; those it skipped are counted
    assert rt["frames_logged"] + rt["frames_missed"] <= rt["commands"] + 2, rt
    assert rt["frames_logged"] + rt["frames_missed"] >= rt["commands"] - 20, rt
    assert sum(summary["stops"].values()) <= rt["frames_logged"]
    stem = f"{summary['scenario']}-seed{summary['seed']}"
    for picture in ("world", "timeline"):
        assert (run_dir / f"{stem}-{picture}.png").stat().st_size > 10_000
    return summary


def _check_ended(summary: dict[str, object]) -> None:
    assert summary["ended"] in ("arrived", "time_limit"), summary
    assert summary["time_s"] <= 40.0 + 0.5  # type: ignore[operator]
    if summary["ended"] == "arrived":
        assert summary["arrived"] and summary["waypoints_reached"] == summary["waypoints_total"]
        assert summary["distance_m"] > 35.0  # type: ignore[operator]
    assert summary["collisions"] == 0
    rt = summary["realtime"]
    assert rt["process_exit"] == 0 and rt["last_command"] == ["STOP", "SHUTDOWN"]  # type: ignore[index]


@pytest.mark.slow
def test_on_a_busy_machine_it_waits_for_the_warm_up_and_ends_truthfully(
    scenario: Path, tmp_path: Path,
) -> None:
    run_dir = tmp_path / "run"
    proc = _start(scenario, run_dir)
    # both cores taken, below the run's priority, through the warm-up and into the drive
    busy = [subprocess.Popen(["nice", "-n", "5", sys.executable, "-c", "while True: pass"])
            for _ in range(2)]
    try:
        with _ended_at_exit(proc, run_dir):
            ready = _wait_event(proc, run_dir, "ready")
            time.sleep(10.0)  # the first part of the drive too
            for b in busy:
                b.kill()
            out, err = proc.communicate(timeout=300)
    finally:
        for b in busy:
            b.kill()
            b.wait()
    assert proc.returncode == 0, err[-3000:]
    assert "Traceback" not in err
    summary = _check_truthful(run_dir, out)
    _check_ended(summary)
    rt = summary["realtime"]
    assert rt["warm_up_s"] > 0 and rt["signal"] is None  # type: ignore[index,operator]
    # the world started once the process was ready, not while it warmed up (its status socket
    # listens before the warm-up: a connection there once started the clock at once)
    assert rt["warm_up_s"] >= ready["after_s"], (rt, ready)  # type: ignore[index,operator]
    started = datetime.datetime.fromisoformat(rt["world_start_utc"])  # type: ignore[index,arg-type]
    assert started >= datetime.datetime.fromisoformat(ready["timestamp"]), (rt, ready)  # type: ignore[arg-type]
    # the progress, off a terminal: the warm-up while it lasted, then the drive
    assert "augv run warming up" in err or rt["warm_up_s"] < 1.0  # type: ignore[index,operator]
    assert "waypoint" in err
    # where the status socket was, said at the start
    assert f"augv status --socket {run_dir / 'status.sock'}" in err
    assert _processes(str(run_dir)) == {}


def _inner_sim(outer: int) -> int:
    """The ``augv sim`` inside the namespace: the child of the one started."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError, IndexError):
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (entry / "cmdline").read_bytes()
            if ppid == outer and b"augv\0sim" in cmd:
                return int(entry.name)
    raise AssertionError("no augv sim inside the namespace")


@pytest.mark.slow
def test_a_dropped_watcher_is_noticed_and_the_run_ends_all_the_same(
    scenario: Path, tmp_path: Path,
) -> None:
    """``augv sim`` stops (SIGSTOP, as a stall of the whole process on a busy machine) until the
    server, with a status queue of 4 lines, drops its watcher (``queue_full``); it opens the
    stream again, counts what it missed, and ends as the truth and the bus say."""
    config = tmp_path / "augv.toml"
    config.write_text(f'base = "{ROOT / "config" / "augv-sim.toml"}"\n'
                      "[status]\nqueue_lines = 4\n")
    run_dir = tmp_path / "run"
    proc = _start(scenario, run_dir, "--config", str(config))
    with _ended_at_exit(proc, run_dir):
        _wait_event(proc, run_dir, "vcu_state_stream")  # the world has started
        inner = _inner_sim(proc.pid)
        os.kill(inner, signal.SIGSTOP)
        try:
            # until the server has dropped it: the socket's buffers hold some seconds of
            # frames before the queue of 4 lines fills
            deadline = time.monotonic() + 60.0
            while not [e for e in _events(run_dir) if e.get("event") == "status_client_dropped"]:
                assert time.monotonic() < deadline, "the watcher was never dropped"
                time.sleep(0.2)
        finally:
            os.kill(inner, signal.SIGCONT)
        out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    dropped = [e for e in _events(run_dir) if e.get("event") == "status_client_dropped"]
    assert any(e["reason"] == "queue_full" and e.get("pid") == inner for e in dropped), dropped
    summary = _check_truthful(run_dir, out)
    _check_ended(summary)
    rt = summary["realtime"]
    assert rt["watch_drops"] >= 1 and rt["frames_missed"] > 0, rt  # type: ignore[index,operator]
    assert _processes(str(run_dir)) == {}


@pytest.mark.slow
def test_ctrl_c_ends_it_with_130_and_a_summary_of_the_frames_that_happened(
    scenario: Path, tmp_path: Path,
) -> None:
    run_dir = tmp_path / "run"
    proc = _start(scenario, run_dir)
    with _ended_at_exit(proc, run_dir):
        _wait_event(proc, run_dir, "ready")
        time.sleep(6.0)  # driving by then
        os.killpg(proc.pid, signal.SIGINT)  # every process of the group, as Ctrl-C
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    summary = _check_truthful(run_dir, out)
    assert summary["ended"] == "interrupted"
    rt = summary["realtime"]
    assert rt["signal"] == "SIGINT"  # type: ignore[index]
    # the frames of those seconds, every one of them in the log
    assert rt["frames_logged"] >= 30 and rt["frames_missed"] == 0, rt  # type: ignore[index,operator]
    assert 0.0 < summary["time_s"] < 40.0  # type: ignore[operator]
    # the process ended cleanly on the same Ctrl-C
    assert rt["process_exit"] == 0 and rt["last_command"] == ["STOP", "SHUTDOWN"]  # type: ignore[index]
    assert _processes(str(run_dir)) == {}
