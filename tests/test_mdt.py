"""Both MDT implementations against independent oracles, on random and adversarial grids."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from augv.core import mdt
from augv.core.errors import InputError
from augv.core.planner import IMPASSABLE, UNREACHABLE, Planner, plan, validate_costs
from tests.oracles import csgraph_field, mcp_field

IMPLS = ("fast", "reference")
STEP = {"1": (1, 1), "1.4": (10, 14)}


def as_expected(field: np.ndarray) -> np.ndarray:
    out = np.where(np.isfinite(field), field, UNREACHABLE)
    return out.astype(np.int64)


def check_path(cost: np.ndarray, values: np.ndarray, cells: np.ndarray, goal, diagonal) -> None:
    straight, diag = STEP[diagonal]
    assert tuple(cells[-1]) == tuple(goal)
    total = 0
    for (r0, c0), (r1, c1) in itertools.pairwise(cells):
        dr, dc = abs(r1 - r0), abs(c1 - c0)
        assert max(dr, dc) == 1, "path steps must join 8-neighbours"
        w = diag if dr and dc else straight
        assert cost[r1, c1] < IMPASSABLE
        assert values[r1, c1] == values[r0, c0] - w * cost[r0, c0]
        total += w * cost[r0, c0]
    assert total == values[tuple(cells[0])]


@st.composite
def grids(draw, max_side: int = 40):
    rows = draw(st.integers(1, max_side))
    cols = draw(st.integers(1, max_side))
    kind = draw(st.sampled_from(["mixed", "equal", "blocked", "islands", "sparse"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if kind == "equal":
        cost = np.full((rows, cols), draw(st.sampled_from([1, 3, 5, 15])), dtype=np.int32)
    elif kind == "blocked":
        cost = np.full((rows, cols), IMPASSABLE, dtype=np.int32)
    else:
        cost = rng.choice(np.array([1, 3, 5, 15], dtype=np.int32), size=(rows, cols))
        p = {"mixed": 0.2, "islands": 0.35, "sparse": 0.05}[kind]
        cost[rng.random((rows, cols)) < p] = IMPASSABLE
        if kind == "islands" and rows > 4 and cols > 4:
            r, c = rows // 2, cols // 2
            cost[r - 2 : r + 3, c - 2 : c + 3] = IMPASSABLE
            cost[r - 1 : r + 2, c - 1 : c + 2] = 3  # an enclosed, unreachable pocket
    corner = draw(st.booleans())
    if corner:
        goal = (draw(st.sampled_from([0, rows - 1])), draw(st.sampled_from([0, cols - 1])))
    else:
        goal = (draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1)))
    if cost[goal] >= IMPASSABLE:
        cost[goal] = draw(st.sampled_from([1, 3]))
    start = (draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1)))
    return cost, goal, start


@pytest.mark.parametrize("impl", IMPLS)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=grids())
def test_unit_diagonal_matches_mcp_and_csgraph(impl: str, case) -> None:
    cost, goal, start = case
    result = plan(cost, goal, start, diagonal="1", implementation=impl)
    np.testing.assert_array_equal(result.values, as_expected(mcp_field(cost, goal)))
    np.testing.assert_array_equal(result.values, as_expected(csgraph_field(cost, goal, "1")))
    if result.reachable:
        check_path(cost, result.values, result.cells, goal, "1")
        assert result.cost == result.values[start]
    else:
        assert result.values[start] == UNREACHABLE and len(result.cells) == 0


@pytest.mark.parametrize("impl", IMPLS)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=grids())
def test_scaled_diagonal_matches_csgraph(impl: str, case) -> None:
    cost, goal, start = case
    result = plan(cost, goal, start, diagonal="1.4", implementation=impl)
    np.testing.assert_array_equal(result.values, as_expected(csgraph_field(cost, goal, "1.4")))
    if result.reachable:
        check_path(cost, result.values, result.cells, goal, "1.4")
        assert result.cost == result.values[start]


@pytest.mark.slow
@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("diagonal", ["1", "1.4"])
@pytest.mark.parametrize("side", [1, 2, 75, 150, 300])
def test_large_and_degenerate_grids(impl: str, diagonal: str, side: int) -> None:
    rng = np.random.default_rng(side)
    cost = rng.choice(np.array([1, 3, 5, 15], dtype=np.int32), size=(side, side))
    cost[rng.random((side, side)) < 0.2] = IMPASSABLE
    goal = (side - 1, side // 2)
    cost[goal] = 1
    start = (0, side // 2)
    cost[start] = 3
    result = plan(cost, goal, start, diagonal=diagonal, implementation=impl)
    expected = csgraph_field(cost, goal, diagonal)
    np.testing.assert_array_equal(result.values, as_expected(expected))
    if diagonal == "1":
        np.testing.assert_array_equal(result.values, as_expected(mcp_field(cost, goal)))
    if result.reachable:
        check_path(cost, result.values, result.cells, goal, diagonal)


def test_planner_buffers_are_reused_across_frames() -> None:
    rng = np.random.default_rng(7)
    planner = Planner((30, 30), diagonal="1.4")
    field_buffer = planner.padded_values().ctypes.data
    for _ in range(20):
        cost = rng.choice(np.array([1, 3, 5, IMPASSABLE], dtype=np.int32), size=(30, 30))
        goal = tuple(int(x) for x in rng.integers(0, 30, size=2))
        start = tuple(int(x) for x in rng.integers(0, 30, size=2))
        cost[goal] = 1
        planner.solve(cost, goal, start)
        # the same memory holds every frame's field: nothing was allocated for it
        assert planner.padded_values().ctypes.data == field_buffer
        np.testing.assert_array_equal(
            planner.values(), as_expected(csgraph_field(cost, goal, "1.4"))
        )
        if len(planner.last_path()):
            check_path(cost, planner.values(), planner.last_path(), goal, "1.4")


def test_everything_blocked_but_goal() -> None:
    cost = np.full((9, 9), IMPASSABLE, dtype=np.int32)
    cost[4, 4] = 3
    for impl in IMPLS:
        r = plan(cost, (4, 4), (0, 0), implementation=impl)
        assert not r.reachable and r.cost == UNREACHABLE and r.cells.shape == (0, 2)
        assert r.values[4, 4] == 0 and (r.values == UNREACHABLE).sum() == 80


def test_start_equals_goal() -> None:
    r = plan(np.full((3, 3), 3), (1, 1), (1, 1))
    assert r.reachable and r.cost == 0 and r.cells.tolist() == [[1, 1]]


@pytest.mark.parametrize(
    ("cost", "match"),
    [
        (np.full((4, 4), 3.5), "non-integral"),
        (np.array([[1.0, np.nan], [1.0, 1.0]]), "NaN"),
        (np.array([[1, -2], [1, 1]]), "-2"),
        (np.array([[1, 0], [1, 1]]), ">= 1"),
        (np.full((4,), 3), "2-D"),
        (np.zeros((0, 4)), "non-empty"),
        (np.full((2, 2), "a"), "dtype"),
        (np.full((2, 2), True), "dtype"),
    ],
)
def test_bad_cost_arrays_are_clear_errors(cost: np.ndarray, match: str) -> None:
    with pytest.raises(InputError, match=match):
        validate_costs(cost)


def test_bad_goals_and_starts() -> None:
    cost = np.full((5, 5), 3, dtype=np.int32)
    cost[2, 2] = IMPASSABLE
    with pytest.raises(InputError, match="outside the grid"):
        plan(cost, (5, 0), (0, 0))
    with pytest.raises(InputError, match="outside the grid"):
        plan(cost, (0, -1), (0, 0))
    with pytest.raises(InputError, match="impassable"):
        plan(cost, (2, 2), (0, 0))
    with pytest.raises(InputError, match="outside the grid"):
        plan(cost, (0, 0), (9, 9))
    blocked_start = plan(cost, (0, 0), (2, 2))
    assert not blocked_start.reachable


def test_values_beyond_k_are_refused_not_wrapped() -> None:
    cost = np.full((1, 60), 50, dtype=np.int32)
    with pytest.raises(InputError, match="unreachable"):
        plan(cost, (0, 0), (0, 59), diagonal="1.4", unreachable=10000)


@pytest.mark.slow
@pytest.mark.parametrize("impl", IMPLS)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=grids(max_side=300), diagonal=st.sampled_from(["1", "1.4"]))
def test_grids_up_to_300_match_csgraph(impl: str, case, diagonal: str) -> None:
    cost, goal, start = case
    result = plan(cost, goal, start, diagonal=diagonal, implementation=impl)
    np.testing.assert_array_equal(result.values, as_expected(csgraph_field(cost, goal, diagonal)))
    if result.reachable:
        check_path(cost, result.values, result.cells, goal, diagonal)


def test_costs_beyond_the_first_bucket_allocation_are_planned_exactly() -> None:
    rng = np.random.default_rng(11)
    cost = rng.choice(np.array([1, 40, 900, 5000], dtype=np.int32), size=(40, 40))
    cost[rng.random((40, 40)) < 0.2] = IMPASSABLE
    cost[39, 20] = 1
    planner = Planner(cost.shape, diagonal="1.4", unreachable=10**8)
    oracle = csgraph_field(cost, (39, 20), "1.4")
    expected = np.where(np.isfinite(oracle), oracle, 10**8).astype(np.int64)
    for _ in range(2):  # the second call reuses the grown buffers
        planner.solve(cost, (39, 20), (0, 20))
        np.testing.assert_array_equal(planner.values(), expected)


@pytest.mark.parametrize("impl", IMPLS)
def test_costs_below_one_reaching_the_planner_are_refused(impl: str) -> None:
    planner = Planner((6, 6), implementation=impl)
    for bad in (0, -4):
        cost = np.full((6, 6), 3, dtype=np.int32)
        cost[2, :] = bad
        with pytest.raises(InputError, match="below 1"):
            planner.solve(cost, (5, 5), (0, 0))


def test_thresholds_that_do_not_fit_the_packed_cells_are_refused() -> None:
    cost = np.array([[1, 3_000_000_000], [1, 1]])
    with pytest.raises(InputError, match="impassable must be"):
        plan(cost, (0, 0), (1, 1), impassable=5_000_000_000)
    with pytest.raises(InputError, match="unreachable must be"):
        Planner((2, 2), impassable=9999, unreachable=2**31)


def test_huge_passable_costs_are_refused_before_any_allocation() -> None:
    cost = np.array([[1, 2**29], [1, 1]])
    with pytest.raises(InputError, match="too large"):
        plan(cost, (0, 0), (1, 1), impassable=2**30 - 1, unreachable=2**30)


@pytest.mark.parametrize("diagonal", ["1", "1.4"])
def test_a_front_deeper_than_the_buckets_grows_them_and_stays_exact(diagonal: str) -> None:
    # A real grid's front fits the first allocation; start from buckets two cells deep so that
    # every deepening step runs, each one re-planning from scratch.
    cost, goal, start = np.full((60, 60), 3, dtype=np.int32), (31, 30), (0, 0)
    cost[10:50:4, 5:55] = IMPASSABLE
    planner = Planner(cost.shape, diagonal=diagonal)
    kernels = planner._kernels
    kernels._buckets(kernels.top.shape[0], 2)
    planner.solve(cost, goal, start)
    assert kernels.bucket.shape[1] > 2
    expected = as_expected(csgraph_field(cost, goal, diagonal))
    np.testing.assert_array_equal(planner.values(), expected)
    check_path(cost, planner.values(), planner.last_path(), goal, diagonal)


@pytest.mark.parametrize("diagonal", ["1", "1.4"])
def test_bucket_memory_stays_bounded_however_costly_the_grid(diagonal: str) -> None:
    rng = np.random.default_rng(5)
    cost = rng.choice(np.array([1, 3, 9000], dtype=np.int32), size=(75, 75))
    planner = Planner(cost.shape, diagonal=diagonal, unreachable=2**30)
    planner.solve(cost, (74, 37), (0, 0))
    assert planner.bucket_bytes <= 4 * mdt.BUCKET_ENTRIES
    expected = np.where(np.isfinite(f := csgraph_field(cost, (74, 37), diagonal)), f, 2**30)
    np.testing.assert_array_equal(planner.values(), expected.astype(np.int64))
    check_path(cost, planner.values(), planner.last_path(), (74, 37), diagonal)


def test_a_front_too_deep_for_bounded_buckets_is_planned_by_the_reference_kernels() -> None:
    # 9,001 buckets leave 465 cells of depth each within the memory bound; the unit-cost ring of
    # 8r cells around the goal outgrows that, so this frame runs the reference kernels instead.
    cost = np.full((200, 200), 1, dtype=np.int32)
    cost[0, 0] = 9000
    planner = Planner(cost.shape, diagonal="1", unreachable=2**30)
    assert (planner.last_kernels, planner.fallbacks) == ("", 0)
    planner.solve(cost, (100, 100), (0, 1))
    assert planner.last_kernels == "reference" and planner.fallbacks == 1
    assert planner.bucket_bytes <= 4 * mdt.BUCKET_ENTRIES
    expected = np.where(np.isfinite(f := csgraph_field(cost, (100, 100), "1")), f, 2**30)
    np.testing.assert_array_equal(planner.values(), expected.astype(np.int64))
    check_path(cost, planner.values(), planner.last_path(), (100, 100), "1")


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize(
    ("dtype", "wall"),
    [(np.int64, 2**32 + 1), (np.uint32, 2**32 - 1), (np.float64, np.inf), (np.float64, 1e10)],
)
def test_walls_of_any_dtype_stay_walls(impl: str, dtype, wall) -> None:
    # solve() takes int32 in the frame loop, but a wider wall value must never wrap into a road
    cost = np.full((7, 5), 1, dtype=dtype)
    cost[:6, 2] = wall
    planner = Planner(cost.shape, diagonal="1", implementation=impl)
    v = planner.solve(cost, (0, 4), (0, 0))
    cells = planner.last_path()
    assert v == 12 and all(c != 2 or r == 6 for r, c in cells.tolist())  # around the wall


@pytest.mark.parametrize("impl", IMPLS)
def test_a_field_without_a_start_leaves_no_stale_path(impl: str) -> None:
    cost = np.full((4, 4), 1, dtype=np.int32)
    planner = Planner(cost.shape, diagonal="1", implementation=impl)
    planner.solve(cost, (3, 3), (0, 0))
    assert planner.solve(cost, (0, 3)) == 0
    assert planner.last_path().shape == (0, 2)
    assert planner.value_at((3, 0)) == 3
    planner.solve(cost, (0, 3), (3, 0))
    assert planner.last_path().tolist() == [[3, 0], [2, 1], [1, 2], [0, 3]]


@pytest.mark.parametrize("impl", IMPLS)
def test_a_refused_frame_leaves_no_field_behind(impl: str) -> None:
    cost = np.full((4, 4), 3, dtype=np.int32)
    planner = Planner(cost.shape, diagonal="1", implementation=impl)
    planner.solve(cost, (3, 3), (0, 0))
    bad = cost.copy()
    bad[1, 1] = 0
    with pytest.raises(InputError, match="below 1"):
        planner.solve(bad, (3, 3), (0, 0))
    assert (planner.values() == UNREACHABLE).all() and planner.last_path().shape == (0, 2)
    assert planner.result().cells.shape == (0, 2) and not planner.result().reachable
    assert planner.solve(cost, (3, 3), (0, 0)) == 9  # the next good frame plans as before


@pytest.mark.parametrize("diagonal", ["1", "1.4"])
def test_too_many_buckets_for_the_memory_bound_go_to_the_reference_kernels(diagonal: str) -> None:
    cost = np.array([[1, 10_000_000, 1]], dtype=np.int32)  # 1e7 or 7e7 buckets: never allocated
    kw = {"diagonal": diagonal, "impassable": 2**30 - 1, "unreachable": 2**30}
    planner = Planner(cost.shape, **kw)
    v = planner.solve(cost, (0, 0), (0, 2))
    assert planner.bucket_bytes <= 4 * mdt.BUCKET_ENTRIES
    assert planner.last_kernels == "reference" and planner.fallbacks == 1
    reference = Planner(cost.shape, implementation="reference", **kw)
    assert v == reference.solve(cost, (0, 0), (0, 2)) == planner.scale * 10_000_001
    np.testing.assert_array_equal(planner.values(), reference.values())


def test_a_start_off_the_grid_refuses_the_frame_too() -> None:
    planner = Planner((4, 4), diagonal="1")
    planner.solve(np.full((4, 4), 3, dtype=np.int32), (3, 3), (0, 0))
    with pytest.raises(InputError, match="outside the grid"):
        planner.solve(np.full((4, 4), 3, dtype=np.int32), (3, 3), (9, 0))
    assert (planner.values() == UNREACHABLE).all() and planner.last_path().shape == (0, 2)


def test_an_ordinary_frame_runs_the_fast_kernels() -> None:
    planner = Planner((75, 75), diagonal="1.4")
    planner.solve(np.full((75, 75), 3, dtype=np.int32), (74, 37), (0, 37))
    assert planner.last_kernels == "fast" and planner.fallbacks == 0
    reference = Planner((75, 75), implementation="reference")
    reference.solve(np.full((75, 75), 3, dtype=np.int32), (74, 37), (0, 37))
    assert reference.last_kernels == "reference" and reference.bucket_bytes == 0
    assert reference.fallbacks == 0, "a reference planner falls back from nothing"


# Worked out by hand: T = 1 everywhere but 5 in the middle, goal in the corner (0, 0). A step
# into a cell from a neighbour costs that cell's T, times 1, or 10 straight / 14 diagonal.
HAND_COST = np.array([[1, 1, 1], [1, 5, 1], [1, 1, 1]], dtype=np.int32)
HAND_VALUES = {
    "1": [[0, 1, 2], [1, 5, 2], [2, 2, 3]],
    # (1, 1): straight onto (0, 1), 10 * 5 + 10 (diagonally onto the goal: 14 * 5 = 70);
    # (1, 2): diagonally onto (0, 1), 14 + 10; (2, 2): straight onto (1, 2), 10 + 24
    "1.4": [[0, 10, 20], [10, 60, 24], [20, 24, 34]],
}


@pytest.mark.parametrize("diagonal", ["1", "1.4"])
@pytest.mark.parametrize("impl", IMPLS)
def test_the_planner_and_the_oracles_on_a_grid_worked_by_hand(impl: str, diagonal: str) -> None:
    expected = np.array(HAND_VALUES[diagonal])
    np.testing.assert_array_equal(csgraph_field(HAND_COST, (0, 0), diagonal), expected)
    if diagonal == "1":
        np.testing.assert_array_equal(mcp_field(HAND_COST, (0, 0)), expected)
    result = plan(HAND_COST, (0, 0), (2, 2), diagonal=diagonal, implementation=impl)
    np.testing.assert_array_equal(result.values, expected)
    assert result.cost == expected[2, 2]


# Every dtype a cost map comes in, with the walls each can hold: a dtype too narrow for 9999
# marks them with its largest value; the value below it is an ordinary (dear) cost.
WALLS = {
    np.uint8: (255, 254),
    np.int8: (127, 126),
    np.int16: (9999, 200),
    np.uint16: (65535, 9998),
    np.int64: (2**40, 9998),
    np.float32: (1e9, 9998.0),
}


@st.composite
def typed_grids(draw):
    dtype = draw(st.sampled_from(list(WALLS)))
    wall, dear = WALLS[dtype]
    rows, cols = draw(st.integers(1, 25)), draw(st.integers(1, 25))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    cost = rng.choice(np.array([1, 3, 5, 15, dear, wall], dtype=dtype), size=(rows, cols),
                      p=[0.3, 0.3, 0.1, 0.05, 0.05, 0.2])
    goal = (draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1)))
    start = (draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1)))
    cost[goal] = 1
    return cost, wall, goal, start


@pytest.mark.parametrize("impl", IMPLS)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=typed_grids(), diagonal=st.sampled_from(["1", "1.4"]))
def test_costs_of_every_dtype_plan_as_the_oracle_says(impl: str, case, diagonal: str) -> None:
    cost, wall, goal, start = case
    as_int = np.where(cost == wall, IMPASSABLE, cost.astype(np.int64))  # the same map, wide
    expected = as_expected(csgraph_field(as_int, goal, diagonal))
    result = plan(cost, goal, start, diagonal=diagonal, implementation=impl)
    np.testing.assert_array_equal(result.values, expected)
    planner = Planner(cost.shape, diagonal=diagonal, implementation=impl)
    planner.solve(cost, goal, start)  # the frame loop's call, on the narrow array itself
    np.testing.assert_array_equal(planner.values(), expected)
    if result.reachable:
        check_path(as_int, result.values, result.cells, goal, diagonal)


def test_a_narrow_goal_on_its_wall_value_is_refused() -> None:
    cost = np.full((3, 3), 3, dtype=np.uint8)
    cost[2, 2] = 255
    with pytest.raises(InputError, match=r"goal \(2, 2\) is on an impassable cell \(cost 255: "
                       r"a cost >= 255 is impassable in uint8\)"):
        plan(cost, (2, 2), (0, 0))


def test_a_goal_on_a_wall_is_refused_quoting_the_value_given_and_the_rule() -> None:
    cost = np.full((3, 3), 3, dtype=np.int32)
    cost[2, 2] = np.iinfo(np.int32).max  # a wall, as 9999 and above are
    with pytest.raises(InputError) as err:
        plan(cost, (2, 2), (0, 0))
    assert "(cost 2147483647: a cost >= 9999 is impassable)" in str(err.value)
    with pytest.raises(InputError, match=r">= 127 impassable"):
        validate_costs(np.array([[1, 0]], dtype=np.int8))


@pytest.mark.parametrize(
    ("diagonal", "fit", "remedy"),
    [("1.4", 76, "or up to 1073 with diagonal 1"), ("1", 1073, "")],
)
def test_a_grid_too_costly_for_32_bits_is_refused_with_the_bound_and_the_remedy(
    diagonal: str, fit: int, remedy: str
) -> None:
    # 1000 * 1000 cells * 1100 * 14 (or 1) >= 2**30; (2**30 - 1) // (10**6 * 14) = 76
    cost = np.full((1000, 1000), 1100, dtype=np.int32)
    with pytest.raises(InputError) as info:
        plan(cost, (0, 0), (1, 1), diagonal=diagonal)
    text = str(info.value)
    assert "grid 1000x1000 with passable costs up to 1100" in text
    assert "must be below 2**30" in text and f"passable costs up to {fit} fit" in text
    assert remedy in text
