"""Modified Distance Transform kernels (paper §2.2-2.3), compiled with Numba.

Every kernel works on one *padded, packed* grid: the cost grid with a one-cell border, flattened,
each cell an int64 holding its cost T in the high 32 bits and its value V in the low 32 bits.
One load then gives a neighbour's cost and value together, which halves the fast kernel's memory
traffic. Neighbour ``k`` of flat cell ``u`` is ``u + offsets[k]``; the border and every
impassable cell have T = ``BLOCKED``, so the grid edge is an ordinary impassable cell and the
inner loops need no bounds tests. ``BLOCKED`` equals ``INF``, the V of a cell not (yet) reached,
so a step into a blocked cell costs at least ``INF`` and never improves a value: the fast
kernel's inner loop has a single comparison per neighbour. Arithmetic is in 64 bits; stored values
stay below ``INF`` = 2**30. ``weights[k]`` multiplies a cell's cost for a step in direction ``k``:
all 1 as the paper reads, or 10 straight / 14 diagonal for paths closer to the straight line.

The value field satisfies V(goal) = 0 and, for every other passable cell,
V(c) = min over passable neighbours n of V(n) + w(c, n) * T(c); cells with no path keep ``INF``.

- :func:`plan_fast` (:func:`pack_costs`, :func:`dial_field`, :func:`descend`): the production
  path, Dijkstra with a bucket queue (Dial's algorithm), exact because the costs are small
  positive integers; every cell is settled once.
- :func:`wavefront_field`: the paper's single FIFO wavefront from C_end. Exact only for constant T
  (its Figure 5); with varying T it leaves the fault line of Figure 6.
- :func:`reduce_field`: the paper's RECURSIVE_REDUCE_COST applied to every cell, written with an
  explicit stack so no grid size can overflow a call stack. Wavefront + reduce is the readable
  reference MDT (Figure 7) and converges to the same field as :func:`dial_field`.
- :func:`descend`: the path by steepest descent from C_start.
"""

from __future__ import annotations

import numpy as np
from numba import njit

INF = 2**30
BLOCKED = INF
LOW = (1 << 32) - 1  # the value half of a packed cell
HIGH = ~LOW  # its cost half

# Direction order: the four straight neighbours first, so a tie in the descent prefers a straight
# step (a path of fewer turns) over a diagonal one.
DIRS = np.array(
    [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)], dtype=np.int64
)


def offsets_for(padded_cols: int) -> np.ndarray:
    return (DIRS[:, 0] * padded_cols + DIRS[:, 1]).astype(np.int64)


def weights_for(diagonal: str) -> np.ndarray:
    if diagonal == "1":
        return np.ones(8, dtype=np.int64)
    if diagonal == "1.4":
        return np.array([10, 10, 10, 10, 14, 14, 14, 14], dtype=np.int64)
    raise ValueError(f"diagonal weighting must be '1' or '1.4', not {diagonal!r}")


@njit(cache=True, inline="always")
def cost_of(x: np.int64) -> np.int64:
    return x >> 32


@njit(cache=True, inline="always")
def value_of(x: np.int64) -> np.int64:
    return x & LOW


@njit(cache=True, inline="always")
def with_value(x: np.int64, v: np.int64) -> np.int64:
    return (x & HIGH) | v


@njit(cache=True, boundscheck=False, nogil=True)
def pack_costs(cost: np.ndarray, impassable: int, cell: np.ndarray) -> int:
    """Fill the packed grid from ``cost`` (rows, cols) with every V = INF; cells with cost
    >= ``impassable`` and the border get T = BLOCKED. Returns the largest passable cost, or -1
    if a passable cost is below 1: the kernels need T >= 1 (a zero-cost cell would never be
    expanded, a negative one would relax for ever), so nothing may run on such a grid."""
    rows, cols = cost.shape
    pc = cols + 2
    blocked = (np.int64(BLOCKED) << 32) | INF
    for i in range(cell.shape[0]):
        cell[i] = blocked
    tmax = 0
    for r in range(rows):
        base = (r + 1) * pc + 1
        for c in range(cols):
            t = cost[r, c]
            if t < impassable:
                if t < 1:
                    return -1
                cell[base + c] = (np.int64(t) << 32) | INF
                if t > tmax:
                    tmax = t
    return tmax


