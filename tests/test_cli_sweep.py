"""Every ``augv`` subcommand against bad arguments and bad files, from one table.

For each row: no traceback on either stream, the exit status the row names (2 for bad input, 1
for a failure of the environment, 0 where the input is in fact acceptable), a one-line
``augv COMMAND: error: ...`` reason, and every ``needle`` (the option or the file at fault) in
it. The commands are discovered from the parser: a command without rows fails
:func:`test_every_subcommand_has_rows`, so a new command joins the sweep by adding its lines to
``ROWS``.

Arguments name files by tokens that each test makes in its own folder: ``@missing.EXT`` (not
there), ``@empty.EXT`` (0 bytes), ``@random.EXT`` (4 KiB of random bytes), ``@dir`` (a folder),
``@dir/NAME`` (a name in that folder), ``@nodir/NAME`` (in a folder that does not exist),
``@out.EXT`` (a new file to write), ``@file`` (a user's file with content),
``@gps`` (a real NMEA recording), and the named files of ``CONTENTS``.

Rows run in-process through :func:`augv.app.cli.main` (a whole interpreter per row would make
the sweep a minute long); :func:`test_the_entry_point_agrees` runs a few through ``python -m
augv`` to show that the process exits with the same status.
"""

from __future__ import annotations

import io
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from augv.app.cli import build_parser, main
from augv.app.config import DEFAULT_CONFIG_PATH

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"

Setup = Callable[[pytest.MonkeyPatch, Path], None]


def _npy(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=allow_pickle)
    return buf.getvalue()


def _npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, cost=np.full((4, 4), 3))
    return buf.getvalue()


def _cost() -> np.ndarray:
    cost = np.full((20, 20), 3, dtype=np.int32)
    cost[10, 2:18] = 9999
    return cost


CONTENTS: dict[str, Callable[[], bytes]] = {
    "cost.npy": lambda: _npy(_cost()),
    "nan.npy": lambda: _npy(np.full((4, 4), np.nan)),
    "negative.npy": lambda: _npy(np.full((4, 4), -3)),
    "zero_shape.npy": lambda: _npy(np.zeros((0, 0))),
    "cube.npy": lambda: _npy(np.full((3, 3, 3), 3)),
    "objects.npy": lambda: _npy(np.array([[1, "a"]], dtype=object), allow_pickle=True),
    "truncated.npy": lambda: _npy(_cost())[:200],
    "huge.npy": lambda: _npy(np.full((600, 600), 300, dtype=np.int32)),
    "arrays.npz": _npz,
    "text.npy": lambda: b"1,2,3\n4,5,6\n",
    "nan.toml": lambda: b"[vehicle]\nwidth_m = nan\n",
    "vcu_nan.toml": lambda: b"[sim_vcu]\ncommand_timeout_ms = nan\n",
    "negative.toml": lambda: b"[grid]\nrows = -3\n",
    "json.toml": lambda: b'{"grid": {"rows": 75}}\n',
    "scene_nan.toml": lambda: b'name = "x"\nstart_cell = [0, 0]\ngoal_cell = [1, 1]\n'
    b"speed_mps = nan\n",
    "scene_negative.toml": lambda: b'name = "x"\nstart_cell = [0, 0]\ngoal_cell = [-1, 1]\n',
    "candump.asc": lambda: (DATA / "can" / "nav_session.log").read_bytes(),
    "corrupt.raw": lambda: b"#augv-raw v1 kind=serial source=x\n" + b"\xff" * 40,
    "picture.png": lambda: b"\x89PNG\r\n\x1a\n" + bytes(range(256)),
    "rec.raw": lambda: (DATA / "raw" / "rx210.augv-raw").read_bytes(),
    "device.mcap": lambda: _device_mcap(),
    "scenario.toml": lambda: SCENARIO,
    "expect_maybe.toml": lambda: b'expect = "maybe"\n' + SCENARIO,
    "expect_stop.toml": lambda: b'expect = "stop"\n' + SCENARIO,  # open ground: a way exists
    "start_in_body.toml": lambda: SCENARIO + b"[[obstacles]]\nrect_m = [-3.0, -0.5, -2.0, 0.5]\n",
    "short.mcap": lambda: b"\x89M",
    "cut.mcap": lambda: _device_mcap()[:40],
    "wall.npy": lambda: _npy(_wall()),
    "route_empty.toml": lambda: (ROOT / "config" / "scenarios" / "narrow-road.toml").read_bytes()
    .replace(b"points_m = [[0.0, 0.0], [60.0, 0.0], [140.0, 0.0]]", b"points_m = []"),
    "scene_road_empty.toml": lambda: b'name = "x"\nstart_cell = [0, 0]\ngoal_cell = [1, 1]\n'
    b"[[road]]\npoints_m = []\n",
    "vehicle.toml": lambda: f'base = "{DEFAULT_CONFIG_PATH}"\n'.encode(),
    "base_dir.toml": lambda: b'base = "."\n',
}
SCENARIO = b'name = "sweep"\n[route]\npoints_m = [[0.0, 0.0], [30.0, 0.0]]\n'


