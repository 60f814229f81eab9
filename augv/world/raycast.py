"""Laser rays cast into the world: flat ground, prisms standing on it, holes cut into it.

The world's solids, as the scanners see them:

- the **ground**, the plane z = 0;
- **obstacles**: prisms with a polygon base on the ground and a flat top at ``height``: their
  vertical walls and their top;
- **trenches**: polygon holes in the ground with vertical walls and a flat floor ``depth`` down.
  A ray that meets the ground inside a trench's outline goes on into the hole and ends on the
  first wall it meets from inside or on the floor.

Polygons are given as flat edge arrays (``x0, y0, x1, y1`` per edge, each polygon's edges
consecutive, ``start[i]:start[i+1]``) with a bounding box per polygon, so a ray skips every
polygon its path does not come near. Trenches are taken not to overlap each other, and nothing
stands inside a trench. :func:`cast` is one Numba kernel over all rays: exact intersections,
no sampling along the ray.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

EPS = 1e-9


@dataclass(frozen=True)
class Solids:
    """Packed polygons: edges (E, 4), start (P + 1), a value per polygon (height or depth),
    bounding boxes (P, 4) as x_min, y_min, x_max, y_max."""

    edges: np.ndarray
    start: np.ndarray
    value: np.ndarray
    bbox: np.ndarray

    @classmethod
    def pack(cls, polygons: list[np.ndarray], values: list[float]) -> Solids:
        edges = []
        start = [0]
        bbox = []
        for poly in polygons:
            p = np.asarray(poly, np.float64)
            q = np.roll(p, -1, axis=0)
            edges.append(np.concatenate([p, q], axis=1))
            start.append(start[-1] + len(p))
            bbox.append([p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()])
        return cls(
            edges=np.ascontiguousarray(np.concatenate(edges) if edges else np.zeros((0, 4))),
            start=np.asarray(start, np.int64),
            value=np.asarray(values, np.float64),
            bbox=np.asarray(bbox, np.float64).reshape(-1, 4),
        )


@njit(cache=True, nogil=True)
def _inside(edges: np.ndarray, a: int, b: int, x: float, y: float) -> bool:
    """Even-odd rule over edges a..b-1."""
    inside = False
    for k in range(a, b):
        x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
        if (y0 > y) != (y1 > y):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            if x < xc:
                inside = not inside
    return inside


@njit(cache=True, nogil=True)
def _wall_t(
    edges: np.ndarray, k: int, ox: float, oy: float, dx: float, dy: float
) -> float:
    """Ray parameter where the 2-D ray meets edge k (inf where it does not)."""
    ex = edges[k, 2] - edges[k, 0]
    ey = edges[k, 3] - edges[k, 1]
    den = dx * ey - dy * ex
    if abs(den) < 1e-12:
        return math.inf
    ax = edges[k, 0] - ox
    ay = edges[k, 1] - oy
    t = (ax * ey - ay * ex) / den
    s = (ax * dy - ay * dx) / den
    if s < 0.0 or s > 1.0 or t <= EPS:
        return math.inf
    return t


@njit(cache=True, nogil=True)
def _box_hit(
    bbox: np.ndarray, i: int, ox: float, oy: float, dx: float, dy: float, t_max: float
) -> bool:
    """Does the 2-D segment from the origin to t_max cross polygon i's bounding box?"""
    t0, t1 = 0.0, t_max
    for axis in range(2):
        o = ox if axis == 0 else oy
        d = dx if axis == 0 else dy
        lo = bbox[i, axis]
        hi = bbox[i, axis + 2]
        if abs(d) < 1e-15:
            if o < lo or o > hi:
                return False
        else:
            ta = (lo - o) / d
            tb = (hi - o) / d
            if ta > tb:
                ta, tb = tb, ta
            t0 = max(t0, ta)
            t1 = min(t1, tb)
            if t0 > t1:
                return False
    return True


