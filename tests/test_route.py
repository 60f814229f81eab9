"""Route files: GPX routes and tracks through gpxpy, the CSV form, and every bad file refused with
an error that names the file and the point or line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.config import load_section
from augv.core.errors import ConfigError
from augv.core.geodesy import LocalFrame
from augv.core.route import (
    RouteConfig,
    load_route,
    parse_csv,
    parse_gpx,
    parse_route,
    route_frame,
    to_local,
)

GPX_RTE = """<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="hand" xmlns="http://www.topografix.com/GPX/1/1">
  <rte>
    <name>depot loop</name>
    <rtept lat="1.300000" lon="103.800000"><name>gate</name></rtept>
    <rtept lat="1.300900" lon="103.800000"><name>yard</name></rtept>
    <rtept lat="1.300900" lon="103.801000"/>
  </rte>
</gpx>
"""

GPX_TRK = """<?xml version="1.0"?>
<gpx version="1.0" creator="logger">
<trk><name>recorded</name>
<trkseg>
<trkpt lat="-33.860000" lon="151.200000"><ele>12.0</ele></trkpt>
<trkpt lat="-33.860100" lon="151.200000"/>
</trkseg>
<trkseg>
<trkpt lat="-33.860200" lon="151.200100"/>
</trkseg>
</trk>
</gpx>
"""

CSV = """# depot loop, WGS-84 degrees
lat,lon,name,speed_limit_mps
1.300000,103.800000,gate,
1.300900,103.800000,yard,3.5

