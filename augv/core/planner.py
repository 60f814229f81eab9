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


class Planner:
    """MDT planner for one grid shape, with every buffer allocated once.

    ``implementation``: ``"fast"`` (bucket queue) or ``"reference"`` (the paper's FIFO wavefront
    followed by the recursive reduce). Both give the same field.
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
        if implementation not in ("fast", "reference"):
            raise InputError(
                f"implementation must be 'fast' or 'reference', not {implementation!r}"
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
        self._ws, self._wd = (10, 14) if diagonal == "1.4" else (1, 1)
        rows, cols = self.shape
        self._pc = cols + 2
        npad = (rows + 2) * (cols + 2)
        self._path_cells = np.empty((npad + 1, 2), dtype=np.int64)
        if implementation == "fast":
            self._work = np.empty(mdt.workspace_size(npad), dtype=np.int32)
            self._tcost = self._work[:npad]
            self._value = self._work[npad : 2 * npad]
            # buckets for costs up to 15; a costlier grid gets more of them, a deeper front
            # deeper ones (see mdt.bucket_depth)
            self._buckets(mdt.bucket_count(15, self._ws, self._wd))
        else:
            self._tcost = np.empty(npad, dtype=np.int32)
            self._value = np.empty(npad, dtype=np.int32)
            self._reference_buffers()
        self._value[:] = mdt.INF
        self._goal = -1
        self._n_path = 0
        self._thresholds: dict[np.dtype, int] = {}
        #: which kernels computed the last field: "fast", or "reference" (the reference
        #: implementation, or a fast planner's frame whose costs need more buckets than the
        #: memory bound allows); "" before the first field
        self.last_kernels = ""
        #: frames a fast planner handed to the reference kernels because of that bound
        self.fallbacks = 0

    @property
    def bucket_bytes(self) -> int:
        """Memory held by the fast kernel's bucket queue (0 for the reference planner); at most
        4 * mdt.BUCKET_ENTRIES (16 MB) however costly the grid."""
        if self.implementation != "fast":
            return 0
        return int(self._top.nbytes + self._bucket.nbytes)

    def _threshold(self, cost: np.ndarray) -> int:
        """:func:`impassable_for` the dtype of ``cost``, looked up once per dtype."""
        t = self._thresholds.get(cost.dtype)
        if t is None:
            t = self._thresholds[cost.dtype] = impassable_for(cost.dtype, self.impassable)
        return t

    def _flat(self, r: int, c: int) -> int:
        return (r + 1) * self._pc + (c + 1)

    def _set_goal(self, cost: np.ndarray, goal: tuple[int, int]) -> None:
        if cost.shape != self.shape:
            raise InputError(f"cost shape {cost.shape} does not match the planner's {self.shape}")
        gr, gc = _check_cell("goal", goal, self.shape)
        if cost[gr, gc] >= self._threshold(cost):
            raise InputError(f"goal {(gr, gc)} is on an impassable cell (cost {cost[gr, gc]})")
        self._goal = self._flat(gr, gc)

    def compute(self, cost: np.ndarray, goal: tuple[int, int]) -> None:
        """Value field for ``cost`` (int32, shape ``self.shape``, values >= 1) towards ``goal``;
        read it with :meth:`values`, :meth:`value_at` and :meth:`path`.

        Raises InputError for a goal off the grid or on an impassable cell, or costs the planner
        cannot serve; the planner then holds no field until the next successful call.
        """
        try:
            self._compute(cost, goal)
        except InputError:
            self._invalidate()
            raise
        self._n_path = 0  # the descent of the fast kernel ran from the goal: no path to show

    def _compute(self, cost: np.ndarray, goal: tuple[int, int]) -> None:
        self._set_goal(cost, goal)
        if self.implementation == "fast":
            self._plan_fast(cost, self._goal)
        else:
            self._reference_field(cost)

    def _reference_buffers(self) -> None:
        npad = self._tcost.shape[0]
        self._cell = np.empty(npad, dtype=np.int64)
        self._offsets = mdt.offsets_for(self._pc)
        self._weights = mdt.weights_for(self.diagonal)
        self._queue = np.empty(npad, dtype=np.int64)
        self._flags = np.empty(npad, dtype=np.bool_)

    def _reference_field(self, cost: np.ndarray) -> tuple[int, int]:
        """The paper's wavefront and recursive reduce into the value grid; (tmax, largest V)."""
        tmax = mdt.pack_costs(cost, self._threshold(cost), self._cell)
        if tmax < 0:
            raise InputError("cost contains passable values below 1; allowed: integers >= 1")
        self._check_range(cost.size, max(1, tmax), 0)
        mdt.wavefront_field(self._cell, self._offsets, self._weights, self._goal, self._queue,
                            self._flags)
        mdt.reduce_field(self._cell, self._offsets, self._weights, self._goal, self._queue,
                         self._flags)
        vmax = mdt.unpack_values(self._cell, self._tcost, self._value)
        self._check_range(cost.size, tmax, vmax)
        self.last_kernels = "reference"
        return tmax, vmax

    def _invalidate(self) -> None:
        """After a refused frame: no goal, no path, every value unreachable, rather than a field
        that no longer matches the costs half-packed into the buffers."""
        self._goal = -1
        self._n_path = 0
        self._value[:] = mdt.INF
        self.last_kernels = ""

    def _buckets(self, count: int, depth: int | None = None) -> None:
        self._top = np.empty(count, dtype=np.int32)
        depth = mdt.bucket_depth(count, *self.shape) if depth is None else depth
        self._bucket = np.empty((count, depth), dtype=np.int32)

    def _plan_fast(self, cost: np.ndarray, start: int) -> tuple[int, int, int, int]:
        threshold = self._threshold(cost)
        while True:
            out = mdt.plan_fast(cost, threshold, self.unreachable, self._ws, self._wd,
                                self._goal, start, self._work, self._top, self._bucket,
                                self._path_cells)
            if out[1] == mdt.FEW_BUCKETS:  # costlier than the buckets so far: more of them
                count = mdt.bucket_count(out[0], self._ws, self._wd)
                if count <= mdt.MAX_BUCKETS:
                    self._buckets(count)
                    continue
            elif out[1] == mdt.BUCKET_FULL:
                depth = self._bucket.shape[1]
                deeper = mdt.bucket_depth(self._top.shape[0], *self.shape, deeper_than=depth)
                if deeper > depth:  # a deeper front than so far: deeper buckets
                    self._buckets(self._top.shape[0], deeper)
                    continue
            else:
                self.last_kernels = "fast"
                break
            # So many buckets (huge costs) that the memory bound leaves too few or too shallow
            # ones: the reference kernels are exact in bounded memory, only slower.
            out = self._plan_reference(cost, start)
            self.fallbacks += 1
            break
        code = out[1]
        if code == mdt.COST_BELOW_ONE:
            raise InputError("cost contains passable values below 1; allowed: integers >= 1")
        if code == mdt.OUT_OF_RANGE:
            self._check_range(cost.size, out[0], 0)
        if code == mdt.GOAL_BLOCKED:  # pragma: no cover - _set_goal refuses it first
            raise InputError("goal is on an impassable cell")
        self._check_range(cost.size, out[0], code)
        if out[2] < 0:  # pragma: no cover - would mean a kernel bug; never a silent wrong path
            raise RuntimeError("steepest descent found an inconsistent value field")
        return out

    def _plan_reference(self, cost: np.ndarray, start: int) -> tuple[int, int, int, int]:
        """The reference kernels, for a grid the fast one's buckets cannot hold; same results."""
        if not hasattr(self, "_cell"):
            self._reference_buffers()
        tmax, vmax = self._reference_field(cost)
        n = mdt.descend(self._value, self._tcost, self._pc, self._ws, self._wd, start,
                        self._goal, self._path_cells)
        return tmax, vmax, n, int(self._value[start])

    def _check_range(self, cells: int, tmax: int, last: int) -> None:
        if cells * tmax * self._wd >= mdt.INF:
            # a value could reach INF and be mistaken for "unreachable": refuse, never guess
            rows, cols = self.shape
            fit = (mdt.INF - 1) // (cells * self._wd)
            remedy = f"passable costs up to {fit} fit" if fit >= 1 else "no costs fit"
            if self._wd > 1:
                remedy += f", or up to {(mdt.INF - 1) // cells} with diagonal 1 (unit weights)"
            raise InputError(
                f"grid {rows}x{cols} with passable costs up to {tmax} is too large for exact "
                f"32-bit values: rows * cols * max cost * {self._wd} must be below 2**30; "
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
        return self._value.reshape(rows + 2, cols + 2)

    def values(self) -> np.ndarray:
        """The last computed field, (rows, cols) int64 with ``unreachable`` where no path."""
        rows, cols = self.shape
        v = self._value.reshape(rows + 2, cols + 2)[1:-1, 1:-1].astype(np.int64)
        v[v >= mdt.INF] = self.unreachable
        return v

    def _descend(self, start: int) -> None:
        n = mdt.descend(self._value, self._tcost, self._pc, self._ws, self._wd, start,
                        self._goal, self._path_cells)
        if n < 0:  # pragma: no cover - would mean a kernel bug; never a silent wrong path
            raise RuntimeError("steepest descent found an inconsistent value field")
        self._n_path = n

    def path(self, start: tuple[int, int]) -> np.ndarray:
        """Cells (N, 2) from ``start`` to the goal of the last :meth:`compute`; empty if none."""
        if self._goal < 0:
            raise InputError("path() needs a field: no compute() or solve() has succeeded")
        self._descend(self._flat(*_check_cell("start", start, self.shape)))
        return self.last_path()

    def solve(self, cost: np.ndarray, goal: tuple[int, int], start: tuple[int, int]) -> int:
        """Field and path in one call, the frame loop's fast path: returns V(start), or
        ``unreachable`` when there is no path; read the results with :meth:`values`,
        :meth:`last_path` and :meth:`value_at`. ``cost`` must be int32 of ``self.shape``.
        """
        try:
            s = self._flat(*_check_cell("start", start, self.shape))
            if self.implementation == "fast":
                self._set_goal(cost, goal)
                _, _, n, v_start = self._plan_fast(cost, s)
                self._n_path = n
                return v_start if n > 0 else self.unreachable
            self._compute(cost, goal)
        except InputError:
            self._invalidate()
            raise
        self._descend(s)
        return self._value_flat(s) if self._n_path > 0 else self.unreachable

    def _value_flat(self, s: int) -> int:
        v = int(self._value[s])
        return self.unreachable if v >= mdt.INF else v

    def last_path(self) -> np.ndarray:
        """Cells (N, 2) of the path found by the last :meth:`solve`."""
        return self._path_cells[: self._n_path].copy()

    def value_at(self, cell: tuple[int, int]) -> int:
        return self._value_flat(self._flat(*_check_cell("cell", cell, self.shape)))

    def plan(self, cost: np.ndarray, goal: tuple[int, int], start: tuple[int, int]) -> PlanResult:
        """:meth:`solve`, with the field and path copied out into a :class:`PlanResult`."""
        v_start = self.solve(cost, goal, start)
        cells = self.last_path()
        reachable = len(cells) > 0
        return PlanResult(
            values=self.values(),
            cells=cells,
            cost=v_start,
            reachable=reachable,
            scale=self.scale,
            unreachable=self.unreachable,
        )


def wavefront_values(
    cost: object,
    goal: tuple[int, int],
    *,
    diagonal: str = "1",
    impassable: int = IMPASSABLE,
    unreachable: int = UNREACHABLE,
) -> np.ndarray:
    """The paper's single FIFO wavefront without the recursive reduce (its Figures 5 and 6):
    exact for constant T, inconsistent where fronts of different cost meet otherwise."""
    t = validate_costs(cost, impassable)
    p = Planner(t.shape, diagonal=diagonal, implementation="reference", impassable=impassable,
                unreachable=unreachable)
    gr, gc = _check_cell("goal", goal, t.shape)
    if t[gr, gc] >= impassable:
        raise InputError(f"goal {(gr, gc)} is on an impassable cell (cost {t[gr, gc]})")
    if mdt.pack_costs(t, impassable, p._cell) < 0:  # pragma: no cover - validated above
        raise InputError("cost contains passable values below 1")
    mdt.wavefront_field(p._cell, p._offsets, p._weights, p._flat(gr, gc), p._queue, p._flags)
    mdt.unpack_values(p._cell, p._tcost, p._value)
    return p.values()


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
    g = _check_cell("goal", goal, t.shape)
    if t[g] >= impassable:  # said with the caller's own value (255 in a uint8 map)
        raise InputError(f"goal {g} is on an impassable cell (cost {np.asarray(cost)[g]})")
    planner = Planner(
        t.shape,
        diagonal=diagonal,
        implementation=implementation,
        impassable=impassable,
        unreachable=unreachable,
    )
    return planner.plan(t, goal, start)
