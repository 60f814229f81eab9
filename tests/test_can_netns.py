"""Across processes: the navigation link and ``augv sim-vcu`` in separate processes.

Both run inside ONE private network namespace (``unshare -n``): there the multicast route of
``udp_multicast`` stays on the namespace's own loopback and cannot leave the machine. The pytest
process only spawns the namespace; inside it this file runs as a helper script (``__main__``
below) that starts ``augv sim-vcu``, drives it through :class:`VehicleLink`, stops it and prints
one JSON verdict, which the test checks. With ``socketcan`` the same helper runs on a ``vcan0``
created inside the namespace, where the kernel has CAN.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import errno
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Coroutine, Sequence
from pathlib import Path
from typing import Any

import can
import pytest

ROOT = Path(__file__).resolve().parent.parent
GROUP = "239.74.163.2"  # administratively scoped IPv4 group
NETNS_SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
VCAN_SETUP = "ip link add dev vcan0 type vcan && ip link set up vcan0"
VCAN_FAILED_EXIT = 97


def _unshare_problem() -> str | None:
    try:
        r = subprocess.run(["unshare", "-n", "true"], capture_output=True, text=True, timeout=10)
    except FileNotFoundError:
        return "unshare(1) is not installed"
    if r.returncode != 0:
        return f"unshare -n is not permitted here: {r.stderr.strip() or r.returncode}"
    return None


def _af_can_problem() -> str | None:
    family = getattr(socket, "AF_CAN", None)
    if family is None:
        return "this Python has no socket.AF_CAN"
    try:
        s = socket.socket(family, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"kernel has no CAN: socket(AF_CAN, SOCK_RAW, CAN_RAW) failed: {exc}"
    s.close()
    return None


@pytest.mark.slow
@pytest.mark.parametrize("interface", ["udp_multicast", "socketcan"])
def test_navigation_and_sim_vcu_in_separate_processes(interface: str, tmp_path: Path) -> None:
    problem = _unshare_problem()
    if problem:
        pytest.skip(problem)
    if interface == "socketcan":
        problem = _af_can_problem()
        if problem:
            pytest.skip(problem)
        channel = "vcan0"
        setup = f"{NETNS_SETUP} && {{ {VCAN_SETUP} || exit {VCAN_FAILED_EXIT}; }}"
    else:
        channel = GROUP
        setup = NETNS_SETUP
    helper = shlex.join(
        [
            sys.executable,
            str(Path(__file__).resolve()),
            "--interface",
            interface,
            "--channel",
            channel,
            "--vcu-log",
            str(tmp_path / "vcu.log"),
        ]
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        ["unshare", "-n", "sh", "-c", f"{setup} && exec {helper}"],
        capture_output=True,
        text=True,
        timeout=90,
        cwd=ROOT,
        env=env,
    )
    if interface == "socketcan" and proc.returncode == VCAN_FAILED_EXIT:
        pytest.skip(f"kernel cannot create vcan0: {proc.stderr.strip()}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    verdict = json.loads(proc.stdout.strip().splitlines()[-1])
    phases = verdict["phases"]
    before = phases["before"]
    assert before["ok"] >= 5 and before["echo_stale"] >= 5 and not before["valid"]
    assert phases["drive"]["valid"]
    assert phases["drive"]["supervision"] == "TRACKING"
    assert phases["drive"]["max_speed_mps"] > 0.5
    assert phases["silence"]["supervision"] == "SAFE_STOP"
    assert phases["silence"]["speed_mps"] < phases["drive"]["max_speed_mps"]
    assert phases["resume"]["supervision"] == "TRACKING"
    assert phases["estop"]["emergency_stop"] is True
    assert verdict["sim_vcu"]["event"] == "stopped" and verdict["sim_vcu_exit"] == 0
    assert verdict["sim_vcu"]["counts"]["safe_stops"] >= 1
    assert verdict["sim_vcu"]["counts"].get("crc_error", 0) == 0
    health = verdict["health"]
    assert health["vcu_state_ok"] > 100 and health.get("vcu_state_crc_error", 0) == 0
    assert verdict["leftover_children"] == []
    # the simulated VCU's log holds each frame once, on the bus it was on: no echo of its own
    # sent frames (udp_multicast loops them back), so a receiver's check finds no repetition
    logged = list(can.LogReader(str(tmp_path / "vcu.log")))
    assert logged and {m.channel for m in logged} == {channel}
    counts = verdict["sim_vcu"]["counts"]
    sent = [m for m in logged if not m.is_rx]
    received = [m for m in logged if m.is_rx]
    assert len(sent) == counts["bus_tx_frames"] and len(received) == counts["bus_rx_frames"]
    state_id = 0x180  # VCU_State: only the VCU sends it, so it is never logged as received
    assert {m.arbitration_id for m in sent} == {state_id}
    assert state_id not in {m.arbitration_id for m in received}
    assert counts["bus_own_echoes"] >= len(sent) - 5  # the loop-back copies, recognised
    decoded = subprocess.run(
        [sys.executable, "-m", "augv", "can-decode", "--json", str(tmp_path / "vcu.log")],
        capture_output=True, text=True, timeout=60, cwd=ROOT, check=True,
    )
    assert "repeated" not in decoded.stdout


# --- the helper, run inside the namespace ------------------------------------------------------


async def _wait_line(stream: asyncio.StreamReader, event: str, timeout_s: float) -> dict[str, Any]:
    async def read() -> dict[str, Any]:
        while True:
            line = await stream.readline()
            if not line:
                raise RuntimeError(f"sim-vcu ended before '{event}'")
            with contextlib.suppress(ValueError):
                record = json.loads(line)
                if record.get("event") == event:
                    return record  # type: ignore[no-any-return]

    return await asyncio.wait_for(read(), timeout_s)


async def _helper(interface: str, channel: str, vcu_log: str) -> dict[str, Any]:
    from augv.core.frame import Command, Mode
    from drivers.can_bus import CanConfig
    from drivers.vehicle_link import VehicleLink

    cfg = CanConfig(interface=interface, channel=channel)
    vcu = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "augv",
        "sim-vcu",
        "--interface",
        interface,
        "--channel",
        channel,
        # a bound on its life even if this helper is killed before it can stop it
        "--duration",
        "60",
        "--log",
        vcu_log,
        stdout=asyncio.subprocess.PIPE,
        cwd=ROOT,
    )
    assert vcu.stdout is not None
    result: dict[str, Any] = {"phases": {}}
    try:
        await _wait_line(vcu.stdout, "ready", 20.0)
        async with VehicleLink(cfg) as link:
            await link.wait_open(5.0)

            def snap() -> dict[str, Any]:
                s = link.latest_state()
                st = s.state
                return {
                    "valid": s.valid,
                    "supervision": None if st is None else st.supervision,
                    "speed_mps": None if st is None else st.speed_mps,
                    "emergency_stop": None if st is None else st.emergency_stop,
                }

            async def until(pred: Any, timeout_s: float) -> None:
                end = time.monotonic() + timeout_s
                while not pred() and time.monotonic() < end:
                    await asyncio.sleep(0.01)

            async def drive(seconds: float) -> float:
                top = 0.0
                deadline = time.monotonic()
                end = deadline + seconds
                while time.monotonic() < end:
                    link.send_command(Command(Mode.DRIVE, 0.0, 2.0))[1]
                    st = link.latest_state().state
                    top = max(top, 0.0 if st is None else st.speed_mps)
                    deadline += 0.1
                    await asyncio.sleep(max(0.0, deadline - time.monotonic()))
                return top

            # heard before any command: intact, but answering none (CommandEcho), so not taken
            await until(lambda: link.counts["vcu_state_ok"] >= 5, 10.0)
            result["phases"]["before"] = snap() | {
                "echo_stale": link.counts["vcu_state_echo_stale"],
                "ok": link.counts["vcu_state_ok"]}
            top = await drive(2.5)
            result["phases"]["drive"] = snap() | {"max_speed_mps": top}
            await asyncio.sleep(1.0)  # the planner falls silent
            result["phases"]["silence"] = snap()
            await drive(1.5)
            result["phases"]["resume"] = snap()
            vcu.send_signal(signal.SIGUSR1)
            await until(
                lambda: bool(
                    link.latest_state().state and link.latest_state().state.emergency_stop
                ),
                2.0,
            )
            result["phases"]["estop"] = snap()
            result["health"] = dict(link.counts)
        vcu.send_signal(signal.SIGTERM)
        result["sim_vcu"] = await _wait_line(vcu.stdout, "stopped", 10.0)
        result["sim_vcu_exit"] = await asyncio.wait_for(vcu.wait(), 10.0)
    finally:
        if vcu.returncode is None:
            vcu.kill()
            await vcu.wait()
    result["leftover_children"] = _children()
    return result


def _children() -> list[int]:
    """Live child processes of this helper (none may be left behind)."""
    me = os.getpid()
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == me and fields[0] != "Z":
                out.append(int(entry.name))
    return out


def inner_main(description: str, options: Sequence[str],
               scenario: Callable[[argparse.Namespace], Coroutine[Any, Any, dict[str, Any]]],
               bound_s: float) -> int:
    """The entry point of a test's helper run inside ``unshare -n``: ``--dir``, ``--out`` and
    the required ``options``; the scenario's verdict, under a bound, as JSON in ``--out``."""
    p = argparse.ArgumentParser(description=f"{description} (inside unshare -n)")
    for name in (*options, "--dir", "--out"):
        p.add_argument(name, required=True)
    args = p.parse_args()
    from augv.app import log

    log.configure(sys.stderr)
    verdict = asyncio.run(asyncio.wait_for(scenario(args), bound_s))
    Path(args.out).write_text(json.dumps(verdict))
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description="cross-process CAN helper (run inside unshare -n)")
    p.add_argument("--interface", required=True)
    p.add_argument("--channel", required=True)
    p.add_argument("--vcu-log", required=True)
    args = p.parse_args()
    from augv.app import log
    log.configure(sys.stderr)
    try:
        helper = _helper(args.interface, args.channel, args.vcu_log)
        verdict = asyncio.run(asyncio.wait_for(helper, 60.0))
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            print(f"address family not supported: {exc}", file=sys.stderr)
        raise
    print(json.dumps(verdict), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
