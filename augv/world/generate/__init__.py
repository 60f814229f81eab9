"""Procedural worlds nobody tuned on, each certified on the truth (``docs/worlds.md``).

The API the campaign runner codes against (kept stable):

- :data:`FAMILIES`: the families by name, each a :class:`Family` with ``.name``,
  ``.description`` and ``.parameters``;
- :func:`generate`: ``count`` worlds of a family for a seed, written as
  ``<family>-s<seed>-<index:04d>.toml`` into a folder; the paths in index order. The same
  arguments give byte-identical files, and world ``i`` is the same whatever ``count`` is.

Each file is a scenario (:func:`augv.world.scenario.load_scenario`, ``augv sim --fast FILE``)
with ``expect`` set by the certificate (:mod:`augv.world.generate.certificate`) and a
``[generator]`` table that reproduces it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

from augv.core.errors import InputError
from augv.world.generate import blocked_road, boulders, dead_end, gate, road_network, trenches
from augv.world.generate.family import Family, Parameter
from augv.world.generate.make import GENERATOR_VERSION, Made, make_world, world_name

__all__ = ["FAMILIES", "GENERATOR_VERSION", "Family", "Made", "Parameter", "family_named",
           "generate", "make_world", "world_name"]

FAMILIES: Mapping[str, Family] = MappingProxyType({
    f.name: f for f in (gate.FAMILY, blocked_road.FAMILY, boulders.FAMILY, trenches.FAMILY,
                        dead_end.FAMILY, road_network.FAMILY)
})
MAX_SEED = 2**32 - 1


def family_named(name: str) -> Family:
    """The family called ``name``; an :class:`InputError` naming the allowed ones otherwise."""
    try:
        return FAMILIES[name]
    except KeyError:
        raise InputError(f"no world family {name!r}: allowed are {', '.join(FAMILIES)}") \
            from None


def generate(family: str, count: int, seed: int, out_dir: Path) -> list[Path]:
    """Write worlds 0 .. ``count`` - 1 of ``family`` for ``seed`` into ``out_dir`` (made if
    missing) and return their paths in index order."""
    fam = family_named(family)
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise InputError(f"count {count!r}: allowed is an integer >= 0")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise InputError(f"seed {seed!r}: allowed is an integer from 0 to {MAX_SEED}")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot be made: {exc.strerror}") from None
    if not out.is_dir():
        raise InputError(f"{out}: is not a folder")
    return [make_world(fam, seed, i, out).path for i in range(count)]
