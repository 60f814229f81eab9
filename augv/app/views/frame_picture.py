"""A picture of one navigation frame: what the vehicle saw and what it decided.

The grid's classes in vehicle-frame metres (x forward up the page, y left to the left, the
vehicle's front axle at the origin below the grid's near edge), the planned path, the local
goal, the pure-pursuit look-ahead point and the commanded heading as an arrow from the vehicle,
with the command and each input's health written beside it. It is drawn from the status
socket's ``FRAME`` and ``MAP`` objects (:mod:`augv.app.vehicle.status.codec`), so a live frame
captured with
``augv status --json --map`` and a frame of a recorded or simulated run draw the same way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from augv.app.files import os_error
from augv.app.vehicle.status.codec import MapClass, MapView

COLOURS = {
    MapClass.CROSS_COUNTRY: "#d8c9a3",
    MapClass.ROAD: "#8c8c8c",
    MapClass.TRENCH: "#3b7dd8",
    MapClass.OBSTACLE: "#202020",
    MapClass.CSPACE: "#e7a0a0",
    MapClass.UNKNOWN: "#f2f2f2",
}
NAMES = {
    MapClass.CROSS_COUNTRY: "cross-country",
    MapClass.ROAD: "road",
    MapClass.TRENCH: "trench (crossable)",
    MapClass.OBSTACLE: "obstacle",
    MapClass.CSPACE: "C-space (grown obstacles)",
    MapClass.UNKNOWN: "unknown",
}


def _centre(view: MapView, cell: tuple[int, int] | np.ndarray) -> tuple[float, float]:
    r, c = int(cell[0]), int(cell[1])
    g = view.grid
    return g.x_min_m + (r + 0.5) * g.resolution_m, g.y_max_m - (c + 0.5) * g.resolution_m


def draw_frame(view: MapView, frame: Mapping[str, Any] | None, out: Path) -> None:
    """Write the picture of ``view`` (and ``frame``'s command and inputs) to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    g = view.grid
    codes = sorted(COLOURS)
    cmap = ListedColormap([COLOURS[c] for c in codes])
    fig, ax = plt.subplots(figsize=(7.5, 8.0), layout="constrained")
    # image rows are x (forward, up the page), columns y (left on the left)
    extent = (g.y_max_m, g.y_min_m, g.x_min_m, g.x_max_m)
    ax.imshow(view.classes, origin="lower", extent=extent, cmap=cmap, vmin=-0.5,
              vmax=len(codes) - 0.5, interpolation="nearest", aspect="equal")
    shown = [c for c in codes if (view.classes == c).any()]
    handles = [Patch(color=COLOURS[c], label=NAMES[c]) for c in shown]
    if len(view.path):
        pts = np.array([_centre(view, p) for p in view.path])
        (line,) = ax.plot(pts[:, 1], pts[:, 0], color="#d62728", lw=2, label="planned path")
        handles.append(line)
    if view.goal is not None:
        gx, gy = _centre(view, view.goal)
        handles.append(ax.scatter([gy], [gx], marker="*", s=220, color="#2ca02c",
                                  edgecolors="black", zorder=5, label="local goal"))
    if view.lookahead is not None:
        lx, ly = _centre(view, view.lookahead)
        handles.append(ax.scatter([ly], [lx], marker="o", s=80, facecolors="none",
                                  edgecolors="#9467bd", linewidths=2, zorder=5,
                                  label="look-ahead point"))
    command = (frame or {}).get("command") or {}
    ax.scatter([0.0], [0.0], marker="^", s=160, color="black", zorder=6)
    ax.annotate("vehicle (front axle)", (0.0, 0.0), xytext=(0.6, 0.3), fontsize=8)
    heading = command.get("heading_deg")
    if heading is not None and math.isfinite(heading):
        a = math.radians(heading)
        length = 0.35 * (g.x_max_m - 0.0)
        arrow = ax.annotate("", xy=(length * math.sin(a), length * math.cos(a)),
                            xytext=(0.0, 0.0),
                            arrowprops={"arrowstyle": "-|>", "color": "#ff7f0e", "lw": 2.5})
        arrow.set_zorder(7)
        handles.append(Patch(color="#ff7f0e", label=f"commanded heading {heading:+.1f}°"))
    ax.set_xlim(g.y_max_m + 0.5, g.y_min_m - 0.5)  # y positive to the left
    ax.set_ylim(-0.8, g.x_max_m + 0.5)
    ax.axhline(g.x_min_m, color="#999999", lw=0.8, ls=":")
    ax.text(g.y_min_m - 0.3, g.x_min_m / 2, "blind zone", fontsize=8, color="#777777",
            ha="right", va="center")
    ax.set_xlabel("y, left of the vehicle (m)")
    ax.set_ylabel("x, ahead of the front axle (m)")
    mode = command.get("mode", "?")
    reason = command.get("stop_reason", "")
    speed = command.get("speed_mps")
    title = f"frame {(frame or {}).get('seq', view.seq)}: {mode}"
    title += f" {speed:.2f} m/s" if mode == "DRIVE" and speed is not None else f" ({reason})"
    ax.set_title(title)
    inputs = (frame or {}).get("inputs") or {}
    if inputs:
        text = "\n".join(
            f"{k}: {v.get('health')}" + (f" {v['age_s']:.2f} s" if v.get("age_s") is not None
                                         else "")
            for k, v in sorted(inputs.items())
        )
        ax.text(1.02, 0.0, text, transform=ax.transAxes, fontsize=8, va="bottom",
                family="monospace")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8,
              frameon=False)
    try:
        fig.savefig(out, dpi=110)
    except OSError as exc:
        raise os_error(exc, str(out), "--out") from None
    finally:
        plt.close(fig)
