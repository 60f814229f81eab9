"""The status benchmark measures what it says (its figures are not asserted)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from augv.app.benchmarks import status as bench


def test_the_benchmark_delivers_every_frame_to_every_reading_client(tmp_path: Path,
                                                                     run: Any) -> None:
    got = run(bench._with_clients(3, 25, tmp_path))
    assert got["delivered"] is True
    assert got["publish"].shape == got["loop"].shape == (25,)
    # the loop figure includes the publish call it starts with
    assert (got["loop"] >= got["publish"]).all()
    assert not list(tmp_path.iterdir())  # the socket went with the server
