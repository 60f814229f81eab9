"""``augv can-decode`` and ``augv sim-vcu`` as a user runs them, on candump logs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

DATA = Path(__file__).resolve().parent / "data" / "can"
ROOT = Path(__file__).resolve().parent.parent


def augv(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "augv", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
        env=env,
    )


@pytest.mark.slow
def test_can_utils_candump_line_is_decoded_as_text_and_json() -> None:
    r = augv("can-decode", str(DATA / "candump_line.log"))
    assert r.returncode == 0, r.stderr
    line = r.stdout.splitlines()[0]
    assert line.startswith("(1700000000.000000) vcan0 0x200 NAV_Command ")
    for needle in (
        "AliveCounter=1",
        "Mode=DRIVE",
        "Heading=130.9",
        "Speed=218.28",
        "StopReason=102",
        "e2e=crc_error",
        "out_of_range=Speed,StopReason",
    ):
        assert needle in line
    assert r.stdout.splitlines()[-1] == "# crc_error=1 frames=1"
    r = augv("can-decode", "--json", str(DATA / "candump_line.log"))
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)
    assert rec["name"] == "NAV_Command" and rec["id"] == "0x200" and rec["t"] == 1700000000.0
    assert rec["signals"]["Heading"] == 130.9 and rec["e2e"] == "crc_error"


@pytest.mark.slow
def test_a_log_written_by_the_project_reads_back_and_decodes_clean() -> None:
    path = DATA / "nav_session.log"
    msgs = list(can.LogReader(str(path)))
    assert len(msgs) == 54
    assert all(m.channel == "vcan0" and m.dlc == 8 for m in msgs)
    assert [m.is_rx for m in msgs if m.arbitration_id == 0x200] == [False] * 9
    r = augv("can-decode", "--json", str(path))
    assert r.returncode == 0, r.stderr
    recs = [json.loads(line) for line in r.stdout.splitlines()]
    assert len(recs) == 54 and {x["kind"] for x in recs} == {"frame"}
    cmds = [x for x in recs if x["name"] == "NAV_Command"]
    assert [x["signals"]["AliveCounter"] for x in cmds] == list(range(9))
    assert [x["e2e"] for x in cmds] == ["initial"] + ["syncing"] * 3 + ["ok"] * 5
    assert cmds[-1]["signals"]["StopReason"] == "ARRIVED"
    states = [x for x in recs if x["name"] == "VCU_State"]
    assert [x["e2e"] for x in states[:4]] == ["initial"] + ["syncing"] * 3
    assert {x["e2e"] for x in states[4:]} == {"ok"}
    assert all(x["out_of_range"] == [] for x in recs)


@pytest.mark.slow
def test_a_corrupt_and_a_replayed_frame_are_flagged(tmp_path: Path) -> None:
    lines = (DATA / "nav_session.log").read_text().splitlines()
    cmd_lines = [i for i, line in enumerate(lines) if " 200#" in line]
    i, j = cmd_lines[5], cmd_lines[7]
    head, payload = lines[i].split("#")
    lines[i] = head + "#" + payload[:5] + ("0" if payload[5] != "0" else "1") + payload[6:]
    lines.insert(j + 1, lines[j])  # the same command again right after itself
    path = tmp_path / "tampered.log"
    path.write_text("\n".join(lines) + "\n")
    r = augv("can-decode", "--json", str(path))
    assert r.returncode == 0, r.stderr
    verdicts = [
        json.loads(x)["e2e"]
        for x in r.stdout.splitlines()
        if json.loads(x).get("name") == "NAV_Command"
    ]
    assert verdicts == [
        "initial",
        "syncing",
        "syncing",
        "syncing",
        "ok",
        "crc_error",
        "ok_some_lost",
        "ok",
        "repeated",
        "ok",
    ]


@pytest.mark.slow
def test_can_decode_errors_exit_2_without_traceback(tmp_path: Path) -> None:
    r = augv("can-decode", str(tmp_path / "missing.log"))
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.log"
    bad.write_text("this is not candump\n")
    r = augv("can-decode", str(bad))
    assert r.returncode == 2 and "not a readable candump log" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.slow
def test_sim_vcu_runs_and_stops_cleanly() -> None:
    r = augv("sim-vcu", "--interface", "virtual", "--channel", "cli-test", "--duration", "0.3")
    assert r.returncode == 0, r.stderr
    events = [json.loads(line) for line in r.stdout.splitlines()]
    assert [e["event"] for e in events] == ["ready", "stopped"]
    assert events[1]["supervision"] == "NO_COMMAND" and events[1]["counts"]["bus_tx_frames"] >= 5


@pytest.mark.slow
def test_sim_vcu_rejects_a_bad_configuration(tmp_path: Path) -> None:
    cfg = tmp_path / "vcu.toml"
    cfg.write_text("[sim_vcu]\ncommand_timeout_ms = 5\n")
    r = augv("sim-vcu", "--config", str(cfg), "--interface", "virtual", "--duration", "0.1")
    assert r.returncode == 2
    assert "'command_timeout_ms'" in r.stderr and "from 20.0 to 10000.0" in r.stderr


def test_can_utils_log2asc_reads_a_project_log() -> None:
    """Interoperability with the real can-utils: its log2asc parses our candump file, frame for
    frame, direction flags included."""
    tool = shutil.which("log2asc")
    if tool is None:
        pytest.skip("can-utils is not installed (no log2asc on PATH)")
    path = DATA / "nav_session.log"
    r = subprocess.run([tool, "-I", str(path), "vcan0"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 0, r.stderr
    rows = [line.split() for line in r.stdout.splitlines() if " d 8 " in line]
    ours = list(can.LogReader(str(path)))
    assert len(rows) == len(ours) == 54
    for row, msg in zip(rows, ours, strict=True):
        assert int(row[2], 16) == msg.arbitration_id
        assert row[3] == ("Rx" if msg.is_rx else "Tx")
        assert bytes.fromhex("".join(row[6:14])) == bytes(msg.data)


@pytest.mark.slow
def test_a_gap_in_a_stream_is_reported_as_a_timeout(tmp_path: Path) -> None:
    lines = (DATA / "nav_session.log").read_text().splitlines()
    state_lines = [i for i, line in enumerate(lines) if " 180#" in line]
    gone = set(state_lines[10:20])  # 200 ms of VCU_State missing: more than 3 cycles of 20 ms
    path = tmp_path / "gap.log"
    path.write_text("\n".join(x for i, x in enumerate(lines) if i not in gone) + "\n")
    r = augv("can-decode", str(path))
    assert r.returncode == 0, r.stderr
    assert "VCU_State_timeouts=1" in r.stdout.splitlines()[-1]
    clean = augv("can-decode", str(DATA / "nav_session.log"))
    assert "timeouts" not in clean.stdout.splitlines()[-1]
