"""Scenario files: every shipped one loads; a bad one is refused with the key named; the
timeline's conditions; overrides of the navigation configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from augv.app.config import load_config
from augv.core.errors import ConfigError
from augv.core.route import parse_route
from augv.world.scenario import list_scenarios, load_scenario
from augv.world.timeline import Timeline

SUITE = {"paper-fig8", "paper-fig9", "loop-1km", "narrow-road", "dead-end", "gps-outage",
         "laser-failure", "vcu-silence", "estop"}
HEAD = 'name = "t"\n[route]\npoints_m = [[0.0, 0.0], [100.0, 0.0]]\n'


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def test_every_shipped_scenario_loads_and_the_suite_is_there() -> None:
    names = list_scenarios()
    assert set(names) >= SUITE
    base = load_config()
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name
        cfg = sc.frame_config(base.nav)
        assert sc.local_route(cfg).count >= 2
        assert sc.spec.time_limit_s > max([e.t_s for e in sc.spec.events] + [0.0])


@pytest.mark.parametrize(
    ("body", "said"),
    [
        ("colour = 3\n" + HEAD, "unknown key 'colour'"),
        ("seed = -1\n" + HEAD, "key 'seed' = -1"),
        (HEAD + "[start]\nyaw_deg = 'north'\n", "[start]: key 'yaw_deg' = 'north'"),
        (HEAD + "[[obstacles]]\npolygon_m = [[0, 0], [1, 1]]\n", "[obstacles[0]]: key 'polygon_m'"),
        (HEAD + "[[obstacles]]\nrect_m = [0, 0, 1, 1]\nheight_m = 0\n",
         "[obstacles[0]]: key 'height_m' = 0"),
        (HEAD + "[[obstacles]]\npolygon_m = [[0, 0], [2, 2], [2, 0], [0, 2]]\n",
         "[obstacles[0]]: key 'polygon_m'"),  # a bow tie: its edges cross
        (HEAD + "[[trenches]]\nrect_m = [5, 0, 4, 1]\n", "[trenches[0]]: key 'rect_m'"),
        (HEAD + "[[roads]]\npoints_m = [[0, 0]]\n", "[roads[0]]: key 'points_m'"),
        (HEAD + "[[roads]]\npoints_m = [[0, 0], [1, 0]]\nwidth_m = 0.5\n",
         "[roads[0]]: key 'width_m' = 0.5"),
        (HEAD + "[[events]]\nkind = 'meteor'\nt_s = 1.0\n", "[events[0]]: key 'kind' = 'meteor'"),
        (HEAD + "[[events]]\nkind = 'gps_outage'\nt_s = 5.0\nuntil_s = 4.0\n",
         "[events[0]]: key 'until_s' = 4.0"),
        (HEAD + "[[events]]\nkind = 'laser_cut'\nt_s = 5.0\nuntil_s = 6.0\n",
         "[events[0]]: key 'scanner' = ''"),
        (HEAD + "[[events]]\nkind = 'gps_jump'\nt_s = 5.0\nuntil_s = 6.0\n",
         "[events[0]]: key 'offset_m'"),
        (HEAD + "[[events]]\nkind = 'estop_release'\nt_s = 5.0\n", "estop_release"),
        ("time_limit_s = 10.0\n" + HEAD + "[[events]]\nkind = 'estop_press'\nt_s = 50.0\n",
         "[events[0]]: key 't_s' = 50.0"),
        (HEAD + "[[obstacles]]\nrect_m = [-1, -1, 1, 1]\n", "[obstacles[0]]: the start point"),
        (HEAD + "[gps.noise]\ncep_m = -3\n", "[gps.noise]: key 'cep_m' = -3"),
        (HEAD + "[sim_vcu]\ncommand_timeout_ms = 5\n", "[sim_vcu]: key 'command_timeout_ms' = 5"),
        (HEAD + "[config.guidance]\nmax_speed = 3\n", "[config.guidance]: unknown key 'max_speed'"),
        (HEAD + "[config.cspace]\nlateral_margin_m = -1\n",
         "[config.cspace]: key 'lateral_margin_m' = -1"),
        (HEAD + "[config.lasers]\nfront = 1\n", "[config]: unknown key 'lasers'"),
        ('name = "t"\n[route]\n', "[route]: give exactly one of points_m, points_deg, file"),
        ('name = "t"\n[route]\npoints_m = [[0, 0], [1, 1]]\nfile = "r.gpx"\n',
         "give exactly one of"),
        ('name = "t"\n[route]\nfile = "missing.gpx"\n', "missing.gpx: no such file"),
        ('name = "t"\n[route]\npoints_deg = [[91.0, 0.0], [1.0, 1.0]]\n', "latitude 91.0"),
        ("[route]\npoints_m = [[0, 0], [1, 1]]\n", "missing required key 'name'"),
        ('name = "t"\n[route\n', "not valid TOML"),
        ('expect = "maybe"\n' + HEAD, "key 'expect' = 'maybe' is invalid: allowed is one of "
         "'arrive', 'stop'"),
        ("expect = 1\n" + HEAD, "key 'expect' = 1"),
        ("generator = 3\n" + HEAD, "[generator]: expected a table"),
        (HEAD + "[generator]\nfamily = 'gate'\nversion = 1\nseed = 2\n",
         "[generator]: missing required key 'index'"),
        (HEAD + "[generator]\nfamily = 'gate'\nversion = 1\nseed = -2\nindex = 0\n",
         "[generator]: key 'seed' = -2 is invalid: allowed is an integer >= 0"),
        (HEAD + "[generator]\nfamily = 7\nversion = 1\nseed = 2\nindex = 0\n",
         "[generator]: key 'family' = 7 is invalid: allowed is a string"),
        # the body behind the front axle, not only the axle, must keep the margin
        (HEAD + "[[obstacles]]\nrect_m = [-3.0, -0.5, -2.0, 0.5]\n",
         "[obstacles[0]]: the body at the start"),
        (HEAD + "[[obstacles]]\nrect_m = [-4.0, 1.7, -2.0, 3.0]\n",
         "comes 0.200 m near it: allowed is a start whose body keeps the lateral margin (0.3 m)"),
        (HEAD + "[[trenches]]\nrect_m = [-4.2, -0.6, -3.0, 0.6]\n",  # too wide to cross
         "[trenches[0]]: the body at the start"),
    ],
)
def test_a_bad_file_is_refused_naming_the_key(tmp_path: Path, body: str, said: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_scenario(write(tmp_path, body))
    assert said in str(err.value)
    assert "bad.toml" in str(err.value) or "missing.gpx" in said


def test_the_start_check_covers_the_whole_body(tmp_path: Path) -> None:
    """An obstacle behind the front axle, under the body: refused (the old check looked at the
    front axle point only); moved beyond the body and its margin, or its margin overridden
    away, accepted."""
    under = HEAD + "[[obstacles]]\nrect_m = [-3.0, -0.5, -2.0, 0.5]\n"
    with pytest.raises(ConfigError, match="the body at the start"):
        load_scenario(write(tmp_path, under))
    clear = HEAD + "[[obstacles]]\nrect_m = [-6.0, -0.5, -5.31, 0.5]\n"  # 0.31 m behind
    assert len(load_scenario(write(tmp_path, clear)).spec.obstacles) == 1
    near = HEAD + "[[obstacles]]\nrect_m = [-6.0, -0.5, -5.2, 0.5]\n"  # 0.2 m behind
    with pytest.raises(ConfigError, match="lateral margin"):
        load_scenario(write(tmp_path, near))
    loose = near + "[config.cspace]\nlateral_margin_m = 0.1\n"
    assert len(load_scenario(write(tmp_path, loose)).spec.obstacles) == 1
    yawed = (HEAD.replace("[route]", "[start]\nyaw_deg = 90.0\n[route]")
             + "[[obstacles]]\nrect_m = [-0.5, -3.0, 0.5, -2.0]\n")  # behind, facing north
    with pytest.raises(ConfigError, match=r"yaw 90\.0°"):
        load_scenario(write(tmp_path, yawed))
    # a crossable trench under the body is ground the tracks span: allowed
    narrow = HEAD + "[[trenches]]\nrect_m = [-3.0, -2.5, -2.2, 2.5]\n"
    assert len(load_scenario(write(tmp_path, narrow)).spec.trenches) == 1


def test_expect_and_the_generator_table_are_kept(tmp_path: Path) -> None:
    text = ('expect = "stop"\n' + HEAD + "[generator]\nfamily = 'dead-end'\nversion = 1\n"
            "seed = 4\nindex = 2\nparams = { lane_m = 12.5, variant = 'closed' }\n"
            "[generator.certificate]\nverdict = 'stop'\npath_m = [[1.0, 2.0, 3.0]]\n")
    sc = load_scenario(write(tmp_path, text))
    assert sc.spec.expect == "stop"
    assert sc.generator == {"family": "dead-end", "version": 1, "seed": 4, "index": 2,
                            "params": {"lane_m": 12.5, "variant": "closed"},
                            "certificate": {"verdict": "stop", "path_m": [[1.0, 2.0, 3.0]]}}
    plain = load_scenario(write(tmp_path, HEAD))
    assert plain.spec.expect is None and plain.generator == {}


def test_an_unknown_name_lists_the_shipped_ones() -> None:
    with pytest.raises(ConfigError) as err:
        load_scenario("no-such-scenario")
    assert "loop-1km" in str(err.value)


def test_a_route_file_next_to_the_scenario_is_read(tmp_path: Path) -> None:
    (tmp_path / "r.csv").write_text("lat,lon\n1.3,103.8\n1.3009,103.8\n")
    p = write(tmp_path, 'name = "t"\n[route]\nfile = "r.csv"\n')
    sc = load_scenario(p)
    assert [pt.lat_deg for pt in sc.route.points] == [1.3, 1.3009]
    # the route as a file for augv run: the very same points
    again = parse_route(sc.route_csv(), "again.csv")
    assert [(q.lat_deg, q.lon_deg) for q in again.points] == [
        (q.lat_deg, q.lon_deg) for q in sc.route.points]


def test_local_route_points_are_where_the_file_says(tmp_path: Path) -> None:
    sc = load_scenario(write(tmp_path, 'name = "t"\n[route]\npoints_m = [[0, 0], [250, -40]]\n'))
    np.testing.assert_allclose(sc.route_xy(), [[0.0, 0.0], [250.0, -40.0]], atol=1e-6)


def test_overrides_change_only_what_they_name() -> None:
    base = load_config()
    sc = load_scenario("paper-fig8")
    cfg = sc.frame_config(base.nav)
    assert type(cfg) is type(base.nav)
    assert cfg.costs.road_half_width_m == 2.0 != base.nav.costs.road_half_width_m
    assert cfg.costs.obstacle == base.nav.costs.obstacle and cfg.guidance == base.nav.guidance
    assert cfg.scanners == base.nav.scanners


def test_timeline_conditions() -> None:
    from augv.world.scenario import EventSpec

    tl = Timeline([
        EventSpec("gps_outage", 10.0, 20.0),
        EventSpec("gps_jump", 15.0, 25.0, offset_m=(5.0, 0.0)),
        EventSpec("gps_jump", 18.0, 19.0, offset_m=(0.0, -2.0)),
        EventSpec("laser_cut", 1.0, 2.0, scanner="front"),
        EventSpec("laser_fault", 1.5, 3.0, scanner="terrain"),
        EventSpec("vcu_silence", 30.0, 31.0),
        EventSpec("estop_press", 40.0),
        EventSpec("estop_release", 45.0),
    ])
    assert tl.at(0.0) == tl.at(100.0) and not tl.at(0.0).estop
    assert tl.at(1.7).lasers_cut == {"front"} and tl.at(1.7).lasers_faulted == {"terrain"}
    assert tl.at(2.0).lasers_cut == frozenset()  # until_s is the first time it is over
    assert tl.at(12.0).gps_outage and tl.at(12.0).gps_offset_m == (0.0, 0.0)
    assert tl.at(18.5).gps_offset_m == (5.0, -2.0) and tl.at(22.0).gps_offset_m == (5.0, 0.0)
    assert tl.at(30.5).vcu_silent and not tl.at(31.0).vcu_silent
    assert tl.at(40.0).estop and tl.at(44.9).estop and not tl.at(45.0).estop
    assert tl.changes()[:3] == [1.0, 1.5, 2.0]
