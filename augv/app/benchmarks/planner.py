"""``augv bench planner``: the MDT against its peers on the same grids, in one run.

Rows: the fast MDT (field + path), the reference MDT, scikit-image MCP, scipy csgraph Dijkstra
(graph prebuilt, and including the graph build), dijkstra3d (a C++ distance field), pyastar2d (C++
A*, one path only) and a plain Python heap Dijkstra (75² only), at 75², 150², 300² and 1000² with
mixed costs and ~20 % obstacles; the 75² cost map build with C-space growth; and, in fresh
processes, Numba's compile time (empty cache) and the first plan with a warm cache, both in this
environment and with the runtime dependencies only: where scipy is installed (a test extra here),
Numba's first compile of the process imports ``scipy.linalg`` to look for BLAS, which costs
about 0.25 s the vehicle's install does not pay.
Figures are medians and 99th percentiles in milliseconds of single calls, measured in interleaved
rounds (every candidate runs in every round), with the ratio of each median to the fast MDT's
median on the same grid. Peers that are not installed are reported as missing.
"""

from __future__ import annotations

import gc
import heapq
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator

import numpy as np

from augv.app.benchmarks import Progress, silent
from augv.core.config import NavConfig
from augv.core.costmap import CostMapParams, build_cost_map
from augv.core.grid import Grid
from augv.core.planner import IMPASSABLE, Planner

TARGET = "planner"
SIDES = (75, 150, 300, 1000)


