"""What a command writes (``augv/app/files.py``): nothing overwritten or deleted without
``--force``, an output never one of the inputs, an output opened only once it is wanted, no
folder made for a socket, and a run's temporary entries gone when it ends."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from augv.app import files
from augv.app.cli import main
from augv.core.errors import InputError

pytestmark = pytest.mark.usefixtures("restore_logging")


def test_an_existing_output_is_refused_unless_forced(tmp_path: Path) -> None:
    out = tmp_path / "v.npy"
    out.write_bytes(b"kept")
    with pytest.raises(InputError, match=r"--values-out .*v\.npy: exists; give --force"):
        files.write_output(out, b"new", "--values-out")
    assert out.read_bytes() == b"kept"
    files.write_output(out, b"new", "--values-out", force=True)
    assert out.read_bytes() == b"new"


def test_a_dangling_link_counts_as_an_existing_output(tmp_path: Path) -> None:
    out = tmp_path / "out.json"
    out.symlink_to(tmp_path / "nowhere")
    with pytest.raises(InputError, match="exists"):
        files.check_output(out, "--path-out")


def test_a_device_is_written_through_without_force() -> None:
    files.write_output("/dev/null", b"x", "--path-out")  # not a file anything is lost from


def test_an_output_that_is_an_input_is_refused_even_forced(tmp_path: Path) -> None:
    cost = tmp_path / "cost.npy"
    cost.write_bytes(b"input")
    (tmp_path / "alias.npy").symlink_to(cost)
    for out in (cost, tmp_path / "alias.npy", tmp_path / "." / "cost.npy"):
        with pytest.raises(InputError, match=r"is the input --cost .*cost\.npy itself"):
            files.check_output(out, "--values-out", force=True, inputs=[("--cost", cost)])
    assert cost.read_bytes() == b"input"
    files.check_output(tmp_path / "v.npy", "--values-out", inputs=[("--cost", cost),
                                                                   ("--config", None)])


def test_open_output_does_not_truncate_a_file_that_appeared_after_the_check(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "rec.mcap"
    real = files.check_output

    def check_then_someone_writes(*a: Any, **kw: Any) -> Path:
        p = real(*a, **kw)
        out.write_bytes(b"someone else's")
        return p

    monkeypatch.setattr(files, "check_output", check_then_someone_writes)
    with pytest.raises(InputError, match="exists"):
        files.open_output(out, "--out")
    assert out.read_bytes() == b"someone else's"


def test_an_output_folder_holding_an_earlier_run_is_refused_naming_what(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "augv.toml").write_text("earlier\n")
    (run / "notes.txt").write_text("the user's\n")
    names = ["augv.toml", "run.mcap", "summary.json"]
    with pytest.raises(InputError) as err:
        files.output_dir(run, "--out", writes=names)
    assert str(err.value) == (f"--out {run}: holds augv.toml of an earlier run; give --force to "
                              "replace them, or another folder")
    assert files.output_dir(run, "--out", writes=["summary.json"]) == run  # nothing in the way
    assert files.output_dir(run, "--out", force=True, writes=names) == run
    assert (run / "augv.toml").read_text() == "earlier\n"  # forced: replaced by the run, later
    assert (run / "notes.txt").read_text() == "the user's\n"
    made = files.output_dir(tmp_path / "a" / "b", "--out", writes=names)
    assert made.is_dir()


def test_figures_twice_in_one_folder_is_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "figures"
    out.mkdir()
    (out / "fig8_road_side_obstacle.png").write_bytes(b"an earlier picture")
    assert main(["figures", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "fig8_road_side_obstacle.png of an earlier run" in err and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == ["fig8_road_side_obstacle.png"]


def test_no_folder_is_made_for_a_socket_path(tmp_path: Path) -> None:
    path = tmp_path / "nonexist" / "dir" / "s.sock"
    with pytest.raises(InputError) as err:
        files.check_socket_folder(path, "--status-socket")
    assert f"the folder {path.parent} does not exist" in str(err.value)
    assert not (tmp_path / "nonexist").exists()
    assert files.check_socket_folder(tmp_path / "s.sock", "--status-socket") == tmp_path / "s.sock"


def test_the_status_server_makes_no_folder_for_a_path_given(tmp_path: Path, run: Any) -> None:
    from augv.app.vehicle.status.server import StatusServer
    from augv.core.errors import AugvError

    async def body() -> None:
        server = StatusServer(tmp_path / "nonexist" / "s.sock")
        with pytest.raises(AugvError, match="nonexist does not exist"):
            await server.start()
        await server.close()

    run(body())
    assert os.listdir(tmp_path) == []


def test_the_simulated_devices_leave_no_link_behind(tmp_path: Path, run: Any) -> None:
    """Their links point at /dev/pts/N, which the kernel gives to another process next."""
    from augv.app.sim.devices import open_ground_devices
    from drivers.sim.gps import stationary

    async def drive(folder: Path) -> list[str]:
        devices = open_ground_devices(folder, stationary(1.3, 103.8))
        await devices.start()
        try:
            made = sorted(p.name for p in folder.iterdir() if p.is_symlink())
            assert all(os.readlink(folder / n).startswith("/dev/pts/") for n in made)
        finally:
            await devices.stop()
        return made

    sim = tmp_path / "run" / "sim"
    sim.parent.mkdir()
    assert run(drive(sim)) == ["gps", "lms2xx-front"]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["run"]  # the folder made is gone
    # a folder that was there stays, with what else is in it
    sim.mkdir()
    (sim / "notes.txt").write_text("kept\n")
    run(drive(sim))
    assert sorted(p.name for p in sim.iterdir()) == ["notes.txt"]