def _wall() -> np.ndarray:
    cost = np.full((5, 5), 3, dtype=np.int32)
    cost[2, 2] = np.iinfo(np.int32).max  # impassable, as every cost >= 9999
    return cost


def _device_mcap() -> bytes:
    """A one-device MCAP recording (augv record's kind): no run to replay in it."""
    from mcap.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    ch = w.register_channel("/raw/gps", "application/octet-stream", 0, {"device": "gps"})
    w.add_message(ch, log_time=1, data=b"$GPGGA\r\n", publish_time=1)
    w.finish()
    return buf.getvalue()


def _make(token: str, tmp: Path) -> str:
    """The path a token stands for, made ready in ``tmp``."""
    if token == "gps":
        return str(DATA / "gps" / "bt451.log")
    if token == "dir":
        (tmp / "adir").mkdir(exist_ok=True)
        return str(tmp / "adir")
    if token == "file":
        p = tmp / "precious.txt"
        if not p.exists():
            p.write_text("precious\n")
        return str(p)
    if token.startswith("nodir/"):
        return str(tmp / "no_such_dir" / token.split("/", 1)[1])
    if token.startswith("dir/"):
        return str(Path(_make("dir", tmp)) / token.split("/", 1)[1])
    p = tmp / token
    if token.startswith(("missing", "out")):
        return str(p)
    if token.startswith("empty"):
        p.write_bytes(b"")
    elif token.startswith("random"):
        p.write_bytes(np.random.default_rng(0).bytes(4096))
    elif token in CONTENTS:
        p.write_bytes(CONTENTS[token]())
    else:  # pragma: no cover - a typo in a row
        raise KeyError(f"unknown file token @{token}")
    return str(p)


def _resolve(argv: tuple[str, ...], tmp: Path) -> list[str]:
    return [re.sub(r"@([\w./-]+)", lambda m: _make(m.group(1), tmp), a) for a in argv]


@dataclass(frozen=True)
class Row:
    argv: tuple[str, ...]
    code: int = 2
    needles: tuple[str, ...] = ()
    setup: Setup | None = None
    marks: tuple[pytest.MarkDecorator, ...] = field(default=())
    alone: bool = True  # the error is all stderr holds (but for argparse's usage)

    @property
    def command(self) -> str:
        return self.argv[0]


def row(*argv: str, code: int = 2, needles: tuple[str, ...] = (), setup: Setup | None = None,
        xfail: str | None = None, skip: tuple[bool, str] | None = None,
        alone: bool = True) -> Row:
    marks: list[pytest.MarkDecorator] = []
    if xfail is not None:
        marks.append(pytest.mark.xfail(strict=True, reason=xfail))
    if skip is not None:
        marks.append(pytest.mark.skipif(skip[0], reason=skip[1]))
    return Row(tuple(argv), code, needles, setup, tuple(marks), alone)


def _no_scenarios(monkeypatch: pytest.MonkeyPatch, tmp: Path) -> None:
    """A broken installation: the shipped scenario folder holds nothing."""
    from augv.core import scene

    empty = tmp / "scenes"
    empty.mkdir()
    monkeypatch.setattr(scene, "SCENARIO_DIR", empty)


def _earlier_run(*names: str) -> Setup:
    """The folder @dir holding the files of an earlier run."""
    def setup(monkeypatch: pytest.MonkeyPatch, tmp: Path) -> None:
        (tmp / "adir").mkdir(exist_ok=True)
        for name in names:
            (tmp / "adir" / name).write_text("an earlier run's\n")
    return setup


def _no_asammdf() -> bool:
    try:
        import asammdf  # noqa: F401
    except ImportError:
        return True
    return False


HAS_ASAMMDF = not _no_asammdf()
NOT_ROOT_FULL = (not Path("/dev/full").exists(), "no /dev/full to fill")
PLAN = ("plan", "--cost", "@cost.npy", "--goal", "19,10", "--start", "0,10")
REPLAY = ("--no-wait", "--rate", "0", "--hold", "0")
VCU = ("sim-vcu", "--interface", "virtual", "--channel", "sweep")

