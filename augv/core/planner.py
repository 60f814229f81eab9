"""Path planning over a cost grid with the MDT: the Python API.

>>> import numpy as np
>>> from augv.core.planner import plan
>>> cost = np.full((5, 5), 3, dtype=np.int32)
>>> result = plan(cost, goal=(4, 4), start=(0, 0), diagonal="1")
>>> int(result.values[0, 0]), result.cost, len(result.cells)
(12, 12, 5)

``plan`` validates its inputs and allocates; a frame loop keeps one :class:`Planner` per grid
shape, whose buffers are allocated once.

Values: V(goal) = 0; for every other passable cell V = min over its 8 neighbours of
V(n) + w * T(cell), with w = 1 for every step (``diagonal="1"``, the paper's text) or w = 10
straight / 14 diagonal (``diagonal="1.4"``: V is then in tenths of a cost unit). Cells with no
path to the goal, impassable cells included, hold ``unreachable`` (the paper's k).

Costs may come in any integer dtype or as integral floats. A cost >= ``impassable`` (9999 by
default) is impassable; an integer dtype too narrow to hold that threshold marks an impassable
cell with its largest value instead: 255 in ``uint8``, 127 in ``int8`` (``int16``, at most
32767, holds 9999 and keeps it), as 8-bit cost maps elsewhere reserve their top values (ROS
costmap_2d: 254 lethal, 255 unknown). Every other value is the cell's cost, so a ``uint8`` map of
roads 1, cross-country 3 and walls 255 plans as the same map in ``int32`` with walls 9999:

>>> u8 = np.full((3, 3), 3, dtype=np.uint8)
>>> u8[1, :2] = 255
>>> plan(u8, goal=(2, 0), start=(0, 0), diagonal="1").cost  # four cells of 3 around the wall
12
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from augv.core import mdt
from augv.core.errors import InputError
from augv.core.grid import Grid

IMPASSABLE = 9999
UNREACHABLE = 999999


@dataclass(frozen=True)
class PlanResult:
    values: np.ndarray  # (rows, cols) int64, ``unreachable`` where there is no path
    cells: np.ndarray  # (N, 2) int64 (row, col) from start to goal; empty when no path
    cost: int  # V(start): the path's cost (in tenths when diagonal = "1.4"); unreachable if none
    reachable: bool
    scale: int  # 1, or 10 when diagonal = "1.4": divide values and cost by it for cost units
    unreachable: int

    def metres(self, grid: Grid) -> np.ndarray:
        """The path's cell centres as (N, 2) (x, y) metres in the vehicle frame."""
        return grid.cells_to_metres(self.cells)


def impassable_for(dtype: np.dtype | type, impassable: int = IMPASSABLE) -> int:
    """The threshold at and above which a cost of ``dtype`` is impassable: ``impassable``, or the
    dtype's largest value where ``impassable`` does not fit in it (255 for ``uint8``)."""
    dt = np.dtype(dtype)
    if dt.kind in "iu":
        top = int(np.iinfo(dt).max)
        if top < impassable:
            return top
    return int(impassable)


def validate_costs(cost: object, impassable: int = IMPASSABLE) -> np.ndarray:
    """Return ``cost`` as a C-contiguous int32 array, impassable cells set to ``impassable``, or
    raise :class:`InputError`.

    Allowed: a non-empty 2-D array of integers, or of integral finite floats, every value >= 1;
    values >= ``impassable`` mean impassable (>= the dtype's largest value for a dtype too narrow
    to hold ``impassable``, see :func:`impassable_for`).
    """
    if not 2 <= int(impassable) <= mdt.BLOCKED:
        raise InputError(f"impassable must be 2..{mdt.BLOCKED}, not {impassable!r}")
    a = np.asarray(cost)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise InputError(f"cost must be a non-empty 2-D array, got shape {a.shape}")
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)):
            raise InputError("cost contains NaN or infinite values; allowed: finite integers >= 1")
        if not np.all(a == np.floor(a)):
            raise InputError("cost contains non-integral values; allowed: integers >= 1")
    elif a.dtype.kind not in "iu":
        raise InputError(f"cost has dtype {a.dtype}; allowed: integers (or integral floats)")
    lo = a.min()
    threshold = impassable_for(a.dtype, impassable)
    if lo < 1:
        raise InputError(f"cost contains {lo}; allowed: integers >= 1 (>= {threshold} impassable)")
    # Compared in their own dtype, then cast: a wide wall value never wraps into a road, and a
    # narrow dtype's walls become the common threshold.
    wall = a >= threshold
    out = np.empty(a.shape, dtype=np.int32)
    np.copyto(out, a, casting="unsafe", where=~wall)
    out[wall] = impassable
    return out


