"""``augv run --record`` against the simulated devices, then ``augv replay`` of its file.

The unmodified process runs in a private network namespace (``unshare -n``) against the
simulated GPS (pty), LMS2xx (pty) and CoLa B scanner (TCP on 127.0.0.1) and ``augv sim-vcu`` on
``udp_multicast``, as tests/test_process.py runs it, with ``--record``; a tap on the bus keeps
every ``NAV_Command`` the VCU was sent. The helper (this file, run as a script inside the
namespace) drives the run: the vehicle drives, a scanner is cut and restored, SIGTERM. The test
then reads the file back with the ``mcap`` reader (independently of the replay) and runs
``augv replay`` on it."""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.driver_helpers import end_run  # noqa: E402
from tests.test_can_netns import GROUP, NETNS_SETUP, _unshare_problem  # noqa: E402

RUN_S = 6.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    problem = _unshare_problem()
    if problem:
        pytest.skip(problem)
    folder = tmp_path_factory.mktemp("recorded-run")
    out = folder / "verdict.json"
    helper = shlex.join([sys.executable, str(Path(__file__).resolve()), "--dir", str(folder),
                         "--out", str(out)])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(["unshare", "-n", "sh", "-c", f"{NETNS_SETUP} && exec {helper}"],
                          capture_output=True, text=True, timeout=240, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr[-4000:]
    verdict: dict[str, Any] = json.loads(out.read_text())
    verdict["file"] = folder / "run.mcap"
    verdict["dir"] = folder
    return verdict


def _read(path: Path) -> tuple[Any, list[tuple[Any, Any, Any]]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
    return summary, messages


@pytest.mark.slow
def test_the_recording_holds_what_the_vehicle_was_sent(recorded: dict[str, Any]) -> None:
    from augv.core.protocols.can import CanCodec

    assert recorded["run_exit"] == 0
    _, messages = _read(recorded["file"])
    tx = [json.loads(m.data) for _, ch, m in messages if ch.topic == "/can"]
    ours = [f for f in tx if f["direction"].startswith("tx") and f["id"] == 0x200]
    sent = [bytes.fromhex(f["data"]) for f in ours if f["direction"] == "tx"]
    # the bytes a listener on the bus received are the bytes the recording says were sent,
    # frame for frame (the listener may have joined a few frames late)
    bus = [bytes.fromhex(h) for h in recorded["bus"]]
    assert len(bus) > 50
    start = sent.index(bus[0])
    assert sent[start:] == bus
    # and each frame's /command is what its NAV_Command says, decoded by the DBC here
    codec = CanCodec()
    commands = [json.loads(m.data) for _, ch, m in messages if ch.topic == "/command"]
    # every frame's NAV_Command, sent or refused (before the bus opened)
    decoded = [codec.decode(0x200, bytes.fromhex(f["data"])).signals  # type: ignore[union-attr]
               for f in ours]
    assert len(decoded) == len(commands) + 1  # + the SHUTDOWN STOP, sent after the last frame
    for c, d in zip(commands, decoded, strict=False):
        assert (c["mode"], c["stop_reason"]) == (d["Mode"], d["StopReason"])
        assert abs(c["speed_mps"] - d["Speed"]) < 0.01
    assert (decoded[-1]["Mode"], decoded[-1]["StopReason"]) == ("STOP", "SHUTDOWN")
    assert any(c["mode"] == "DRIVE" for c in commands)
    # one /frame per frame, numbered 1, 2, ...; the file in the run-wide order
    frames = [json.loads(m.data) for _, ch, m in messages if ch.topic == "/frame"]
    assert [f["seq"] for f in frames] == list(range(1, len(frames) + 1))
    assert [f["sent"] for f in frames] == [
        {k: c[k] for k in ("mode", "heading_deg", "speed_mps", "stop_reason")} for c in commands]
    seqs = [m.sequence for _, ch, m in messages]
    assert seqs == sorted(seqs)
    # the bus frames' log times are when the process heard them, in order; a VCU_State's own
    # receive time (its publish time) may be before the command logged just ahead of it
    can_msgs = [m for _, ch, m in messages if ch.topic == "/can"]
    assert [m.log_time for m in can_msgs] == sorted(m.log_time for m in can_msgs)
    assert all(m.publish_time <= m.log_time for m in can_msgs)


@pytest.mark.slow
def test_the_replay_gives_the_recorded_commands_frame_by_frame(recorded: dict[str, Any]) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "augv", "replay", str(recorded["file"]), "--json"],
        capture_output=True, text=True, timeout=240, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    report = json.loads(proc.stdout.splitlines()[-1])
    _, messages = _read(recorded["file"])
    frames = [json.loads(m.data) for _, ch, m in messages if ch.topic == "/frame"]
    assert report["frames"] == len(frames)
    assert report["identical_commands"] == report["frames"]
    assert report["identical_inputs"] == report["frames"]
    assert report["first_difference"] is None


# --- the helper, run inside the namespace ------------------------------------------------------


def test_record_meta_names_the_scenario_and_seed_and_nothing_else() -> None:
    from augv.app.commands.run import record_meta
    from augv.core.errors import InputError

    assert record_meta(["scenario=loop-1km", "seed=3", "seed=4"], True) == {
        "scenario": "loop-1km", "seed": "4"}
    for bad in ("version=9", "scenario", "=3"):
        with pytest.raises(InputError, match="--record-meta"):
            record_meta([bad], True)
    with pytest.raises(InputError, match="only with --record"):
        record_meta(["seed=1"], False)


class BusTap:
    """Every NAV_Command's bytes on the bus, and when each arrived."""

    def __init__(self) -> None:
        import can

        self.bus = can.Bus(interface="udp_multicast", channel=GROUP, port=43113, fd=False)
        self.frames: list[tuple[float, bytes]] = []

    async def listen(self) -> None:
        while True:
            msg = await asyncio.to_thread(self.bus.recv, 0.1)
            if msg is not None and msg.arbitration_id == 0x200:
                self.frames.append((time.monotonic(), bytes(msg.data)))

    async def wait_drive(self, timeout_s: float) -> bool:
        from augv.core.protocols.can import CanCodec

        codec, end = CanCodec(), time.monotonic() + timeout_s
        while time.monotonic() < end:
            for _, data in self.frames:
                d = codec.decode(0x200, data)
                if d is not None and d.signals["Mode"] == "DRIVE":
                    return True
            await asyncio.sleep(0.05)
        return False


def _write_config(devices: Any, folder: Path) -> Path:
    """The shipped configuration with its devices pointed at the simulated ones, the bus on
    ``udp_multicast`` and a route 220 m north of the start."""
    import tomllib

    import tomli_w

    from augv.app.sim.devices import process_config

    route = folder / "route.csv"
    route.write_text("lat,lon\n1.300000000,103.800000000\n1.302000000,103.8\n")
    base = tomllib.loads((ROOT / "config" / "augv.toml").read_text())
    cfg = process_config(base, devices, interface="udp_multicast", channel=GROUP,
                         route_file=route)
    path = folder / "augv-test.toml"
    path.write_bytes(tomli_w.dumps(cfg).encode())
    return path


async def _scenario(folder: Path) -> dict[str, Any]:
    from augv.app.sim.devices import open_ground_devices
    from drivers.sim.gps import straight_line

    devices = open_ground_devices(folder / "dev", straight_line(1.3, 103.8, 3.0, 0.0))
    await devices.start()
    config = _write_config(devices, folder)
    tap = BusTap()
    listening = asyncio.create_task(tap.listen())
    vcu = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "sim-vcu", "--interface", "udp_multicast", "--channel",
        GROUP, "--duration", "200", stdout=asyncio.subprocess.DEVNULL, cwd=ROOT)
    log = (folder / "run.log").open("w")
    run = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "run", "--config", str(config), "--no-status",
        "--record", str(folder / "run.mcap"), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    verdict: dict[str, Any] = {}
    try:
        verdict["drove"] = await tap.wait_drive(60.0)
        await asyncio.sleep(RUN_S / 2)
        await devices.cut("lasers.terrain")  # a session ends and a new one starts, recorded
        await asyncio.sleep(1.0)
        await devices.restore("lasers.terrain")
        await asyncio.sleep(RUN_S / 2)
        run.send_signal(signal.SIGTERM)
        verdict["run_exit"] = await asyncio.wait_for(run.wait(), 60.0)
        await asyncio.sleep(0.3)
        verdict["bus"] = [data.hex() for _, data in tap.frames]
    finally:
        await end_run(run, vcu, log, listening, tap, devices)
    return verdict


def main() -> int:
    p = argparse.ArgumentParser(description="augv run --record against simulated devices")
    p.add_argument("--dir", required=True)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    from augv.app import log

    log.configure(sys.stderr)
    verdict = asyncio.run(asyncio.wait_for(_scenario(Path(args.dir)), 200.0))
    Path(args.out).write_text(json.dumps(verdict))
    return 0


if __name__ == "__main__":
    sys.exit(main())
