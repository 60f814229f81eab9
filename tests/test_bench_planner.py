"""The planner benchmark runs and compares against every peer (figures are not asserted)."""

from __future__ import annotations

import numpy as np

from augv.app.benchmarks import planner as bench
from augv.core.planner import IMPASSABLE, Planner


def test_benchmark_rows_cover_every_peer_on_the_same_grid() -> None:
    rows = bench._bench_side(75, scale=0.0)
    names = {r["name"] for r in rows}
    for expected in (
        "fast MDT field+path (diag 1)",
        "fast MDT field+path (diag 1.4)",
        "reference MDT (FIFO + reduce)",
        "skimage MCP",
        "scipy csgraph (prebuilt)",
        "scipy csgraph (+build)",
        "dijkstra3d field",
        "pyastar2d A* (path only)",
        "plain Python heap Dijkstra",
    ):
        assert expected in names
    for r in rows:
        assert isinstance(r["median_ms"], float) and r["median_ms"] > 0, r
        assert r["ratio"] > 0


def test_benchmark_grid_has_the_stated_obstacle_share() -> None:
    cost, goal, start = bench.make_grid(300)
    share = (cost >= IMPASSABLE).mean()
    assert 0.17 < share < 0.23
    assert cost[goal] < IMPASSABLE and cost[start] < IMPASSABLE


def test_python_heap_dijkstra_peer_agrees_with_the_mdt() -> None:
    cost, goal, start = bench.make_grid(75)
    ref = np.array(bench._python_dijkstra(cost, goal))
    p = Planner(cost.shape, diagonal="1")
    p.solve(cost, goal, start)
    ours = p.values().astype(float)
    ours[ours >= p.unreachable] = np.inf
    ref[cost >= IMPASSABLE] = np.inf
    np.testing.assert_array_equal(ours, ref)
