"""Small worlds for the campaign tests, written as scenario files with a generator's marks
(``expect`` and a ``[generator]`` table), and the helpers to run and end processes."""

from __future__ import annotations

import json
from pathlib import Path

import psutil

SHORT = """\
name = "{name}"
expect = "{expect}"
seed = 1
time_limit_s = {limit}

[route]
points_m = [[0.0, 0.0], [{length}, 0.0]]

[[roads]]
name = "road"
points_m = [[-20.0, 0.0], [100.0, 0.0]]
width_m = 7.0
{obstacle}
[config.costs]
road_half_width_m = 2.0

[gps.noise]
cep_m = 0.5
jump_rate_hz = 0.0
outage_rate_hz = 0.0

[generator]
family = "{family}"
version = 1
seed = 7
index = {index}
length_m = {length}
"""

# a block beside the road: the clearance to it is finite
BESIDE = """
[[obstacles]]
name = "block"
rect_m = [12.0, 4.6, 14.0, 6.0]
height_m = 1.5
"""
# a wall across the road and beyond: the vehicle must stop short of it
WALL = """
[[obstacles]]
name = "wall"
rect_m = [14.0, -30.0, 15.0, 30.0]
height_m = 2.0
"""


def write_worlds(folder: Path, limit: float = 12.0) -> list[Path]:
    """Three short worlds: a clear road, a block beside it, a wall across it."""
    folder.mkdir(parents=True, exist_ok=True)
    specs = [("clear", "arrive", "", "road", 20.0), ("beside", "arrive", BESIDE, "road", 20.0),
             ("walled", "stop", WALL, "wall", 30.0)]
    out = []
    for i, (name, expect, obstacle, family, length) in enumerate(specs):
        p = folder / f"{name}.toml"
        p.write_text(SHORT.format(name=name, expect=expect, limit=limit, obstacle=obstacle,
                                  family=family, index=i, length=length))
        out.append(p)
    return out


def descendants(pid: int) -> set[int]:
    try:
        return {c.pid for c in psutil.Process(pid).children(recursive=True)}
    except psutil.NoSuchProcess:
        return set()


def alive(pids: set[int], tracker: bool = True) -> list[str]:
    """The command lines of those of ``pids`` still running (a zombie has ended). With
    ``tracker=False`` multiprocessing's resource tracker is left out: it serves the process
    that started it until that process exits (and is then checked gone by the tests that end
    the whole process)."""
    out = []
    for pid in pids:
        try:
            p = psutil.Process(pid)
            if p.status() == psutil.STATUS_ZOMBIE:
                continue
            cmd = " ".join(p.cmdline())
        except psutil.NoSuchProcess:
            continue
        if tracker or "multiprocessing.resource_tracker" not in cmd:
            out.append(f"{pid}: {cmd}")
    return out


def outcomes(rows: list[dict[str, object]]) -> dict[str, dict[str, object]]:
    """Each run's deterministic summary, by run name."""
    from augv.app.campaign.rows import deterministic

    return {str(r["run"]): deterministic(json.loads(str(r["summary_json"]))) for r in rows}