def make_grid(side: int, seed: int = 0) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    rng = np.random.default_rng(seed + side)
    cost = rng.choice(np.array([1, 3, 3, 5], dtype=np.int32), size=(side, side))
    cost[rng.random((side, side)) < 0.2] = IMPASSABLE
    goal, start = (side - 1, side // 2), (0, side // 2)
    cost[goal] = 1
    cost[start] = 3
    return cost, goal, start


def measure(fn: Callable[[], object], repeats: int, warmup: int = 2) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    times = np.empty(repeats)
    gc.disable()
    try:
        for i in range(repeats):
            t0 = time.perf_counter()
            fn()
            times[i] = time.perf_counter() - t0
    finally:
        gc.enable()
    return float(np.median(times) * 1e3), float(np.percentile(times, 99) * 1e3)


def _python_dijkstra(cost: np.ndarray, goal: tuple[int, int]) -> list[list[float]]:
    rows, cols = cost.shape
    t = cost.tolist()
    dist = [[float("inf")] * cols for _ in range(rows)]
    dist[goal[0]][goal[1]] = 0.0
    heap = [(0.0, goal[0], goal[1])]
    while heap:
        d, r, c = heapq.heappop(heap)
        if d > dist[r][c]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = r + dr, c + dc
                if (dr or dc) and 0 <= nr < rows and 0 <= nc < cols and t[nr][nc] < IMPASSABLE:
                    nd = d + t[nr][nc]
                    if nd < dist[nr][nc]:
                        dist[nr][nc] = nd
                        heapq.heappush(heap, (nd, nr, nc))
    return dist


def _peers(cost: np.ndarray, goal: tuple[int, int], start: tuple[int, int]):
    """(name, callable or None if missing) for every peer on this grid."""
    out: list[tuple[str, Callable[[], object] | None]] = []
    try:
        import skimage.graph

        c = cost.astype(float)
        c[cost >= IMPASSABLE] = np.inf
        c[goal] = 0.0
        out.append(("skimage MCP", lambda: skimage.graph.MCP(c, fully_connected=True)
                    .find_costs([goal])))
    except ImportError:
        out.append(("skimage MCP", None))
    try:
        import scipy.sparse.csgraph

        from augv.app.benchmarks.graphs import grid_graph

        graph = grid_graph(cost)
        gi = goal[0] * cost.shape[1] + goal[1]
        out.append(("scipy csgraph (prebuilt)",
                    lambda: scipy.sparse.csgraph.dijkstra(graph, directed=True, indices=gi)))
        out.append(("scipy csgraph (+build)",
                    lambda: scipy.sparse.csgraph.dijkstra(grid_graph(cost), directed=True,
                                                          indices=gi)))
    except ImportError:
        out.append(("scipy csgraph", None))
    try:
        import dijkstra3d

        f32 = np.where(cost >= IMPASSABLE, np.inf, cost).astype(np.float32)
        out.append(("dijkstra3d field",
                    lambda: dijkstra3d.distance_field(f32, goal, connectivity=8)))
    except ImportError:
        out.append(("dijkstra3d field", None))
    try:
        import pyastar2d

        f32 = np.where(cost >= IMPASSABLE, np.inf, cost).astype(np.float32)
        out.append(("pyastar2d A* (path only)",
                    lambda: pyastar2d.astar_path(f32, start, goal, allow_diagonal=True)))
    except ImportError:
        out.append(("pyastar2d A* (path only)", None))
    return out


_FRESH = r"""
import json, sys, time
if sys.argv[1:] == ["runtime-only"]:
    # as on a vehicle without the test extras: Numba's first compile looks for scipy's BLAS
    sys.modules["scipy"] = None
t0 = time.perf_counter()
import numpy as np
from augv.core.planner import Planner
t1 = time.perf_counter()
cost = np.full((75, 75), 3, dtype=np.int32)
p = Planner((75, 75), diagonal="1.4")
p.solve(cost, (74, 37), (0, 37))
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_plan_s": t2 - t1, "total_s": t2 - t0}))
"""


def _fresh_process(cache_dir: str, runtime_only: bool = False) -> dict[str, float]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    argv = [sys.executable, "-c", _FRESH] + (["runtime-only"] if runtime_only else [])
    out = subprocess.run(argv, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure_interleaved(
    candidates: list[tuple[str, Callable[[], object], int]], rounds: int
) -> dict[str, np.ndarray]:
    """Per-call times (s) of every candidate, measured in interleaved rounds: each round runs
    every candidate ``batch`` times, so a burst of load on the machine (a shared VM here) falls
    on all candidates alike instead of on whichever happened to be running."""
    for _, fn, _ in candidates:  # warm-up: compile, fill caches
        fn()
        fn()
    times: dict[str, list[float]] = {name: [] for name, _, _ in candidates}
    gc.disable()
    try:
        for _ in range(rounds):
            for name, fn, batch in candidates:
                out = times[name]
                for _ in range(batch):
                    t0 = time.perf_counter()
                    fn()
                    out.append(time.perf_counter() - t0)
    finally:
        gc.enable()
    return {name: np.asarray(v) for name, v in times.items()}


def _bench_side(side: int, scale: float) -> list[dict[str, object]]:
    label = f"{side}x{side}"
    cost, goal, start = make_grid(side)
    rounds = max(3, int(scale * {75: 200, 150: 60, 300: 15, 1000: 5}[side]))
    fast_batch = {75: 10, 150: 5, 300: 3, 1000: 1}[side]

    def mdt(planner: Planner) -> Callable[[], object]:
        # the frame loop's call: the whole field, then the path cells
        return lambda: (planner.solve(cost, goal, start), planner.last_path())

    whole_planner = Planner(cost.shape, diagonal="1")

    def whole() -> object:
        whole_planner.solve(cost, goal, start)
        return whole_planner.result()

    base_name = "fast MDT field+path (diag 1)"
    candidates: list[tuple[str, Callable[[], object] | None, int]] = [
        (base_name, mdt(Planner(cost.shape, diagonal="1")), fast_batch),
        ("fast MDT field+path (diag 1.4)", mdt(Planner(cost.shape, diagonal="1.4")), fast_batch),
        ("fast MDT plan() (+ copies into PlanResult)", whole, fast_batch),
        ("reference MDT (FIFO + reduce)",
         mdt(Planner(cost.shape, diagonal="1", implementation="reference")), 1),
    ]
    candidates += [(name, fn, 1) for name, fn in _peers(cost, goal, start)]
    if side == 75:
        candidates.append(("plain Python heap Dijkstra", lambda: _python_dijkstra(cost, goal), 1))
    present = [(n, f, b) for n, f, b in candidates if f is not None]
    times = measure_interleaved(present, rounds)  # type: ignore[arg-type]
    base = float(np.median(times[base_name]) * 1e3)
    rows: list[dict[str, object]] = []
    for name, fn, _ in candidates:
        if fn is None:
            rows.append({"grid": label, "name": name, "median_ms": "missing"})
            continue
        t = times[name]
        m = float(np.median(t) * 1e3)
        rows.append({"grid": label, "name": name, "median_ms": m,
                     "p99_ms": float(np.percentile(t, 99) * 1e3), "ratio": m / base,
                     "calls": len(t)})
    return rows


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    scale = 0.2 if quick else 1.0
    for side in SIDES:
        progress(f"{side}x{side}: the MDT and its peers in interleaved rounds")
        yield from _bench_side(side, scale)
    progress("75x75 cost map build")
    cfg = NavConfig()
    grid = Grid.from_config(cfg.grid)
    params = CostMapParams.from_config(cfg)
    cost, _, _ = make_grid(75)
    obstacles = cost >= IMPASSABLE
    roads = [np.array([[3.0, 0.0], [10.0, 1.0], [18.0, 0.0]])]
    m, p99 = measure(lambda: build_cost_map(params, grid, obstacles=obstacles, roads=roads,
                                            speed_mps=5.0), int(2000 * scale))
    yield {"grid": "75x75", "name": "cost map build (20% obstacles, C-space, road)",
           "median_ms": m, "p99_ms": p99}
    progress("fresh processes: Numba compile and first plan")
    with tempfile.TemporaryDirectory() as cache:
        cold = _fresh_process(cache)
        runs = 3 if quick else 5
        warm = {only: [_fresh_process(cache, only) for _ in range(runs)] for only in (False, True)}
    yield {"grid": "75x75", "name": "fresh process, empty cache: compile + first plan",
           "median_ms": cold["first_plan_s"] * 1e3}
    for only, label in ((False, "this venv (scipy installed)"), (True, "runtime deps only")):
        for key, what in (("first_plan_s", "first plan"), ("total_s", "import + first plan")):
            yield {"grid": "75x75",
                   "name": f"fresh process, warm cache, {label}: {what}",
                   "median_ms": float(np.median([w[key] for w in warm[only]]) * 1e3)}
