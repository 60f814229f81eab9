"""What a campaign runs: its worlds (scenario files, folders of them, shipped names, generated
families) times its seeds, one :class:`Task` a run.

A task is what a worker needs and nothing more: the scenario file's path, the seed, the
configuration's path, the simulated time limit if overridden, and the wall-clock cap of the run.
Paths are absolute: on a cluster every worker must see the same files at the same paths.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from augv.app.campaign.worlds import World
from augv.core.errors import InputError
from augv.world.scenario import scenario_path

# the default wall-clock cap of a run: the run may go as slowly as real time, plus two minutes
# for a worker's first run, which loads (or, with a cold cache, compiles) every Numba kernel
TIMEOUT_BASE_S = 120.0
TIMEOUT_PER_SIMULATED_S = 1.0
# past this the run is stuck inside one frame step, where the per-frame check cannot see it:
# the worker's watchdog ends the worker process
HARD_CAP_FACTOR = 2.0
HARD_CAP_EXTRA_S = 60.0
WORLDS_FOLDER = "worlds"


@dataclass(frozen=True)
class Task:
    """One run: a scenario file and a seed."""

    row: int
    run: str  # the run's name in the campaign: <scenario>-seed<N>
    scenario_path: str
    seed: int
    config_path: str | None
    time_limit_s: float | None  # the scenario's own when None
    timeout_s: float  # the wall-clock cap, checked after every frame
    hard_cap_s: float = float("inf")  # the watchdog's: the worker process ends

    @property
    def key(self) -> tuple[str, int]:
        """What makes a run the same run on resume."""
        return (self.scenario_path, self.seed)


def scenario_files(items: Sequence[str]) -> list[Path]:
    """Each item as scenario files: a file, every ``*.toml`` in a folder (sorted), or a
    shipped scenario's name."""
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(p.glob("*.toml"))
            if not found:
                raise InputError(f"{item}: a folder without scenario files (*.toml)")
            out += found
        elif p.exists() or "/" in item or item.endswith(".toml"):
            if not p.is_file():
                raise InputError(f"{item}: no such file")
            out.append(p)
        else:
            out.append(scenario_path(item))  # a shipped name, or a ConfigError listing them
    return out


def check_families(families: Sequence[str]) -> None:
    """Refuse a family the generator does not have, or any family without the generator."""
    if not families:
        return
    try:
        from augv.world.generate import FAMILIES
    except ImportError as exc:
        raise InputError(f"--family {families[0]}: the world generator (augv.world.generate) "
                         f"is not in this install: {exc}") from None
    for family in families:
        if family not in FAMILIES:
            raise InputError(f"--family {family}: no such family: allowed is one of "
                             + ", ".join(sorted(FAMILIES)))


def generated_files(families: Sequence[str], count: int, gen_seed: int, folder: Path) -> list[Path]:
    """``count`` worlds of each family from ``augv.world.generate``, written into ``folder``."""
    check_families(families)
    from augv.world.generate import generate

    folder.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    for family in families:
        out += generate(family, count, gen_seed, folder)
    return out


def _run_names(worlds: Sequence[World]) -> dict[Path, str]:
    """The name a world's runs go by: the scenario's name, or with the file's path hashed in
    where two files share one."""
    names = Counter(w.name for w in {w.path: w for w in worlds}.values())
    return {w.path: w.name if names[w.name] == 1 else
            f"{w.name}-{hashlib.sha256(str(w.path).encode()).hexdigest()[:8]}" for w in worlds}


def tasks(
    worlds: Sequence[World],
    seeds: int,
    first_seed: int | None,
    config: str | None,
    time_limit_s: float | None,
    run_timeout_s: float | None,
) -> list[Task]:
    """Every world times ``seeds`` seeds from ``first_seed`` (default: each scenario's own)."""
    names = _run_names(worlds)
    out: list[Task] = []
    for world in worlds:
        own = world.seed if first_seed is None else first_seed
        limit = world.time_limit_s if time_limit_s is None else time_limit_s
        timeout = run_timeout_s if run_timeout_s is not None else (
            TIMEOUT_BASE_S + TIMEOUT_PER_SIMULATED_S * limit)
        for seed in range(own, own + seeds):
            out.append(Task(row=len(out), run=f"{names[world.path]}-seed{seed}",
                            scenario_path=str(world.path), seed=seed, config_path=config,
                            time_limit_s=time_limit_s, timeout_s=timeout,
                            hard_cap_s=HARD_CAP_FACTOR * timeout + HARD_CAP_EXTRA_S))
    return out
