"""Pictures a reader can trust: nothing overlaps or is cut off, one colour scale for the fields
compared, a legend of exactly what is drawn, and "no path" said where there is none."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.image import AxesImage

from augv.app.views.render import ascii_map, comparison_fields, figure, summary
from augv.core.scene import ScenarioRun, list_scenarios, load_scenario, run_scenario

WALLED_IN = """
name = "the start is walled in"
diagonal = "1.4"
grow_obstacles = false
goal_cell = [12, 8]
start_cell = [0, 0]
[grid]
rows = 13
cols = 17
resolution_m = 1.0
x_min_m = 0.0
y_max_m = 8.5
[[obstacle]]
rect_cells = [2, 0, 2, 3]
[[obstacle]]
rect_cells = [0, 3, 2, 3]
"""


@pytest.fixture
def drawn() -> Iterator[Any]:
    figures: list[Any] = []

    def draw(run_: ScenarioRun) -> Any:
        fig = figure(run_, comparison_fields(run_))
        fig.canvas.draw()
        figures.append(fig)
        return fig

    yield draw
    for fig in figures:
        plt.close(fig)


def _run(name: str) -> ScenarioRun:
    return run_scenario(load_scenario(name))


def _legend_texts(fig: Any) -> list[str]:
    (legend,) = fig.legends
    return [t.get_text() for t in legend.get_texts()]


@pytest.mark.slow
@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_titles_labels_and_legend_do_not_overlap(path: Path, drawn: Any) -> None:
    fig = drawn(run_scenario(load_scenario(path)))
    renderer = fig.canvas.get_renderer()
    (legend,) = fig.legends
    boxes = {"suptitle": fig.get_suptitle() and fig._suptitle.get_window_extent(renderer),
             "legend": legend.get_window_extent(renderer)}
    for i, ax in enumerate(fig.axes):
        boxes[f"axes {i}"] = ax.get_tightbbox(renderer)  # the panel with its titles and labels
    names = list(boxes)
    for i, a in enumerate(names):
        assert fig.bbox.contains(boxes[a].x0, boxes[a].y0), f"{a} cut off"
        assert fig.bbox.contains(boxes[a].x1, boxes[a].y1), f"{a} cut off"
        for b in names[i + 1 :]:
            assert not boxes[a].overlaps(boxes[b]), f"{a} runs into {b}"


@pytest.mark.slow
@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_start_and_goal_are_never_clipped_at_the_edge(path: Path, drawn: Any) -> None:
    fig = drawn(run_scenario(load_scenario(path)))
    for ax in fig.axes[:-1]:  # the last axes is the colour bar
        markers = [line for line in ax.get_lines() if line.get_marker() in ("o", "*")]
        assert len(markers) == 2 and not any(m.get_clip_on() for m in markers)


def test_the_two_fields_of_figure_6_share_one_labelled_colour_scale(drawn: Any) -> None:
    fig = drawn(_run("fig6_7_varying_cost"))
    panels = [ax for ax in fig.axes if ax.get_title().startswith(("V (", "single FIFO"))]
    assert len(panels) == 2
    norms = {(im.norm.vmin, im.norm.vmax) for ax in panels for im in ax.get_images()}
    assert norms == {(0.0, 42.0)}, "42 is the wavefront's largest value, above the MDT's 31"
    bars = [ax for ax in fig.axes if ax not in panels and ax.get_ylabel()]
    assert [b.get_ylabel() for b in bars if "V" in b.get_ylabel()] == [
        "V: cost to the goal (cost-map units)"
    ]


def test_the_legend_lists_what_is_drawn_and_only_that(drawn: Any) -> None:
    fig6 = _legend_texts(drawn(_run("fig6_7_varying_cost")))
    assert any(t.startswith("cross-country (T = 3)") for t in fig6)
    assert any(t.startswith("terrain at road cost (T = 1)") for t in fig6)
    assert not any("trench" in t or "C-space" in t for t in fig6), "absent classes"
    assert "V panels, white: no path to the goal (V = k)" in fig6  # the wall's cells
    fig9 = _legend_texts(drawn(_run("fig9_trenches")))
    assert "crossable trench (T = 15)" in fig9
    assert "obstacle or too-wide trench (impassable)" in fig9
    assert not any(t.startswith("road") for t in fig9)


def test_figure_8_says_its_road_is_where_the_centre_may_be(drawn: Any) -> None:
    texts = _legend_texts(drawn(_run("fig8_road_side_obstacle")))
    assert ("road (T = 1): where the vehicle's centre may be, within 2 m of the centroid line"
            in texts)
    assert "road centroid line" in texts


def test_an_unreachable_start_says_no_path(tmp_path: Path, drawn: Any) -> None:
    scene = tmp_path / "walled.toml"
    scene.write_text(WALLED_IN)
    run_ = run_scenario(load_scenario(scene))
    assert not run_.result.reachable
    fig = drawn(run_)
    notes = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert notes.count("no path from the start") == 2  # on the classes and on V
    assert "path" not in _legend_texts(fig)
    assert fig.axes[0].get_title() == "cost classes and path: no path"
    assert summary(run_) == "path: none (no path from the start to the goal)"
    text = ascii_map(run_.costmap, run_.result, run_.scenario.start, run_.scenario.goal)
    assert text.splitlines()[-1] == ". cross-country  # obstacle  S start (no path)  G goal"


def test_values_are_drawn_in_cost_units(drawn: Any) -> None:
    fig = drawn(_run("fig6_7_varying_cost"))
    images = [im for ax in fig.axes for im in ax.get_images() if isinstance(im, AxesImage)]
    assert images[1].get_array().max() == 31  # the MDT field's largest value (diagonal 1)
    assert summary(_run("fig8_road_side_obstacle")) == (
        "path: 82 cells, cost 143.8 (diagonal steps 1.4 T)"
    )
