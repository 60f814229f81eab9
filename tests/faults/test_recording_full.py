"""Issue 21 (9): ``--record`` onto a disk that fills up, or fails.

The fault is injected at the recorder's I/O seam (:class:`~augv.app.recording.recorder.SinkFile`):
a file object that takes so many bytes and then fails every write with ``ENOSPC`` (a full disk:
truncating still works) or ``EIO`` (a dead disk: truncating fails too), as a small tmpfs would,
which needs root. First the sink alone, read back with the ``mcap`` reader; then the real
``augv run --record`` through its real devices with the same seam (``tests/faults/launch.py``):
the vehicle keeps driving, the status socket says the recording failed, and ``augv replay``
replays what was written.
"""

from __future__ import annotations

import asyncio
import errno
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import NonSeekingReader, make_reader

from augv.app.recording import channels as rc
from augv.app.recording.recorder import McapSink, RecorderOptions, RunRecorder
from augv.app.recording.replay import iter_records
from tests.faults.launch import FailingRaw
from tests.faults.process_harness import ROOT, Harness, run_in_netns

DEVICES = {"gps": "nmea"}
SMALL = RecorderOptions(chunk_bytes=4096, compression="none")


def _payload(k: int) -> bytes:
    return k.to_bytes(4, "little") * 256  # 1 KiB, different for every message


def _fill(sink: McapSink, n: int) -> None:
    sink.open(rc.run_channels(DEVICES, frames=False))
    for k in range(n):
        sink.write(rc.raw_topic("gps"), 1_000 + k, k, _payload(k))


def _read_all(path: Path) -> list[bytes]:
    with path.open("rb") as fh:
        return [m.data for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]


