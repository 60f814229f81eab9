"""The frame step is pure in fact: nothing it was given and nothing it handed out changes later.

Each frame's inputs and record are copied deeply as the step returns them; later frames run
(where the state's buffers, the planners' buffers and the cost map are reused and changed); then
every array of every earlier input and record is compared with its copy element by element. A
record that shares a buffer with the state (a path that is a view of the planner's cells, a cost
map the path-hold penalty was added to in place) fails here."""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from augv.core import frame as frame_module
from augv.core.frame import step
from tests.frame_world import Loop
from tests.fusion_world import Box, World


def _leaves(obj: Any, where: str = "") -> Iterator[tuple[str, Any]]:
    """Every leaf value of a tree of dataclasses, mappings, sequences and arrays, by path."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from _leaves(getattr(obj, f.name), f"{where}.{f.name}")
    elif isinstance(obj, dict):
        for k in sorted(obj, key=str):
            yield from _leaves(obj[k], f"{where}[{k!r}]")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{where}[{i}]")
    else:
        yield where, obj


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                and a.shape == b.shape and a.dtype == b.dtype
                and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f")))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True  # NaN
    return bool(a == b)


def _differences(kept: Any, now: Any) -> list[str]:
    before = dict(_leaves(kept))
    after = dict(_leaves(now))
    assert before.keys() == after.keys()
    return [k for k in before if not _same(before[k], after[k])]


def test_no_input_or_record_changes_after_the_step() -> None:
    # a box ahead to be driven round: goals are held, paths kept to (the path-hold penalty),
    # the start leaves the margin, the memory and the planners' buffers are reused
    loop = Loop(World(boxes=[Box(20.0, 21.0, -1.5, 2.5, 1.5), Box(34.0, 36.0, 1.0, 4.0, 1.5)]),
                route=[(0.0, 0.0), (80.0, 0.0)])
    kept: list[tuple[Any, Any, Any, Any]] = []
    for _ in range(60):
        inputs = loop.inputs()
        before = copy.deepcopy(inputs)
        command, loop.state, record = step(inputs, loop.state, loop.cfg)
        assert not _differences(before, inputs), "the step changed its own inputs"
        kept.append((inputs, copy.deepcopy(inputs), record, copy.deepcopy(record)))
        loop.records.append(record)
        loop.plant(command, 0.1)
        loop.t += 0.1
    held = [r for r in loop.records if r.path.size and r.goal is not None]
    assert len(held) > 30, "the scene must plan paths for the check to mean anything"
    for i, (inputs, inputs_copy, record, record_copy) in enumerate(kept):
        assert not _differences(inputs_copy, inputs), f"frame {i}: an input changed later"
        changed = _differences(record_copy, record)
        assert not changed, f"frame {i}: the record changed later: {changed[:5]}"


def test_the_recorded_cost_map_is_the_one_built(monkeypatch: pytest.MonkeyPatch) -> None:
    """The penalties of one plan (the path hold, a start leaving its margin) go on the planner's
    copy: the record shows the cost map as the builder made it, in every frame."""
    built: list[np.ndarray] = []
    real = frame_module.build_cost_map

    def build(*args: Any, **kwargs: Any) -> Any:
        cm = real(*args, **kwargs)
        built.append(cm.cost.copy())
        return cm

    monkeypatch.setattr(frame_module, "build_cost_map", build)
    loop = Loop(World(boxes=[Box(20.0, 21.0, -1.5, 2.5, 1.5), Box(34.0, 36.0, 1.0, 4.0, 1.5)]),
                route=[(0.0, 0.0), (80.0, 0.0)])
    loop.run(60)
    assert len(built) == len(loop.records)
    held = 0
    for i, (cost, record) in enumerate(zip(built, loop.records, strict=True)):
        assert np.array_equal(cost, record.costmap.cost), f"frame {i}: the cost map was changed"
        held += record.goal is not None and record.path.size > 0
    assert held > 30
