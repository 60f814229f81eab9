"""``augv status`` as an operator runs it, against the real server fed by a fake frame loop."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.status_fakes import FRAME, serving, small_map

ROOT = Path(__file__).resolve().parent.parent


def augv(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "augv", *args],
        capture_output=True, text=True, timeout=timeout_s, cwd=ROOT, env=env,
    )


def test_human_summary_shows_every_part_of_the_frame(tmp_path: Path) -> None:
    path = tmp_path / "status.sock"
    with serving(path) as srv:
        r = augv("status", "--socket", str(path))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == f"augv 0.1.0 at {path} (protocol 1.1)"
    assert srv.published >= 1
    text = r.stdout
    for needle in (
        "mode       DRIVE  stop reason NONE",
        "command    DRIVE  heading -3.2°  speed 4.50 m/s  stop NONE",
        "pose       east 12.3 m  north -4.5 m  heading 87.0°  speed 4.40 m/s  ±3.1 m",
        "fix        valid  lat 1.300100  lon 103.800200  hdop 1.1  age 0.04 s",
        "waypoint   4/12 wp3  41.2 m",  # index 3 counts from 0: the 4th of 12
        "  lasers.terrain  STALE   0.61 s",
        "  roads           ABSENT  —",
        "  compute         0.61      0.55      1.20      2.00",
        "  lateness        0.20      0.10      0.90      1.50",
        "  frames ",
    ):
        assert needle in text, needle
    assert "map " not in text  # only with --map


def test_json_prints_the_poll_object(tmp_path: Path) -> None:
    path = tmp_path / "status.sock"
    with serving(path):
        r = augv("status", "--socket", str(path), "--json")
    assert r.returncode == 0, r.stderr
    (line,) = r.stdout.splitlines()
    poll = json.loads(line)
    assert poll["class"] == "POLL"
    f = poll["frame"]
    seq = f["seq"]
    assert seq >= 1 and f["timings"]["frames"] == seq
    expect = {**json.loads(json.dumps(FRAME)), "class": "FRAME"}
    for key in ("seq", "time", "timings"):
        del f[key], expect[key]
    assert f == expect


def test_map_adds_the_map_summary_and_object(tmp_path: Path) -> None:
    path = tmp_path / "status.sock"
    with serving(path):
        human = augv("status", "--socket", str(path), "--map")
        js = augv("status", "--socket", str(path), "--map", "--json")
    assert human.returncode == 0, human.stderr
    assert "30x40 cells of 0.2 m  path 25 cells  goal (24, 20)  look-ahead (8, 20)" in human.stdout
    # the small map's classes by hand: 4 x 5 obstacle, its 6 x 7 ring less the block, 2 x 8
    # trench, 4 x 6 unknown, a 30 x 5 road
    assert ("cross-country 968, road 150, trench 16, obstacle 20, c-space 22, unknown 24"
            in human.stdout)
    assert js.returncode == 0, js.stderr
    poll, map_obj = (json.loads(x) for x in js.stdout.splitlines())
    assert poll["class"] == "POLL" and map_obj["class"] == "MAP"
    del map_obj["seq"]
    expect = small_map(1)
    del expect["seq"]
    assert map_obj == json.loads(json.dumps(expect))


def test_before_the_first_frame(tmp_path: Path) -> None:
    path = tmp_path / "status.sock"
    with serving(path, with_frames=False, with_map=False):
        r = augv("status", "--socket", str(path))
        m = augv("status", "--socket", str(path), "--map")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[1] == "no frame yet: the process is starting"
    assert m.returncode == 1
    assert "?MAP: no map yet" in m.stderr


@pytest.mark.parametrize("kind", ["missing", "stale", "file"])
def test_no_server_is_exit_1_with_one_line_naming_the_path(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "status.sock"
    if kind == "stale":
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.bind(str(path))
        s.close()
    elif kind == "file":
        path.write_text("")
    try:
        r = augv("status", "--socket", str(path))
    finally:
        path.unlink(missing_ok=True)
    assert r.returncode == 1
    assert r.stdout == ""
    (line,) = r.stderr.splitlines()
    assert line.startswith("augv status: error: ") and str(path) in line
    assert {"missing": "no status socket at", "stale": "nothing is listening at",
            "file": "is not a socket"}[kind] in line


def test_a_server_that_never_answers_is_exit_1_within_the_timeout(tmp_path: Path) -> None:
    path = tmp_path / "status.sock"
    mute = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        mute.bind(str(path))
        mute.listen(1)  # accepts in the kernel, never says VERSION
        r = augv("status", "--socket", str(path), timeout_s=20)
    finally:
        mute.close()
        path.unlink()
    assert r.returncode == 1
    (line,) = r.stderr.splitlines()
    assert line == f"augv status: error: {path}: no answer within 2 s"


def test_a_refused_client_shows_the_servers_reason(tmp_path: Path) -> None:
    path = tmp_path / "status.sock"
    with serving(path, max_clients=1):
        holder = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        holder.connect(str(path))
        try:
            assert holder.recv(100).startswith(b'{"class":"VERSION"')
            r = augv("status", "--socket", str(path))
        finally:
            holder.close()
    assert r.returncode == 1
    assert r.stderr.strip() == (
        f"augv status: error: {path}: refused: too many clients: the limit is 1"
    )
