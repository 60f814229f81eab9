"""Pictures of a simulated run (``augv sim --out DIR``): the world with the tracks, and a
timeline.

- ``<scenario>-seed<N>-world.png``: roads (grey, centre lines dashed), obstacles (black),
  trenches (blue; the ones too wide to cross dark), the route and its waypoints (numbered), the
  true track of the front axle, the GPS fixes, the position estimate, the planned path once a
  second (on the true pose: the lasers see the world as it is), where the vehicle stood
  stopped, by reason, and the contact that ended the run, if one did.
- ``<scenario>-seed<N>-timeline.png``: true and commanded speed; the commanded heading (the
  heading error the VCU steers out); the footprint's clearance; the GPS fixes' and the
  estimate's distance from the truth; stops shaded by reason.

Matplotlib is a developer dependency (the ``test`` extra), imported only here.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from augv.app.files import os_error
from augv.app.views.render import _pyplot
from augv.world.runlog import RunLog
from augv.world.scenario import Scenario
from augv.world.world import min_width

STOP_COLOURS = {
    "NO_PATH": "#d62728", "STALE_GPS": "#9467bd", "STALE_LASER": "#8c564b",
    "STALE_VEHICLE_STATE": "#e377c2", "OPERATOR": "#ff7f0e", "ARRIVED": "#2ca02c",
    "STARTUP": "#7f7f7f",
}
CLEARANCE_TOP_M = 10.0


def _colour(reason: str) -> str:
    return STOP_COLOURS.get(reason, "#17becf")


def polygon_patch(poly: Any, **style: Any) -> Any:
    """A matplotlib patch of a shapely polygon with its holes: the exterior counter-clockwise,
    each interior clockwise, in one path (a ring road is a ring, not a disc)."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath
    from shapely.geometry.polygon import orient

    poly = orient(poly, 1.0)
    verts: list[np.ndarray] = []
    codes: list[np.uint8] = []
    for ring in (poly.exterior, *poly.interiors):
        xy = np.asarray(ring.coords)
        verts.append(xy)
        codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(xy) - 2) + [MplPath.CLOSEPOLY]
    return PathPatch(MplPath(np.concatenate(verts), codes), **style)


def draw_world(scenario: Scenario, log: RunLog, path: Path, crossable_m: float = 1.0) -> None:
    fig, _ = world_figure(scenario, log, crossable_m)
    _save(fig, path, layout=False)


def world_figure(scenario: Scenario, log: RunLog, crossable_m: float = 1.0) -> tuple[Any, Any]:
    """The world picture's figure and axes (not yet saved)."""
    plt = _pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.patches import Polygon as Patch2D

    s = scenario.spec
    track = log.track()
    pts = [log.route_xy, track]
    pts += [np.asarray(o.outline()) for o in s.obstacles]
    pts += [np.asarray(t.outline()) for t in s.trenches]
    allxy = np.concatenate([p for p in pts if len(p)])
    lo, hi = allxy.min(axis=0) - 12.0, allxy.max(axis=0) + 12.0
    span = hi - lo
    width = 12.0
    height = float(np.clip(width * span[1] / span[0], 3.0, 11.0)) + 1.6  # + the legend
    fig, ax = plt.subplots(figsize=(width, height))
    for road in s.roads:
        from shapely.geometry import LineString

        area = LineString(road.points_m).buffer(road.width_m / 2, cap_style="flat")
        for poly in getattr(area, "geoms", [area]):
            ax.add_patch(polygon_patch(poly, facecolor="#c8c8c8", edgecolor="none", zorder=1))
        pts = np.asarray(road.points_m)
        ax.plot(pts[:, 0], pts[:, 1], color="white", lw=1, ls="--", zorder=2)
    for ob in s.obstacles:
        ax.add_patch(Patch2D(np.asarray(ob.outline()), closed=True, facecolor="#202020",
                             zorder=3))
    for tr in s.trenches:
        wide = min_width(np.asarray(tr.outline())) > crossable_m + 1e-9
        ax.add_patch(Patch2D(np.asarray(tr.outline()), closed=True, zorder=3,
                             facecolor="#1f3f8f" if wide else "#6fa8ef"))
    route = log.route_xy
    ax.plot(route[:, 0], route[:, 1], color="#2ca02c", lw=1.2, ls=":", zorder=4)
    ax.scatter(route[:, 0], route[:, 1], s=40, facecolor="none", edgecolor="#2ca02c", zorder=4)
    for i, (x, y) in enumerate(route):
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(5, 5), fontsize=8,
                    color="#1a6e1a", zorder=9)
    if log.fixes:
        fx = np.array([(f[1], f[2]) for f in log.fixes])
        ax.scatter(fx[:, 0], fx[:, 1], s=2, color="#d62728", alpha=0.35, zorder=5, lw=0)
    for f in log.frames:
        if f.path_xy is not None and len(f.path_xy) > 1:
            ax.plot(f.path_xy[:, 0], f.path_xy[:, 1], color="#17a017", lw=0.7, alpha=0.8,
                    zorder=6)
    est = np.array([(f.est_x_m, f.est_y_m) for f in log.frames]).reshape(-1, 2)
    ax.plot(est[:, 0], est[:, 1], color="#ff7f0e", lw=1.0, zorder=7)
    ax.plot(track[:, 0], track[:, 1], color="#1f77b4", lw=1.6, zorder=8)
    reasons = sorted({f.stop_reason for f in log.frames if f.mode == "STOP"})
    for reason in reasons:
        pts = np.array([(f.x_m, f.y_m) for f in log.frames
                        if f.mode == "STOP" and f.stop_reason == reason])
        ax.scatter(pts[:, 0], pts[:, 1], marker="x", s=30, color=_colour(reason), zorder=9)
    if len(track):
        ax.scatter([track[0, 0]], [track[0, 1]], marker="^", s=80, color="#1f77b4", zorder=9)
    contact = log.verdict.contact
    if contact is not None:
        ax.scatter([contact.x_m], [contact.y_m], marker="*", s=220, color="#ff0000",
                   edgecolor="black", zorder=10)
        ax.annotate(f"contact: {contact.part}, {', '.join(contact.what)}",
                    (contact.x_m, contact.y_m), textcoords="offset points", xytext=(8, -12),
                    fontsize=9, color="#b00000", zorder=10)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    v = log.verdict
    ended = log.ended or "running"
    if v.stuck_reason:
        ended += f" ({v.stuck_reason})"
    ax.set_title(f"{scenario.name}, seed {log.seed}: {ended}; waypoints by the truth "
                 f"{v.reached}/{log.waypoints_total}")
    handles: list[Any] = [
        Patch(color="#c8c8c8", label="road"),
        Patch(color="#202020", label="obstacle"),
        Patch(color="#6fa8ef", label="trench (crossable)"),
        Patch(color="#1f3f8f", label="trench (too wide)"),
        Line2D([], [], color="#2ca02c", ls=":", marker="o", mfc="none", label="route"),
        Line2D([], [], color="#1f77b4", lw=1.6, label="true track (front axle)"),
        Line2D([], [], color="#ff7f0e", label="position estimate"),
        Line2D([], [], color="#d62728", marker=".", ls="none", label="GPS fixes"),
        Line2D([], [], color="#17a017", lw=0.7, label="planned path (1 s)"),
    ] + [Line2D([], [], color=_colour(r), marker="x", ls="none", label=f"stop: {r}")
         for r in reasons]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 1.3 / height, 1, 1))
    return fig, ax


