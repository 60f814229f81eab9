"""Typed, immutable configuration loaded from TOML.

Every section is a frozen dataclass whose fields carry their constraints in ``metadata`` (see
:func:`spec`). :func:`load_section` checks a TOML table against such a dataclass and raises a
:class:`~augv.core.errors.ConfigError` that names the key, the value and what is allowed; unknown
keys are errors too, because a misspelt key silently falling back to a default is how a vehicle
ends up with the wrong margin. Other modules (drivers, CAN) describe their own sections the same
way.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from augv.core.errors import ConfigError

T = TypeVar("T")

_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")  # a key naming an item of a table of tables


def spec(
    *,
    min: float | None = None,
    max: float | None = None,
    choices: tuple[object, ...] | None = None,
    doc: str = "",
) -> dict[str, object]:
    """Field metadata: inclusive numeric bounds, an allowed set of values, a one-line doc."""
    return {"min": min, "max": max, "choices": choices, "doc": doc}


def _describe(meta: Mapping[str, Any], kind: str) -> str:
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and hi is not None:
        return f"{kind} from {lo} to {hi}"
    if lo is not None:
        return f"{kind} >= {lo}"
    if hi is not None:
        return f"{kind} <= {hi}"
    return kind


def _sub_where(where: str, key: str) -> str:
    """``file.toml`` + ``grid`` -> ``file.toml [grid]``; ``f [a]`` + ``b`` -> ``f [a.b]``."""
    if where.endswith("]"):
        return f"{where[:-1]}.{key}]"
    return f"{where} [{key}]" if where else f"[{key}]"


def _fail(where: str, key: str, value: object, allowed: str) -> ConfigError:
    return ConfigError(f"{where}: key '{key}' = {value!r} is invalid: allowed is {allowed}")


def _convert(where: str, key: str, value: object, typ: Any, meta: Mapping[str, Any]) -> object:
    origin = typing.get_origin(typ)
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, Mapping):
            raise _fail(where, key, value, "a table")
        return load_section(typ, value, _sub_where(where, key))
    if origin is dict:
        key_type, value_type = typing.get_args(typ)
        if not isinstance(value, Mapping):
            raise _fail(where, key, value, "a table")
        sub = _sub_where(where, key)
        out_map: dict[object, object] = {}
        for k, v in value.items():
            if key_type is str and not _NAME.fullmatch(str(k)):
                raise _fail(sub, str(k), v, "a name of letters, digits, '_' and '-'")
            out_map[k] = _convert(sub, str(k), v, value_type, meta)
        return out_map
    if origin is tuple:
        args = typing.get_args(typ)
        if not isinstance(value, list):
            raise _fail(where, key, value, "an array")
        elem = args[0]
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(where, f"{key}[{i}]", v, elem, meta) for i, v in enumerate(value))
        if len(args) != len(value):
            raise _fail(where, key, value, f"an array of {len(args)} values")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_convert(where, f"{key}[{i}]", v, a, meta) for i, (a, v) in pairs)
    if origin in (types.UnionType, typing.Union):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        return _convert(where, key, value, args[0], meta)
    if typ is bool:
        if not isinstance(value, bool):
            raise _fail(where, key, value, "true or false")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(where, key, value, _describe(meta, "an integer"))
        out: object = value
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _fail(where, key, value, _describe(meta, "a number"))
        if not math.isfinite(value):
            raise _fail(where, key, value, _describe(meta, "a finite number"))
        out = float(value)
    elif typ is str:
        if not isinstance(value, str):
            raise _fail(where, key, value, _describe(meta, "a string"))
        out = value
    else:  # pragma: no cover - a programming error in a section definition
        raise TypeError(f"unsupported config field type {typ!r}")
    choices = meta.get("choices")
    if choices is not None and out not in choices:
        raise _fail(where, key, value, _describe(meta, ""))
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and out < lo) or (hi is not None and out > hi):  # type: ignore[operator]
        kind = "an integer" if typ is int else "a number"
        raise _fail(where, key, value, _describe(meta, kind))
    return out


def load_section(cls: type[T], table: Mapping[str, object], where: str) -> T:
    """Build the dataclass ``cls`` from ``table``; missing keys take the field defaults."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key '{unknown[0]}': allowed keys are {', '.join(sorted(fields))}"
        )
    values: dict[str, object] = {}
    for name, f in fields.items():
        if name in table:
            values[name] = _convert(where, name, table[name], hints[name], f.metadata)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}: missing required key '{name}'")
    obj = cls(**values)
    check = getattr(obj, "check", None)
    if check is not None:
        check(where)
    return obj


