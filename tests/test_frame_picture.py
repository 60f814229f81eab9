"""A frame drawn from its status objects: the CLI writes the picture; bad files are refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from augv.app.cli import main
from augv.app.vehicle.status.codec import frame_message, map_message
from tests.frame_world import Loop
from tests.fusion_world import Box, World


def frame_file(path: Path) -> Path:
    loop = Loop(World(boxes=[Box(20.0, 21.0, -1.5, 2.5, 1.5)]),
                route=[(0.0, 0.0), (80.0, 0.0)])
    loop.run(38)  # the box in view, the path round it
    record = loop.records[-1]
    poll = {"class": "POLL", "frame": frame_message(record, record.command, seq=record.seq,
                                                      time_s=record.time_s, fix=None)}
    lines = [json.dumps(poll), json.dumps(map_message(record, loop.state.work.grid))]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.slow
def test_render_frame_writes_the_picture(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = frame_file(tmp_path / "frame.jsonl")
    out = tmp_path / "frame.png"
    assert main(["render-frame", str(src), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    assert "frame 38" in capsys.readouterr().out


def test_a_file_without_a_map_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "poll.jsonl"
    src.write_text(json.dumps({"class": "POLL", "frame": None}) + "\n")
    assert main(["render-frame", str(src), "--out", str(tmp_path / "x.png")]) == 2
    assert "no MAP object" in capsys.readouterr().err
