"""Pictures of a planned scene: cost classes, the value field V and the path.

The picture has the cost classes and the path on the left and the value field V beside it (and,
for the paper's small figures, the single FIFO wavefront's field, on the same colour scale so
that the two compare cell by cell). Values are shown in the cost map's units (a straight step
across a cell costs its T, a diagonal one T or 1.4 T); white is a cell with no path to the goal
(impassable, or cut off), whose value is k. The legend lists only what the picture shows.

Matplotlib is a developer dependency (the ``test`` extra) and is imported only when a picture is
drawn; the ASCII rendering needs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from augv.app.files import check_output, os_error
from augv.core.costmap import CostMap
from augv.core.errors import AugvError, InputError
from augv.core.planner import PlanResult, wavefront_values
from augv.core.scene import ScenarioRun

# class codes of :func:`classes`
CROSS, ROAD, TRENCH, CSPACE, OBSTACLE = range(5)
CLASS_NAMES = ("cross-country", "road", "trench", "C-space", "obstacle")
CLASS_COLOURS = ("#d8c9a3", "#7f7f7f", "#3b7dd8", "#e7a0a0", "#202020")
ASCII = {CROSS: ".", ROAD: "=", TRENCH: "~", CSPACE: "+", OBSTACLE: "#"}
NO_PATH_COLOUR = "white"
CENTROID_COLOUR = "#303030"
WAVEFRONT_LABEL = "single FIFO wavefront (no reduce)"


def classes(cm: CostMap, road_cost: int | None = None) -> np.ndarray:
    """Class code per cell; terrain given at road cost (``road_cost``) shows as road."""
    out = np.full(cm.cost.shape, CROSS, dtype=np.int8)
    out[cm.road] = ROAD
    if road_cost is not None:
        out[cm.cost == road_cost] = ROAD
    out[cm.trench] = TRENCH
    out[cm.cspace] = CSPACE
    out[cm.obstacle] = OBSTACLE
    return out


def cost_units(value: int, scale: int) -> int | float:
    """A value of the field (or V(start)) in the cost map's units: 342 tenths -> 34.2."""
    return value // scale if value % scale == 0 else value / scale


def ascii_map(cm: CostMap, result: PlanResult, start: tuple[int, int],
              goal: tuple[int, int], road_cost: int | None = None) -> str:
    """Rows from far (top) to near (bottom), left of the vehicle on the left; the legend names
    the classes present."""
    codes = classes(cm, road_cost)
    chars = np.vectorize(ASCII.get)(codes).astype("<U1")
    for r, c in result.cells:
        chars[r, c] = "*"
    chars[start] = "S"
    chars[goal] = "G"
    lines = ["".join(row) for row in chars[::-1]]
    present = set(np.unique(codes).tolist())
    legend = "  ".join(f"{ch} {CLASS_NAMES[k]}" for k, ch in ASCII.items() if k in present)
    marks = "* path  S start  G goal" if result.reachable else "S start (no path)  G goal"
    lines.append(f"{legend}  {marks}")
    return "\n".join(lines)


def ascii_values(values: np.ndarray, unreachable: int, scale: int = 1) -> str:
    """The value field as a table (far row first) in cost units, ``k`` where unreachable."""
    cells = [["k" if v >= unreachable else f"{cost_units(int(v), scale):g}" for v in row]
             for row in values[::-1]]
    width = max(len(c) for row in cells for c in row)
    return "\n".join(" ".join(c.rjust(width) for c in row) for row in cells)


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise AugvError(f"pictures need matplotlib (pip install '.[test]'): {exc}") from None
    return plt


def picture_formats() -> dict[str, str]:
    """Suffix (without the dot) -> description of every format a picture can be written in."""
    from matplotlib.backend_bases import FigureCanvasBase

    _pyplot()
    return dict(FigureCanvasBase.get_supported_filetypes())


