"""``augv convert``: augv-raw recordings from tests/data become MCAP files holding the same bytes
and decoding to the same fixes and scans.

The oracle is ``augv decode`` run on the augv-raw file itself (its JSON lines), and the bytes the
augv-raw parser reads from it; the MCAP file is read with the ``mcap`` reader and its protobuf
messages decoded by ``mcap-protobuf-support`` from the schemas stored in the file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from drivers import recording

ROOT = Path(__file__).resolve().parent.parent
RAW = ROOT / "tests" / "data" / "raw"


def _augv(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "augv", *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, check=False)


def _decoded(path: Path, topic: str) -> list[tuple[int, Any]]:
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return [(m.log_time, obj) for _, _, m, obj in
                reader.iter_decoded_messages(topics=[topic], log_time_order=False)]


def _raw(path: Path, topic: str) -> list[tuple[int, bytes]]:
    with path.open("rb") as fh:
        return [(m.log_time, m.data) for _, _, m in
                make_reader(fh).iter_messages(topics=[topic], log_time_order=False)]


def _decode_lines(family: str, path: Path) -> list[dict[str, Any]]:
    proc = _augv("decode", family, str(path))
    assert proc.returncode == 0, proc.stderr
    return [json.loads(line) for line in proc.stdout.splitlines()[:-1]]


def test_the_rx210_recording_converts_to_the_same_bytes_and_fixes(tmp_path: Path) -> None:
    src = RAW / "rx210.augv-raw"
    out = tmp_path / "rx210.mcap"
    proc = _augv("convert", str(src), "--out", str(out), "--family", "nmea")
    assert proc.returncode == 0, proc.stderr
    header, records = recording.parse_recording(src.read_bytes())
    data = [r for r in records if r.kind == recording.DATA]
    # the bytes, read for read, at their recorded times after the recording's start
    raw = _raw(out, "/raw/gps")
    assert [d for _, d in raw] == [r.data for r in data]
    t0 = raw[0][0]
    assert [(t - t0) / 1e9 for t, _ in raw] == pytest.approx([r.t - data[0].t for r in data],
                                                             abs=1e-9)
    # the fixes augv decode finds in the augv-raw file, every one with a position
    want = [f for f in _decode_lines("nmea", src) if f.get("lat") is not None]
    got = _decoded(out, "/gps/fix")
    assert len(got) == len(want) == 48
    for (_, fix), w in zip(got, want, strict=True):
        assert fix.latitude == pytest.approx(w["lat"], abs=1e-9)
        assert fix.longitude == pytest.approx(w["lon"], abs=1e-9)
    # each fix is stamped with the receive time of the read that completed its cycle
    raw_times = {t for t, _ in raw}
    assert all(t in raw_times for t, _ in got)
    # and the file still reads as a device recording (augv decode, augv replay-serial)
    assert recording.payload(out.read_bytes()) == recording.payload(src.read_bytes())
    h, notes = recording.read_device_recording(out.read_bytes())
    assert h["source"] == header["source"] and h["family"] == "nmea"
    assert next(n.data for n in notes if n.kind == recording.NOTE) == b"open 1"


def test_the_lms200_recording_converts_to_the_same_scans(tmp_path: Path) -> None:
    src = RAW / "lms200-stream50.augv-raw"
    out = tmp_path / "lms.mcap"
    proc = _augv("convert", str(src), "--out", str(out), "--family", "lms2xx",
                 "--device", "front")
    assert proc.returncode == 0, proc.stderr
    want = [s for s in _decode_lines("lms2xx", src) if s["type"] == "scan"]
    got = _decoded(out, "/lasers/front/scan")
    assert len(got) == len(want) == 50
    for (_, scan), w in zip(got, want, strict=True):
        ranges = np.array([np.nan if r is None else r for r in w["ranges"]])
        assert np.allclose(np.array(scan.ranges), ranges, equal_nan=True, atol=1e-6)
        assert scan.start_angle == pytest.approx(w["angle_min_rad"])
        assert scan.end_angle == pytest.approx(w["angle_max_rad"])
        assert scan.frame_id == "lasers.front"
    assert [d for _, d in _raw(out, "/raw/front")] == [
        r.data for r in recording.parse_recording(src.read_bytes())[1]
        if r.kind == recording.DATA]


def test_a_file_that_is_not_augv_raw_is_refused(tmp_path: Path) -> None:
    proc = _augv("convert", str(ROOT / "tests" / "data" / "gps" / "rx210.log"), "--out",
                 str(tmp_path / "x.mcap"), "--family", "nmea")
    assert proc.returncode == 2 and "augv-raw" in proc.stderr
    assert not (tmp_path / "x.mcap").exists()
