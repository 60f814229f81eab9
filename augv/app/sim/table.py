"""The summary table of simulated runs (``augv sim``), one row per run, drawn with rich: how
each run ended and what the truth made of it (its waypoints, the worst approach to one), the
navigation's own count beside it, then the run's figures."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from rich.console import Console
from rich.table import Table

COLUMNS = (
    ("seed", "seed"),
    ("ended", "ended"),
    ("waypoints", "waypoints"),
    ("nav says", "nav"),
    ("worst approach m", "worst_approach_m"),
    ("min clear m", "min_clearance_m"),
    ("distance m", "distance_m"),
    ("route m", "route_length_m"),
    ("dist/route", None),
    ("time s", "time_s"),
    ("mean m/s", "mean_speed_mps"),
    ("on road", "share_on_road"),
    ("stops (frames)", "stops"),
    ("final", "final_stop_reason"),
    ("step ms med/p99", "frame_ms"),
)
LEFT = ("ended", "stops (frames)", "final")


def ending(s: Mapping[str, object]) -> str:
    """``arrived``, ``time_limit``, ``stuck NO_PATH``, ``collision front-right`` ..."""
    ended = str(s["ended"])
    if ended == "stuck" and s.get("stuck_reason"):
        return f"stuck {s['stuck_reason']}"
    collision = s.get("collision")
    if ended == "collision" and isinstance(collision, Mapping):
        return f"collision {collision['part']}"
    return ended


def cells(s: Mapping[str, object]) -> list[str]:
    out = []
    for _, key in COLUMNS:
        if key is None:
            d, r = s["distance_m"], s["route_length_m"]
            out.append(f"{float(d) / float(r):.3f}" if r else "-")  # type: ignore[arg-type]
        elif key == "ended":
            out.append(ending(s))
        elif key == "waypoints":
            out.append(f"{s['waypoints_reached']}/{s['waypoints_total']}")
        elif key == "nav":
            out.append(f"{s['nav_waypoints']}/{s['waypoints_total']}"
                       + (" arrived" if s["nav_arrived"] else ""))
        elif key == "stops":
            stops = s["stops"]
            assert isinstance(stops, Mapping)
            out.append(" ".join(f"{k}:{v}" for k, v in stops.items()) or "-")
        elif key == "frame_ms":
            ms = s["frame_ms"]
            assert isinstance(ms, Mapping)
            out.append(f"{ms['median']}/{ms['p99']}")
        else:
            v = s[key]
            out.append("-" if v is None else str(v))
    return out


def print_table(
    summaries: Sequence[Mapping[str, object]],
    console: Console | None = None,
    mode: str = "--fast",
) -> None:
    title = ", ".join(sorted({str(s["scenario"]) for s in summaries}))
    table = Table(title=f"augv sim{' ' + mode if mode else ''}: {title} (waypoints by the truth)")
    for head, _ in COLUMNS:
        table.add_column(head, justify="left" if head in LEFT else "right")
    for s in summaries:
        table.add_row(*cells(s))
    if console is None:
        console = Console()
        if not console.is_terminal:  # a pipe or a file: the whole table, not 80 columns
            console = Console(width=200)
    console.print(table)