ROWS: list[Row] = [
    # bench: no files; a target that does not exist is a usage error like any other
    row("bench", "nope", needles=("TARGET", "nope", "decode")),
    row("bench", needles=("TARGET",)),
    row("bench", "decode", "--bogus", needles=("--bogus",)),
    # campaign: every refusal comes before a cluster is started or a folder made
    row("campaign", needles=("scenario files", "--family")),
    row("campaign", "paper-fig8", needles=("--out DIR is required",)),
    row("campaign", "paper-fig8", "--out", "@file", needles=("--out", "is a file")),
    row("campaign", "nosuch", "--out", "@out.d", needles=("no scenario 'nosuch'", "loop-1km")),
    row("campaign", "@missing.toml", "--out", "@out.d", needles=("missing.toml", "no such file")),
    row("campaign", "@random.toml", "--out", "@out.d", needles=("random.toml", "not valid TOML")),
    row("campaign", "@dir", "--out", "@out.d", needles=("adir", "without scenario files")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--seeds", "0", needles=("--seeds", "0")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--seed", "-1", needles=("--seed", "-1")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--workers", "0",
        needles=("--workers", "0")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--time-limit-s", "0",
        needles=("--time-limit-s", "0")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--run-timeout-s", "-1",
        needles=("--run-timeout-s", "-1")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--count", "0", needles=("--count", "0")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--resume", "--force",
        needles=("--resume", "--force")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--scheduler", "localhost",
        needles=("--scheduler", "localhost", "tcp://HOST:PORT")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--scheduler", "tcp://127.0.0.1:1",
        "--workers", "2", needles=("--workers", "own workers")),
    row("campaign", "paper-fig8", "--out", "@out.d", "--config", "@random.toml",
        needles=("random.toml", "not valid TOML")),
    row("campaign", "--family", "nosuch", "--out", "@out.d", needles=("--family", "nosuch")),
    row("campaign", "--resume", "--out", "@out.d", needles=("--resume", "no campaign")),
    row("campaign", "report", needles=("report DIR",)),
    row("campaign", "report", "@dir", needles=("adir", "not a campaign folder")),
    row("campaign", "report", "@dir", "--seeds", "3", needles=("--seeds", "not an option")),
    row("campaign", "rerun", "@dir", needles=("rerun DIR ROW",)),
    row("campaign", "rerun", "@dir", "3", needles=("adir", "not a campaign folder")),
    row("campaign", "--rerun", "3", needles=("--rerun", "--out DIR")),
    # can-decode
    row("can-decode", "@missing.log", needles=("missing.log", "no such file")),
    row("can-decode", "@empty.log", needles=("empty.log", "no CAN frames")),
    row("can-decode", "@random.log", needles=("random.log", "not a readable candump log")),
    row("can-decode", "@random.blf", needles=("random.blf", "BLF")),
    row("can-decode", "@empty.blf", needles=("empty.blf", "BLF")),
    row("can-decode", "@random.asc", needles=("random.asc",)),
    row("can-decode", "@candump.asc", needles=("candump.asc", "named .log")),
    row("can-decode", "@random.db", needles=("random.db", "SQLite")),
    row("can-decode", "@random.xyz", needles=("random.xyz", "unknown CAN log format")),
    row("can-decode", "@dir", needles=("adir", "is a directory")),
    row("can-decode", "@random.mf4", code=1, needles=("random.mf4", "asammdf"),
        skip=(HAS_ASAMMDF, "asammdf is installed: MF4 files are readable here")),
    row("can-decode", "--dbc", "@random.dbc", str(DATA / "can" / "nav_session.log"),
        needles=("random.dbc", "not a valid DBC")),
    row("can-decode", "--dbc", "@missing.dbc", str(DATA / "can" / "nav_session.log"),
        needles=("missing.dbc",)),
    row("can-decode", "--config", "@missing.toml", str(DATA / "can" / "nav_session.log"),
        needles=("missing.toml",)),
    row("can-decode", "--config", "@random.toml", str(DATA / "can" / "nav_session.log"),
        needles=("random.toml",)),
    # check-config
    # run: a bad configuration or route is refused before anything starts
    row("run", "--config", "@missing.toml", needles=("missing.toml", "no such file")),
    row("run", "--config", "@random.toml", needles=("random.toml",)),
    row("run", "--config", "@vehicle.toml", "--route", "@missing.gpx", needles=("missing.gpx",)),
    row("run", "--config", "@vehicle.toml", "--route", "@random.toml", needles=("random.toml",)),
    row("run", "--log-format", "xml", needles=("--log-format", "xml")),
    row("run", "--config", "@vehicle.toml", "--record", "@dir", needles=("--record", "directory")),
    row("run", "--config", "@vehicle.toml", "--record", "@nodir/run.mcap",
        needles=("--record", "no_such_dir")),
    row("run", "--status-socket", "@nodir/s.sock",
        needles=("--status-socket", "no_such_dir", "does not exist")),
    row("run", "--config", "@vehicle.toml", "--foxglove", "host:99999",
        needles=("--foxglove", "99999")),
    row("run", "--record-queue", "0", needles=("--record-queue", "0")),
    # replay
    row("replay", "@missing.mcap", needles=("missing.mcap", "cannot be read")),
    row("replay", "@empty.mcap", needles=("empty.mcap", "empty file (0 bytes)", "not an MCAP")),
    row("replay", "@short.mcap", needles=("short.mcap", "not an MCAP file (2 bytes")),
    row("replay", "@cut.mcap", needles=("cut.mcap", "damaged or cut short")),
    row("replay", "@random.mcap", needles=("random.mcap", "not an MCAP")),
    row("replay", "@dir", needles=("adir",)),
    row("replay", "@gps", needles=("bt451.log", "not an MCAP")),
    row("replay", "@device.mcap", needles=("device.mcap", "not a run recording")),
    # convert
    row("convert", "@missing.raw", "--out", "@out.mcap", "--family", "nmea",
        needles=("missing.raw",)),
    row("convert", "@gps", "--out", "@out.mcap", "--family", "nmea",
        needles=("bt451.log", "augv-raw")),
    row("convert", "@corrupt.raw", "--out", "@out.mcap", "--family", "nmea",
        needles=("corrupt",)),
    row("convert", "@rec.raw", "--out", "@nodir/x.mcap", "--family", "nmea",
        needles=("--out", "no_such_dir")),
    row("convert", "@rec.raw", "--out", "@dir", "--family", "nmea", needles=("--out", "adir")),
    row("convert", "@rec.raw", "--out", "@rec.raw", "--family", "nmea",
        needles=("--out", "rec.raw", "is the input")),
    row("convert", "@rec.raw", "--out", "@file", "--family", "nmea",
        needles=("--out", "precious.txt", "exists", "--force")),
    row("convert", "@rec.raw", "--out", "@out.mcap", "--family", "bogus",
        needles=("--family", "bogus")),
    row("convert", "@rec.raw", "--out", "@out.mcap", "--family", "nmea", "--device", "a b",
        needles=("--device", "a b")),
    # render-frame
    row("render-frame", "@missing.jsonl", "--out", "@out.png", needles=("missing.jsonl",)),
    row("render-frame", "@random.toml", "--out", "@out.png", needles=("random.toml",)),
    row("render-frame", "@empty.toml", "--out", "@out.png", needles=("no MAP",)),
    row("render-frame", "@empty.toml", "--out", "@dir/x.xyz", needles=("--out", ".xyz")),
    row("render-frame", "@empty.toml", "--out", "@picture.png",
        needles=("--out", "picture.png", "exists", "--force")),
    # status and watch: a process that is not there is a failure of the environment (exit 1)
    row("status", "--socket", "@missing.sock", code=1, needles=("missing.sock",)),
    row("status", "--socket", "@random.toml", code=1, needles=("random.toml",)),
    row("status", "--nope", needles=("--nope",)),
    row("watch", "--nope", needles=("--nope",)),
    row("check-config", "@missing.toml", needles=("missing.toml", "no such file")),
    row("check-config", "@vehicle.toml", code=0),  # the shipped vehicle laid under: valid
    # an empty file: no scanner, which a vehicle needs; what would do is named
    row("check-config", "@empty.toml",
        needles=("empty.toml", "no laser scanner", "[lasers.NAME]", "base = ")),
    row("run", "--config", "@empty.toml", needles=("empty.toml", "no laser scanner")),
    row("check-config", "@base_dir.toml", needles=("base_dir.toml", "is a folder, not a file")),
    row("check-config", "@random.toml", needles=("random.toml",)),
    row("check-config", "@dir", needles=("adir",)),
    row("check-config", "@json.toml", needles=("json.toml", "not valid TOML")),
    row("check-config", "@gps", needles=("bt451.log", "not valid TOML")),
    row("check-config", "@nan.toml", needles=("nan.toml", "width_m", "finite")),
    row("check-config", "@negative.toml", needles=("negative.toml", "rows", "-3")),
    row("check-config", "@scenario.toml",
        needles=("scenario.toml", "unknown key 'name'", "looks like a scenario file",
                 "augv check-scenario")),
    # check-scenario
    row("check-scenario", "@missing.toml", needles=("missing.toml", "no such file")),
    row("check-scenario", "@empty.toml", needles=("empty.toml", "missing required key 'name'")),
    row("check-scenario", "@random.toml", needles=("random.toml", "not valid TOML")),
    row("check-scenario", "@dir", needles=("adir",)),
    row("check-scenario", "@gps", needles=("bt451.log", "not valid TOML")),
    row("check-scenario", "@nan.toml", needles=("nan.toml", "unknown key 'vehicle'")),
    row("check-scenario", "nosuch", needles=("no scenario 'nosuch'", "loop-1km")),
    row("check-scenario", "@expect_maybe.toml",
        needles=("expect_maybe.toml", "'expect'", "'maybe'", "'arrive', 'stop'")),
    row("check-scenario", "@start_in_body.toml",
        needles=("start_in_body.toml", "[obstacles[0]]", "the body at the start")),
    row("check-scenario", "@scenario.toml", code=0),
    row("check-scenario", "@expect_stop.toml", "--certify", code=1,
        needles=("expect_stop.toml", "expect = 'stop'", "'arrive'")),
    row("check-scenario", "@scenario.toml", "--config", "@random.toml", needles=("random.toml",)),
    row("check-scenario", needles=("FILE",)),
    # worlds
    row("worlds", needles=("ACTION",)),
    row("worlds", "erupt", needles=("ACTION", "erupt", "'list', 'generate'")),
    row("worlds", "list", "gate", needles=("FAMILY", "gate", "list takes none")),
    row("worlds", "generate", "--out", "@dir", needles=("FAMILY", "allowed are gate")),
    row("worlds", "generate", "volcano", "--out", "@dir",
        needles=("volcano", "allowed are gate, blocked-road")),
    row("worlds", "generate", "gate", needles=("--out",)),
    row("worlds", "generate", "gate", "--count", "-1", "--out", "@dir", needles=("--count", "-1")),
    row("worlds", "generate", "gate", "--count", "two", "--out", "@dir", needles=("--count",)),
    row("worlds", "generate", "gate", "--seed", "-1", "--out", "@dir", needles=("--seed", "-1")),
    row("worlds", "generate", "gate", "--seed", str(2**32), "--out", "@dir",
        needles=("--seed", str(2**32))),
    row("worlds", "generate", "gate", "--out", "@file", needles=("--out", "not a directory")),
    row("worlds", "generate", "gate", "--out", "/proc/augv-sweep/w",
        needles=("--out", "/proc/augv-sweep")),
    row("worlds", "generate", "gate", "--out", "@dir", "--config", "@random.toml",
        needles=("random.toml",)),
    row("worlds", "generate", "gate", "--count", "0", "--out", "@dir", code=0),
    # decode
    row("decode", "nmea", "@missing.log", needles=("missing.log", "no such file")),
    row("decode", "nmea", "@empty.log", needles=("empty.log", "empty")),
    row("decode", "nmea", "@random.bin", needles=("random.bin", "no nmea messages")),
    row("decode", "lms2xx", "@random.bin", needles=("random.bin", "no lms2xx messages")),
    row("decode", "cola-a", "@random.bin", needles=("random.bin", "no cola-a messages")),
    row("decode", "lms2xx", "@gps", needles=("bt451.log", "no lms2xx messages", "nmea")),
    row("decode", "cola-b", "@picture.png", needles=("picture.png", "no cola-b messages")),
    row("decode", "nmea", "@dir", needles=("adir", "is a directory")),
    row("decode", "nmea", "@corrupt.raw", needles=("corrupt",)),
    row("decode", "gsm", "@gps", needles=("family", "gsm")),
    row("decode", "lms2xx", "--lms2xx-mode", "9", "@gps", needles=("--lms2xx-mode",)),
    row("decode", "nmea", "--lms2xx-mode", "4", "@gps", needles=("--lms2xx-mode",)),
    # figures
    row("figures", "--out", "@file", needles=("--out", "precious.txt", "not a directory")),
    row("figures", "--out", "/proc/augv-sweep/figures", needles=("--out", "/proc/augv-sweep")),
    row("figures", "--out", "@dir", code=1, needles=("scenes", "installation"),
        setup=_no_scenarios),
    # plan
    row("plan", "--cost", "@missing.npy", *PLAN[3:], needles=("--cost", "missing.npy")),
    row("plan", "--cost", "@empty.npy", *PLAN[3:], needles=("--cost", "empty.npy")),
    row("plan", "--cost", "@random.npy", *PLAN[3:],
        needles=("--cost", "random.npy", "not a NumPy array file")),
    row("plan", "--cost", "@text.npy", *PLAN[3:], needles=("text.npy", "not a NumPy array")),
    row("plan", "--cost", "@truncated.npy", *PLAN[3:], needles=("truncated.npy", "damaged")),
    row("plan", "--cost", "@arrays.npz", *PLAN[3:], needles=("arrays.npz", ".npz")),
    row("plan", "--cost", "@objects.npy", *PLAN[3:], needles=("objects.npy", "objects")),
    row("plan", "--cost", "@dir", *PLAN[3:], needles=("--cost", "is a directory")),
    row("plan", "--cost", "@zero_shape.npy", *PLAN[3:], needles=("zero_shape.npy", "non-empty")),
    row("plan", "--cost", "@cube.npy", *PLAN[3:], needles=("cube.npy", "2-D")),
    row("plan", "--cost", "@nan.npy", *PLAN[3:], needles=("nan.npy", "NaN")),
    row("plan", "--cost", "@negative.npy", *PLAN[3:], needles=("negative.npy", "-3")),
    row("plan", "--cost", "@huge.npy", "--goal", "0,0", "--start", "5,5",
        needles=("600x600", "2**30", "diagonal 1")),
    row(*PLAN, "--values-out", "@nodir/V.npy", needles=("--values-out", "no_such_dir")),
    row(*PLAN, "--values-out", "@dir", needles=("--values-out", "is a directory")),
    row(*PLAN, "--path-out", "@nodir/p.json", needles=("--path-out", "no_such_dir")),
    row(*PLAN, "--values-out", "@cost.npy", needles=("--values-out", "is the input --cost")),
    row(*PLAN, "--values-out", "@cost.npy", "--force",
        needles=("--values-out", "is the input --cost")),
    row(*PLAN, "--path-out", "@file", needles=("--path-out", "precious.txt", "exists", "--force")),
    row(*PLAN, "--values-out", "@out.npy", "--path-out", "@out.npy",
        needles=("--path-out", "--values-out")),
    row(*PLAN, "--path-out", "/dev/full", code=1, needles=("--path-out", "/dev/full"),
        skip=NOT_ROOT_FULL),
    row(*PLAN[:3], "--goal", "-1,10", "--start", "0,10", needles=("--goal",)),
    row(*PLAN[:3], "--goal=-1,10", "--start", "0,10", needles=("goal (-1, 10)", "outside")),
    row(*PLAN[:3], "--goal", "19", "--start", "0,10", needles=("--goal", "ROW,COL")),
    row(*PLAN[:3], "--goal", "nan,1", "--start", "0,10", needles=("--goal", "ROW,COL")),
    row(*PLAN[:3], "--goal", "10,10", "--start", "0,10", needles=("goal", "impassable")),
    row("plan", "--cost", "@wall.npy", "--goal", "2,2", "--start", "0,0",
        needles=("goal (2, 2)", "cost 2147483647", "a cost >= 9999 is impassable")),
    row(*PLAN, "--diagonal", "2", needles=("--diagonal", "'1', '1.4'")),
    row(*PLAN, "--config", "@missing.toml", needles=("missing.toml",)),
    row(*PLAN, "--config", "@random.toml", needles=("random.toml",)),
    # record (the recorder is being rebuilt elsewhere; the rows say how it must behave)
    row("record", "--serial", "@missing.tty", "--out", "@out.raw", "--duration", "0.5",
        code=1, needles=("missing.tty",)),
    row("record", "--serial", "/dev/null", "--out", "@out.raw", "--duration", "nan",
        needles=("--duration",)),
    row("record", "--serial", "/dev/null", "--out", "@nodir/rec.raw", needles=("no_such_dir",)),
    row("record", "--serial", "/dev/null", "--out", "@dir", needles=("adir",)),
    row("record", "--tcp", "nohost", "--out", "@out.raw", needles=("--tcp",)),
    row("record", "--tcp", "127.0.0.1:1", "--out", "@file", "--duration", "0.5",
        needles=("--out", "precious.txt", "exists", "--force")),
    row("record", "--tcp", "127.0.0.1:1", "--out", "@file", "--duration", "0.5", "--force", code=1,
        needles=("127.0.0.1:1", "never opened", "nothing was written")),
    row("record", "--serial", "/dev/null", "--baud", "-1", "--out", "@out.raw",
        needles=("--baud",)),
    # render
    row("render", "no_such_scene", needles=("no_such_scene", "known names are fig")),
    row("render", "fig8_road", needles=("fig8_road", "did you mean fig8_road_side_obstacle")),
    row("render", "no_such_scene", needles=("no_such_scene", "holds none"),
        setup=_no_scenarios),
    row("render", "@missing.toml", needles=("missing.toml",)),
    row("render", "@empty.toml", needles=("empty.toml", "'name'")),
    row("render", "@random.toml", needles=("random.toml",)),
    row("render", "@dir", needles=("adir",)),
    row("render", "@gps", needles=("bt451.log", "not valid TOML")),
    row("render", "@scene_nan.toml", needles=("scene_nan.toml", "speed_mps", "finite")),
    row("render", "@scene_negative.toml", needles=("scene_negative.toml", "goal_cell")),
    row("render", "@scene_road_empty.toml",
        needles=("points_m", "= []", "allowed is an array of at least one")),
    row("render", "fig5_constant_cost", "--out", "@dir/x.xyz", needles=("--out", ".xyz")),
    row("render", "fig5_constant_cost", "--out", "@dir/noformat",
        needles=("--out", "no format")),
    row("render", "fig5_constant_cost", "--out", "@nodir/x.png",
        needles=("--out", "no_such_dir")),
    row("render", "fig5_constant_cost", "--out", "@dir", needles=("--out", "directory")),
    row("render", "fig5_constant_cost", "--out", "@picture.png",
        needles=("--out", "picture.png", "exists", "--force")),
    row("render", "fig5_constant_cost", "--implementation", "quick",
        needles=("--implementation", "'fast', 'reference'")),
    # replay-serial
    row("replay-serial", "@missing.log", *REPLAY, needles=("missing.log", "no such file")),
    row("replay-serial", "@empty.log", *REPLAY, needles=("empty.log", "empty")),
    row("replay-serial", "@dir", *REPLAY, needles=("adir", "is a directory")),
    row("replay-serial", "@corrupt.raw", *REPLAY, needles=("corrupt",)),
    row("replay-serial", "@gps", "--rate", "nan", needles=("--rate", "nan", "finite")),
    row("replay-serial", "@gps", "--rate", "-1", needles=("--rate", "-1", "from 0.0")),
    row("replay-serial", "@gps", "--hold", "-1", needles=("--hold", "-1")),
    row("replay-serial", "@gps", "--epoch-hz", "0", needles=("--epoch-hz", "0")),
    row("replay-serial", "@gps", "--epoch-hz", "inf", needles=("--epoch-hz", "finite")),
    row("replay-serial", "@gps", *REPLAY, "--link", "@file",
        needles=("--link", "precious.txt", "refusing")),
    row("replay-serial", "@gps", *REPLAY, "--link", "@dir", needles=("--link", "directory")),
    row("replay-serial", "@gps", *REPLAY, "--link", "@nodir/gps",
        needles=("--link", "no_such_dir")),
    # sim-vcu
    row(*VCU, "--port", "0", "--duration", "0.2", needles=("--port", "0")),
    row(*VCU, "--port", "70000", "--duration", "0.2", needles=("--port", "70000")),
    row(*VCU, "--duration", "-1", needles=("--duration", "-1")),
    row(*VCU, "--duration", "nan", needles=("--duration",)),
    row(*VCU, "--duration", "0.2", "--log", "@nodir/v.log", needles=("--log", "no_such_dir")),
    row(*VCU, "--duration", "0.2", "--log", "@file", needles=("--log", "exists", "--force")),
    row(*VCU, "--duration", "0.2", "--config", "@missing.toml", needles=("missing.toml",)),
    row(*VCU, "--duration", "0.2", "--config", "@random.toml", needles=("random.toml",)),
    row(*VCU, "--duration", "0.2", "--config", "@vcu_nan.toml",
        needles=("vcu_nan.toml", "command_timeout_ms", "finite")),
    # sim
    row("sim", "--seeds", "2", needles=("--seeds", "one seed", "--fast")),
    row("sim", "--out", "@file", needles=("--out", "not a directory")),
    row("sim", "paper-fig8", "--out", "@dir", setup=_earlier_run("augv.toml", "run.mcap"),
        needles=("--out", "adir", "augv.toml, run.mcap", "--force")),
    row("sim", "--fast", "paper-fig8", "--out", "@dir", setup=_earlier_run("run.mcap"),
        needles=("--out", "adir", "run.mcap", "--force")),
    row("sim", "nosuch", needles=("no scenario 'nosuch'", "loop-1km")),
    row("sim", "--config", "@random.toml", needles=("random.toml", "not valid TOML")),
    row("sim", "--fast", "--seeds", "0", needles=("--seeds", "0")),
    row("sim", "--fast", "--seed", "-1", needles=("--seed", "-1")),
    row("sim", "--fast", "--out", "@file", needles=("--out", "not a directory")),
    row("sim", "--fast", "@missing.toml", needles=("missing.toml", "no such file")),
    row("sim", "--fast", "@random.toml", needles=("random.toml", "not valid TOML")),
    row("sim", "--fast", "nosuch", needles=("no scenario 'nosuch'", "loop-1km")),
    row("sim", "--fast", "@route_empty.toml",
        needles=("[route]", "'points_m' = []", "allowed is an array of at least 2")),
    row("sim", "--fast", "--config", "@missing.toml", needles=("missing.toml",)),
    row("sim-vcu", "--interface", "bogus", needles=("--interface", "bogus")),
    # sim-vcu logs its events on stderr (stdout is its ready/stopped lines): the failed opens too
    row("sim-vcu", "--interface", "socketcan", "--channel", "nosuchcan0", "--duration", "1",
        code=1, needles=("nosuchcan0",), alone=False),
]