def check_picture_path(
    path: str | Path, option: str, *, force: bool = False,
    inputs: Sequence[tuple[str, str | Path | None]] = (),
) -> Path:
    """Refuse, before any planning, a picture path whose format or folder cannot serve, or
    that exists (unless ``force``; :func:`augv.app.files.check_output`)."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option} {p}: is a directory; give a file name such as fig.png")
    formats = picture_formats()
    suffix = p.suffix.lstrip(".").lower()
    if suffix not in formats:
        known = ", ".join(f".{k}" for k in sorted(formats))
        said = f"format '.{suffix}'" if suffix else "no format (the name has no suffix)"
        raise InputError(f"{option} {p}: {said} is not one a picture can be written in: "
                         f"known are {known}")
    return check_output(p, option, force=force, inputs=inputs)


def _class_label(code: int, run_: ScenarioRun) -> str:
    sc, cm = run_.scenario, run_.costmap
    costs = sc.config.costs
    if code == ROAD:
        roads = bool(cm.road.any())
        terrain = bool(((cm.cost == costs.road) & ~cm.road).any())
        what = {(True, False): "road", (False, True): "terrain at road cost"}.get(
            (roads, terrain), "road, or terrain at road cost")
        label = f"{what} (T = {costs.road})"
        if roads and costs.road_half_width_m > 0:
            # the road layer is where the centre may go, not the road's own edges
            label += (f": where the vehicle's centre may be, within "
                      f"{costs.road_half_width_m:g} m of the centroid line")
        return label
    if code == OBSTACLE:
        wide = bool((cm.obstacle & _trench_cells(run_)).any())
        return "obstacle or too-wide trench (impassable)" if wide else "obstacle (impassable)"
    return {
        CROSS: f"cross-country (T = {costs.cross_country})",
        TRENCH: f"crossable trench (T = {costs.trench})",
        CSPACE: "C-space: obstacles grown by the vehicle (impassable)",
    }[code]


def _trench_cells(run_: ScenarioRun) -> np.ndarray:
    """The scenario's trench shapes, crossable or not."""
    grid = run_.scenario.grid
    out = np.zeros(grid.shape, dtype=bool)
    for shape in run_.scenario.spec.trench:
        out |= shape.mask(grid)
    return out


def render_png(out: Path, run_: ScenarioRun, extra_fields: dict[str, np.ndarray] | None = None,
               ) -> None:
    """:func:`figure` written to ``out`` (its suffix names the format)."""
    plt = _pyplot()
    fig = figure(run_, extra_fields)
    try:
        fig.savefig(out, dpi=110)
    except OSError as exc:
        raise os_error(exc, out, "--out", "written") from None
    finally:
        plt.close(fig)


def figure(run_: ScenarioRun, extra_fields: dict[str, np.ndarray] | None = None) -> Any:
    """Cost classes and path on the left, V beside it, then any ``extra_fields`` (value fields of
    the same grid, drawn without the path, which belongs to V) on V's colour scale: a matplotlib
    Figure, to be closed by the caller."""
    plt = _pyplot()
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    sc, cm, res, grid = run_.scenario, run_.costmap, run_.result, run_.scenario.grid
    fields = {"V (value to the goal)": res.values}
    fields.update(extra_fields or {})
    n = 1 + len(fields)
    # panels about 4.3 in wide; the height follows the grid's aspect, plus titles and legend
    height = min(7.5, max(4.5, 1.9 + 4.3 * grid.rows / grid.cols))
    fig, axes = plt.subplots(1, n, figsize=(5.0 * n + 1.0, height), squeeze=False,
                             layout="constrained")
    axes = axes[0]
    # room between panels, legend and titles: the legend's box includes its padding
    fig.get_layout_engine().set(h_pad=0.12, w_pad=0.06)
    extent = (grid.y_max_m, grid.y_min_m, grid.x_min_m, grid.x_max_m)
    path_xy = res.metres(grid) if res.reachable else np.zeros((0, 2))
    s_xy = grid.cell_centre(*sc.start)
    g_xy = grid.cell_centre(*sc.goal)
    roads = road_lines(run_)
    marker_size = 9 if grid.rows * grid.cols <= 400 else 8

    def overlay(ax: Any, with_path: bool) -> None:
        if with_path and len(path_xy):
            ax.plot(path_xy[:, 1], path_xy[:, 0], color="#ff2020", lw=2, zorder=4)
        # not clipped: a start or goal on the edge cell stays whole
        ax.plot(s_xy[1], s_xy[0], "o", color="#00a000", mec="k", ms=marker_size, zorder=6,
                clip_on=False)
        ax.plot(g_xy[1], g_xy[0], "*", color="#ffd000", mec="k", ms=marker_size + 6, zorder=6,
                clip_on=False)
        if not res.reachable:
            # the note leans towards the middle of the panel, so it stays inside it
            left = s_xy[1] > (grid.y_max_m + grid.y_min_m) / 2  # the y axis runs right to left
            low = s_xy[0] < (grid.x_min_m + grid.x_max_m) / 2
            ax.annotate("no path from the start", (s_xy[1], s_xy[0]),
                        xytext=(-6 if left else 6, 14 if low else -14),
                        textcoords="offset points", ha="left" if left else "right",
                        va="bottom" if low else "top", fontsize=9, color="#b00000", zorder=7,
                        bbox={"boxstyle": "round", "fc": "white", "ec": "#b00000"})
        ax.set_xlabel("y (m, left +)")
        ax.set_ylabel("x (m, forward)")
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])

    # the cost classes
    codes = classes(cm, sc.config.costs.road)
    ax = axes[0]
    ax.imshow(codes, origin="lower", extent=extent, cmap=ListedColormap(CLASS_COLOURS),
              vmin=-0.5, vmax=4.5, interpolation="nearest")
    for line in roads:
        ax.plot(line[:, 1], line[:, 0], ls="--", color=CENTROID_COLOUR, lw=1, zorder=3)
    overlay(ax, with_path=True)
    ax.set_title("cost classes and path" + ("" if res.reachable else ": no path"))

    # the value fields, all on one colour scale
    finite = [v[v < res.unreachable] for v in fields.values()]
    top = max((float(f.max()) for f in finite if f.size), default=1.0) / res.scale
    norm = Normalize(vmin=0.0, vmax=max(top, 1e-9))
    cmap = plt.get_cmap("viridis").with_extremes(bad=NO_PATH_COLOUR)
    image = None
    for i, (ax, (label, values)) in enumerate(zip(axes[1:], fields.items(), strict=True)):
        masked = np.ma.masked_where(values >= res.unreachable, values / res.scale)
        image = ax.imshow(masked, origin="lower", extent=extent, cmap=cmap, norm=norm,
                          interpolation="nearest")
        overlay(ax, with_path=i == 0)
        if values.size <= 400:
            xs, ys = grid.cell_centres()
            for (r, c), v in np.ndenumerate(values):
                if v >= res.unreachable:
                    text, colour = "k", "#606060"
                else:
                    units = cost_units(int(v), res.scale)
                    text = f"{units:g}"
                    colour = "white" if norm(units) < 0.45 else "black"
                ax.text(ys[r, c], xs[r, c], text, ha="center", va="center", fontsize=6,
                        color=colour, zorder=5)
        ax.set_title(label)
    bar = fig.colorbar(image, ax=list(axes[1:]), shrink=0.85, pad=0.02)
    bar.set_label("V: cost to the goal (cost-map units)")

    # one legend of what is shown
    present = sorted(set(np.unique(codes).tolist()))
    handles: list[Any] = [Patch(color=CLASS_COLOURS[k], label=_class_label(k, run_))
                          for k in present]
    if roads:
        handles.append(Line2D([], [], ls="--", color=CENTROID_COLOUR, label="road centroid line"))
    if res.reachable:
        handles.append(Line2D([], [], color="#ff2020", lw=2, label="path"))
    handles.append(Line2D([], [], marker="o", ls="", color="#00a000", mec="k", label="start"))
    handles.append(Line2D([], [], marker="*", ls="", color="#ffd000", mec="k", ms=12,
                          label="goal"))
    if any((v >= res.unreachable).any() for v in fields.values()):
        handles.append(Patch(fc=NO_PATH_COLOUR, ec="k", lw=0.5,
                             label="V panels, white: no path to the goal (V = k)"))
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4),
               fontsize=8, frameon=False)
    steps = ("a straight step costs the cell's T, a diagonal one 1.4 T" if res.scale == 10
             else "every step, straight or diagonal, costs the cell's T (as in the paper)")
    fig.suptitle(f"{sc.name}\n{steps}", fontsize=10)
    return fig


