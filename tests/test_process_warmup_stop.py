"""``augv run`` honours SIGTERM and SIGINT during its warm-up, which holds the event loop for as
long as the Numba kernels take to compile (minutes on a cold cache on a busy machine): the
process ends there, exit 0, with a ``shutdown`` event and a valid recording without frames; the
bus is not open yet, so nothing is sent."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _events(out: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in out.read_text().splitlines() if line.startswith("{")]


@pytest.mark.slow
@pytest.mark.parametrize("sigs", [
    [signal.SIGTERM], [signal.SIGINT],
    # Ctrl-C at augv sim's terminal reaches the process, and augv sim's SIGTERM follows it
    [signal.SIGINT, signal.SIGTERM],
], ids=["term", "int", "int-then-term"])
def test_a_stop_signal_during_the_warm_up_ends_the_process_there(
    tmp_path: Path, sigs: list[signal.Signals],
) -> None:
    config = tmp_path / "augv.toml"
    # the bus never leaves the process (a virtual one), in case the warm-up were over early
    config.write_text(f'base = "{ROOT / "config" / "augv-sim.toml"}"\n'
                      '[can]\ninterface = "virtual"\nchannel = "warm-up-test"\n')
    out = tmp_path / "run.log"
    recording = tmp_path / "run.mcap"
    # an empty Numba cache: the warm-up compiles every kernel, far longer than this test waits
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    with out.open("wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "augv", "run", "--config", str(config), "--no-status",
             "--record", str(recording)],
            stdout=fh, stderr=subprocess.STDOUT, cwd=tmp_path, env=env)
    try:
        deadline = time.monotonic() + 120.0
        while not any(e.get("event") == "warming_up" for e in _events(out)):
            assert proc.poll() is None, out.read_text()[-2000:]
            assert time.monotonic() < deadline, "the warm-up never started"
            time.sleep(0.1)
        time.sleep(1.0)  # inside the compilation
        for sig in sigs:
            proc.send_signal(sig)
            time.sleep(0.05)
        # ended by the signal, not by the end of the warm-up (a bound, not a timing)
        assert proc.wait(60.0) == 0, out.read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    events = _events(out)
    kinds = [e.get("event") for e in events]
    assert "ready" not in kinds and "frame_failed" not in kinds, kinds
    shutdown = next(e for e in events if e.get("event") == "shutdown")
    assert shutdown["during"] == "warm_up" and shutdown["signal"] == sigs[0].name
    assert "Traceback" not in out.read_text()
    # the recording is a finished MCAP file: its metadata, no frame
    from mcap.reader import make_reader

    with recording.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 0
    assert meta["recorder"]["dropped"] == "0"
