"""A local metric frame: the tangent plane (east, north, up) on the WGS-84 ellipsoid at a route
origin. Pure numpy; scalars or arrays in, same shapes out.

Exact in both directions (geodetic -> ECEF -> rotation, and back with Bowring's method iterated
to sub-millimetre), so the only approximation is the flat plane itself, about 0.1 m at 1 km.
Headings measured in this frame are true headings; UTM grid north is not (up to half a degree off
at a zone edge), which is why this module exists rather than a UTM projection.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B = WGS84_A * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)

F64 = NDArray[np.float64]


def geodetic_to_ecef(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike = 0.0) -> F64:
    """(..., 3) earth-centred, earth-fixed metres."""
    lat = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lon = np.radians(np.asarray(lon_deg, dtype=np.float64))
    h = np.asarray(alt_m, dtype=np.float64)
    sl, cl = np.sin(lat), np.cos(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sl * sl)
    x = (n + h) * cl * np.cos(lon)
    y = (n + h) * cl * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * sl
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def ecef_to_geodetic(xyz: ArrayLike) -> tuple[F64, F64, F64]:
    """Latitude and longitude in degrees, height in metres, from (..., 3) ECEF metres."""
    p3 = np.asarray(xyz, dtype=np.float64)
    x, y, z = p3[..., 0], p3[..., 1], p3[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    # Bowring's initial guess, then a few fixed-point steps: converged to ~1e-12 rad.
    beta = np.arctan2(z * WGS84_A, p * WGS84_B)
    lat = np.arctan2(
        z + WGS84_EP2 * WGS84_B * np.sin(beta) ** 3, p - WGS84_E2 * WGS84_A * np.cos(beta) ** 3
    )
    for _ in range(3):
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
        lat = np.arctan2(
            z + WGS84_EP2 * WGS84_B * np.sin(beta) ** 3,
            p - WGS84_E2 * WGS84_A * np.cos(beta) ** 3,
        )
    sl, cl = np.sin(lat), np.cos(lat)
    # Well conditioned at every latitude, unlike p / cos(lat) - N near the poles.
    h = p * cl + z * sl - WGS84_A * np.sqrt(1.0 - WGS84_E2 * sl * sl)
    return np.degrees(lat), np.degrees(lon), h


@dataclass(frozen=True)
class LocalFrame:
    """East-north-up metres about ``origin`` (degrees, degrees, metres above the ellipsoid)."""

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (-90.0 < self.origin_lat_deg < 90.0 and -180.0 <= self.origin_lon_deg <= 180.0):
            raise ValueError(f"bad origin {self.origin_lat_deg}, {self.origin_lon_deg}")

    def _rotation(self) -> F64:
        lat = np.radians(self.origin_lat_deg)
        lon = np.radians(self.origin_lon_deg)
        sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
        # rows: east, north, up expressed in ECEF
        return np.array(
            [[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]], dtype=np.float64
        )

    def _origin(self) -> F64:
        return geodetic_to_ecef(self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m)

    @functools.cached_property
    def _scalar_terms(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        o = self._origin()
        return (float(o[0]), float(o[1]), float(o[2])), tuple(float(v) for v in
                                                             self._rotation().ravel())

    def _enu_scalar(self, lat_deg: float, lon_deg: float, h: float) -> tuple[F64, F64, F64]:
        # One point, as every GPS fix is: the same formulas in scalar math, a tenth of the cost
        # of NumPy's per-call overhead on 0-d arrays.
        (ox, oy, oz), r = self._scalar_terms
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sl, cl = math.sin(lat), math.cos(lat)
        n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * sl * sl)
        dx = (n + h) * cl * math.cos(lon) - ox
        dy = (n + h) * cl * math.sin(lon) - oy
        dz = (n * (1.0 - WGS84_E2) + h) * sl - oz
        return (np.float64(r[0] * dx + r[1] * dy + r[2] * dz),
                np.float64(r[3] * dx + r[4] * dy + r[5] * dz),
                np.float64(r[6] * dx + r[7] * dy + r[8] * dz))

    def to_enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike | None = None
    ) -> tuple[F64, F64, F64]:
        """East, north, up metres of geodetic points (``alt_m`` None: on the origin's height)."""
        h = self.origin_alt_m if alt_m is None else alt_m
        if isinstance(lat_deg, float | int) and isinstance(lon_deg, float | int) and isinstance(
            h, float | int
        ):
            return self._enu_scalar(float(lat_deg), float(lon_deg), float(h))
        d = geodetic_to_ecef(lat_deg, lon_deg, h) - self._origin()
        enu = d @ self._rotation().T
        return enu[..., 0], enu[..., 1], enu[..., 2]

    def _geodetic_scalar(self, e: float, n: float, u: float) -> tuple[F64, F64, F64]:
        # One point, as the status socket converts the pose every frame: ecef_to_geodetic's
        # formulas in scalar math, about a hundredth of the cost of NumPy on 0-d arrays.
        (ox, oy, oz), r = self._scalar_terms
        x = e * r[0] + n * r[3] + u * r[6] + ox
        y = e * r[1] + n * r[4] + u * r[7] + oy
        z = e * r[2] + n * r[5] + u * r[8] + oz
        p = math.hypot(x, y)
        beta = math.atan2(z * WGS84_A, p * WGS84_B)
        lat = math.atan2(z + WGS84_EP2 * WGS84_B * math.sin(beta) ** 3,
                         p - WGS84_E2 * WGS84_A * math.cos(beta) ** 3)
        for _ in range(3):
            beta = math.atan2((1.0 - WGS84_F) * math.sin(lat), math.cos(lat))
            lat = math.atan2(z + WGS84_EP2 * WGS84_B * math.sin(beta) ** 3,
                             p - WGS84_E2 * WGS84_A * math.cos(beta) ** 3)
        sl, cl = math.sin(lat), math.cos(lat)
        h = p * cl + z * sl - WGS84_A * math.sqrt(1.0 - WGS84_E2 * sl * sl)
        return (np.float64(math.degrees(lat)), np.float64(math.degrees(math.atan2(y, x))),
                np.float64(h))

    def to_geodetic(
        self, east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike = 0.0
    ) -> tuple[F64, F64, F64]:
        """Latitude, longitude (degrees) and height (m) of local points."""
        if isinstance(east_m, float | int) and isinstance(north_m, float | int) and isinstance(
            up_m, float | int
        ):
            return self._geodetic_scalar(float(east_m), float(north_m), float(up_m))
        enu = np.stack(
            np.broadcast_arrays(
                np.asarray(east_m, np.float64),
                np.asarray(north_m, np.float64),
                np.asarray(up_m, np.float64),
            ),
            axis=-1,
        )
        xyz = enu @ self._rotation() + self._origin()
        return ecef_to_geodetic(xyz)
