"""Laser scanner mounts: where each scanner sits on the vehicle and which ranges it trusts.

Vehicle frame (REP-103): x forward, y left, z up, origin at the front axle centre on the ground
plane (z = 0 is the ground under a level vehicle). A mount pose is the scanner frame's origin
``(x_m, y_m, z_m)`` in the vehicle frame and its orientation as fixed-axis roll, pitch, yaw in
degrees: the scanner frame is rotated about the vehicle's x axis by roll, then about its y axis by
pitch, then about its z axis by yaw, so ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. With the
right-hand rule a positive pitch tilts the scanner's forward axis *down*, a positive yaw turns it
to the left, a positive roll raises its left side.

A beam at angle ``a`` (scanner frame, 0 forward, positive left) has the direction
``R @ (cos a, sin a, 0)`` in the vehicle frame and its return lies at
``origin + range * direction``.

The default pair is the paper's (Figure 3, "Elevation Analysis"): ``front``, a near-horizontal
180° scanner on the front bumper 0.5 m above the ground that sees obstacles out to the far edge
of the grid, and ``terrain``, a 270° scanner on the cab roof 2 m up, pitched down 20° so its line
meets flat ground 5.5 m ahead of the front axle (2.5 m inside the grid, which begins 3 m ahead),
for the terrain: trenches and drop-offs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from augv.core.config import load_section, spec
from augv.core.errors import ConfigError
from augv.core.protocols.scan import Scan


@dataclass(frozen=True)
class MountPose:
    """A scanner's 6-DoF pose in the vehicle frame (see the module docstring for the angles)."""

    x_m: float = field(default=0.0, metadata=spec(min=-50.0, max=50.0, doc="ahead of the axle"))
    y_m: float = field(default=0.0, metadata=spec(min=-50.0, max=50.0, doc="left of centre"))
    z_m: float = field(
        default=0.5, metadata=spec(min=0.01, max=20.0, doc="height above the ground plane")
    )
    roll_deg: float = field(default=0.0, metadata=spec(min=-90.0, max=90.0))
    pitch_deg: float = field(
        default=0.0, metadata=spec(min=-90.0, max=90.0, doc="positive tilts the beams down")
    )
    yaw_deg: float = field(default=0.0, metadata=spec(min=-180.0, max=180.0, doc="positive left"))

    @property
    def origin(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.z_m], dtype=np.float64)

    def rotation(self) -> np.ndarray:
        """``Rz(yaw) @ Ry(pitch) @ Rx(roll)``: scanner-frame vectors -> vehicle-frame vectors."""
        r, p, y = (math.radians(a) for a in (self.roll_deg, self.pitch_deg, self.yaw_deg))
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
            math.cos(y), math.sin(y)
        return np.array(
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            dtype=np.float64,
        )


@dataclass(frozen=True)
class ScannerConfig:
    """One laser scanner: its mount and the returns it trusts.

    A return nearer than ``range_min_m`` is ignored (dirt on the window, the vehicle's own
    body); one farther than ``range_max_m`` counts as no return within the window. A scan whose
    ``host_time`` is more than ``max_age_s`` before the frame is left out.
    """

    mount: MountPose
    range_min_m: float = field(default=0.5, metadata=spec(min=0.0, max=1000.0))
    range_max_m: float = field(default=20.0, metadata=spec(min=0.1, max=1000.0))
    max_age_s: float = field(
        default=0.2, metadata=spec(min=0.0, max=10.0, doc="older scans are left out")
    )

    def check(self, where: str) -> None:
        if self.range_max_m <= self.range_min_m:
            raise ConfigError(
                f"{where}: key 'range_max_m' = {self.range_max_m!r} is invalid: allowed is a "
                f"number > range_min_m ({self.range_min_m})"
            )


def default_scanners() -> dict[str, ScannerConfig]:
    """The vehicle's pair (see the module docstring)."""
    return {
        # an LMS2xx at 0.5°: 361 beams over 180°, 32 m mode
        "front": ScannerConfig(
            mount=MountPose(x_m=0.8, y_m=0.0, z_m=0.5), range_min_m=0.5, range_max_m=30.0,
        ),
        # an LMS1xx at 0.5°: 541 beams over 270°, 20 m; tan(20°) * 5.5 m = 2.0 m
        "terrain": ScannerConfig(
            mount=MountPose(x_m=0.0, y_m=0.0, z_m=2.0, pitch_deg=20.0), range_min_m=0.5,
            range_max_m=20.0,
        ),
    }


def _merged(base: Mapping[str, object], over: Mapping[str, object]) -> dict[str, object]:
    out = dict(base)
    for key, value in over.items():
        old = out.get(key)
        if isinstance(old, Mapping) and isinstance(value, Mapping):
            out[key] = _merged(old, value)
        else:
            out[key] = value
    return out


def load_scanners(table: object | None, where: str) -> dict[str, ScannerConfig]:
    """The ``[scanners]`` table: one sub-table per scanner, by name.

    Absent (``None``): the default pair. Present: exactly the scanners it names, in name order.
    A scanner named like a default one (``front``, ``terrain``) starts from that scanner's
    values, so ``[scanners.terrain.mount] pitch_deg = 19.2`` changes only the pitch; any other
    name starts from the :class:`ScannerConfig` defaults and must give its ``mount``.
    """
    if table is None:
        return default_scanners()
    if not isinstance(table, Mapping) or not table:
        raise ConfigError(f"{where}: expected a table of scanners by name, got {table!r}")
    defaults = default_scanners()
    out: dict[str, ScannerConfig] = {}
    for name in sorted(table):
        entry = table[name]
        sub = f"{where} [{name}]" if not where.endswith("]") else f"{where[:-1]}.{name}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{sub}: expected a table, got {entry!r}")
        base = defaults.get(name)
        merged = _merged(dataclasses.asdict(base), entry) if base is not None else entry
        out[name] = load_section(ScannerConfig, merged, sub)
    return out


@njit(cache=True, nogil=True)
def beam_directions(rotation: np.ndarray, angles: np.ndarray, out: np.ndarray) -> None:
    """``out[i] = rotation @ (cos a_i, sin a_i, 0)``: unit beam directions in the vehicle frame."""
    for i in range(angles.shape[0]):
        c, s = math.cos(angles[i]), math.sin(angles[i])
        for k in range(3):
            out[i, k] = rotation[k, 0] * c + rotation[k, 1] * s


def scan_points(scan: Scan, mount: MountPose) -> np.ndarray:
    """(n_beams, 3) returns of ``scan`` in the vehicle frame; NaN rows for beams without one."""
    angles = np.ascontiguousarray(scan.angles, dtype=np.float64)
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    dirs = np.empty((angles.shape[0], 3))
    beam_directions(mount.rotation(), angles, dirs)
    return mount.origin + ranges[:, None] * dirs
