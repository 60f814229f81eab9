"""Speed within what was seen: no faster than lets the vehicle stop within what its sensors have
actually observed ahead along the path.

A speed ``v`` is allowed while the distance to stop, the reaction time's included, fits in the
distance ``d`` observed ahead less a margin ``m``:

    v t_r + v² / (2 a) <= d - m,   i.e.   v <= a (sqrt(t_r² + 2 (d - m) / a) - t_r)

(``v <= sqrt(2 a (d - m))`` without the reaction time), with the deceleration ``a``, the reaction
time ``t_r`` and the margin of ``[safety]`` (:class:`augv.core.safety.SafetyConfig`). Per hazard
class, ``d`` is what the sensor that sees that class has observed, measured along the path from
the body's front (the path's cells behind the straight line from the front to its first cell,
and on straight past the path's end, so that a short path still has what lies beyond it):

- **trenches**: the pitched terrain scanner's newest scan (:func:`ground_range`). A beam observed
  the ground up to where it ended: its return inside the scanner's range window (ground, a hole's
  floor, or whatever stopped it), or, for a downward beam without a return, its crossing of the
  ground plane inside the window (a drop-off: missing ground, observed). ``d`` is the least
  distance along the path of an end within the body's half width plus the lateral margin of the
  path: how far the vehicle's lane has been seen (a lane that never meets the line, a path
  turning away sideways before it, takes the least distance of a beam's end straight ahead
  within that half width). With the default mount the line lies 5.5 m
  ahead, which allows 3.6 m/s at 1.5 m/s², 0.2 s and 0.5 m: a wide ditch met head-on is stopped
  for, whatever the configured maximum speed;
- **obstacles**: the front scanner's newest scan (:func:`clear_range`): the path's length up to
  its last point before the first one that the scanner does not see free — the beams on either
  side of the point's bearing from the scanner returned nearer than it (or said nothing), or it
  lies outside the scan's angles or beyond the scanner's range. The bearing is taken in the
  scanner's plane as if it were level (it is the near-horizontal obstacle scanner).

Both scans are carried from where the vehicle was when they were taken to where it is now by the
fusion's pose history. A frame without a new scan of a scanner (its health still OK) carries the
last distance on, less the distance driven since (:class:`SeenMemory`); none ever seen is 0.

Limits: the distance is the range at which the sensor observed the lane, not proof that all the
ground before it was seen. At the start the ground between the body and the terrain line has
not passed under the line; a vehicle starting beside an unseen hole relies on the start speed
limit. A trench narrower than what the terrain line resolves is not seen at all
(docs/fusion.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from augv.core.mounts import ScannerConfig
from augv.core.odometry import Pose2D
from augv.core.protocols.scan import BeamReason, Scan

_VALID = int(BeamReason.VALID)
# the lane goes on straight past the path's end this far: a path shorter than the terrain line's
# distance (a goal near ahead) still has the ground beyond its end observed
PAST_END_M = 30.0
_NO_RETURN = int(BeamReason.NO_RETURN)
_MAX_EXCEEDED = int(BeamReason.MAX_EXCEEDED)


def stopping_speed(distance_m: float, decel_mps2: float, reaction_s: float,
                   margin_m: float) -> float:
    """The highest speed that stops within ``distance_m - margin_m``, the distance driven in
    the reaction time included (module docstring); 0 when there is no room."""
    room = distance_m - margin_m
    if not room > 0.0:
        return 0.0
    a, t = decel_mps2, reaction_s
    return a * (math.sqrt(t * t + 2.0 * room / a) - t)


@njit(cache=True, nogil=True)
def _path_points(cells: np.ndarray, x_min: float, y_max: float, res: float, x_front: float,
                 extend_m: float, pts: np.ndarray, along: np.ndarray) -> int:
    """The body's front centre, the path's cell centres and a last point ``extend_m`` on past
    the path's end along its last step into ``pts``, each point's distance along the polyline
    from the front into ``along``; returns how many."""
    n = cells.shape[0] + 1
    pts[0, 0], pts[0, 1] = x_front, 0.0
    along[0] = 0.0
    for i in range(1, n):
        pts[i, 0] = x_min + (cells[i - 1, 0] + 0.5) * res
        pts[i, 1] = y_max - (cells[i - 1, 1] + 0.5) * res
        dx, dy = pts[i, 0] - pts[i - 1, 0], pts[i, 1] - pts[i - 1, 1]
        along[i] = along[i - 1] + math.sqrt(dx * dx + dy * dy)
    dx, dy = pts[n - 1, 0] - pts[n - 2, 0], pts[n - 1, 1] - pts[n - 2, 1]
    step = math.sqrt(dx * dx + dy * dy)
    if step <= 0.0:
        dx, dy, step = 1.0, 0.0, 1.0
    pts[n, 0] = pts[n - 1, 0] + extend_m * dx / step
    pts[n, 1] = pts[n - 1, 1] + extend_m * dy / step
    along[n] = along[n - 1] + extend_m
    return n + 1


@njit(cache=True, nogil=True)
def _no_return(why: int, r: float, range_max: float) -> bool:
    """A beam that found nothing within its scanner's window."""
    if why == _VALID:
        return r > range_max
    return why in (_NO_RETURN, _MAX_EXCEEDED)