def _id(r: Row) -> str:
    return "-".join(a.lstrip("-@") for a in r.argv)[:60]


pytestmark = pytest.mark.usefixtures("restore_logging")


def test_every_subcommand_has_rows() -> None:
    parser = build_parser()
    (sub,) = (a for a in parser._actions if a.dest == "command")
    commands = set(sub.choices)  # type: ignore[union-attr]
    covered = {r.command for r in ROWS}
    assert commands - covered == set(), "commands without sweep rows"
    assert covered - commands == set(), "rows for commands that do not exist"


def _run(r: Row, tmp: Path, monkeypatch: pytest.MonkeyPatch,
         capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    if r.setup is not None:
        r.setup(monkeypatch, tmp)
    argv = _resolve(r.argv, tmp)
    monkeypatch.chdir(tmp)  # a command that writes a default output writes it here
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("r", [pytest.param(r, marks=r.marks, id=_id(r)) for r in ROWS])
def test_bad_input_is_refused_clearly(
    r: Row, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = _run(r, tmp_path, monkeypatch, capsys)
    assert "Traceback" not in err and "Traceback" not in out
    assert code == r.code, err
    if r.code == 0:
        return
    reasons = [line for line in err.splitlines() if line.startswith(f"augv {r.command}: error: ")]
    assert len(reasons) == 1, err
    if r.alone:  # argparse's usage may come before its error; no log line may
        others = [line for line in err.splitlines() if line not in reasons
                  and not line.startswith(("usage: ", " "))]
        assert others == [], "the error alone, with no log line before it"
    for needle in r.needles:
        assert needle in reasons[0], reasons[0]


ENTRY_POINT_ROWS = [
    ("plan", "--cost", "@random.npy", "--goal", "1,1", "--start", "0,0"),
    ("replay-serial", "@gps", "--rate", "nan"),
    ("figures", "--out", "@file"),
]


@pytest.mark.slow
@pytest.mark.parametrize("argv", ENTRY_POINT_ROWS, ids=lambda a: a[0])
def test_the_entry_point_agrees(argv: tuple[str, ...], tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "augv", *_resolve(argv, tmp_path)],
                          capture_output=True, text=True, timeout=60, check=False, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.splitlines()[-1].startswith(f"augv {argv[0]}: error: ")


def test_a_bad_link_leaves_the_users_file_alone(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """The sweep row above, with the file's content checked afterwards."""
    precious = tmp_path / "precious.txt"
    precious.write_text("precious\n")
    shutil.copy(DATA / "gps" / "bt451.log", tmp_path / "gps.log")
    code = main(["replay-serial", str(tmp_path / "gps.log"), *REPLAY, "--link", str(precious)])
    assert code == 2
    assert precious.read_text() == "precious\n" and not precious.is_symlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gps.log", "precious.txt"]