def _shade_stops(ax: Any, log: RunLog) -> None:
    start = None
    reason = ""
    frames = log.frames
    for i, f in enumerate([*frames, None]):  # type: ignore[operator]
        stopped = f is not None and f.mode == "STOP"
        if stopped and start is None:
            start, reason = f.t_s, f.stop_reason
        elif start is not None and (not stopped or f.stop_reason != reason):
            end = frames[i - 1].t_s
            ax.axvspan(start, end + 0.1, color=_colour(reason), alpha=0.15, lw=0)
            start = f.t_s if stopped else None
            reason = f.stop_reason if stopped else ""


def draw_timeline(scenario: Scenario, log: RunLog, path: Path, margin_m: float = 0.3) -> None:
    plt = _pyplot()
    from matplotlib.patches import Patch

    t = np.array([f.t_s for f in log.frames])
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    ax = axes[0]
    ax.plot(t, [f.speed_mps for f in log.frames], label="true speed", color="#1f77b4")
    ax.plot(t, [f.speed_cmd_mps for f in log.frames], label="commanded", color="#ff7f0e",
            lw=0.8)
    ax.set_ylabel("speed (m/s)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    ax.plot(t, [f.heading_deg for f in log.frames], color="#2ca02c", lw=0.8)
    ax.set_ylabel("heading cmd (°)")
    ax = axes[2]
    clear = np.array([min(f.clearance_m, CLEARANCE_TOP_M) for f in log.frames])
    ax.plot(t, clear, color="#1f77b4")
    ax.axhline(margin_m, color="#d62728", ls="--", lw=0.8, label=f"margin {margin_m} m")
    ax.set_ylim(0, CLEARANCE_TOP_M * 1.05)
    ax.set_ylabel("clearance (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[3]
    if log.fixes:
        ax.plot([f[0] for f in log.fixes], [f[3] for f in log.fixes], color="#d62728",
                lw=0.6, label="GPS fix")
    err = [math.hypot(f.est_x_m - f.x_m, f.est_y_m - f.y_m) for f in log.frames]
    ax.plot(t, err, color="#ff7f0e", label="estimate")
    ax.set_ylabel("position error (m)")
    ax.set_xlabel("time (s)")
    reasons = sorted({f.stop_reason for f in log.frames if f.mode == "STOP"})
    ax.legend(handles=[*ax.get_legend_handles_labels()[0],
                       *[Patch(color=_colour(r), alpha=0.3, label=f"stop: {r}")
                         for r in reasons]], loc="upper right", fontsize=8)
    for a in axes:
        _shade_stops(a, log)
        a.grid(alpha=0.3)
    axes[0].set_title(f"{scenario.name}, seed {log.seed}")
    _save(fig, path)


def _save(fig: Any, path: Path, layout: bool = True) -> None:
    plt = _pyplot()
    if layout:
        fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise os_error(exc, path, "--out", "written") from None
    finally:
        plt.close(fig)


def picture_names(scenario: str, seed: int) -> list[str]:
    """The file names of one run's pictures (world, timeline)."""
    stem = f"{scenario}-seed{seed}"
    return [f"{stem}-world.png", f"{stem}-timeline.png"]


def draw_run(scenario: Scenario, log: RunLog, folder: Path, crossable_m: float = 1.0,
             margin_m: float = 0.3) -> list[Path]:
    """Both pictures of one run into ``folder``; returns their paths."""
    world, timeline = (folder / name for name in picture_names(scenario.name, log.seed))
    draw_world(scenario, log, world, crossable_m)
    draw_timeline(scenario, log, timeline, margin_m)
    return [world, timeline]