def test_a_full_disk_keeps_every_chunk_written_before_it(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    raw = FailingRaw(path.open("wb", buffering=0), 60_000, errno.ENOSPC)
    sink = McapSink(raw, options=SMALL)  # type: ignore[arg-type]
    _fill(sink, 200)
    assert sink.failure is not None and sink.failure.startswith("ENOSPC")
    assert sink.writer is None and sink.ended == "footer"  # its buffers let go
    assert sink.lost > 100 and sink.messages + sink.lost == 200
    sink.close({})
    raw.raw.close()
    # the mcap reader reads the file to its end, without a summary: the first messages, whole
    got = _read_all(path)
    assert 40 <= len(got) <= sink.messages
    assert got == [_payload(k) for k in range(len(got))]
    with path.open("rb") as fh:
        assert make_reader(fh).get_summary() is None  # the footer says there is none
    with path.open("rb") as fh:
        assert len(list(NonSeekingReader(fh).iter_messages(log_time_order=False))) == len(got)


def test_a_dead_disk_leaves_a_file_read_up_to_its_last_whole_chunk(tmp_path: Path) -> None:
    path = tmp_path / "dead.mcap"
    raw = FailingRaw(path.open("wb", buffering=0), 60_000, errno.EIO)
    sink = McapSink(raw, options=SMALL)  # type: ignore[arg-type]
    _fill(sink, 200)
    assert sink.failure is not None and sink.failure.startswith("EIO")
    assert sink.ended == "as-is"  # neither cut back nor ended: the disk took nothing more
    raw.raw.close()
    # the mcap reader stops at the piece of a record at the end ...
    with path.open("rb") as fh, pytest.raises(Exception):  # noqa: B017 - its own error types
        list(make_reader(fh).iter_messages(log_time_order=False))
    # ... and the replay's reader reads every whole chunk before it
    chunks = [r.data for r in iter_records(path)]
    assert len(chunks) >= 40 and chunks == [_payload(k) for k in range(len(chunks))]


def test_a_disk_full_from_the_start_is_no_error_of_the_run() -> None:
    raw = FailingRaw(io.BytesIO(), 20, errno.ENOSPC)  # not even the header fits
    sink = McapSink(raw, options=SMALL)  # type: ignore[arg-type]
    _fill(sink, 5)  # nothing raises
    assert sink.failure is not None and sink.ended == "empty" and sink.lost == 5


def test_the_recorder_stops_taking_items_once_its_file_failed(tmp_path: Path) -> None:
    raw = FailingRaw(io.BytesIO(), 30_000, errno.ENOSPC)
    sink = McapSink(raw, options=SMALL)  # type: ignore[arg-type]
    rec = RunRecorder(None, DEVICES, [sink], SMALL)
    rec.start()
    try:
        for k in range(400):
            rec.chunk("gps", 1.0 + k * 1e-3, _payload(k))
        deadline = time.monotonic() + 30.0  # a bound on a hang, not a measurement
        while not rec.stopped and time.monotonic() < deadline:
            time.sleep(0.01)
        state = rec.state()
        assert rec.stopped and state["state"] == "failed"
        assert str(state["error"]).startswith("ENOSPC")
        # memory stays bounded: nothing more is queued
        for k in range(1000):
            rec.chunk("gps", 2.0 + k * 1e-3, _payload(k))
        assert len(rec._queue) == 0
    finally:
        rec.close()
    assert rec.state()["state"] == "failed"


# --- the real augv run ---------------------------------------------------------------------------


@pytest.mark.slow
def test_augv_run_keeps_driving_when_its_recording_disk_fills(tmp_path: Path) -> None:
    v = run_in_netns("tests.faults.test_recording_full", tmp_path)
    assert v["first_drive"]
    # the recording failed, the run did not: it drives on, no STOP for it (a loaded machine
    # may make a frame late or an input stale meanwhile: those STOPs are not the recording's)
    rec = v["recording"]
    assert rec["state"] == "failed" and rec["error"].startswith("ENOSPC"), rec
    assert v["drive_after_failure"] and "INTERNAL_ERROR" not in v["reasons_after_failure"], v
    assert v["failure_logged"] and v["exit"] == 0
    # what was written before is a valid MCAP file: the mcap reader reads it to its end
    assert v["mcap_messages"] > 0 and v["mcap_frames"] > 0 and v["mcap_error"] is None
    # and augv replay replays it: every frame's command identical
    replay = v["replay"]
    assert replay["frames"] > 0 and replay["identical_commands"] == replay["frames"], replay
    assert replay["ended"] == "no summary"
    # a disk that died mid-record (the file ends inside a chunk): replayed up to there
    cut = v["replay_cut"]
    assert 0 < cut["frames"] < replay["frames"] and cut["identical"] and cut["ended"] == "truncated"
    assert v["leftover_children"] == []


DISK_BYTES = 400_000  # the file's first chunks, some seconds in


async def scenario(h: Harness) -> dict[str, Any]:
    await h.start()
    out = h.folder / "run.mcap"
    run = await h.augv_run("run", "--record", str(out),
                           env={"AUGV_FAULT_DISK": f"ENOSPC:{DISK_BYTES}"})
    v: dict[str, Any] = {"first_drive": await h.first_drive(run) is not None}
    failed = await run.wait_event("recording_failed", 60.0)
    t_fail = time.monotonic()
    v["failure_logged"] = failed is not None
    drive = await h.tap.wait(lambda f: f.mode == "DRIVE", t_fail + 0.5, 20.0)
    frame = await run.apoll()
    v["recording"] = ((frame or {}).get("faults") or {}).get("recording")
    after = h.tap.commands(t_fail)
    v["drive_after_failure"] = drive is not None
    v["reasons_after_failure"] = sorted({f.reason for f in after})
    v["exit"] = await h.stop_run(run)
    messages = frames = 0
    v["mcap_error"] = None
    try:
        with out.open("rb") as fh:
            for _, channel, _m in make_reader(fh).iter_messages(log_time_order=False):
                messages += 1
                frames += channel.topic == rc.FRAME
    except Exception as exc:  # the verdict says what the reader raised
        v["mcap_error"] = repr(exc)
    v["mcap_messages"], v["mcap_frames"] = messages, frames
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "augv", "replay", "--json", str(out),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)))
    stdout, stderr = await proc.communicate()
    try:
        v["replay"] = json.loads(stdout.decode().strip().splitlines()[-1])
    except (ValueError, IndexError):
        v["replay"] = {"frames": 0, "stderr": stderr.decode()[-2000:]}
    from augv.app.recording.replay import replay_file

    data = out.read_bytes()
    cut = h.folder / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])  # no footer, the end inside a chunk
    r = await asyncio.to_thread(replay_file, cut)
    v["replay_cut"] = {"frames": r.frames, "identical": r.identical, "ended": r.ended}
    return v