def read_toml(path: str | Path) -> dict[str, object]:
    """Parse a TOML file; a missing file or a syntax error becomes a ConfigError naming it."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        bad = exc.object[exc.start]
        raise ConfigError(
            f"{p}: not valid TOML: not UTF-8 text (byte {exc.start} is {bad:#04x})"
        ) from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot be read: {exc.strerror}") from None


# --- the navigation core's sections -------------------------------------------------------------


@dataclass(frozen=True)
class GridConfig:
    """The local grid in the vehicle frame (x forward, y left, origin at the front axle centre).

    Row r covers x in [x_min + r*res, x_min + (r+1)*res); column c covers
    y in (y_max - (c+1)*res, y_max - c*res]: row 0 is nearest the vehicle, column 0 is leftmost.
    """

    rows: int = field(default=75, metadata=spec(min=1, max=4096, doc="cells along x (forward)"))
    cols: int = field(default=75, metadata=spec(min=1, max=4096, doc="cells along y (lateral)"))
    resolution_m: float = field(default=0.2, metadata=spec(min=0.01, max=10.0))
    x_min_m: float = field(
        default=3.0, metadata=spec(min=0.0, max=100.0, doc="near edge: the blind zone")
    )
    y_max_m: float = field(default=7.5, metadata=spec(min=-1000.0, max=1000.0, doc="left edge"))


@dataclass(frozen=True)
class CostConfig:
    """Traversal costs T (paper Table 1). Values >= ``obstacle`` are impassable."""

    road: int = field(default=1, metadata=spec(min=1, max=1000))
    cross_country: int = field(default=3, metadata=spec(min=1, max=1000))
    trench: int = field(default=5, metadata=spec(min=1, max=1000))
    obstacle: int = field(default=9999, metadata=spec(min=2, max=1_000_000))
    road_half_width_m: float = field(
        default=0.0,
        metadata=spec(
            min=0.0, max=20.0, doc="road cells: within this of the centroid line (0: on it)"
        ),
    )
    unreachable: int = field(
        default=999999,
        metadata=spec(min=2, max=2**30, doc="k: the value of cells with no path to the goal"),
    )

    def check(self, where: str) -> None:
        # Either key of a pair may be the one that is wrong (obstacle = 5 leaves trench = 5, a
        # default, impassable): both are named, with their values and the rule.
        for key in ("road", "cross_country", "trench"):
            v = getattr(self, key)
            if v >= self.obstacle:
                raise ConfigError(
                    f"{where}: keys '{key}' = {v} and 'obstacle' = {self.obstacle} are invalid "
                    f"together: allowed is {key} < obstacle ({self.obstacle}), costs at or above "
                    "obstacle being impassable; lower the one or raise the other"
                )
        if self.unreachable <= self.obstacle:
            raise ConfigError(
                f"{where}: keys 'unreachable' = {self.unreachable} and 'obstacle' = "
                f"{self.obstacle} are invalid together: allowed is unreachable > obstacle "
                f"({self.obstacle})"
            )


@dataclass(frozen=True)
class VehicleConfig:
    """The body and what it can cross. The cost map uses the width (C-space) and the crossable
    trench width; the frame and the safety layer (:mod:`augv.core.safety`) the whole body: the
    rectangle from ``front_overhang_m`` ahead of the front axle centre to ``length_m +
    rear_overhang_m`` behind it, ``width_m`` wide."""

    width_m: float = field(default=3.0, metadata=spec(min=0.1, max=20.0))
    length_m: float = field(
        default=5.0, metadata=spec(min=0.1, max=50.0, doc="the body behind the front axle")
    )
    front_overhang_m: float = field(
        default=0.0, metadata=spec(min=0.0, max=10.0, doc="the body ahead of the front axle")
    )
    rear_overhang_m: float = field(
        default=0.0, metadata=spec(min=0.0, max=10.0, doc="the body behind length_m")
    )
    crossable_trench_width_m: float = field(
        default=1.0, metadata=spec(min=0.0, max=20.0, doc="widest trench the tracks can span")
    )


@dataclass(frozen=True)
class CSpaceConfig:
    """Configuration-space growth of obstacles (see :func:`augv.core.costmap.grow_obstacles`)."""

    lateral_margin_m: float = field(default=0.3, metadata=spec(min=0.0, max=20.0))
    longitudinal_base_m: float = field(default=0.4, metadata=spec(min=0.0, max=50.0))
    longitudinal_gain_s: float = field(
        default=0.3, metadata=spec(min=0.0, max=10.0, doc="extra growth in metres per m/s")
    )
    longitudinal_max_m: float = field(default=4.0, metadata=spec(min=0.0, max=50.0))
    body_behind: bool = field(
        default=False,
        metadata=spec(
            doc="grow obstacles beyond themselves by the vehicle's length: the body trailing "
            "the front axle stays clear until it has passed"
        ),
    )

    def check(self, where: str) -> None:
        if self.longitudinal_max_m < self.longitudinal_base_m:
            raise _fail(
                where, "longitudinal_max_m", self.longitudinal_max_m,
                f"a number >= longitudinal_base_m ({self.longitudinal_base_m})",
            )


@dataclass(frozen=True)
class ClearanceConfig:
    """The cost map's soft clearance band (see :mod:`augv.core.costmap`): passable cells within
    ``band_m`` of the grown obstacles cost up to ``max_cost`` more. ``band_m = 0``: off."""

    band_m: float = field(
        default=0.0, metadata=spec(min=0.0, max=20.0, doc="width of the band; 0 turns it off")
    )
    max_cost: int = field(
        default=6, metadata=spec(min=0, max=1000, doc="extra cost next to the C-space edge")
    )


@dataclass(frozen=True)
class PlannerConfig:
    diagonal: str = field(
        default="1.4",
        metadata=spec(
            choices=("1", "1.4"),
            doc="weight of a diagonal step: 1 as the paper reads, 1.4 (costs scaled 10/14)",
        ),
    )
    implementation: str = field(default="fast", metadata=spec(choices=("fast", "reference")))


@dataclass(frozen=True)
class NavConfig:
    """The navigation core's sections. The process's root configuration
    (:class:`augv.app.config.AugvConfig`) holds a FrameConfig beside the device and bus sections."""

    grid: GridConfig = field(default_factory=GridConfig)
    costs: CostConfig = field(default_factory=CostConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    cspace: CSpaceConfig = field(default_factory=CSpaceConfig)
    clearance: ClearanceConfig = field(default_factory=ClearanceConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)

    def check(self, where: str) -> None:
        """Combinations the planner could not serve on an ordinary frame."""
        costs, grid = self.costs, self.grid
        w = 14 if self.planner.diagonal == "1.4" else 1
        band = self.clearance.max_cost if self.clearance.band_m > 0 else 0
        tmax = max(costs.road, costs.cross_country, costs.trench) + band
        if grid.rows * grid.cols * tmax * w >= 2**30:
            raise ConfigError(
                f"{where}: grid {grid.rows}x{grid.cols} with costs up to {tmax} (diagonal "
                f"{self.planner.diagonal}) is too large for exact 32-bit values: allowed is "
                f"rows * cols * max cost * {w} < 2**30"
            )
        across = (grid.rows + grid.cols) * tmax * w  # a path along two sides of the grid
        if costs.unreachable <= across:
            raise _fail(
                where + " [costs]", "unreachable", costs.unreachable,
                f"an integer > {across}, the cost of a path along two sides of the grid",
            )
