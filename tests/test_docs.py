"""The documentation stands on its own: every link inside the repository resolves, every file a
document names in backquotes exists, and nothing points outside the repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
LINK = re.compile(r"\]\(([^)#\s]+)(#[^)]*)?\)")
# a repository path in backquotes: a top-level folder of the project, then a file name
NAMED = re.compile(r"`((?:augv|drivers|config|docs|tests|tools|systemd)/[\w./-]+\.\w+)`")


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_links_resolve_inside_the_repository(doc: Path) -> None:
    text = doc.read_text()
    for target, _ in LINK.findall(text):
        if re.match(r"[a-z]+://", target):
            continue
        path = (doc.parent / target).resolve()
        assert path.is_relative_to(ROOT), f"{doc.name}: {target} leaves the repository"
        assert path.exists(), f"{doc.name}: link to {target}, which does not exist"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_named_files_exist(doc: Path) -> None:
    for name in NAMED.findall(doc.read_text()):
        if any(c in name for c in "*<>{}"):
            continue
        assert (ROOT / name).exists(), f"{doc.name} names {name}, which does not exist"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_nothing_outside_the_repository_is_cited(doc: Path) -> None:
    text = doc.read_text()
    for outside in ("DESIGN.md", "../shared", "/work/"):
        assert outside not in text, f"{doc.name} cites {outside}"


def test_the_readme_puts_each_scene_and_scenario_in_its_folder() -> None:
    """A section that names `config/scenes/` or `config/scenarios/` names files of that folder
    (the paper's scenes are in the one, the simulation's scenarios in the other)."""
    shipped = {d: {p.stem for p in (ROOT / "config" / d).glob("*.toml")}
               for d in ("scenes", "scenarios")}
    checked = 0
    for section in (ROOT / "README.md").read_text().split("\n## ")[1:]:
        folders = set(re.findall(r"`config/(scenes|scenarios)/", section))
        if len(folders) != 1:
            continue
        (folder,) = folders
        named = set(re.findall(r"`([\w-]+)`", section)) & (shipped["scenes"] | shipped["scenarios"])
        assert named, f"section {section.splitlines()[0]!r} names no {folder} file"
        assert named <= shipped[folder], (
            f"section {section.splitlines()[0]!r} puts {sorted(named - shipped[folder])} in "
            f"config/{folder}/")
        checked += 1
    assert checked >= 2


def test_one_table_of_cell_classes_is_the_cores() -> None:
    """docs/status.md's table of cell classes is the core's :class:`CellClass`, and the
    recording's ``/grid/classes`` is documented by it, not by a table of its own."""
    from augv.core.costmap import CELL_CLASS_NAMES, CellClass, Terrain

    text = (ROOT / "docs" / "status.md").read_text()
    table = text[text.index("The one table of cell classes"):]
    rows = re.findall(r"^\| (\d+) \| ([\w-]+) \|", table.split("\n\n", 2)[1], re.M)
    assert {int(k): v for k, v in rows} == CELL_CLASS_NAMES
    assert {(c.name, c.value) for c in CellClass} >= {(t.name, t.value) for t in Terrain}
    recording = (ROOT / "docs" / "recording.md").read_text()
    row = next(line for line in recording.splitlines() if line.startswith("| `/grid/classes`"))
    assert "(status.md#map)" in row and not re.search(r"\d (road|cross-country)", row)
