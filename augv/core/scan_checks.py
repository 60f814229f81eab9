"""Does a scan look like a world? A pure plausibility check per scanner.

A scanner can keep sending well-formed scans, in time, with a right checksum, that say nothing:
its window covered (every beam 0 m), its receiver saturated (every beam the largest value the
protocol can carry), dazzled (every beam the dazzle code). A silent scanner is STALE; such a one
is **blind**, and its returns must neither drive the vehicle nor reach the laser memory — a
saturated horizontal scanner's "nothing within range" would clear every obstacle it remembers,
a pitched one's would mark the ground ahead as a drop-off.

One scan is **implausible** (:func:`assess_scan`) when any of these holds:

- more than ``[scan_checks] max_error_fraction`` of its beams carry an error code that is not
  "no return" (dazzle, overflow, low signal, read error, a code above the maximum, an
  implausible value): the scanner measured nothing;
- more than ``max_identical_fraction`` of its beams carry one and the same valid range, to the
  bit: no scene puts most of a fan of beams at exactly one distance (a wall square on is at
  ``d / cos(a)``), a stuck value or a saturated receiver does (0 m; 8.182 m, the largest LMS2xx
  value in millimetres; 65.535 m, the largest CoLa one);
- the scanner is pitched so that some of its beams must meet flat ground within
  ``ground_reach`` of its ``range_max_m`` (at least ``min_ground_beams`` of them: the terrain
  scanner's central beams, 5.9 to 12 m ahead), and fewer than ``min_ground_fraction`` of those
  return anything within its range window (ground, an obstacle, a trench floor): it has stopped
  seeing the ground it must see. A horizontal scanner is not held to this: on open ground it
  honestly sees nothing, every beam "no return" (not 0 m, not its largest value, which the two
  checks above catch).

A scanner is **blind** (:func:`blind_update`) once its scans have been implausible for
``blind_after_s`` (a single dazzled scan in the sun is not a blind scanner) and sees again once
they have been plausible for ``clear_after_s``. While blind its input is ``FAULT`` and the STOP
says ``LASER_BLIND``. An implausible scan never reaches the fusion, blind or not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from augv.core.config import spec
from augv.core.mounts import ScannerConfig
from augv.core.protocols.scan import BeamReason, Scan

EPS_S = 1e-9  # host times are whole nanoseconds: sums of periods must not slip a scan


@dataclass(frozen=True)
class ScanCheckConfig:
    """``[scan_checks]``: when a scanner's returns are believed."""

    max_error_fraction: float = field(
        default=0.9,
        metadata=spec(min=0.0, max=1.0, doc="more beams with an error or dazzle code: blind"),
    )
    max_identical_fraction: float = field(
        default=0.8,
        metadata=spec(min=0.0, max=1.0, doc="more beams at one and the same range: blind"),
    )
    min_ground_fraction: float = field(
        default=0.2,
        metadata=spec(
            min=0.0, max=1.0, doc="a pitched scanner seeing less of the ground it must: blind"
        ),
    )
    ground_reach: float = field(
        default=0.6,
        metadata=spec(
            min=0.05, max=1.0,
            doc="the ground it must see: beams meeting flat ground within this of range_max_m",
        ),
    )
    min_ground_beams: int = field(
        default=10,
        metadata=spec(min=1, max=100_000, doc="fewer such beams: the ground is not checked"),
    )
    blind_after_s: float = field(
        default=0.1, metadata=spec(min=0.0, max=10.0, doc="implausible this long: blind")
    )
    clear_after_s: float = field(
        default=0.5, metadata=spec(min=0.0, max=60.0, doc="plausible this long: sees again")
    )


