"""Pictures of a planned scene: cost classes, the value field V and the path.

Matplotlib is a developer dependency (the ``test`` extra) and is imported only when a PNG is
drawn; the ASCII rendering needs nothing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from augv.core.costmap import CostMap
from augv.core.errors import AugvError
from augv.core.grid import Grid
from augv.core.planner import PlanResult

# class codes of :func:`classes`
CROSS, ROAD, TRENCH, CSPACE, OBSTACLE = range(5)
CLASS_NAMES = ("cross-country", "road", "trench", "C-space", "obstacle")
CLASS_COLOURS = ("#d8c9a3", "#7f7f7f", "#3b7dd8", "#e7a0a0", "#202020")
ASCII = {CROSS: ".", ROAD: "=", TRENCH: "~", CSPACE: "+", OBSTACLE: "#"}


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


def ascii_map(cm: CostMap, result: PlanResult, start: tuple[int, int],
              goal: tuple[int, int], road_cost: int | None = None) -> str:
    """Rows from far (top) to near (bottom), left of the vehicle on the left."""
    chars = np.vectorize(ASCII.get)(classes(cm, road_cost)).astype("<U1")
    for r, c in result.cells:
        chars[r, c] = "*"
    chars[start] = "S"
    chars[goal] = "G"
    lines = ["".join(row) for row in chars[::-1]]
    legend = "  ".join(f"{ch} {CLASS_NAMES[k]}" for k, ch in ASCII.items())
    lines.append(f"{legend}  * path  S start  G goal")
    return "\n".join(lines)


def ascii_values(values: np.ndarray, unreachable: int) -> str:
    """The value field as a table (far row first), ``k`` where unreachable."""
    cells = [["k" if v >= unreachable else str(int(v)) for v in row] for row in values[::-1]]
    width = max(len(c) for row in cells for c in row)
    return "\n".join(" ".join(c.rjust(width) for c in row) for row in cells)


def render_png(
    out: Path,
    grid: Grid,
    cm: CostMap,
    result: PlanResult,
    start: tuple[int, int],
    goal: tuple[int, int],
    title: str,
    extra_fields: dict[str, np.ndarray] | None = None,
    road_cost: int | None = None,
) -> None:
    """Cost classes and path on the left, V beside it, then any ``extra_fields`` (drawn without
    the path, which belongs to V)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.colors import ListedColormap
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise AugvError(f"pictures need matplotlib (pip install '.[test]'): {exc}") from None
    fields = {"V (value to the goal)": result.values}
    fields.update(extra_fields or {})
    n = 1 + len(fields)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 5.6), squeeze=False)
    extent = (grid.y_max_m, grid.y_min_m, grid.x_min_m, grid.x_max_m)
    path_xy = result.metres(grid) if result.reachable else np.zeros((0, 2))
    s_xy = grid.cell_centre(*start)
    g_xy = grid.cell_centre(*goal)

    def overlay(ax, with_path: bool = True) -> None:
        if with_path and len(path_xy):
            ax.plot(path_xy[:, 1], path_xy[:, 0], color="#ff2020", lw=2, label="path")
        ax.plot(s_xy[1], s_xy[0], "o", color="#00a000", ms=8, label="start")
        ax.plot(g_xy[1], g_xy[0], "*", color="#ffd000", mec="k", ms=14, label="goal")
        ax.set_xlabel("y (m, left +)")
        ax.set_ylabel("x (m, forward)")

    ax = axes[0, 0]
    cmap = ListedColormap(CLASS_COLOURS)
    ax.imshow(classes(cm, road_cost), origin="lower", extent=extent, cmap=cmap, vmin=-0.5, vmax=4.5,
              interpolation="nearest")
    overlay(ax)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in CLASS_COLOURS]
    fig.legend(handles + ax.get_legend_handles_labels()[0],
               list(CLASS_NAMES) + ax.get_legend_handles_labels()[1], fontsize=8, ncol=8,
               loc="lower center", frameon=False)
    ax.set_title("cost classes and path")
    for i, (ax, (label, values)) in enumerate(zip(axes[0, 1:], fields.items(), strict=True)):
        masked = np.ma.masked_where(values >= result.unreachable, values / result.scale)
        im = ax.imshow(masked, origin="lower", extent=extent, cmap="viridis",
                       interpolation="nearest")
        overlay(ax, with_path=i == 0)
        if values.shape[0] * values.shape[1] <= 400:
            xs, ys = grid.cell_centres()
            for (r, c), v in np.ndenumerate(values):
                text = "k" if v >= result.unreachable else f"{v / result.scale:g}"
                ax.text(ys[r, c], xs[r, c], text, ha="center", va="center", fontsize=6,
                        color="w" if v >= result.unreachable else "k")
        fig.colorbar(im, ax=ax, shrink=0.8)
        ax.set_title(label)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 1.0))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