@njit(cache=True, nogil=True)
def _lane_position(x: float, y: float, pts: np.ndarray, along: np.ndarray, n: int,
                   half_w: float, lo: float, hi: float) -> float:
    """The least distance along the path (searched from ``lo`` to ``hi``) of a foot of the
    perpendicular from (x, y) onto it no farther than ``half_w``: where the point lies in the
    lane; inf when nowhere. A point past the path's end, or before its start, is in no lane;
    one in the wedge outside a bend has its foot at the bend's vertex."""
    beyond = False  # the point lies past the end of the segment before
    for j in range(n - 1):
        if along[j] >= hi:
            break
        if along[j + 1] < lo:
            beyond = False
            continue
        ax, ay = pts[j, 0], pts[j, 1]
        sx, sy = pts[j + 1, 0] - ax, pts[j + 1, 1] - ay
        seg2 = sx * sx + sy * sy
        if seg2 <= 0.0:
            continue
        f = ((x - ax) * sx + (y - ay) * sy) / seg2
        if f < 0.0:
            if beyond and (x - ax) ** 2 + (y - ay) ** 2 <= half_w * half_w:
                return along[j]
        elif f <= 1.0:
            qx, qy = x - (ax + f * sx), y - (ay + f * sy)
            if qx * qx + qy * qy <= half_w * half_w:
                return along[j] + f * (along[j + 1] - along[j])
        beyond = f > 1.0
    return math.inf


