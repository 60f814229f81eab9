"""The paper's figures as scenarios: each behaves as the paper describes, asserted on the grids."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from augv.core.errors import ConfigError
from augv.core.planner import wavefront_values
from augv.core.scene import list_scenarios, load_scenario, run_scenario
from tests.oracles import mcp_field

IMPASSABLE = 9999


def bellman_violations(cost: np.ndarray, values: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Cells whose value is not min over neighbours + T (unit diagonal weights)."""
    rows, cols = cost.shape
    pad = np.full((rows + 2, cols + 2), np.inf)
    pad[1:-1, 1:-1] = np.where(values >= 999999, np.inf, values)
    best = np.full((rows, cols), np.inf)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                best = np.minimum(best, pad[1 + dr : rows + 1 + dr, 1 + dc : cols + 1 + dc])
    want = best + cost
    bad = (cost < IMPASSABLE) & np.isfinite(want) & (values != want)
    bad[goal] = False
    return bad


def test_figure5_single_wavefront_is_exact_for_constant_cost() -> None:
    sc = load_scenario("fig5_constant_cost")
    run = run_scenario(sc)
    cost = run.costmap.cost
    assert set(np.unique(cost)) == {1, IMPASSABLE}
    wave = wavefront_values(cost, sc.goal, diagonal="1")
    np.testing.assert_array_equal(wave, run.result.values)
    assert not bellman_violations(cost, wave, sc.goal).any()


@pytest.mark.parametrize("impl", ["fast", "reference"])
def test_figures6_7_wavefront_fault_line_and_mdt_repairs_it(impl: str) -> None:
    sc = load_scenario("fig6_7_varying_cost")
    run = run_scenario(sc, impl)
    cost = run.costmap.cost
    wave = wavefront_values(cost, sc.goal, diagonal="1")
    faults = bellman_violations(cost, wave, sc.goal)
    # Figure 6: the fronts meet behind the wall (right of it) with inconsistent values
    assert faults.any()
    wall_cols = np.flatnonzero((cost >= IMPASSABLE).any(axis=0))
    fault_cols = np.flatnonzero(faults.any(axis=0))
    assert fault_cols.min() > wall_cols.max()
    assert np.all(wave >= run.result.values)  # the single pass only over-estimates
    # Figure 7: the MDT field is consistent everywhere and exact
    assert not bellman_violations(cost, run.result.values, sc.goal).any()
    expected = mcp_field(cost, sc.goal)
    np.testing.assert_array_equal(run.result.values, np.where(np.isfinite(expected), expected,
                                                               999999).astype(np.int64))
    # and the wrong field would have sent the vehicle the expensive way
    assert run.result.values[sc.start] < wave[sc.start]


def test_figure6_values_beside_the_wall_are_the_papers() -> None:
    """Right of the wall (columns 9..16), rows 3..5: the single wavefront brings 30, 33, 36 up
    from the expensive lower half beside the 16, 17, 18 that came round the top (Figure 6); the
    MDT gives every cell of row 5 the 13 above it plus its T = 3, and so on down (Figure 7)."""
    sc = load_scenario("fig6_7_varying_cost")
    run = run_scenario(sc)
    wave = wavefront_values(run.costmap.cost, sc.goal, diagonal="1")
    right = np.s_[3:6, 9:17]
    assert wave[right][::-1].tolist() == [
        [30, 30, 30, 30, 33, 16, 17, 18],  # row 5
        [27, 27, 27, 30, 33, 36, 19, 20],  # row 4
        [24, 24, 27, 30, 33, 36, 39, 22],  # row 3
    ]
    assert (wave[4, 14], wave[5, 14]) == (36, 16), "36 beside 16: a fault of 17 over T = 3"
    assert run.result.values[right][::-1].tolist() == [
        [16, 16, 16, 16, 16, 16, 17, 18],
        [19, 19, 19, 19, 19, 19, 19, 20],
        [22, 22, 22, 22, 22, 22, 22, 22],
    ]


def test_figure8_path_leaves_the_road_around_the_obstacle_and_rejoins() -> None:
    sc = load_scenario("fig8_road_side_obstacle")
    run = run_scenario(sc)
    cm, res, grid = run.costmap, run.result, sc.grid
    assert res.reachable
    on_road = cm.road[res.cells[:, 0], res.cells[:, 1]]
    xy = res.metres(grid)
    obstacle_x = (8.6, 11.0)
    beside = (xy[:, 0] >= obstacle_x[0]) & (xy[:, 0] <= obstacle_x[1])
    assert on_road[0] and on_road[-1]
    assert not on_road[beside].any(), "beside the obstacle no road cell is free"
    before = np.flatnonzero(on_road & (xy[:, 0] < obstacle_x[0]))
    after = np.flatnonzero(on_road & (xy[:, 0] > obstacle_x[1]))
    assert len(before) > 10 and len(after) > 10, "follows the road before and after"
    # the road between the obstacle and its far edge is narrower than the vehicle
    road_left_edge, obstacle_left = 3.5, 1.0
    assert road_left_edge - obstacle_left < sc.config.vehicle.width_m
    # keep the body clear: lateral distance from every obstacle cell >= half width + margin
    ox, oy = grid.cell_centres()
    obs = np.stack([ox[cm.obstacle], oy[cm.obstacle]], axis=1)
    lateral = sc.config.vehicle.width_m / 2 + sc.config.cspace.lateral_margin_m
    for x, y in xy:
        close = np.abs(obs[:, 0] - x) <= 0.4 + 1e-9
        if close.any():
            assert np.min(np.abs(obs[close, 1] - y)) > lateral - 1e-9
    assert not cm.cspace[res.cells[:, 0], res.cells[:, 1]].any()