def _check_cell(name: str, cell: tuple[int, int], shape: tuple[int, int]) -> tuple[int, int]:
    try:
        r, c = (int(cell[0]), int(cell[1]))
    except (TypeError, ValueError, IndexError):
        raise InputError(f"{name} must be a (row, col) pair, got {cell!r}") from None
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise InputError(
            f"{name} {(r, c)} is outside the grid: rows 0..{shape[0] - 1}, cols 0..{shape[1] - 1}"
        )
    return r, c


def _check_goal(cost: np.ndarray, goal: tuple[int, int], threshold: int,
                shown: np.ndarray | None = None) -> tuple[int, int]:
    """``goal`` as a cell of ``cost`` that is passable (below ``threshold``), or InputError; the
    message quotes ``shown``'s value (the caller's own array, 255 in a uint8 map, 2147483647
    where ``cost`` holds the threshold) and the rule that makes it impassable."""
    g = _check_cell("goal", goal, cost.shape)
    if cost[g] >= threshold:
        given = cost if shown is None else shown
        rule = impassable_for(given.dtype, threshold)
        raise InputError(f"goal {g} is on an impassable cell (cost {given[g]}: a cost >= "
                         f"{rule} is impassable{f' in {given.dtype}' if rule != threshold else ''}"
                         "); allowed is a goal on a passable cell")
    return g


class _Reference:
    """The paper's FIFO wavefront and RECURSIVE_REDUCE_COST (with an explicit stack), on packed
    cells: the readable reference, and the fast kernels' fallback for grids so costly that the
    bucket queue's memory bound cannot hold them (the same results)."""

    def __init__(self, p: Planner) -> None:
        npad = p.value.shape[0]
        self.p = p
        self.cell = np.empty(npad, dtype=np.int64)
        self.offsets = mdt.offsets_for(p.pc)
        self.weights = mdt.weights_for(p.diagonal)
        self.queue = np.empty(npad, dtype=np.int64)
        self.flags = np.empty(npad, dtype=np.bool_)

    def _pack(self, cost: np.ndarray, threshold: int) -> int:
        tmax = mdt.pack_costs(cost, threshold, self.cell)
        if tmax < 0:
            raise InputError("cost contains passable values below 1; allowed: integers >= 1")
        return tmax

    def field(self, cost: np.ndarray, threshold: int, goal: int, *, reduce: bool = True) -> None:
        p = self.p
        tmax = self._pack(cost, threshold)
        p.check_range(cost.size, max(1, tmax), 0)
        mdt.wavefront_field(self.cell, self.offsets, self.weights, goal, self.queue, self.flags)
        if reduce:
            mdt.reduce_field(self.cell, self.offsets, self.weights, goal, self.queue,
                             self.flags)
        vmax = mdt.unpack_values(self.cell, p.tcost, p.value)
        if reduce:
            p.check_range(cost.size, tmax, vmax)
        p.last_kernels = "reference"

    def solve(self, cost: np.ndarray, threshold: int, goal: int, start: int) -> tuple[int, int]:
        """The field towards ``goal`` and the path from ``start`` (padded flat indices):
        (path length, V(start))."""
        self.field(cost, threshold, goal)
        p = self.p
        n = mdt.descend(p.value, p.tcost, p.pc, p.ws, p.wd, start, goal, p.path_cells)
        if n < 0:  # pragma: no cover - would mean a kernel bug; never a silent wrong path
            raise RuntimeError("steepest descent found an inconsistent value field")
        return n, int(p.value[start])


