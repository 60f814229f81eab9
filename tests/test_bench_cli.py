"""``augv bench``: targets in the help, usage errors exit 2, progress on stderr, rows as they
are measured, one key name per meaning."""

from __future__ import annotations

import json
import re
import types
from pathlib import Path

import pytest

from augv.app.cli import main
from augv.app.commands import bench

# the targets, read from the benchmark modules' source (not through the command's discovery)
TARGETS = sorted({
    m.group(1)
    for f in (Path(__file__).resolve().parents[1] / "augv" / "app" / "benchmarks").glob("*.py")
    if (m := re.search(r'^TARGET = "([a-z]+)"', f.read_text(), re.M))
})


pytestmark = pytest.mark.usefixtures("restore_logging")


def test_rows_are_printed_as_they_are_measured(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    seen_between: list[tuple[str, str]] = []

    def run(quick: bool, progress):  # a benchmark of two slow steps
        progress("step one")
        yield {"name": "one", "median_ms": 1.5}
        seen_between.append(capsys.readouterr())  # what a user sees while step two runs
        progress("step two")
        yield {"name": "two words", "median_ms": 2.0, "grid": "75x75"}

    fake = types.ModuleType("fake_bench")
    fake.TARGET = "fake"  # type: ignore[attr-defined]
    fake.run = run  # type: ignore[attr-defined]
    monkeypatch.setattr(bench, "_modules", lambda: {"fake": [fake]})
    assert main(["bench", "fake"]) == 0
    (between,) = seen_between
    assert between.out == "name=one median_ms=1.5\n"
    assert "step one" in between.err and "step two" not in between.err
    rest = capsys.readouterr()
    assert rest.out == 'name="two words" median_ms=2 grid=75x75\n'
    assert "step two" in rest.err and "done: 2 rows" in rest.err


def test_targets_are_listed_and_an_unknown_one_is_a_usage_error(
    capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["bench", "--help"])
    assert info.value.code == 0
    help_words = " ".join(capsys.readouterr().out.split())  # argparse wraps to the terminal
    assert "what to measure: " + ", ".join(TARGETS) in help_words
    with pytest.raises(SystemExit) as info:
        main(["bench", "nope"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'nope' (choose from " + ", ".join(map(repr, TARGETS)) + ")" in err


def test_decode_rows_share_their_key_names(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "decode", "--quick", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 6 and all("name" in r and "bench" not in r for r in rows)
    assert all(r["x_real_rate"] > 0 for r in rows)