def test_figure9_crosses_the_narrow_trench_at_its_neck_and_avoids_the_wide_one() -> None:
    sc = load_scenario("fig9_trenches")
    run = run_scenario(sc)
    cm, res, grid = run.costmap, run.result, sc.grid
    assert res.reachable
    xs, ys = grid.cell_centres()
    first = cm.trench & (xs < 9.0)
    # the crossable trench is trench cost, nowhere impassable
    assert np.all(cm.cost[first] == sc.config.costs.trench)
    thickness = first.sum(axis=0)  # trench cells per column (the trench runs along y)
    neck = thickness.min()
    assert neck == 2
    crossed = first[res.cells[:, 0], res.cells[:, 1]]
    assert crossed.sum() == neck, "crosses where the trench is narrowest"
    cols = res.cells[crossed, 1]
    assert np.all(thickness[cols] == neck) and len(set(cols.tolist())) == 1, (
        "straight across the axis"
    )
    wide = (xs >= 12.0) & (xs <= 14.3) & (ys <= 1.0)
    assert np.all(cm.cost[wide] == IMPASSABLE), "the 2.4 m trench is an obstacle"
    assert not wide[res.cells[:, 0], res.cells[:, 1]].any()
    assert not cm.cspace[res.cells[:, 0], res.cells[:, 1]].any()


@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_every_scenario_fast_equals_reference(path: Path) -> None:
    sc = load_scenario(path)
    fast = run_scenario(sc, "fast").result
    ref = run_scenario(sc, "reference").result
    np.testing.assert_array_equal(fast.values, ref.values)
    assert fast.cost == ref.cost


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('name = "x"\ngoal_cell = [0, 0]\n', "exactly one of start_m, start_cell"),
        ('name = "x"\nstart_cell = [0, 0]\ngoal_cell = [99, 0]\n', "outside the grid"),
        ('name = "x"\nstart_cell = [0,0]\ngoal_m = [0.0, 0.0]\n', "outside the grid"),
        ('start_cell = [0,0]\ngoal_cell = [1,1]\n', "missing required key 'name'"),
        ('name = "x"\nstart_cell = [0,0]\ngoal_cell = [1,1]\n[[obstacle]]\ncost = 3\n',
         "exactly one of rect_m"),
        ('name = "x"\nstart_cell = [0,0]\ngoal_cell = [1,1]\n[[obstacle]]\nrect_m = [1, 2]\n',
         "'rect_m'"),
        ('name = "x"\nstart_cell = [0,0]\ngoal_cell = [1,1]\n[[terrain]]\nrect_cells = [0,0,1,1]\n',
         "'cost'"),
        ('name = "x"\nstart_cell = [0,0]\ngoal_cell = [1,1]\nspeed = 3\n', "unknown key 'speed'"),
    ],
)
def test_malformed_scenarios_are_clear_errors(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=None) as info:
        load_scenario(p)
    assert needle in str(info.value)


@pytest.mark.slow
def test_render_writes_png_and_ascii(tmp_path: Path) -> None:
    out = tmp_path / "fig.png"
    proc = subprocess.run(
        [sys.executable, "-m", "augv", "render", "fig6_7_varying_cost", "--out", str(out),
         "--ascii"],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "V (single FIFO wavefront (no reduce))" in proc.stdout
    assert "*" in proc.stdout and "S" in proc.stdout and "G" in proc.stdout
    bad = subprocess.run([sys.executable, "-m", "augv", "render", "no_such_scenario"],
                         capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and "known names are" in bad.stderr
    assert "Traceback" not in bad.stderr


@pytest.mark.slow
def test_plan_cli_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    cost = rng.choice(np.array([1, 3, 5, 9999], dtype=np.int32), size=(75, 75))
    cost[74, 37] = 1
    cost[0, 37] = 3
    np.save(tmp_path / "cost.npy", cost)
    cmd = [sys.executable, "-m", "augv", "plan", "--cost", str(tmp_path / "cost.npy"),
           "--goal", "74,37", "--start", "0,37", "--values-out", str(tmp_path / "V.npy"),
           "--path-out", str(tmp_path / "path.json")]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "path.json").read_text())
    values = np.load(tmp_path / "V.npy")
    assert doc["reachable"] and doc["cells"][0] == [0, 37] and doc["cells"][-1] == [74, 37]
    # the cost in the cost map's units; V.npy holds it times values_scale (10 for diagonal 1.4)
    assert doc["diagonal"] == "1.4" and doc["values_scale"] == 10
    assert round(doc["cost"] * 10) == values[0, 37]
    assert doc["path_cells"] == len(doc["cells"]) == len(doc["metres"])
    assert json.loads(proc.stdout) == {k: v for k, v in doc.items() if k not in ("cells", "metres")}
    np.save(tmp_path / "nan.npy", np.full((4, 4), np.nan))
    bad = subprocess.run([*cmd[:5], str(tmp_path / "nan.npy"), *cmd[6:10]],
                         capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and "NaN" in bad.stderr and "Traceback" not in bad.stderr
    off = subprocess.run([*cmd[:7], "80,0", *cmd[8:10]], capture_output=True, text=True,
                         check=False)
    assert off.returncode == 2 and "outside the grid" in off.stderr


def test_negative_cell_indices_are_refused(tmp_path: Path) -> None:
    p = tmp_path / "neg.toml"
    p.write_text('name = "x"\nstart_cell = [0,0]\ngoal_cell = [1,1]\n'
                 '[[obstacle]]\nrect_cells = [-5, 0, -2, 3]\n')
    with pytest.raises(ConfigError, match="indices >= 0"):
        load_scenario(p)