@njit(cache=True, nogil=True)
def cast(
    origin: np.ndarray,
    dirs: np.ndarray,
    max_range: float,
    obs_edges: np.ndarray,
    obs_start: np.ndarray,
    obs_height: np.ndarray,
    obs_bbox: np.ndarray,
    tr_edges: np.ndarray,
    tr_start: np.ndarray,
    tr_depth: np.ndarray,
    tr_bbox: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out[i]``: the range of the first surface ray i meets (unit direction ``dirs[i]`` from
    ``origin``, world frame, z up), NaN where there is none within ``max_range``."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    n_obs = obs_height.shape[0]
    n_tr = tr_depth.shape[0]
    for i in range(dirs.shape[0]):
        dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        best = math.inf
        if dz < -1e-12:
            t_g = -oz / dz
            best = t_g
            if t_g <= max_range:
                gx = ox + t_g * dx
                gy = oy + t_g * dy
                for j in range(n_tr):
                    if (gx < tr_bbox[j, 0] or gx > tr_bbox[j, 2] or gy < tr_bbox[j, 1]
                            or gy > tr_bbox[j, 3]):
                        continue
                    a, b = tr_start[j], tr_start[j + 1]
                    if not _inside(tr_edges, a, b, gx, gy):
                        continue
                    # into the hole: the floor, or the first wall met from inside before it
                    hit = (-tr_depth[j] - oz) / dz
                    for k in range(a, b):
                        t = _wall_t(tr_edges, k, ox, oy, dx, dy)
                        if t_g < t < hit:
                            hit = t
                    best = hit
                    break
        reach = min(best, max_range)
        for j in range(n_obs):
            if not _box_hit(obs_bbox, j, ox, oy, dx, dy, reach):
                continue
            h = obs_height[j]
            a, b = obs_start[j], obs_start[j + 1]
            for k in range(a, b):
                t = _wall_t(obs_edges, k, ox, oy, dx, dy)
                if t < best:
                    z = oz + t * dz
                    if 0.0 <= z <= h:
                        best = t
            if abs(dz) > 1e-12:
                t = (h - oz) / dz
                if EPS < t < best and _inside(obs_edges, a, b, ox + t * dx, oy + t * dy):
                    best = t
        out[i] = best if best <= max_range else math.nan


@njit(cache=True, nogil=True)
def beam_dirs_world(
    rotation: np.ndarray, yaw: float, angles: np.ndarray, out: np.ndarray
) -> None:
    """World-frame unit directions of the beams: the mount's rotation, then the vehicle's yaw
    (the vehicle is level)."""
    c, s = math.cos(yaw), math.sin(yaw)
    for i in range(angles.shape[0]):
        ca, sa = math.cos(angles[i]), math.sin(angles[i])
        vx = rotation[0, 0] * ca + rotation[0, 1] * sa
        vy = rotation[1, 0] * ca + rotation[1, 1] * sa
        vz = rotation[2, 0] * ca + rotation[2, 1] * sa
        out[i, 0] = c * vx - s * vy
        out[i, 1] = s * vx + c * vy
        out[i, 2] = vz


@njit(cache=True, nogil=True)
def scan(
    pose: np.ndarray,
    mount_origin: np.ndarray,
    rotation: np.ndarray,
    angles: np.ndarray,
    max_range: float,
    obs_edges: np.ndarray,
    obs_start: np.ndarray,
    obs_height: np.ndarray,
    obs_bbox: np.ndarray,
    tr_edges: np.ndarray,
    tr_start: np.ndarray,
    tr_depth: np.ndarray,
    tr_bbox: np.ndarray,
    out: np.ndarray,
) -> None:
    """One scan: the scanner on its mount on a level vehicle at ``pose`` (x, y, yaw of the
    vehicle frame's origin in the world), the beams at ``angles`` (scanner frame), cast."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    origin = np.empty(3)
    origin[0] = pose[0] + c * mount_origin[0] - s * mount_origin[1]
    origin[1] = pose[1] + s * mount_origin[0] + c * mount_origin[1]
    origin[2] = mount_origin[2]
    dirs = np.empty((angles.shape[0], 3))
    beam_dirs_world(rotation, pose[2], angles, dirs)
    cast(origin, dirs, max_range, obs_edges, obs_start, obs_height, obs_bbox, tr_edges, tr_start,
         tr_depth, tr_bbox, out)
