"""``--link``: only ever a link to a pseudo-terminal is replaced or removed, nothing else is
touched, and no temporary link is left behind, however the command ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from augv.app.cli import main
from drivers import pty
from drivers.pty import LinkRefused, PtyDevice, is_pty_link, link_slave

ROOT = Path(__file__).resolve().parent.parent
GPS_LOG = ROOT / "tests" / "data" / "gps" / "bt451.log"
QUICK = ("--no-wait", "--rate", "0", "--hold", "0")


pytestmark = pytest.mark.usefixtures("restore_logging")


def snapshot(folder: Path) -> dict[str, tuple[str, str]]:
    """Every entry of ``folder``: its kind and its content (file bytes, link target)."""
    out = {}
    for p in sorted(folder.iterdir()):
        if p.is_symlink():
            out[p.name] = ("link", os.readlink(p))
        elif p.is_dir():
            out[p.name] = ("dir", ",".join(sorted(c.name for c in p.iterdir())))
        elif p.is_fifo():  # reading it would wait for a writer
            out[p.name] = ("fifo", "")
        else:
            out[p.name] = ("file", p.read_bytes().hex())
    return out


def _regular(p: Path) -> None:
    p.write_text("precious\n")


def _directory(p: Path) -> None:
    p.mkdir()
    (p / "inside.txt").write_text("kept\n")


def _link_to_file(p: Path) -> None:
    (p.parent / "target.txt").write_text("the target\n")
    p.symlink_to(p.parent / "target.txt")


def _link_to_dir(p: Path) -> None:
    (p.parent / "target_dir").mkdir()
    p.symlink_to(p.parent / "target_dir")


def _dangling_elsewhere(p: Path) -> None:
    p.symlink_to("/nonexistent/elsewhere")


def _fifo(p: Path) -> None:
    os.mkfifo(p)


NOT_OURS: dict[str, Callable[[Path], None]] = {
    "regular file": _regular,
    "directory": _directory,
    "link to a file": _link_to_file,
    "link to a directory": _link_to_dir,
    "link elsewhere": _dangling_elsewhere,
    "fifo": _fifo,
}


@pytest.mark.parametrize("kind", NOT_OURS)
def test_link_slave_refuses_whatever_is_not_a_pty_link(kind: str, tmp_path: Path) -> None:
    link = tmp_path / "gps"
    NOT_OURS[kind](link)
    before = snapshot(tmp_path)
    with pytest.raises(LinkRefused, match="refusing to replace it"):
        link_slave("/dev/pts/7", link)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("kind", NOT_OURS)
def test_the_command_refuses_it_too_and_exits_2(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    link = tmp_path / "gps"
    NOT_OURS[kind](link)
    before = snapshot(tmp_path)
    assert main(["replay-serial", str(GPS_LOG), *QUICK, "--link", str(link)]) == 2
    assert f"--link {link}" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


@pytest.mark.slow
def test_the_data_loss_of_the_issue_cannot_happen(tmp_path: Path) -> None:
    """``echo precious > f; augv replay-serial LOG --link f --no-wait --rate 0 --hold 0``"""
    f = tmp_path / "f"
    f.write_text("precious\n")
    proc = subprocess.run(
        [sys.executable, "-m", "augv", "replay-serial", str(GPS_LOG), "--link", str(f), *QUICK],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f.read_text() == "precious\n" and not f.is_symlink()
    assert [p.name for p in tmp_path.iterdir()] == ["f"]


def test_an_old_pty_link_is_replaced_and_nothing_else_appears(tmp_path: Path) -> None:
    link = tmp_path / "gps"
    link.symlink_to("/dev/pts/999")  # left dangling by an earlier run
    link_slave("/dev/pts/998", link)
    assert os.readlink(link) == "/dev/pts/998"
    assert [p.name for p in tmp_path.iterdir()] == ["gps"]
    assert is_pty_link(link) and not is_pty_link(tmp_path / "absent")


def test_a_missing_folder_creates_nothing(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        PtyDevice(link=tmp_path / "no_such_dir" / "gps")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_rename_leaves_no_temporary_link(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    link = tmp_path / "gps"
    link.symlink_to("/dev/pts/999")

    def fail(src: object, dst: object) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(pty.os, "replace", fail)
    with pytest.raises(OSError, match="Input/output"):
        link_slave("/dev/pts/998", link)
    assert snapshot(tmp_path) == {"gps": ("link", "/dev/pts/999")}


def test_remove_link_spares_what_took_its_place(tmp_path: Path) -> None:
    link = tmp_path / "gps"
    dev = PtyDevice(link=link)
    try:
        assert os.readlink(link) == dev.slave_path
        link.unlink()
        link.write_text("a user's file, made while the device ran\n")
        assert dev.remove_link() is False
        assert link.read_text().startswith("a user's file")
    finally:
        dev.close()
    newer = PtyDevice(link=tmp_path / "gps2")
    older_path = newer.slave_path
    newest = PtyDevice(link=tmp_path / "gps2")  # plugged back in: the link moves on
    try:
        assert newer.remove_link() is False, "the link is the newer device's now"
        assert os.readlink(tmp_path / "gps2") == newest.slave_path != older_path
        assert newest.remove_link() is True and not (tmp_path / "gps2").exists()
    finally:
        newer.close()
        newest.close()


def _start_replay(link: Path, *extra: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "augv", "replay-serial", str(GPS_LOG), "--link", str(link),
         "--no-wait", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert proc.stdout is not None
    first = proc.stdout.readline()  # printed once the pty and its link exist
    assert "serving" in first and str(link) in first, proc.stderr.read() if proc.stderr else ""
    return proc


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_stopped_replay_removes_its_link_and_nothing_else(
    sig: signal.Signals, code: int, tmp_path: Path
) -> None:
    (tmp_path / "neighbour.txt").write_text("kept\n")
    link = tmp_path / "gps"
    proc = _start_replay(link, "--rate", "1")  # 19 cycles at 1 Hz: still running when stopped
    try:
        assert is_pty_link(link)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == code, err
    assert "Traceback" not in err
    assert snapshot(tmp_path) == {"neighbour.txt": ("file", b"kept\n".hex())}


@pytest.mark.slow
def test_a_file_put_at_the_link_during_the_replay_survives_its_end(tmp_path: Path) -> None:
    link = tmp_path / "gps"
    proc = _start_replay(link, "--rate", "0", "--hold", "2")
    try:
        replacement = tmp_path / "new.txt"
        replacement.write_text("written while the replay ran\n")
        os.replace(replacement, link)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 0, err
    assert link.read_text() == "written while the replay ran\n"
    assert [p.name for p in tmp_path.iterdir()] == ["gps"]


@pytest.mark.slow
def test_a_finished_replay_leaves_the_folder_as_it_found_it(tmp_path: Path) -> None:
    link = tmp_path / "gps"
    link.symlink_to("/dev/pts/999")  # an earlier run's link: replaced, then removed
    proc = subprocess.run(
        [sys.executable, "-m", "augv", "replay-serial", str(GPS_LOG), "--link", str(link), *QUICK],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert list(tmp_path.iterdir()) == []