@njit(cache=True, boundscheck=False, nogil=True)
def dial_field(
    cell: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    tmax: int,
    head: np.ndarray,
    nxt: np.ndarray,
    item: np.ndarray,
) -> int:
    """Exact value field by Dial's bucket queue; returns the largest value.

    ``head`` needs at least tmax * max(weights) + 1 entries, ``nxt`` and ``item`` at least
    8 * len(cell) + 1 (every successful relaxation pushes once). Bucket ``b`` holds the cells of
    value d = b (mod nb) as a stack threaded through ``nxt``; a relaxation adds at most
    tmax * max(weights) < nb, so every entry of the current bucket has value exactly d, and a cell
    whose value dropped since its push is recognised by V != d. Costs are >= 1, so nothing is
    pushed into the bucket being emptied.
    """
    wmax = 0
    for k in range(8):
        if weights[k] > wmax:
            wmax = weights[k]
    nb = tmax * wmax + 1
    for i in range(nb):
        head[i] = -1
    cell[goal] = with_value(cell[goal], 0)
    item[0] = goal
    nxt[0] = -1
    head[0] = 0
    used = 1
    pending = 1
    d = 0
    b = 0
    last = 0
    while pending > 0:
        p = head[b]
        head[b] = -1
        while p != -1:
            pending -= 1
            u = item[p]
            p = nxt[p]
            if value_of(cell[u]) != d:
                continue
            last = d
            for k in range(8):
                v = u + offsets[k]
                x = cell[v]
                nd = d + cost_of(x) * weights[k]
                if nd < value_of(x):
                    cell[v] = with_value(x, nd)
                    bb = b + (nd - d)
                    if bb >= nb:
                        bb -= nb
                    item[used] = v
                    nxt[used] = head[bb]
                    head[bb] = used
                    used += 1
                    pending += 1
        d += 1
        b += 1
        if b == nb:
            b = 0
    return last


@njit(cache=True, boundscheck=False, nogil=True, inline="always")
def _best_neighbour(cell: np.ndarray, offsets: np.ndarray, weights: np.ndarray,
                    u: int) -> tuple[np.int64, int]:
    """min over passable, reached neighbours n of V(n) + w * T(u), and that neighbour."""
    t = cost_of(cell[u])
    best = np.int64(INF)
    arg = -1
    for k in range(8):
        n = u + offsets[k]
        x = cell[n]
        if cost_of(x) < BLOCKED and value_of(x) < INF:
            cand = value_of(x) + t * weights[k]
            if cand < best:
                best = cand
                arg = n
    return best, arg


@njit(cache=True, boundscheck=False, nogil=True)
def wavefront_field(
    cell: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    queue: np.ndarray,
    processed: np.ndarray,
) -> None:
    """The paper's FIFO expansion from C_end: each cell is valued once, when it is popped, from
    the neighbours valued before it (its §2.2 steps up to the recursive part). Obstacles are
    never queued, so the front flows around them."""
    processed[:] = False
    cell[goal] = with_value(cell[goal], 0)
    processed[goal] = True
    qh = 0
    qt = 0
    for k in range(8):
        v = goal + offsets[k]
        if cost_of(cell[v]) < BLOCKED and not processed[v]:
            processed[v] = True
            queue[qt] = v
            qt += 1
    while qh < qt:
        u = queue[qh]
        qh += 1
        best, _ = _best_neighbour(cell, offsets, weights, u)
        cell[u] = with_value(cell[u], best)
        for k in range(8):
            n = u + offsets[k]
            if cost_of(cell[n]) < BLOCKED and not processed[n]:
                processed[n] = True
                queue[qt] = n
                qt += 1