@njit(cache=True, nogil=True)
def _ground_range(
    angles: np.ndarray, ranges: np.ndarray, reasons: np.ndarray, rot: np.ndarray,
    origin: np.ndarray, known: np.ndarray, dirs: np.ndarray, cos_r: float, sin_r: float,
    tx: float, ty: float, range_min: float, range_max: float, pts: np.ndarray,
    along: np.ndarray, n: int, half_w: float,
) -> tuple[float, int, float]:
    """(the least distance along the path of a beam's end within ``half_w`` of the path, how
    many beams ended there, the least distance ahead of a beam's end within ``half_w`` of the
    body's axis): see the module docstring. The scan's vehicle frame is carried to
    now by the rotation (cos_r, sin_r) and the translation (tx, ty). ``dirs`` caches the beam
    directions of the angles ``known`` (both updated where the scan's angles differ). The beams
    are taken from the middle of the scan outwards: the lane lies ahead, and once a beam has
    ended in it, every beam ending farther off than that is passed over at once."""
    best = math.inf
    straight = math.inf
    count = 0
    nb = angles.shape[0]
    if n < 2 or nb == 0:
        return best, count, straight
    x0, y0 = pts[0, 0], pts[0, 1]
    lo_x, hi_x, lo_y, hi_y = math.inf, -math.inf, math.inf, -math.inf
    for j in range(n):
        lo_x, hi_x = min(lo_x, pts[j, 0]), max(hi_x, pts[j, 0])
        lo_y, hi_y = min(lo_y, pts[j, 1]), max(hi_y, pts[j, 1])
    mid = nb // 2
    for k in range(nb):
        b = mid + (k + 1) // 2 if k % 2 else mid - k // 2
        if b < 0 or b >= nb:
            continue
        a = angles[b]
        if not math.isfinite(a):
            continue
        if a != known[b]:
            ca, sa = math.cos(a), math.sin(a)
            for i in range(3):
                dirs[b, i] = rot[i, 0] * ca + rot[i, 1] * sa
            known[b] = a
        vx, vy, vz = dirs[b, 0], dirs[b, 1], dirs[b, 2]
        why = reasons[b]
        r = ranges[b]
        t_end = -1.0
        if why == _VALID and range_min <= r <= range_max:
            t_end = r
        elif _no_return(why, r, range_max) and vz < 0.0:
            t_g = -origin[2] / vz
            if range_min <= t_g <= range_max:
                t_end = t_g
        if t_end < 0.0:
            continue
        ex, ey = origin[0] + t_end * vx, origin[1] + t_end * vy
        x = cos_r * ex - sin_r * ey + tx
        y = sin_r * ex + cos_r * ey + ty
        if abs(y) <= half_w and x >= x0:
            straight = min(straight, x - x0)
        if x < lo_x - half_w or x > hi_x + half_w or y < lo_y - half_w or y > hi_y + half_w:
            continue
        # a point within half_w of the path lies at least this far along it
        near = math.sqrt((x - x0) ** 2 + (y - y0) ** 2) - half_w
        if near >= best:
            continue
        at = _lane_position(x, y, pts, along, n, half_w, near, best)
        if at < math.inf:
            count += 1
            best = min(best, at)
    return best, count, straight


@njit(cache=True, nogil=True)
def _beam_clear(reasons: np.ndarray, ranges: np.ndarray, b: int, range_min: float,
                range_max: float) -> float:
    """How far beam b saw free: its return inside the window, the window's end without one;
    -1 when it says nothing (unmeasured, too near, bad)."""
    why = reasons[b]
    r = ranges[b]
    if why == _VALID and range_min <= r <= range_max:
        return r
    if _no_return(why, r, range_max):
        return range_max
    return -1.0


@njit(cache=True, nogil=True)
def _clear_range(
    angles: np.ndarray, ranges: np.ndarray, reasons: np.ndarray, cos_r: float, sin_r: float,
    tx: float, ty: float, mx: float, my: float, myaw: float, range_min: float,
    range_max: float, pts: np.ndarray, along: np.ndarray, n: int,
) -> float:
    """The distance along the path up to its last point before the first one the scan does not
    see free (module docstring); the scan's vehicle frame carried to now by (cos_r, sin_r, tx,
    ty)."""
    nb = angles.shape[0]
    last = 0.0
    idx = nb // 2
    for i in range(n):
        # the point in the scan's vehicle frame, then from the scanner
        px, py = pts[i, 0] - tx, pts[i, 1] - ty
        qx, qy = cos_r * px + sin_r * py, -sin_r * px + cos_r * py
        dx, dy = qx - mx, qy - my
        rho = math.sqrt(dx * dx + dy * dy)
        if rho > range_max:
            return last
        if rho < range_min or dx <= 0.0:
            last = along[i]  # beside or behind the scanner: the body's own reach, not its view
            continue
        bearing = math.atan2(dy, dx) - myaw
        bearing = (bearing + math.pi) % (2.0 * math.pi) - math.pi
        if not angles[0] <= bearing <= angles[nb - 1]:
            return last
        # the beams either side of the bearing (it moves little from point to point: walk)
        while idx > 0 and angles[idx] > bearing:
            idx -= 1
        while idx < nb - 2 and angles[idx + 1] < bearing:
            idx += 1
        lo, hi = idx, min(nb - 1, idx + 1)
        clear = math.inf
        told = False
        for b in (lo, hi):
            c = _beam_clear(reasons, ranges, b, range_min, range_max)
            if c >= 0.0:
                told = True
                clear = min(clear, c)
        if not told or clear < rho:
            return last
        last = along[i]
    return last