1.300900,103.801000,,
"""


def test_gpx_route_points_in_order_with_names() -> None:
    r = parse_gpx(GPX_RTE, "loop.gpx")
    assert [(p.lat_deg, p.lon_deg) for p in r.points] == [
        (1.3, 103.8), (1.3009, 103.8), (1.3009, 103.801)
    ]
    assert [p.name for p in r.points] == ["gate", "yard", None]
    assert r.name == "depot loop"
    assert r.points[1].where == "loop.gpx: route point 2 (line 6)"


def test_gpx_track_joins_its_segments() -> None:
    r = parse_route(GPX_TRK, "trk.gpx")
    assert [(p.lat_deg, p.lon_deg) for p in r.points] == [
        (-33.86, 151.2), (-33.8601, 151.2), (-33.8602, 151.2001)
    ]
    assert r.points[2].where == "trk.gpx: track point 3 (line 9)"


def test_csv_form_with_header_names_and_limits() -> None:
    r = parse_route(CSV, "loop.csv")
    assert [(p.lat_deg, p.lon_deg, p.name, p.speed_limit_mps) for p in r.points] == [
        (1.3, 103.8, "gate", None),
        (1.3009, 103.8, "yard", 3.5),
        (1.3009, 103.801, None, None),
    ]
    assert r.points[2].where == "loop.csv: line 6"


def test_csv_columns_in_any_order_and_lat_lon_only() -> None:
    r = parse_csv("lon,lat\n103.8,1.3\n103.801,1.3\n")
    assert [(p.lat_deg, p.lon_deg) for p in r.points] == [(1.3, 103.8), (1.3, 103.801)]


def test_same_route_from_gpx_and_csv() -> None:
    a, b = parse_route(GPX_RTE), parse_route(CSV)
    assert [(p.lat_deg, p.lon_deg, p.name) for p in a.points] == [
        (p.lat_deg, p.lon_deg, p.name) for p in b.points
    ]


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        # fewer than 2 points
        ("lat,lon\n1.3,103.8\n", ["r.csv", "at least 2 points", "has 1"]),
        ("lat,lon\n", ["at least 2 points", "has 0"]),
        ('<gpx><rte><rtept lat="1" lon="2"/></rte></gpx>', ["at least 2 points", "has 1"]),
        # garbage
        ("", ["empty", "header"]),
        ("hello world\nthis is not a route\n", ["line 1", "header", "hello world"]),
        ("\x00\x01\x02garbage", ["line 1", "header"]),
        ("<gpx><rte><rtept", ["not valid GPX", "line 1"]),
        ("<html><body>404</body></html>", ["no <rte> or <trk>"]),
        ('lat,lon\n1,2\n"unterminated,3\n', ["line 3"]),
        # bad numbers, named by line or point
        ("lat,lon\n1.3,103.8\n1.3x,103.8\n", ["line 3", "latitude", "'1.3x'", "not a number"]),
        ("lat,lon\n1.3,103.8\n1.3,\n", ["line 3", "longitude", "missing"]),
        ("lat,lon\n1.3,103.8\nnan,103.8\n", ["line 3", "latitude", "finite"]),
        ("lat,lon\n1.3,103.8\n1.3,103.8,7\n", ["line 3", "3 fields", "names 2"]),
        ("lat,lon,speed_limit_mps\n1.3,103.8,fast\n1.3,103.9,\n",
         ["line 2", "speed_limit_mps", "'fast'"]),
        ("lat,lon,speed_limit_mps\n1.3,103.8,-2\n1.3,103.9,\n",
         ["line 2", "speed_limit_mps", "> 0"]),
        ("lat,lon,heading\n1.3,103.8,1\n", ["line 1", "header", "heading"]),
        ("lat,lat\n1.3,1.3\n", ["line 1", "named twice"]),
        ("name\nx\n", ["line 1", "lat and lon"]),
        ('<gpx><rte><rtept lat="1" lon="2"/>\n<rtept lat="1.x" lon="2"/></rte></gpx>',
         ["route point 2 (line 2)", "latitude", "'1.x'"]),
        ('<gpx><trk><trkseg><trkpt lat="1" lon="2"/>\n\n<trkpt lon="2"/></trkseg></trk></gpx>',
         ["track point 2 (line 3)", "latitude", "missing"]),
        # a latitude of 95
        ("lat,lon\n1.3,103.8\n95,103.8\n", ["line 3", "latitude 95.0", "-90 < latitude < 90"]),
        ('<gpx><rte><rtept lat="1" lon="2"/>\n<rtept lat="95" lon="2"/></rte></gpx>',
         ["route point 2 (line 2)", "latitude 95.0", "-90 < latitude < 90"]),
        ("lat,lon\n1.3,103.8\n1.3,181\n", ["line 3", "longitude 181.0", "-180 to 180"]),
        # ambiguous GPX
        ('<gpx><rte><rtept lat="1" lon="2"/><rtept lat="1" lon="3"/></rte><rte/></gpx>',
         ["2 routes"]),
        ('<gpx><rte/><trk/></gpx>', ["both a route and a track"]),
    ],
)
def test_bad_route_names_what_and_where(text: str, needles: list[str]) -> None:
    source = "r.gpx" if text.startswith("<") else "r.csv"
    with pytest.raises(ConfigError) as info:
        parse_route(text, source)
    message = str(info.value)
    assert message.startswith(source), message
    for needle in needles:
        assert needle in message, message


def test_loader_reads_files_by_suffix_and_sniffs_others(tmp_path: Path) -> None:
    (tmp_path / "a.gpx").write_text(GPX_RTE)
    (tmp_path / "b.csv").write_text(CSV)
    (tmp_path / "c.route").write_text(GPX_TRK)
    assert len(load_route(tmp_path / "a.gpx").points) == 3
    assert load_route(tmp_path / "b.csv").points[1].speed_limit_mps == 3.5
    assert load_route(str(tmp_path / "c.route")).points[0].lat_deg == -33.86
    # a BOM from a spreadsheet export is not part of the header
    (tmp_path / "d.csv").write_bytes(b"\xef\xbb\xbf" + CSV.encode())
    assert len(load_route(tmp_path / "d.csv").points) == 3


def test_loader_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_route(tmp_path / "missing.gpx")
    with pytest.raises(ConfigError, match="is a directory"):
        load_route(tmp_path)
    (tmp_path / "bin.csv").write_bytes(b"lat,lon\n\xff\xfe\x00\x01\n")
    with pytest.raises(ConfigError, match=r"bin\.csv: not UTF-8"):
        load_route(tmp_path / "bin.csv")
    (tmp_path / "x.gpx").write_text(CSV)  # the suffix wins over the content
    with pytest.raises(ConfigError, match=r"x\.gpx: not valid GPX"):
        load_route(tmp_path / "x.gpx")
    with pytest.raises(ConfigError, match="format 'kml'"):
        parse_route(CSV, "r", fmt="kml")


def test_origin_is_the_first_point_or_the_configured_one() -> None:
    r = parse_route(CSV)
    assert route_frame(r, RouteConfig()) == LocalFrame(1.3, 103.8)
    cfg = RouteConfig(origin_lat_deg=1.2999, origin_lon_deg=103.7999)
    lr = to_local(r, cfg)
    assert lr.frame == LocalFrame(1.2999, 103.7999)
    # 0.0001 deg of latitude is 11.06 m at 1.3 N, of longitude 11.13 m (independent spherical
    # figures; the ellipsoid differs by < 0.5 %)
    assert lr.east_m[0] == pytest.approx(11.13, rel=5e-3)
    assert lr.north_m[0] == pytest.approx(11.06, rel=5e-3)
    first = to_local(r)
    assert (first.east_m[0], first.north_m[0]) == (0.0, 0.0)
    # 0.0009 deg of latitude: 99.5 m north
    assert first.north_m[1] == pytest.approx(99.5, rel=5e-3)
    assert first.east_m[2] == pytest.approx(111.3, rel=5e-3)
    assert first.names == ("gate", "yard", None)
    assert math.isnan(first.speed_limit_mps[0]) and first.speed_limit_mps[1] == 3.5


def test_route_config_from_toml_table() -> None:
    cfg = load_section(RouteConfig, {"origin_lat_deg": 1.3, "origin_lon_deg": 103.8}, "f [route]")
    assert (cfg.origin_lat_deg, cfg.origin_lon_deg) == (1.3, 103.8)
    with pytest.raises(ConfigError, match="set together"):
        load_section(RouteConfig, {"origin_lat_deg": 1.3}, "f [route]")
    with pytest.raises(ConfigError, match="'origin_lat_deg' = 95"):
        load_section(RouteConfig, {"origin_lat_deg": 95, "origin_lon_deg": 1.0}, "f [route]")
    with pytest.raises(ConfigError, match="unknown key 'origin'"):
        load_section(RouteConfig, {"origin": "first"}, "f [route]")


def test_close_points_merge_and_the_destination_is_kept() -> None:
    text = "lat,lon,name\n1.3,103.8,a\n1.3000001,103.8,dup\n1.3009,103.8,b\n1.30090001,103.8,end\n"
    lr = to_local(parse_route(text))
    assert lr.names == ("a", "end")
    with pytest.raises(ConfigError, match="2 distinct points"):
        to_local(parse_route("lat,lon\n1.3,103.8\n1.3000001,103.8\n"))


def test_points_beyond_the_extent_are_refused() -> None:
    text = "lat,lon\n1.3,103.8\n1.5,103.8\n"  # 22 km north
    with pytest.raises(ConfigError, match=r"line 3: 2211\d m from the local frame origin"):
        to_local(parse_route(text, "far.csv"))
    assert to_local(parse_route(text), RouteConfig(max_extent_m=30_000)).count == 2


GPX_ON_ROAD = """<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="hand" xmlns="http://www.topografix.com/GPX/1/1"
     xmlns:augv="urn:augv:route:1">
  <rte>
    <rtept lat="1.300000" lon="103.800000"><extensions><augv:on_road>yes</augv:on_road>
      </extensions></rtept>
    <rtept lat="1.300900" lon="103.800000"><extensions><augv:on_road>no</augv:on_road>
      </extensions></rtept>
    <rtept lat="1.300900" lon="103.801000"/>
  </rte>