@njit(cache=True, boundscheck=False, nogil=True)
def reduce_field(
    cell: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    stack: np.ndarray,
    on_stack: np.ndarray,
) -> int:
    """RECURSIVE_REDUCE_COST for every cell, until no cell can be reduced; returns the number of
    reductions made.

    The paper recurses into all neighbours of a cell whose value dropped. Here the recursion is an
    explicit stack holding each cell at most once (``on_stack``), so its depth is bounded by the
    cell count. Only a drop triggers work, so the loop ends at the fixed point of the value
    equation, which is the exact shortest-path field.
    """
    on_stack[:] = False
    reductions = 0
    for s in range(cell.shape[0]):
        if cost_of(cell[s]) >= BLOCKED or s == goal:
            continue
        stack[0] = s
        on_stack[s] = True
        top = 1
        while top > 0:
            top -= 1
            u = stack[top]
            on_stack[u] = False
            best, _ = _best_neighbour(cell, offsets, weights, u)
            if best < value_of(cell[u]):
                cell[u] = with_value(cell[u], best)
                reductions += 1
                for k in range(8):
                    n = u + offsets[k]
                    if cost_of(cell[n]) < BLOCKED and n != goal and not on_stack[n]:
                        on_stack[n] = True
                        stack[top] = n
                        top += 1
    return reductions


@njit(cache=True, boundscheck=False, nogil=True)
def descend(
    cell: np.ndarray, offsets: np.ndarray, weights: np.ndarray, start: int, goal: int,
    out: np.ndarray,
) -> int:
    """Steepest descent from ``start``: each step goes to the neighbour n minimising
    V(n) + w * T(cur) (with unit weights simply the lowest-valued neighbour). Writes the flat
    padded cells to ``out`` and returns how many; 0 when the start has no path.

    On a converged field every step satisfies V(next) = V(cur) - w * T(cur); the walk stops (and
    returns -1) if that ever fails, rather than wander on a broken field.
    """
    if cost_of(cell[start]) >= BLOCKED or value_of(cell[start]) >= INF:
        return 0
    cur = start
    count = 1
    out[0] = cur
    limit = out.shape[0]
    while cur != goal:
        best, nxt_cell = _best_neighbour(cell, offsets, weights, cur)
        if nxt_cell < 0 or best != value_of(cell[cur]) or count >= limit:
            return -1
        cur = nxt_cell
        out[count] = cur
        count += 1
    return count


@njit(cache=True, boundscheck=False, nogil=True)
def flat_to_cells(flat: np.ndarray, n: int, padded_cols: int, out: np.ndarray) -> None:
    """(row, col) of the first ``n`` padded flat indices, into ``out`` (N, 2)."""
    for i in range(n):
        f = flat[i]
        out[i, 0] = f // padded_cols - 1
        out[i, 1] = f % padded_cols - 1


@njit(cache=True, boundscheck=False, nogil=True)
def plan_fast(
    cost: np.ndarray,
    impassable: int,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    start: int,
    cell: np.ndarray,
    head: np.ndarray,
    nxt: np.ndarray,
    item: np.ndarray,
    path: np.ndarray,
    path_cells: np.ndarray,
) -> tuple[int, int, int, int]:
    """One frame's planning in a single call: :func:`pack_costs`, :func:`dial_field`,
    :func:`descend`, and the path as (row, col) in ``path_cells``.

    Returns (tmax, largest value, path length, V(start)); the path length is 0 when the start
    has no path (V(start) is then INF). ``goal`` and ``start`` are padded flat indices; the
    caller has checked that the goal is passable and that tmax * max(weights) * cells stays
    below INF (see ``Planner``). A largest value of -1 means ``head`` has fewer than
    tmax * max(weights) + 1 buckets, -2 a passable cost below 1: nothing was computed then.
    """
    tmax = pack_costs(cost, impassable, cell)
    if tmax < 0:
        return tmax, -2, 0, INF  # a passable cost below 1: refused, nothing computed
    if tmax < 1:
        tmax = 1
    wmax = 0
    for k in range(8):
        if weights[k] > wmax:
            wmax = weights[k]
    if tmax * wmax + 1 > head.shape[0]:
        return tmax, -1, 0, INF  # the caller grows ``head`` to tmax * wmax + 1 and calls again
    last = dial_field(cell, offsets, weights, goal, tmax, head, nxt, item)
    n = descend(cell, offsets, weights, start, goal, path)
    if n > 0:
        flat_to_cells(path, n, cost.shape[1] + 2, path_cells)
    return tmax, last, n, value_of(cell[start])