def newest_scan(given: Scan | Sequence[Scan] | None, now_s: float,
                max_age_s: float) -> Scan | None:
    """The newest scan of a frame's scans of one scanner that is not from the future nor older
    than ``max_age_s``."""
    if given is None:
        return None
    scans = (given,) if isinstance(given, Scan) else given
    best = None
    for scan in scans:
        t = getattr(scan, "host_time", math.nan)
        if (isinstance(scan, Scan) and math.isfinite(t) and now_s - max_age_s <= t <= now_s
                and (best is None or t > best.host_time)):
            best = scan
    return best


def kernel_array(a: object, dtype: type) -> np.ndarray | None:
    """``a`` as the one array type the kernels are compiled for (C-contiguous, writable,
    ``dtype``; a decoder's read-only view would be another signature, compiled inside a frame),
    or None when it is not a 1-D array of numbers."""
    arr = np.asarray(a)
    if arr.ndim != 1 or arr.dtype.kind not in "iuf":
        return None
    if arr.dtype == dtype and arr.flags.c_contiguous and arr.flags.writeable:
        return arr
    return arr.astype(dtype, order="C")


def _beams(scan: Scan) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    angles = kernel_array(scan.angles, np.float64)
    ranges = kernel_array(scan.ranges, np.float64)
    reasons = kernel_array(scan.reasons, np.int64)
    if angles is None or ranges is None or reasons is None or not (
        angles.shape == ranges.shape == reasons.shape
    ) or not angles.shape[0]:
        return None
    return angles, ranges, reasons


def carried(scan_pose: Pose2D, now_pose: Pose2D) -> tuple[float, float, float, float]:
    """(cos, sin, tx, ty): the vehicle frame at ``scan_pose`` in the one at ``now_pose`` (both
    in the odometry frame), as ``p_now = R p_then + t``."""
    dyaw = scan_pose.yaw_rad - now_pose.yaw_rad
    c, s = math.cos(now_pose.yaw_rad), math.sin(now_pose.yaw_rad)
    dx, dy = scan_pose.x_m - now_pose.x_m, scan_pose.y_m - now_pose.y_m
    return math.cos(dyaw), math.sin(dyaw), c * dx + s * dy, -s * dx + c * dy


@dataclass
class PathAhead:
    """The path from the body's front (reused buffers: ``n`` points are valid)."""

    pts: np.ndarray
    along: np.ndarray
    n: int = 0

    @classmethod
    def empty(cls, capacity: int) -> PathAhead:
        return cls(np.zeros((capacity + 2, 2)), np.zeros(capacity + 2))

    def fill(self, cells: np.ndarray, x_min: float, y_max: float, res: float,
             x_front: float) -> None:
        """The path's cells (N >= 1, on the grid of ``x_min``, ``y_max``, ``res``) from the
        body's front at ``x_front``, and on straight past its end by :data:`PAST_END_M`."""
        if cells.shape[0] + 2 > self.pts.shape[0]:
            self.pts = np.zeros((cells.shape[0] + 2, 2))
            self.along = np.zeros(cells.shape[0] + 2)
        self.n = _path_points(np.ascontiguousarray(cells, dtype=np.int64), x_min, y_max, res,
                              x_front, PAST_END_M, self.pts, self.along)


