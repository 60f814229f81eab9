"""Generated worlds: deterministic, loadable, checked, reproducible from the file alone,
labelled by the certificate, and driven by ``augv sim --fast``."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from augv.app.cli import main
from augv.core.errors import InputError
from augv.world.generate import FAMILIES, generate, make_world
from augv.world.generate.family import COMMON, Draw, draw_gps, finish
from augv.world.generate.make import _base, setting_of
from augv.world.generate.problem import certify_scenario
from augv.world.scenario import load_scenario

pytestmark = pytest.mark.usefixtures("restore_logging")

SEED = 2
COUNT = 2


@pytest.fixture(scope="module")
def worlds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Path]]:
    """``COUNT`` worlds of every family for ``SEED``."""
    out = tmp_path_factory.mktemp("worlds")
    return {name: generate(name, COUNT, SEED, out / name) for name in FAMILIES}


def test_the_files_are_named_and_returned_in_index_order(worlds: dict[str, list[Path]]) -> None:
    for name, paths in worlds.items():
        assert [p.name for p in paths] == [f"{name}-s{SEED}-{i:04d}.toml" for i in range(COUNT)]
        assert sorted(p.name for p in paths[0].parent.iterdir()) == [p.name for p in paths]


def test_the_same_arguments_give_the_same_bytes(worlds: dict[str, list[Path]],
                                                 tmp_path: Path) -> None:
    """Again, in another folder, and world 1 alone (whatever the count, world i is the same)."""
    for name, paths in worlds.items():
        again = make_world(FAMILIES[name], SEED, 1, tmp_path).path
        assert again.read_bytes() == paths[1].read_bytes()
    other = generate("gate", 1, SEED + 1, tmp_path / "other")[0]
    assert other.read_bytes() != worlds["gate"][0].read_bytes()


def test_every_world_loads_and_passes_check_scenario(worlds: dict[str, list[Path]],
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    for paths in worlds.values():
        for p in paths:
            sc = load_scenario(p)
            assert sc.spec.expect in ("arrive", "stop")
            assert sc.name == p.stem and sc.spec.description
            assert main(["check-scenario", str(p)]) == 0
            out = capsys.readouterr().out
            assert out.count("\n") == 1 and f"{p}: ok" in out and f"expect {sc.spec.expect}" in out


def test_the_generator_table_reproduces_the_world(worlds: dict[str, list[Path]]) -> None:
    """From the file alone: its family, seed, index and attempt draw the very same parameters
    and tables again; every parameter drawn is one the family declares."""
    setting = setting_of(_base())
    for name, paths in worlds.items():
        declared = {p.name for p in FAMILIES[name].parameters} | {p.name for p in COMMON}
        for p in paths:
            table = tomllib.loads(p.read_text())
            gen = load_scenario(p).generator
            assert gen == table["generator"]  # kept as data, whole
            assert (gen["family"], gen["seed"], gen["index"]) == (name, SEED, paths.index(p))
            d = Draw(name, gen["seed"], gen["index"], gen["attempt"])
            gps = draw_gps(d)
            tables = finish(d, FAMILIES[name].sketch(d, setting))
            assert gps == table["gps"]
            for key, value in tables.items():
                assert _plain(value) == table[key], key
            assert _plain(d.params) == gen["params"]
            assert set(gen["params"]) <= declared, set(gen["params"]) - declared


def _plain(v: object) -> object:
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


def test_the_label_is_the_certificates(worlds: dict[str, list[Path]]) -> None:
    """Every world certified again from its file says what the file says; an arrival's path
    keeps the margin and is as long as recorded; both verdicts occur."""
    verdicts = set()
    for paths in worlds.values():
        for p in paths:
            sc = load_scenario(p)
            figures = sc.generator["certificate"]
            cert = certify_scenario(sc)
            assert cert.verdict == sc.spec.expect == figures["verdict"]
            assert cert.method == figures["method"]
            verdicts.add(cert.verdict)
            if cert.verdict == "arrive":
                assert figures["path_length_m"] == round(cert.path_length_m, 3)
                assert figures["min_clearance_m"] >= 0.3 - 1e-6
                assert figures["path_m"] == cert.evidence()
                assert sc.spec.time_limit_s >= 30.0 + cert.path_length_m / 1.0
            else:
                assert "path_m" not in figures
    assert verdicts == {"arrive", "stop"}


def test_dead_ends_come_both_ways(worlds: dict[str, list[Path]]) -> None:
    """The dead-end family draws worlds with and without a way (seed 2: one of each)."""
    assert {load_scenario(p).spec.expect for p in worlds["dead-end"]} == {"arrive", "stop"}


def test_a_bad_family_count_or_seed_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="allowed are gate, blocked-road, boulders, trenches, "
                                         "dead-end, road-network"):
        generate("volcano", 1, 0, tmp_path)
    with pytest.raises(InputError, match="count -1"):
        generate("gate", -1, 0, tmp_path)
    with pytest.raises(InputError, match="seed -3"):
        generate("gate", 1, -3, tmp_path)
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match=r"is not a folder|cannot be made"):
        generate("gate", 1, 0, tmp_path / "file")
    assert generate("gate", 0, 0, tmp_path / "none") == []


def test_worlds_list_names_every_family_and_parameter(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["worlds", "list"]) == 0
    out = capsys.readouterr().out
    for fam in FAMILIES.values():
        assert f"{fam.name}: {fam.description}" in out
        for par in fam.parameters:
            assert f"  {par.name}: {par.allowed}" in out
    for par in COMMON:
        assert f"  {par.name}: {par.allowed}" in out


def test_worlds_generate_writes_and_summarises(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["worlds", "generate", "trenches", "--count", "2", "--seed", "5", "--out",
                 str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and lines[0].startswith(str(tmp_path / "trenches-s5-0000.toml"))
    assert lines[2].startswith("trenches seed 5: 2 worlds: ") and "(median)" in lines[2]
    assert main(["worlds", "generate", "trenches", "--count", "1", "--seed", "5", "--out",
                 str(tmp_path / "again"), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["expect"] in ("arrive", "stop") and row["index"] == 0
    assert (tmp_path / "again" / "trenches-s5-0000.toml").read_bytes() == (
        tmp_path / "trenches-s5-0000.toml").read_bytes()


def _shortest(paths: list[Path]) -> Path:
    return min(paths, key=lambda p: load_scenario(p).spec.time_limit_s)


@pytest.mark.slow
@pytest.mark.parametrize("family", list(FAMILIES))
def test_sim_fast_drives_a_generated_world_to_its_end(family: str,
                                                      worlds: dict[str, list[Path]]) -> None:
    path = _shortest(worlds[family])
    limit = load_scenario(path).spec.time_limit_s
    proc = subprocess.run([sys.executable, "-m", "augv", "sim", "--fast", str(path), "--json"],
                          capture_output=True, text=True, timeout=900, check=False)
    assert "Traceback" not in proc.stderr
    assert proc.returncode in (0, 1), proc.stderr  # 1: the vehicle met something
    summary = json.loads(proc.stdout.splitlines()[-1])
    assert summary["scenario"] == path.stem
    assert summary["ended"] in ("arrived", "time_limit", "stuck", "collision")
    assert summary["time_s"] <= limit + 0.1
    assert (proc.returncode == 1) == (summary["collisions"] > 0)
