"""Benchmarks behind ``augv bench TARGET``.

Every module here defines ``TARGET`` (a name such as ``"planner"`` or ``"decode"``) and
``run(quick: bool, progress: Progress = silent) -> Iterator[dict]``: rows of measured figures,
each yielded as soon as it is measured and each with a ``name``; ``progress`` is told in a few
words what is about to be measured before every long step. Several modules may contribute rows
to one target. Figures are medians and ratios against peers measured in the same run; nothing
here is asserted by a test.
"""

from collections.abc import Callable
from pathlib import Path

from augv.core.errors import AugvError

Progress = Callable[[str], None]


def silent(message: str) -> None:
    """A ``progress`` that says nothing (the default)."""


def recorded_data(family: str) -> Path:
    """``tests/data/<family>`` of the checkout this package runs from. The decode benchmarks
    measure the real recordings, which belong to a checkout, not to an installed package."""
    folder = Path(__file__).resolve().parents[3] / "tests" / "data" / family
    if not folder.is_dir():
        raise AugvError(
            f"the decode benchmarks measure the recordings in tests/data/{family} of a checkout; "
            f"there is no {folder}"
        )
    return folder
