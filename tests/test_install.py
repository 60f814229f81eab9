"""The project as it is installed on a vehicle: a wheel, not an editable checkout.

The wheel is built from this checkout and installed, without its dependencies, into a fresh
virtual environment that borrows the test environment's third-party packages through a path
entry (their ``.pth`` files are not processed there, so this checkout's editable install stays
invisible). The commands then run from a directory outside the checkout and must find the
shipped configuration, the DBC and the scenes inside the installed package."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest
from setuptools import find_packages

ROOT = Path(__file__).resolve().parent.parent


def _run(cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{cmd}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


def test_the_package_list_is_whole() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(project["tool"]["setuptools"]["packages"])
    data = {"augv_config", "augv_config.scenarios", "augv_config.scenes"}
    found = set(find_packages(str(ROOT), include=["augv*", "drivers*"])) | data
    assert listed == found


@pytest.mark.slow
def test_installed_wheel_runs_outside_the_checkout(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    # built from a copy: an in-tree build would leave build/ and *.egg-info in the checkout
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", ".numba_cache", "out", "__pycache__",
        ".hypothesis", ".pytest_cache", ".ruff_cache",
    ))
    wheels = tmp_path / "wheels"
    built = _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "--no-index", "-q", "-w", str(wheels), str(src)],
        tmp_path, env,
    )
    # a quiet build: setuptools names every data folder missing from the package list
    assert "absent from the `packages`" not in built.stderr + built.stdout
    (wheel,) = wheels.glob("augv-*.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, env)
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps",
          "--no-index", "-q", str(wheel)], tmp_path, env)
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                     tmp_path, env).stdout.strip())
    (site / "test-deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = _run([str(py), "-c", "import augv, augv_config, drivers; "
                  "print(augv.__file__, augv_config.__file__, drivers.__file__)"], work, env)
    for path in where.stdout.split():
        assert Path(path).is_relative_to(site), path  # the installed copy, not this checkout
    augv = str(venv / "bin" / "augv")
    out = _run([augv, "check-config"], work, env).stdout
    assert "ok (grid 75x75" in out and str(site) in out  # the shipped file, found in the package
    out = _run([augv, "render", "fig8_road_side_obstacle", "--ascii"], work, env).stdout
    assert "S" in out and "G" in out
    shutil.copy(ROOT / "tests" / "data" / "can" / "candump_line.log", work / "bus.log")
    out = _run([augv, "can-decode", "bus.log"], work, env).stdout
    assert "NAV_Command" in out