def ground_beams(scan: Scan, scanner: ScannerConfig, cfg: ScanCheckConfig) -> np.ndarray:
    """The beams of ``scan`` that meet flat ground within ``ground_reach`` of the scanner's
    range window (vehicle level, as the fusion takes it). Read-only: shared between scans of
    the same fan (a scanner's beams are the same from scan to scan)."""
    a = np.asarray(scan.angles, dtype=np.float64)
    n = int(a.shape[0])
    key = (scanner, cfg.ground_reach, n, float(a[0]) if n else 0.0, float(a[-1]) if n else 0.0)
    got = _GROUND.get(key)
    if got is None:
        rot = scanner.mount.rotation()
        dz = rot[2, 0] * np.cos(a) + rot[2, 1] * np.sin(a)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dz < 0.0, scanner.mount.z_m / -dz, np.inf)
        got = (t >= scanner.range_min_m) & (t <= cfg.ground_reach * scanner.range_max_m)
        got.setflags(write=False)
        if len(_GROUND) >= 64:  # a handful of scanners and fans; never grows without bound
            _GROUND.clear()
        _GROUND[key] = got
    return got


_GROUND: dict[tuple[object, ...], np.ndarray] = {}


def _most_common(values: np.ndarray, more_than: float) -> tuple[float, int]:
    """The most common of ``values`` and its count, where it may exceed ``more_than`` values
    (else any value and a count no larger): more than half of them one value puts it in the
    middle of their order, found in linear time."""
    n = int(values.shape[0])
    if more_than >= n / 2:
        k = n // 2
        v = float(np.partition(values, k)[k])
        return v, int(np.count_nonzero(values == v))
    uniq, counts = np.unique(values, return_counts=True)
    i = int(np.argmax(counts))
    return float(uniq[i]), int(counts[i])


def assess_scan(scan: Scan, scanner: ScannerConfig, cfg: ScanCheckConfig) -> str:
    """Why ``scan`` is implausible ("" when it is not): see the module docstring."""
    reasons = np.asarray(scan.reasons)
    n = int(reasons.shape[0])
    if n == 0 or np.asarray(scan.ranges).shape[0] != n or np.asarray(scan.angles).shape[0] != n:
        return ""  # malformed: the fusion counts and leaves it out
    # every reason but VALID (0) and NO_RETURN (1) is an error code
    errors = int(np.count_nonzero(reasons > BeamReason.NO_RETURN))
    if errors > cfg.max_error_fraction * n:
        return f"{errors} of {n} beams error or dazzle codes"
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    valid_mask = (reasons == BeamReason.VALID) & np.isfinite(ranges)
    limit = cfg.max_identical_fraction * n
    if np.count_nonzero(valid_mask) > limit:
        value, count = _most_common(ranges[valid_mask], limit)
        if count > limit:
            return f"{count} of {n} beams at exactly {value:.3f} m"
    ground = ground_beams(scan, scanner, cfg)
    expected = int(np.count_nonzero(ground))
    if expected >= cfg.min_ground_beams:
        r = ranges[ground]
        ok = valid_mask[ground] & (r >= scanner.range_min_m) & (r <= scanner.range_max_m)
        seen = int(np.count_nonzero(ok))
        if seen < cfg.min_ground_fraction * expected:
            return f"sees {seen} of the {expected} beams of ground it must see"
    return ""


@dataclass(frozen=True)
class BlindState:
    """One scanner's blindness (immutable)."""

    blind: bool = False
    why: str = ""  # the last implausible scan's reason
    implausible_since_s: float | None = None  # first scan of the current implausible run
    plausible_since_s: float | None = None  # first scan of the current plausible run (blind)
    implausible: int = 0  # scans found implausible since start


def blind_update(
    state: BlindState, host_s: float, why: str, cfg: ScanCheckConfig
) -> BlindState:
    """One scan at host time ``host_s``, implausible for ``why`` ("" plausible)."""
    if not math.isfinite(host_s):
        return state
    if why:
        since = state.implausible_since_s if state.implausible_since_s is not None else host_s
        blind = state.blind or host_s - since >= cfg.blind_after_s - EPS_S
        return replace(state, blind=blind, why=why, implausible_since_s=since,
                       plausible_since_s=None, implausible=state.implausible + 1)
    if not state.blind:
        if state.implausible_since_s is None:
            return state
        return replace(state, implausible_since_s=None)
    since = state.plausible_since_s if state.plausible_since_s is not None else host_s
    if host_s - since >= cfg.clear_after_s - EPS_S:
        return replace(state, blind=False, implausible_since_s=None, plausible_since_s=None)
    return replace(state, implausible_since_s=None, plausible_since_s=since)
