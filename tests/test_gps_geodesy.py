"""The local tangent-plane frame against independent facts of the WGS-84 ellipsoid."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.geodesy import WGS84_A, LocalFrame, ecef_to_geodetic, geodetic_to_ecef


def test_ecef_known_points() -> None:
    assert np.allclose(geodetic_to_ecef(0, 0, 0), [WGS84_A, 0, 0])
    assert np.allclose(geodetic_to_ecef(90, 0, 0), [0, 0, 6356752.314245], atol=1e-6)
    lat, lon, h = ecef_to_geodetic(geodetic_to_ecef(48.1, 11.5, 500.0))
    assert abs(lat - 48.1) < 1e-11 and abs(lon - 11.5) < 1e-11 and abs(h - 500.0) < 1e-6


def test_one_minute_of_latitude_is_about_a_nautical_mile() -> None:
    f = LocalFrame(45.0, 7.0)
    e, n, _ = f.to_enu(45.0 + 1 / 60, 7.0)
    # meridian arc of 1' at 45 deg is 1852.2 m (a nautical mile is defined near there)
    assert abs(n - 1852.25) < 0.5 and abs(e) < 1e-6
    e, n, _ = f.to_enu(45.0, 7.0 + 1 / 60)
    # parallel: N cos(lat) dlon
    nrad = WGS84_A / math.sqrt(1 - 0.00669437999014 * math.sin(math.radians(45)) ** 2)
    assert abs(e - nrad * math.cos(math.radians(45)) * math.radians(1 / 60)) < 0.01


def test_tangent_plane_is_good_to_decimetres_over_a_kilometre() -> None:
    f = LocalFrame(1.3, 103.8)
    e, n, u = f.to_enu(*f.to_geodetic(1000.0, 0.0)[:2])
    # back on the ellipsoid the point drops below the plane by d^2/2R ~ 0.08 m
    assert abs(math.hypot(e, n) - 1000.0) < 0.1 and -0.1 < u < 0.0


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-80, 80),
    st.floats(-180, 180),
    st.floats(-5000, 5000),
    st.floats(-5000, 5000),
    st.floats(-100, 100),
)
def test_round_trip(lat0: float, lon0: float, e: float, n: float, u: float) -> None:
    f = LocalFrame(lat0, lon0, 10.0)
    lat, lon, h = f.to_geodetic(e, n, u)
    e2, n2, u2 = f.to_enu(lat, lon, h)
    assert abs(e2 - e) < 1e-6 and abs(n2 - n) < 1e-6 and abs(u2 - u) < 1e-6


def test_arrays_keep_their_shape() -> None:
    f = LocalFrame(10.0, 20.0)
    lat, lon, _ = f.to_geodetic(np.zeros((3, 2)), np.ones((3, 2)))
    assert lat.shape == (3, 2)
    _, n, _ = f.to_enu(lat, lon)
    assert np.allclose(n, 1.0, atol=1e-6)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-80, 80),
    st.floats(-180, 180),
    st.floats(-5000, 5000),
    st.floats(-5000, 5000),
    st.floats(-100, 100),
)
def test_one_point_in_floats_is_the_same_as_in_arrays(
    lat0: float, lon0: float, e: float, n: float, u: float
) -> None:
    # a GPS fix comes as two floats and takes the scalar path; arrays take NumPy's
    f = LocalFrame(lat0, lon0, 10.0)
    lat, lon, h = (float(v) for v in f.to_geodetic(e, n, u))
    scalar = f.to_enu(lat, lon, h)
    array = f.to_enu(np.array([lat]), np.array([lon]), np.array([h]))
    assert all(isinstance(v, float) for v in scalar)
    for s, a, want in zip(scalar, array, (e, n, u), strict=True):
        assert abs(s - a[0]) < 1e-6 and abs(s - want) < 1e-6
    # and back: the scalar path of to_geodetic gives what the array path gives
    geo = f.to_geodetic(np.array([e]), np.array([n]), np.array([u]))
    for s, a in zip((lat, lon, h), geo, strict=True):
        assert abs(s - a[0]) < 1e-9
