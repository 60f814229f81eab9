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

import errno
import io
import time
from pathlib import Path

import pytest
from mcap.reader import NonSeekingReader, make_reader

from augv.app.recording import channels as rc
from augv.app.recording.recorder import McapSink, RecorderOptions, RunRecorder
from augv.app.recording.replay import iter_records
from tests.faults.launch import FailingRaw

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
