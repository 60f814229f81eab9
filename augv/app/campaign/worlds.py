"""The worlds a campaign drives: what each scenario file says about itself beyond the world.

A generated world (``augv.world.generate``) carries two keys no shipped scenario has: a
top-level ``expect = "arrive" | "stop"`` (what a correct navigation does in it) and a
``[generator]`` table (family, version, seed, index, the drawn parameters, the certificate's
figures). They are read here from the TOML itself (:func:`read_marks`), for the campaign's
row; :func:`load_world` loads the scenario with the loader that knows nothing of them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from augv.app.campaign.rows import EXPECTS, flatten
from augv.core.config import read_toml
from augv.core.errors import ConfigError
from augv.core.resources import shipped_path
from augv.world.scenario import SCENARIO_FOLDER, Scenario, load_scenario

MARKS = ("expect", "generator")


@dataclass(frozen=True)
class World:
    """One scenario file of a campaign and what its rows say of it."""

    path: Path  # absolute
    name: str
    family: str
    expect: str | None
    generator: Mapping[str, object]  # the [generator] table, flattened as gen_* columns
    sha256: str
    time_limit_s: float  # the scenario's own simulated limit
    seed: int  # the scenario's own seed

    def columns(self) -> dict[str, object]:
        return {
            "scenario": self.name, "scenario_path": str(self.path),
            "scenario_sha256": self.sha256, "family": self.family, "expect": self.expect,
            **flatten(self.generator, "gen_"),
        }


def read_marks(path: Path) -> tuple[str | None, dict[str, object]]:
    """The file's ``expect`` (None when absent) and ``[generator]`` table (empty when absent)."""
    table = read_toml(path)
    expect = table.get("expect")
    if expect is not None and expect not in EXPECTS:
        raise ConfigError(f"{path}: key 'expect' = {expect!r} is invalid: allowed is one of "
                          + ", ".join(repr(e) for e in EXPECTS))
    generator = table.get("generator", {})
    if not isinstance(generator, Mapping):
        raise ConfigError(f"{path}: key 'generator' = {generator!r} is invalid: allowed is a "
                          "table")
    return expect, dict(generator)


def load_world(path: Path) -> Scenario:
    """Load ``path`` with the scenario loader; a file with ``expect`` or ``[generator]`` goes
    to the loader as a copy without them (its route file, if any, named by its absolute
    path), and the scenario keeps the file's own path. Once the loader accepts the two keys,
    this is ``load_scenario(path)``."""
    table = read_toml(path)
    if not any(k in table for k in MARKS):
        return load_scenario(path)
    for key in MARKS:
        table.pop(key, None)
    route = table.get("route")
    if isinstance(route, dict) and isinstance(route.get("file"), str):
        file = Path(route["file"])
        route["file"] = str(file if file.is_absolute() else path.parent / file)
    with tempfile.TemporaryDirectory(prefix="augv-world-") as tmp:
        copy = Path(tmp) / path.name
        copy.write_text(tomli_w.dumps(table))
        try:
            scenario = load_scenario(copy)
        except ConfigError as exc:
            raise ConfigError(str(exc).replace(str(copy), str(path))) from None
    return dataclasses.replace(scenario, path=path)


def _family(path: Path, generator: Mapping[str, object]) -> str:
    family = generator.get("family")
    if isinstance(family, str) and family:
        return family
    if path.parent == shipped_path(SCENARIO_FOLDER).resolve():
        return "shipped"
    return path.parent.name or "files"


def describe(path: Path) -> World:
    """Load and check ``path`` (a bad file is a ConfigError naming it) and describe it."""
    path = path.resolve()
    expect, generator = read_marks(path)
    scenario = load_world(path)
    return World(path=path, name=scenario.name, family=_family(path, generator), expect=expect,
                 generator=generator, sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
                 time_limit_s=scenario.spec.time_limit_s, seed=scenario.spec.seed)