def comparison_fields(run_: ScenarioRun) -> dict[str, np.ndarray]:
    """For the paper's small figures with unit diagonal steps, the single FIFO wavefront's field
    to draw beside the MDT's (its Figure 6 beside Figure 7); nothing for the others."""
    sc = run_.scenario
    if sc.spec.diagonal != "1" or sc.grid.rows * sc.grid.cols > 400:
        return {}
    return {WAVEFRONT_LABEL: wavefront_values(
        run_.costmap.cost, sc.goal, diagonal="1",
        impassable=sc.config.costs.obstacle, unreachable=sc.config.costs.unreachable,
    )}


def draw(run_: ScenarioRun, out: Path | None, as_ascii: bool) -> None:
    """The picture into ``out`` (if given) and/or the ASCII rendering on standard output."""
    sc = run_.scenario
    res = run_.result
    extra = comparison_fields(run_)
    if out is not None:
        render_png(out, run_, extra)
    if as_ascii:
        print(sc.name)
        print(ascii_map(run_.costmap, res, sc.start, sc.goal, sc.config.costs.road))
        if sc.grid.cols <= 25:
            print("\nV (MDT):")
            print(ascii_values(res.values, res.unreachable, res.scale))
            for label, values in extra.items():
                print(f"\nV ({label}):")
                print(ascii_values(values, res.unreachable, res.scale))
        print(summary(run_))


def summary(run_: ScenarioRun) -> str:
    """One line: the path's length and cost in cost-map units, or that there is none."""
    res = run_.result
    if not res.reachable:
        return "path: none (no path from the start to the goal)"
    weights = "diagonal steps 1.4 T" if res.scale == 10 else "diagonal steps T"
    return f"path: {len(res.cells)} cells, cost {cost_units(res.cost, res.scale):g} ({weights})"


def road_lines(run_: ScenarioRun) -> Sequence[np.ndarray]:
    """The scenario's road centroid polylines, (N, 2) x, y metres each."""
    return [np.asarray(r.points_m, dtype=float) for r in run_.scenario.spec.road]
