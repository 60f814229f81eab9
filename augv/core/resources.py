"""The shipped configuration files, wherever the project is installed.

They live in the checkout's ``config/`` folder, installed as the package ``augv_config``; this
module is the one place that knows it."""

from __future__ import annotations

from importlib.resources import as_file, files
from importlib.resources.abc import Traversable
from pathlib import Path

PACKAGE = "augv_config"


def shipped(*parts: str) -> Traversable:
    """A shipped file or folder, e.g. ``shipped("augv.dbc")`` or ``shipped("scenes")``."""
    node = files(PACKAGE)
    for part in parts:
        node = node.joinpath(part)
    return node


def shipped_path(*parts: str) -> Path:
    """The same as a file-system path (the package is always installed as files: it is
    never zipped, ``pip`` unpacks wheels)."""
    with as_file(shipped(*parts)) as p:
        return Path(p)