</gpx>
"""


def test_a_leg_said_to_run_on_a_road_or_not() -> None:
    """``on_road`` of a point holds on the leg that starts there: yes, no, or not said."""
    csv_text = "lat,lon,on_road\n1.3,103.8,yes\n1.3009,103.8,no\n1.3009,103.801,\n"
    for r in (parse_route(csv_text, "r.csv"), parse_route(GPX_ON_ROAD, "r.gpx")):
        assert [p.on_road for p in r.points] == [True, False, None]
        lr = to_local(r)
        assert lr.on_road == (True, False, None)
        assert [lr.leg_on_road(i) for i in range(3)] == [True, False, None]
    assert to_local(parse_route(CSV)).leg_on_road(0) is None  # no column: nothing said
    with pytest.raises(ConfigError, match=r"r\.csv: line 2: on_road 'Yes'.*yes, no or empty"):
        parse_route("lat,lon,on_road\n1.3,103.8,Yes\n1.3,103.9,\n", "r.csv")
    twice = GPX_ON_ROAD.replace("<augv:on_road>no</augv:on_road>",
                                "<augv:on_road>no</augv:on_road><augv:on_road>no</augv:on_road>")
    with pytest.raises(ConfigError, match=r"route point 2 \(line 7\): on_road is given 2 times"):
        parse_route(twice, "r.gpx")
    bad = GPX_ON_ROAD.replace(">no<", ">maybe<")
    with pytest.raises(ConfigError, match=r"route point 2 \(line 7\): on_road 'maybe'"):
        parse_route(bad, "r.gpx")


coords = st.tuples(
    st.floats(-89.0, 89.0, allow_nan=False), st.floats(-180.0, 180.0, allow_nan=False)
)


@settings(max_examples=60, deadline=None)
@given(st.lists(coords, min_size=2, max_size=20))
def test_csv_round_trips_any_points(points: list[tuple[float, float]]) -> None:
    text = "lat,lon\n" + "".join(f"{a!r},{b!r}\n" for a, b in points)
    r = parse_csv(text)
    assert [(p.lat_deg, p.lon_deg) for p in r.points] == points
    assert [p.where for p in r.points] == [f"<route>: line {i + 2}" for i in range(len(points))]


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=200))
def test_any_text_is_a_route_or_a_config_error(text: str) -> None:
    try:
        r = parse_route(text)
    except ConfigError:
        return
    assert len(r.points) >= 2
    assert all(np.isfinite([p.lat_deg, p.lon_deg]).all() for p in r.points)