class _Fast:
    """Dial's bucket-queue kernel (:func:`augv.core.mdt.plan_fast`): field and path in one call,
    with buckets grown as the grid's costs need, within the memory bound."""

    def __init__(self, p: Planner) -> None:
        self.p = p
        npad = p.value.shape[0]
        self.work = np.empty(mdt.workspace_size(npad), dtype=np.int32)
        # the kernel keeps its costs and values in the workspace: the planner reads them there
        p.tcost = self.work[:npad]
        p.value = self.work[npad : 2 * npad]
        # buckets for costs up to 15; a costlier grid gets more of them, a deeper front
        # deeper ones (see mdt.bucket_depth)
        self._buckets(mdt.bucket_count(15, p.ws, p.wd))
        self.reference: _Reference | None = None
        #: frames handed to the reference kernels because of the memory bound
        self.fallbacks = 0

    def _buckets(self, count: int, depth: int | None = None) -> None:
        self.top = np.empty(count, dtype=np.int32)
        depth = mdt.bucket_depth(count, *self.p.shape) if depth is None else depth
        self.bucket = np.empty((count, depth), dtype=np.int32)

    @property
    def bucket_bytes(self) -> int:
        return int(self.top.nbytes + self.bucket.nbytes)

    def solve(self, cost: np.ndarray, threshold: int, goal: int, start: int) -> tuple[int, int]:
        p = self.p
        while True:
            out = mdt.plan_fast(cost, threshold, p.unreachable, p.ws, p.wd, goal, start,
                                self.work, self.top, self.bucket, p.path_cells)
            if out[1] == mdt.FEW_BUCKETS:  # costlier than the buckets so far: more of them
                count = mdt.bucket_count(out[0], p.ws, p.wd)
                if count <= mdt.MAX_BUCKETS:
                    self._buckets(count)
                    continue
            elif out[1] == mdt.BUCKET_FULL:
                depth = self.bucket.shape[1]
                deeper = mdt.bucket_depth(self.top.shape[0], *p.shape, deeper_than=depth)
                if deeper > depth:  # a deeper front than so far: deeper buckets
                    self._buckets(self.top.shape[0], deeper)
                    continue
            else:
                p.last_kernels = "fast"
                break
            # So many buckets (huge costs) that the memory bound leaves too few or too shallow
            # ones: the reference kernels are exact in bounded memory, only slower.
            if self.reference is None:
                self.reference = _Reference(p)
            self.fallbacks += 1
            return self.reference.solve(cost, threshold, goal, start)
        code = out[1]
        if code == mdt.COST_BELOW_ONE:
            raise InputError("cost contains passable values below 1; allowed: integers >= 1")
        if code == mdt.OUT_OF_RANGE:
            p.check_range(cost.size, out[0], 0)
        if code == mdt.GOAL_BLOCKED:  # pragma: no cover - the goal is checked first
            raise InputError("goal is on an impassable cell")
        p.check_range(cost.size, out[0], code)
        if out[2] < 0:  # pragma: no cover - would mean a kernel bug; never a silent wrong path
            raise RuntimeError("steepest descent found an inconsistent value field")
        return int(out[2]), int(out[3])


#: the implementations by their configuration name (``[planner] implementation``)
IMPLEMENTATIONS: dict[str, type[_Fast] | type[_Reference]] = {
    "fast": _Fast, "reference": _Reference,
}