class BeamCache:
    """The beam directions of a scanner's angles in the vehicle frame, worked out once."""

    def __init__(self, scanner: ScannerConfig) -> None:
        self.rot = scanner.mount.rotation()
        self.origin = scanner.mount.origin
        self.known = np.full(0, np.nan)
        self.dirs = np.zeros((0, 3))

    def fit(self, beams: int) -> None:
        if self.known.shape[0] != beams:
            self.known = np.full(beams, np.nan)
            self.dirs = np.zeros((beams, 3))


def ground_range(scan: Scan, carry: tuple[float, float, float, float], path: PathAhead,
                 half_width_m: float, scanner: ScannerConfig,
                 cache: BeamCache) -> float | None:
    """How far along the path the pitched scanner's scan observed the ground of the lane
    (module docstring); None when the scan is unusable or no beam of it ended in the lane."""
    beams = _beams(scan)
    if beams is None:
        return None
    cache.fit(beams[0].shape[0])
    best, count, straight = _ground_range(
        *beams, cache.rot, cache.origin, cache.known, cache.dirs, *carry, scanner.range_min_m,
        scanner.range_max_m, path.pts, path.along, path.n, half_width_m,
    )
    if count:
        return float(best)
    return float(straight) if math.isfinite(straight) else None


def clear_range(scan: Scan, carry: tuple[float, float, float, float], path: PathAhead,
                scanner: ScannerConfig) -> float | None:
    """How far along the path the obstacle scanner's scan sees it free (module docstring);
    None when the scan is unusable."""
    beams = _beams(scan)
    if beams is None:
        return None
    m = scanner.mount
    return float(_clear_range(*beams, *carry, m.x_m, m.y_m, math.radians(m.yaw_deg),
                              scanner.range_min_m, scanner.range_max_m, path.pts, path.along,
                              path.n))


@dataclass(frozen=True)
class SeenMemory:
    """The last distances seen and where the vehicle was then (odometry frame): a frame without
    a new scan carries them on, less the distance driven since."""

    ground_m: float | None
    clear_m: float | None
    x_m: float
    y_m: float

    def carried_to(self, pose: Pose2D) -> tuple[float | None, float | None]:
        driven = math.hypot(pose.x_m - self.x_m, pose.y_m - self.y_m)
        return tuple(  # type: ignore[return-value]
            None if d is None else max(0.0, d - driven) for d in (self.ground_m, self.clear_m)
        )


def seen_ranges(
    scans: Mapping[str, Scan | Sequence[Scan] | None],
    now_s: float,
    now_pose: Pose2D,
    pose_at: Callable[[float], Pose2D | None],
    path: PathAhead,
    half_width_m: float,
    scanners: Mapping[str, ScannerConfig],
    names: tuple[str, str],
    cache: BeamCache,
    memory: SeenMemory | None,
) -> tuple[float, float, SeenMemory]:
    """(ground range, clear range, the memory for the next frame): each from its scanner's
    newest scan of this frame (``names``: the terrain and the front scanner; ``cache`` the
    terrain scanner's beams), or carried on from the memory; 0 when never seen."""
    terrain, front = names
    got: list[float | None] = [None, None]
    for i, name in enumerate((terrain, front)):
        sc = scanners[name]
        scan = newest_scan(scans.get(name), now_s, sc.max_age_s)
        if scan is None:
            continue
        at = pose_at(scan.host_time)
        if at is None:
            continue
        carry = carried(at, now_pose)
        got[i] = (ground_range(scan, carry, path, half_width_m, sc, cache) if i == 0
                  else clear_range(scan, carry, path, sc))
    held = memory.carried_to(now_pose) if memory is not None else (None, None)
    ground = got[0] if got[0] is not None else held[0]
    clear = got[1] if got[1] is not None else held[1]
    fresh = SeenMemory(ground, clear, now_pose.x_m, now_pose.y_m)
    return (ground if ground is not None else 0.0), (clear if clear is not None else 0.0), fresh
