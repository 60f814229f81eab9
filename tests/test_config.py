"""Configuration loading: defaults, and every bad value named with key, value, allowed."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from augv.app.config import DEFAULT_CONFIG_PATH, AugvConfig, load_config
from augv.core.config import NavConfig
from augv.core.errors import ConfigError


def test_shipped_config_is_the_paper_defaults() -> None:
    whole = load_config(DEFAULT_CONFIG_PATH)
    cfg = whole.nav
    assert (cfg.grid.rows, cfg.grid.cols, cfg.grid.resolution_m) == (75, 75, 0.2)
    assert (cfg.costs.road, cfg.costs.cross_country, cfg.costs.trench) == (1, 3, 5)
    assert cfg.costs.obstacle == 9999 and cfg.costs.unreachable == 999999
    nav = {f.name for f in dataclasses.fields(NavConfig)} - {"clearance", "cspace"}
    for name in nav:  # the navigation sections are the dataclass defaults
        assert getattr(cfg, name) == getattr(AugvConfig().nav, name), f"[{name}] drifted apart"
    # the vehicle keeps a soft clearance band off obstacles; the paper's figures do not
    assert cfg.clearance.band_m == 1.0 and NavConfig().clearance.band_m == 0.0
    assert cfg.cspace.body_behind and not NavConfig().cspace.body_behind
    assert dataclasses.replace(cfg.cspace, body_behind=False) == NavConfig().cspace
    # the vehicle's devices: the paper's pair of scanners, the GPS, the bus
    assert {n: la.driver for n, la in whole.lasers.items()} == {
        "front": "lms2xx", "terrain": "cola"}
    assert whole.lasers["front"].device.port == "/dev/ttyUSB1"  # type: ignore[union-attr]
    assert whole.gps.transport.port == "/dev/ttyUSB0" and whole.can.channel == "can0"
    # the frame's scanners are the [lasers] tables' mounts and windows
    assert cfg.scanners == {n: la.scanner for n, la in whole.lasers.items()}


def test_config_is_immutable() -> None:
    cfg = load_config()
    with pytest.raises(AttributeError):
        cfg.nav.grid.rows = 10  # type: ignore[misc]


# mounts for the laser rows below (written before their own [lasers.X] table, as TOML allows)
MF = "[lasers.front.mount]\n"
MA = "[lasers.a.mount]\n"
SA = "[safety]\nfront_scanner = \"a\"\nterrain_scanner = \"a\"\n"  # the one scanner sees all


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ("[grid]\nrows = -3\n", ["[grid]", "'rows'", "-3", "from 1 to 4096"]),
        ("[grid]\nrows = 2.5\n", ["'rows'", "2.5", "an integer"]),
        ("[grid]\nrowz = 3\n", ["unknown key 'rowz'", "rows"]),
        ("[planner]\ndiagonal = \"2\"\n", ["'diagonal'", "'2'", "'1', '1.4'"]),
        ("[costs]\nobstacle = 500\ntrench = 600\n", ["'trench'", "600", "< obstacle (500)"]),
        ("[costs]\nunreachable = 100\n", ["'unreachable'", "> obstacle"]),
        ("[vehicle]\nwidth_m = \"wide\"\n", ["'width_m'", "'wide'", "a number"]),
        ("[vehicle]\nwidth_m = nan\n", ["'width_m'", "finite"]),
        ("grid = 3\n", ["grid", "a table"]),
        ("[grid\n", ["not valid TOML", "line 1"]),
        # combinations the planner could not serve on an ordinary frame
        ("[cspace]\nlongitudinal_base_m = 2.0\nlongitudinal_max_m = 0.5\n",
         ["longitudinal_max_m", ">= longitudinal_base_m"]),
        ("[grid]\nrows = 4096\ncols = 4096\n", ["too large", "2**30"]),
        ("[costs]\ncross_country = 1000\nobstacle = 100000\n", ["'unreachable'", "two sides"]),
        # the device sections compose into the same file, checked the same way
        ("[gps]\nbackoff_cap_s = -1\n", ["[gps]", "'backoff_cap_s'", "-1"]),
        ("[gps.transport]\nkind = \"usb\"\n", ["[gps.transport]", "'kind'", "'serial', 'tcp'"]),
        ("[can]\ninterface = \"pcan\"\n", ["[can]", "'interface'", "'socketcan'"]),
        (MF + "[lasers.front]\ndriver = \"lms5xx\"\n", ["[lasers.front]", "'driver'", "'cola'"]),
        (MF + "[lasers.front]\ndriver = \"cola\"\n", ["[lasers.front]", "[lasers.front.cola]"]),
        (MF + "[lasers.front]\ndriver = \"cola\"\n[lasers.front.cola]\n[lasers.front.lms2xx]\n",
         ["'lms2xx'", "driver = 'cola'"]),
        (MF + "[lasers.front]\n[lasers.front.lms2xx]\nbaudrate = 1200\n",
         ["[lasers.front.lms2xx]", "'baudrate'", "1200", "38400"]),
        ("[lasers.\"front left\"]\n", ["[lasers]", "'front left'", "a name"]),
        ("[lasers.a]\n[lasers.a.lms2xx]\n", ["[lasers.a]", "missing required key 'mount'"]),
        ("[scanners.a]\n", ["'scanners'", "[lasers.<name>]"]),
        (MF + "[lasers.front]\nrange_min_m = 5.0\nrange_max_m = 2.0\n[lasers.front.lms2xx]\n",
         ["'range_max_m'", "> range_min_m"]),
        ("[process]\nframe_budget_s = 0.2\n", ["[process]", "'frame_budget_s'", "frame_period_s"]),
        ("[safety]\ndeceleration_mps2 = 0\n", ["[safety]", "'deceleration_mps2'", "from 0.1"]),
        ("[safety]\nreaction_s = 0.2\n", ["[safety]", "unknown key 'reaction_s'",
                                           "reaction_time_s"]),
        ("[safety]\nterrain_scanner = \"roof\"\n", ["[safety]", "'terrain_scanner'", "'roof'",
                                                    "'front', 'terrain'"]),
        ("[vehicle]\nrear_overhang_m = -1\n", ["[vehicle]", "'rear_overhang_m'", "from 0.0"]),
        ("lasers = 3\n", ["'lasers'", "a table"]),
        (MA + SA + "[lasers.a]\n[lasers.a.lms2xx]\nport = \"/dev/ttyUSB0\"\n",
         ["'/dev/ttyUSB0'", "[gps]", "[lasers.a]", "one device per port"]),
        (MA + "[lasers.a]\n[lasers.a.lms2xx]\nportt = 3\n", ["unknown key 'portt'", "port"]),
    ],
)
def test_bad_config_names_key_value_and_allowed(
    tmp_path: Path, text: str, needles: list[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    for needle in needles:
        assert needle in str(info.value)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "absent.toml")


@pytest.mark.slow
def test_cli_exits_2_without_traceback(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[cspace]\nlateral_margin_m = -1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "augv", "check-config", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "lateral_margin_m" in proc.stderr and "-1" in proc.stderr
    ok = subprocess.run(
        [sys.executable, "-m", "augv", "check-config", str(DEFAULT_CONFIG_PATH)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert ok.returncode == 0, ok.stderr


# --- a file laid over another (``base``) --------------------------------------------------------


def test_the_simulation_config_is_the_shipped_one_with_the_devices_moved() -> None:
    ship = load_config()
    sim = load_config(DEFAULT_CONFIG_PATH.parent / "augv-sim.toml")
    here = DEFAULT_CONFIG_PATH.parent  # its relative ports are beside it (docs/process.md)
    assert sim.gps.transport.port == str(here / "sim/gps")
    assert ship.gps.transport.port == "/dev/ttyUSB0"
    assert sim.lasers["front"].device.port == str(here / "sim/lms2xx-front")
    terrain = sim.lasers["terrain"].device
    assert (terrain.host, terrain.port) == ("127.0.0.1", 2112)
    assert (sim.can.interface, sim.can.channel) == ("udp_multicast", "239.74.163.2")
    # a key the overlay does not name stays as the base has it, inside an overlaid table too
    assert sim.lasers["front"].device.name == ship.lasers["front"].device.name == "front"
    assert sim.lasers["terrain"].device.protocol == ship.lasers["terrain"].device.protocol
    assert sim.nav == ship.nav
    assert sim.process.frame_period_s == ship.process.frame_period_s
    assert sim.process.lock_memory is False and ship.process.lock_memory is True


def test_an_overlay_of_an_overlay(tmp_path: Path) -> None:
    sim = DEFAULT_CONFIG_PATH.parent / "augv-sim.toml"
    (tmp_path / "mine.toml").write_text(f'base = "{sim}"\n[can]\nchannel = "239.1.2.3"\n')
    cfg = load_config(tmp_path / "mine.toml")
    assert (cfg.can.interface, cfg.can.channel) == ("udp_multicast", "239.1.2.3")
    assert cfg.gps.transport.port == str(sim.parent / "sim/gps")  # the base file's path


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("base = 3\n", "key 'base' = 3: allowed is the path of the configuration file"),
        ('base = ""\n', "key 'base' = '': allowed is the path"),
        ('base = "nope.toml"\n', "key 'base' = 'nope.toml': no such file"),
        ('base = "a.toml"\n', "the files form a loop"),
        ('base = "."\n', "is a folder, not a file; allowed is the path of a configuration file"),
    ],
)
def test_a_bad_base_is_named(tmp_path: Path, text: str, says: str) -> None:
    (tmp_path / "a.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"a\.toml") as err:
        load_config(tmp_path / "a.toml")
    assert says in str(err.value)


def test_an_overlay_key_is_checked_like_any_other(tmp_path: Path) -> None:
    sim = DEFAULT_CONFIG_PATH.parent / "augv-sim.toml"
    (tmp_path / "bad.toml").write_text(f'base = "{sim}"\n[can]\ninterface = "serial"\n')
    with pytest.raises(ConfigError) as err:
        load_config(tmp_path / "bad.toml")
    assert "interface" in str(err.value) and "'serial'" in str(err.value)
    assert "udp_multicast" in str(err.value)  # what is allowed


# --- relative paths: relative to the file they are written in -----------------------------------


def test_relative_paths_are_relative_to_the_files_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    vehicle = tmp_path / "etc"
    vehicle.mkdir()
    (vehicle / "augv.toml").write_text(
        f'base = "{DEFAULT_CONFIG_PATH}"\n'
        '[process]\nroute_file = "routes/loop.gpx"\n'
        '[gps.transport]\nport = "sim/gps"\n'
        '[lasers.front.lms2xx]\nport = "/dev/ttyS3"\n'
        '[can]\ndbc = "../bus/augv.dbc"\n'
        '[status]\nsocket_path = "run/status.sock"\n'
    )
    elsewhere = tmp_path / "work"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the working directory does not matter
    cfg = load_config(Path("..") / "etc" / "augv.toml")
    assert cfg.process.route_file == str(vehicle / "routes" / "loop.gpx")
    assert cfg.gps.transport.port == str(vehicle / "sim" / "gps")
    assert cfg.lasers["front"].device.port == "/dev/ttyS3"  # absolute: as written
    assert cfg.can.dbc == str(tmp_path / "bus" / "augv.dbc")
    assert cfg.status.socket_path == str(vehicle / "run" / "status.sock")


def test_in_an_overlay_each_path_belongs_to_the_file_that_names_it(tmp_path: Path) -> None:
    (tmp_path / "vehicle").mkdir()
    (tmp_path / "test").mkdir()
    (tmp_path / "vehicle" / "augv.toml").write_text(
        f'base = "{DEFAULT_CONFIG_PATH}"\n[process]\nroute_file = "route.csv"\n')
    (tmp_path / "test" / "mine.toml").write_text(
        'base = "../vehicle/augv.toml"\n[gps.transport]\nport = "gps"\n'
        '[lasers.front.lms2xx]\nport = "socket://127.0.0.1:4001"\n')
    cfg = load_config(tmp_path / "test" / "mine.toml")
    assert cfg.process.route_file == str(tmp_path / "vehicle" / "route.csv")
    assert cfg.gps.transport.port == str(tmp_path / "test" / "gps")
    assert cfg.lasers["front"].device.port == "socket://127.0.0.1:4001"  # a URL, not a path


def test_a_pty_link_stays_the_link(tmp_path: Path) -> None:
    """The link, not the /dev/pts/N it points at now: a simulator plugged back in is a new pty
    behind the same link."""
    from drivers.pty import PtyDevice

    dev = PtyDevice(link=tmp_path / "gps")
    try:
        (tmp_path / "a.toml").write_text(
            f'base = "{DEFAULT_CONFIG_PATH}"\n[gps.transport]\nport = "./gps"\n')
        assert load_config(tmp_path / "a.toml").gps.transport.port == str(tmp_path / "gps")
    finally:
        dev.close()


@pytest.mark.usefixtures("restore_logging")
def test_a_route_file_is_found_whatever_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from augv.app.cli import main

    (tmp_path / "route.csv").write_text("lat,lon\n1.3,103.8\n1.31,103.8\n")
    (tmp_path / "augv.toml").write_text(
        f'base = "{DEFAULT_CONFIG_PATH}"\n[process]\nroute_file = "route.csv"\n')
    monkeypatch.chdir(tmp_path.parent)
    assert main(["check-config", str(tmp_path / "augv.toml")]) == 0
    from augv.core.route import load_route

    load_route(load_config(tmp_path / "augv.toml").process.route_file)  # found from elsewhere


# --- a vehicle needs a scanner ------------------------------------------------------------------


@pytest.mark.usefixtures("restore_logging")
@pytest.mark.parametrize("text", ["", "[grid]\nrows = 75\n"])
def test_a_vehicle_configuration_without_a_scanner_is_refused(
    tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from augv.app.cli import main
    from augv.app.config import load_vehicle_config

    path = tmp_path / "empty.toml"
    path.write_text(text)
    assert load_config(path).lasers == {}  # the library takes it, for the tests and tools
    with pytest.raises(ConfigError) as err:
        load_vehicle_config(path)
    said = str(err.value)
    assert str(path) in said and "no laser scanner" in said
    assert "[lasers.NAME]" in said and f'base = "{DEFAULT_CONFIG_PATH}"' in said
    for command in (["check-config", str(path)], ["run", "--config", str(path)]):
        assert main(command) == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert line.startswith(f"augv {command[0]}: error: ") and "no laser scanner" in line
