"""Scenarios: a described local scene (terrain, roads, obstacles, trenches, start, goal) in TOML.

A scenario file overrides parts of the navigation configuration (``[grid]``, ``[costs]``,
``[vehicle]``, ``[cspace]``) and lists shapes in vehicle-frame metres or in cells::

    name = "Figure 8"
    diagonal = "1.4"
    start_m = [3.1, 0.0]
    goal_m = [17.9, 0.0]
    [[road]]
    points_m = [[0.0, 0.0], [20.0, 0.0]]
    [[obstacle]]
    rect_m = [9.0, -3.5, 10.6, 1.0]     # x0, y0, x1, y1
    [[trench]]
    circle_m = [12.0, 2.0, 1.5]          # x, y, radius
    [[terrain]]
    rect_cells = [0, 0, 5, 16]           # r0, c0, r1, c1 inclusive
    cost = 1

A shape covers the cells whose centre lies inside it (rectangles and circles inclusive of their
edge; polygons by the even-odd rule).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from augv.core.config import (
    CostConfig,
    CSpaceConfig,
    GridConfig,
    NavConfig,
    VehicleConfig,
    load_section,
    read_toml,
    spec,
)
from augv.core.costmap import CostMap, CostMapParams, build_cost_map
from augv.core.errors import ConfigError
from augv.core.grid import Grid
from augv.core.planner import Planner, PlanResult
from augv.core.resources import shipped_path

SCENARIO_DIR = shipped_path("scenes")


@dataclass(frozen=True)
class ShapeSpec:
    rect_m: tuple[float, float, float, float] | None = None
    rect_cells: tuple[int, int, int, int] | None = None
    circle_m: tuple[float, float, float] | None = None
    polygon_m: tuple[tuple[float, float], ...] | None = None
    cost: int | None = field(default=None, metadata=spec(min=1, max=1_000_000))

    def check(self, where: str) -> None:
        given = [k for k in ("rect_m", "rect_cells", "circle_m", "polygon_m") if getattr(self, k)]
        if len(given) != 1:
            raise ConfigError(
                f"{where}: give exactly one of rect_m, rect_cells, circle_m, polygon_m "
                f"(got {', '.join(given) or 'none'})"
            )
        if self.polygon_m is not None and len(self.polygon_m) < 3:
            raise ConfigError(f"{where}: key 'polygon_m' needs at least 3 points")
        if self.rect_cells is not None and min(self.rect_cells) < 0:
            raise ConfigError(
                f"{where}: key 'rect_cells' = {list(self.rect_cells)} is invalid: allowed are "
                "cell indices >= 0"
            )
        if self.circle_m is not None and self.circle_m[2] < 0:
            raise ConfigError(f"{where}: key 'circle_m' has a negative radius {self.circle_m[2]}")

    def mask(self, grid: Grid) -> np.ndarray:
        xs, ys = grid.cell_centres()
        eps = 1e-9
        if self.rect_m is not None:
            x0, y0, x1, y1 = self.rect_m
            return (
                (xs >= min(x0, x1) - eps)
                & (xs <= max(x0, x1) + eps)
                & (ys >= min(y0, y1) - eps)
                & (ys <= max(y0, y1) + eps)
            )
        if self.rect_cells is not None:
            r0, c0, r1, c1 = self.rect_cells
            m = np.zeros(grid.shape, dtype=bool)
            m[max(0, min(r0, r1)) : max(r0, r1) + 1, max(0, min(c0, c1)) : max(c0, c1) + 1] = True
            return m
        if self.circle_m is not None:
            cx, cy, radius = self.circle_m
            return np.hypot(xs - cx, ys - cy) <= radius + eps
        poly = np.asarray(self.polygon_m, dtype=float)
        inside = np.zeros(grid.shape, dtype=bool)
        for (xa, ya), (xb, yb) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            crosses = (ya > ys) != (yb > ys)
            with np.errstate(divide="ignore", invalid="ignore"):
                x_at = xa + (ys - ya) * (xb - xa) / (yb - ya)
            inside ^= crosses & (xs < x_at)
        return inside


@dataclass(frozen=True)
class RoadSpec:
    points_m: tuple[tuple[float, float], ...] = ()

    def check(self, where: str) -> None:
        if len(self.points_m) < 1:
            raise ConfigError(f"{where}: key 'points_m' = {[list(p) for p in self.points_m]!r} is "
                              "invalid: allowed is an array of at least one [x, y] point")


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    description: str = ""
    diagonal: str = field(default="1.4", metadata=spec(choices=("1", "1.4")))
    speed_mps: float = field(default=0.0, metadata=spec(min=0.0, max=50.0))
    grow_obstacles: bool = True
    start_m: tuple[float, float] | None = None
    goal_m: tuple[float, float] | None = None
    start_cell: tuple[int, int] | None = None
    goal_cell: tuple[int, int] | None = None
    grid: GridConfig = field(default_factory=GridConfig)
    costs: CostConfig = field(default_factory=CostConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    cspace: CSpaceConfig = field(default_factory=CSpaceConfig)
    terrain: tuple[ShapeSpec, ...] = ()
    road: tuple[RoadSpec, ...] = ()
    obstacle: tuple[ShapeSpec, ...] = ()
    trench: tuple[ShapeSpec, ...] = ()

    def check(self, where: str) -> None:
        for which in ("start", "goal"):
            n = sum(getattr(self, f"{which}_{u}") is not None for u in ("m", "cell"))
            if n != 1:
                raise ConfigError(f"{where}: give exactly one of {which}_m, {which}_cell")
        for i, t in enumerate(self.terrain):
            if t.cost is None:
                raise ConfigError(f"{where} [terrain[{i}]]: missing required key 'cost'")


@dataclass(frozen=True)
class Scenario:
    spec: ScenarioSpec
    path: Path
    config: NavConfig
    grid: Grid
    start: tuple[int, int]
    goal: tuple[int, int]

    @property
    def name(self) -> str:
        return self.spec.name


def _cell(grid: Grid, where: str, key: str, xy: tuple[float, float] | None,
          cell: tuple[int, int] | None) -> tuple[int, int]:
    if cell is not None:
        r, c = cell
        if not (0 <= r < grid.rows and 0 <= c < grid.cols):
            raise ConfigError(
                f"{where}: key '{key}_cell' = {list(cell)} is outside the grid "
                f"(rows 0..{grid.rows - 1}, cols 0..{grid.cols - 1})"
            )
        return (r, c)
    assert xy is not None
    found = grid.cell_of(*xy)
    if found is None:
        raise ConfigError(
            f"{where}: key '{key}_m' = {list(xy)} is outside the grid "
            f"(x {grid.x_min_m}..{grid.x_max_m}, y {grid.y_min_m}..{grid.y_max_m})"
        )
    return found


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.exists():
        return p
    candidate = SCENARIO_DIR / f"{name_or_path}.toml"
    if candidate.exists():
        return candidate
    names = sorted(s.stem for s in SCENARIO_DIR.glob("*.toml"))
    if not names:
        raise ConfigError(
            f"no scenario file {str(name_or_path)!r}, and no shipped scenarios to name: "
            f"{SCENARIO_DIR} holds none (an incomplete installation)"
        )
    close = difflib.get_close_matches(str(name_or_path), names, n=1, cutoff=0.4)
    hint = f"; did you mean {close[0]}?" if close else ""
    raise ConfigError(
        f"no scenario file or name {str(name_or_path)!r}: known names are "
        f"{', '.join(names)}{hint}"
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    path = resolve_scenario_path(name_or_path)
    where = str(path)
    spec_ = load_section(ScenarioSpec, read_toml(path), where)
    base = NavConfig()
    cfg = replace(
        base, grid=spec_.grid, costs=spec_.costs, vehicle=spec_.vehicle, cspace=spec_.cspace
    )
    cfg = replace(cfg, planner=replace(cfg.planner, diagonal=spec_.diagonal))
    grid = Grid.from_config(cfg.grid)
    start = _cell(grid, where, "start", spec_.start_m, spec_.start_cell)
    goal = _cell(grid, where, "goal", spec_.goal_m, spec_.goal_cell)
    return Scenario(spec=spec_, path=path, config=cfg, grid=grid, start=start, goal=goal)


def list_scenarios() -> list[Path]:
    return sorted(SCENARIO_DIR.glob("*.toml"))


def scenario_costmap(sc: Scenario) -> CostMap:
    grid = sc.grid
    params = CostMapParams.from_config(sc.config)
    if not sc.spec.grow_obstacles:
        params = replace(
            params, lateral_m=0.0, longitudinal_base_m=0.0, longitudinal_gain_s=0.0,
            longitudinal_max_m=0.0,
        )
    base = np.full(grid.shape, sc.config.costs.cross_country, dtype=np.int32)
    for t in sc.spec.terrain:
        base[t.mask(grid)] = t.cost
    obstacles = np.zeros(grid.shape, dtype=bool)
    for o in sc.spec.obstacle:
        obstacles |= o.mask(grid)
    trench = np.zeros(grid.shape, dtype=bool)
    for t in sc.spec.trench:
        trench |= t.mask(grid)
    roads = [np.asarray(r.points_m, dtype=float) for r in sc.spec.road]
    return build_cost_map(
        params, grid, obstacles=obstacles, trench=trench, roads=roads,
        speed_mps=sc.spec.speed_mps, base=base,
    )


@dataclass(frozen=True)
class ScenarioRun:
    scenario: Scenario
    costmap: CostMap
    result: PlanResult


def run_scenario(sc: Scenario, implementation: str = "fast") -> ScenarioRun:
    cm = scenario_costmap(sc)
    if cm.cost[sc.goal] >= sc.config.costs.obstacle:
        raise ConfigError(f"{sc.path}: the goal cell {sc.goal} lies in an obstacle or its C-space")
    planner = Planner(
        sc.grid.shape,
        diagonal=sc.spec.diagonal,
        implementation=implementation,
        impassable=sc.config.costs.obstacle,
        unreachable=sc.config.costs.unreachable,
    )
    planner.solve(cm.cost, sc.goal, sc.start)
    return ScenarioRun(sc, cm, planner.result())
