"""``augv plan`` on cost maps of every dtype, held to the independent oracle."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from augv.app.cli import main
from tests.oracles import csgraph_field

IMPASSABLE = 9999
UNREACHABLE = 999999
# a wall value each dtype can hold: its largest where 9999 does not fit
WALLS = {"uint8": 255, "int8": 127, "int16": 9999, "uint16": 65535, "int64": 2**40,
         "float32": 1e9}


pytestmark = pytest.mark.usefixtures("restore_logging")


@pytest.mark.parametrize("diagonal", ["1", "1.4"])
@pytest.mark.parametrize("dtype", list(WALLS))
def test_every_dtype_plans_through_the_cli_as_the_oracle_says(
    dtype: str, diagonal: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(len(dtype))
    wide = rng.choice(np.array([1, 3, 5, IMPASSABLE]), size=(30, 40), p=[0.3, 0.4, 0.1, 0.2])
    wide[29, 20] = wide[0, 20] = 3
    narrow = np.where(wide == IMPASSABLE, WALLS[dtype], wide).astype(dtype)
    np.save(tmp_path / "cost.npy", narrow)
    code = main(["plan", "--cost", str(tmp_path / "cost.npy"), "--goal", "29,20",
                 "--start", "0,20", "--diagonal", diagonal,
                 "--values-out", str(tmp_path / "V.npy"), "--path-out", str(tmp_path / "p.json")])
    out = capsys.readouterr().out
    assert code == 0
    oracle = csgraph_field(wide, (29, 20), diagonal)
    values = np.load(tmp_path / "V.npy")
    np.testing.assert_array_equal(values, np.where(np.isfinite(oracle), oracle, UNREACHABLE))
    summary = json.loads(out)
    scale = 10 if diagonal == "1.4" else 1
    assert summary["values_scale"] == scale and summary["diagonal"] == diagonal
    assert summary["reachable"] == np.isfinite(oracle[0, 20])
    if summary["reachable"]:
        assert round(summary["cost"] * scale) == oracle[0, 20]
        doc = json.loads((tmp_path / "p.json").read_text())
        assert doc["cells"][0] == [0, 20] and doc["cells"][-1] == [29, 20]
        assert summary["path_cells"] == len(doc["cells"])
        assert all(wide[r, c] < IMPASSABLE for r, c in doc["cells"])
    else:
        assert summary["cost"] is None and summary["path_cells"] == 0