class Planner:
    """MDT planner for one grid shape, with every buffer allocated once.

    ``implementation``: ``"fast"`` (bucket queue) or ``"reference"`` (the paper's FIFO wavefront
    followed by the recursive reduce), chosen here once. Both give the same field.

    :meth:`solve` is the one thing that plans; :meth:`values`, :meth:`padded_values`,
    :meth:`value_at`, :meth:`last_path` and :meth:`result` read what the last call found.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        *,
        diagonal: str = "1.4",
        implementation: str = "fast",
        impassable: int = IMPASSABLE,
        unreachable: int = UNREACHABLE,
    ) -> None:
        kernels = IMPLEMENTATIONS.get(implementation)
        if kernels is None:
            raise InputError(
                f"implementation must be one of {', '.join(map(repr, IMPLEMENTATIONS))}, "
                f"not {implementation!r}"
            )
        if diagonal not in ("1", "1.4"):
            raise InputError(f"diagonal must be '1' or '1.4', not {diagonal!r}")
        self.shape = (int(shape[0]), int(shape[1]))
        self.diagonal = diagonal
        self.implementation = implementation
        self.impassable = int(impassable)
        self.unreachable = int(unreachable)
        if not 2 <= self.impassable <= mdt.BLOCKED:
            # costs are stored in 32 bits next to the values: a larger threshold would wrap
            raise InputError(f"impassable must be 2..{mdt.BLOCKED}, not {impassable!r}")
        if not self.impassable < self.unreachable <= mdt.INF:
            raise InputError(
                f"unreachable must be above impassable ({self.impassable}) and at most "
                f"{mdt.INF}, not {unreachable!r}"
            )
        self.scale = 10 if diagonal == "1.4" else 1
        self.ws, self.wd = (10, 14) if diagonal == "1.4" else (1, 1)
        rows, cols = self.shape
        self.pc = cols + 2
        npad = (rows + 2) * (cols + 2)
        self.path_cells = np.empty((npad + 1, 2), dtype=np.int64)
        self.tcost = np.empty(npad, dtype=np.int32)
        self.value = np.empty(npad, dtype=np.int32)
        self._kernels = kernels(self)  # the fast kernels put tcost and value in their workspace
        self.value[:] = mdt.INF
        self._goal = -1
        self._n_path = 0
        self._v_start = self.unreachable
        self._thresholds: dict[np.dtype, int] = {}
        #: which kernels computed the last field: "fast", or "reference" (the reference
        #: implementation, or a fast planner's frame whose costs need more buckets than the
        #: memory bound allows); "" before the first field
        self.last_kernels = ""

    @property
    def fallbacks(self) -> int:
        """Frames a fast planner handed to the reference kernels because of the memory bound."""
        return self._kernels.fallbacks if isinstance(self._kernels, _Fast) else 0

    @property
    def bucket_bytes(self) -> int:
        """Memory held by the fast kernel's bucket queue (0 for the reference planner); at most
        4 * mdt.BUCKET_ENTRIES (16 MB) however costly the grid."""
        return self._kernels.bucket_bytes if isinstance(self._kernels, _Fast) else 0

    def _threshold(self, cost: np.ndarray) -> int:
        """:func:`impassable_for` the dtype of ``cost``, looked up once per dtype."""
        t = self._thresholds.get(cost.dtype)
        if t is None:
            t = self._thresholds[cost.dtype] = impassable_for(cost.dtype, self.impassable)
        return t

    def flat(self, cell: tuple[int, int]) -> int:
        """The padded flat index of a (row, col) cell, as the kernels address it."""
        return (cell[0] + 1) * self.pc + (cell[1] + 1)

    def solve(
        self, cost: np.ndarray, goal: tuple[int, int], start: tuple[int, int] | None = None
    ) -> int:
        """The value field of ``cost`` (int32 of ``self.shape``, values >= 1) towards ``goal``
        and, with a ``start``, the path from it: returns V(start) (V(goal) = 0 without one), or
        ``unreachable`` when the start has no path. Read the results with :meth:`values`,
        :meth:`last_path`, :meth:`value_at` and :meth:`result`.

        Raises InputError for a goal off the grid or on an impassable cell, or costs the planner
        cannot serve; the planner then holds no field until the next successful call.
        """
        try:
            if cost.shape != self.shape:
                raise InputError(
                    f"cost shape {cost.shape} does not match the planner's {self.shape}")
            threshold = self._threshold(cost)
            g = self.flat(_check_goal(cost, goal, threshold))
            s = g if start is None else self.flat(_check_cell("start", start, self.shape))
            self._goal = g
            n, v = self._kernels.solve(cost, threshold, g, s)
        except InputError:
            self._invalidate()
            raise
        # without a start the descent ran from the goal: there is no path to show
        self._n_path = n if start is not None else 0
        self._v_start = v if n > 0 and v < mdt.INF else self.unreachable
        return self._v_start

    def _invalidate(self) -> None:
        """After a refused call: no goal, no path, every value unreachable, rather than a field
        that no longer matches the costs half-packed into the buffers."""
        self._goal = -1
        self._n_path = 0
        self._v_start = self.unreachable
        self.value[:] = mdt.INF
        self.last_kernels = ""

    def check_range(self, cells: int, tmax: int, last: int) -> None:
        """InputError where 32-bit values could overflow or reach the unreachable mark."""
        if cells * tmax * self.wd >= mdt.INF:
            # a value could reach INF and be mistaken for "unreachable": refuse, never guess
            rows, cols = self.shape
            fit = (mdt.INF - 1) // (cells * self.wd)
            remedy = f"passable costs up to {fit} fit" if fit >= 1 else "no costs fit"
            if self.wd > 1:
                remedy += f", or up to {(mdt.INF - 1) // cells} with diagonal 1 (unit weights)"
            raise InputError(
                f"grid {rows}x{cols} with passable costs up to {tmax} is too large for exact "
                f"32-bit values: rows * cols * max cost * {self.wd} must be below 2**30; "
                f"{remedy}"
            )
        if last >= self.unreachable:
            raise InputError(
                f"path values reach {last}, not below unreachable k = {self.unreachable}: "
                "raise costs.unreachable"
            )

    def padded_values(self) -> np.ndarray:
        """The last computed field as the kernels hold it, without a copy: (rows + 2, cols + 2)
        int32 with a one-cell border; a value >= :data:`augv.core.mdt.INF` is unreachable."""
        rows, cols = self.shape
        return self.value.reshape(rows + 2, cols + 2)

    def values(self) -> np.ndarray:
        """The last computed field, (rows, cols) int64 with ``unreachable`` where no path."""
        v = self.padded_values()[1:-1, 1:-1].astype(np.int64)
        v[v >= mdt.INF] = self.unreachable
        return v

    def last_path(self) -> np.ndarray:
        """Cells (N, 2) of the path found by the last :meth:`solve` (a copy); empty if none."""
        return self.path_cells[: self._n_path].copy()

    def value_at(self, cell: tuple[int, int]) -> int:
        v = int(self.value[self.flat(_check_cell("cell", cell, self.shape))])
        return self.unreachable if v >= mdt.INF else v

    def result(self) -> PlanResult:
        """The last :meth:`solve` with its field and path copied out."""
        cells = self.last_path()
        return PlanResult(values=self.values(), cells=cells, cost=self._v_start,
                          reachable=len(cells) > 0, scale=self.scale,
                          unreachable=self.unreachable)

    def wavefront(self, cost: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
        """The paper's single FIFO wavefront without the recursive reduce (its Figures 5 and 6),
        with this planner's buffers: exact for constant T, inconsistent where fronts of
        different cost meet otherwise. Returns the field as :meth:`values`."""
        threshold = self._threshold(cost)
        g = self.flat(_check_goal(cost, goal, threshold))
        ref = self._kernels if isinstance(self._kernels, _Reference) else _Reference(self)
        ref.field(cost, threshold, g, reduce=False)
        self._goal, self._n_path = g, 0
        return self.values()


def wavefront_values(
    cost: object,
    goal: tuple[int, int],
    *,
    diagonal: str = "1",
    impassable: int = IMPASSABLE,
    unreachable: int = UNREACHABLE,
) -> np.ndarray:
    """:meth:`Planner.wavefront` of validated costs (the paper's Figures 5 and 6)."""
    t = validate_costs(cost, impassable)
    p = Planner(t.shape, diagonal=diagonal, implementation="reference", impassable=impassable,
                unreachable=unreachable)
    return p.wavefront(t, goal)


def plan(
    cost: object,
    goal: tuple[int, int],
    start: tuple[int, int],
    *,
    diagonal: str = "1.4",
    implementation: str = "fast",
    impassable: int = IMPASSABLE,
    unreachable: int = UNREACHABLE,
) -> PlanResult:
    """Validate ``cost`` and plan from ``start`` to ``goal`` (both (row, col)).

    An unreachable start gives ``reachable=False`` and an empty path, not an exception; a goal
    off the grid or on an impassable cell, or an invalid cost array, raises InputError.
    """
    t = validate_costs(cost, impassable)
    _check_goal(t, goal, impassable, shown=np.asarray(cost))
    planner = Planner(
        t.shape,
        diagonal=diagonal,
        implementation=implementation,
        impassable=impassable,
        unreachable=unreachable,
    )
    planner.solve(t, goal, start)
    return planner.result()
