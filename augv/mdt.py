"""Modified Distance Transform kernels (paper §2.2-2.3), compiled with Numba.

All kernels work on a *padded* flat int32 grid: the cost grid with a one-cell border, flattened,
where every impassable cell and the border hold ``BLOCKED``. Neighbour ``k`` of flat cell ``u`` is
``u + offsets[k]``; the border makes the grid edge an ordinary impassable cell, so the inner loops
need no bounds tests. ``BLOCKED`` equals ``INF``, the value of a cell not (yet) reached, so a step
into a blocked cell costs at least ``INF`` and never improves a value: the fast kernel's inner loop
has a single comparison per neighbour. Arithmetic is done in 64 bits; stored values stay below
``INF`` = 2**30. ``weights[k]`` multiplies a cell's cost for a step in direction ``k``: all 1
as the paper reads, or 10 straight / 14 diagonal for paths closer to the straight line.

The value field they compute satisfies V(goal) = 0 and, for every other passable cell,
V(c) = min over passable neighbours n of V(n) + w(c, n) * T(c); cells with no path keep ``INF``.

- :func:`plan_fast` (:func:`dial_packed` + :func:`descend_packed`): the production kernel,
  Dijkstra with a bucket queue (Dial's algorithm), exact because the costs are small positive
  integers; every cell is settled once.
- :func:`wavefront_field`: the paper's single FIFO wavefront from C_end. Exact only for constant T
  (its Figure 5); with varying T it leaves the fault line of Figure 6.
- :func:`reduce_field`: the paper's RECURSIVE_REDUCE_COST applied to every cell, written with an
  explicit stack so no grid size can overflow a call stack. Wavefront + reduce is the readable
  reference MDT (Figure 7) and converges to the same field as :func:`dial_packed`.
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


@njit(cache=True, boundscheck=False, nogil=True)
def pad_costs(cost: np.ndarray, impassable: int, out: np.ndarray) -> int:
    """Copy ``cost`` (rows, cols) into the padded flat int32 ``out``; returns the largest
    passable cost. Cells with cost >= ``impassable`` and the border become ``BLOCKED``.
    """
    rows, cols = cost.shape
    pc = cols + 2
    out[:] = BLOCKED
    tmax = 0
    for r in range(rows):
        base = (r + 1) * pc + 1
        for c in range(cols):
            t = cost[r, c]
            if t < impassable:
                out[base + c] = t
                if t > tmax:
                    tmax = t
    return tmax


@njit(cache=True, boundscheck=False, nogil=True)
def pack_costs(cost: np.ndarray, impassable: int, cell: np.ndarray) -> int:
    """Fill the fast kernel's packed grid: ``cell = T << 32 | V`` with V = INF, T = BLOCKED for
    impassable and border cells. Returns the largest passable cost. One 64-bit load then gives a
    neighbour's cost and value together, which halves the inner loop's memory traffic."""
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
                cell[base + c] = (np.int64(t) << 32) | INF
                if t > tmax:
                    tmax = t
    return tmax


@njit(cache=True, boundscheck=False, nogil=True)
def dial_packed(
    cell: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    tmax: int,
    head: np.ndarray,
    nxt: np.ndarray,
    item: np.ndarray,
) -> int:
    """Exact value field by Dial's bucket queue on the packed grid; returns the largest value.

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
    cell[goal] = cell[goal] & HIGH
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
            if (cell[u] & LOW) != d:
                continue
            last = d
            for k in range(8):
                v = u + offsets[k]
                x = cell[v]
                nd = d + (x >> 32) * weights[k]
                if nd < (x & LOW):
                    cell[v] = (x & HIGH) | nd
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


@njit(cache=True, boundscheck=False, nogil=True)
def descend_packed(
    cell: np.ndarray, offsets: np.ndarray, weights: np.ndarray, start: int, goal: int,
    out: np.ndarray,
) -> int:
    """:func:`descend` on the packed grid."""
    if (cell[start] & LOW) >= INF:
        return 0
    cur = start
    count = 1
    out[0] = cur
    limit = out.shape[0]
    while cur != goal:
        t = cell[cur] >> 32
        best = np.int64(INF)
        nxt_cell = -1
        for k in range(8):
            n = cur + offsets[k]
            x = cell[n]
            if (x >> 32) < BLOCKED and (x & LOW) < INF:
                cand = (x & LOW) + t * weights[k]
                if cand < best:
                    best = cand
                    nxt_cell = n
        if nxt_cell < 0 or best != (cell[cur] & LOW) or count >= limit:
            return -1
        cur = nxt_cell
        out[count] = cur
        count += 1
    return count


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
) -> tuple[int, int, int]:
    """One frame's planning in a single call: pack, :func:`dial_packed`, :func:`descend_packed`.

    Returns (tmax, largest value, path length); the path length is 0 when the start has no path.
    ``goal`` and ``start`` are padded flat indices; the caller has checked that the goal is
    passable and that tmax * max(weights) * cells stays below INF (see ``Planner``).
    """
    tmax = pack_costs(cost, impassable, cell)
    if tmax < 1:
        tmax = 1
    last = dial_packed(cell, offsets, weights, goal, tmax, head, nxt, item)
    n = descend_packed(cell, offsets, weights, start, goal, path)
    return tmax, last, n


@njit(cache=True, boundscheck=False, nogil=True)
def wavefront_field(
    tp: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    dist: np.ndarray,
    queue: np.ndarray,
    processed: np.ndarray,
) -> None:
    """The paper's FIFO expansion from C_end: each cell is valued once, when it is popped, from
    the neighbours valued before it (its §2.2 steps up to the recursive part)."""
    dist[:] = INF
    processed[:] = False
    dist[goal] = 0
    processed[goal] = True
    qh = 0
    qt = 0
    for k in range(8):
        v = goal + offsets[k]
        if tp[v] < BLOCKED and not processed[v]:
            processed[v] = True
            queue[qt] = v
            qt += 1
    while qh < qt:
        u = queue[qh]
        qh += 1
        t = tp[u]
        best = INF
        for k in range(8):
            n = u + offsets[k]
            if tp[n] < BLOCKED and dist[n] < INF:
                cand = np.int64(dist[n]) + t * weights[k]
                if cand < best:
                    best = cand
        dist[u] = best
        for k in range(8):
            n = u + offsets[k]
            if tp[n] < BLOCKED and not processed[n]:
                processed[n] = True
                queue[qt] = n
                qt += 1


@njit(cache=True, boundscheck=False, nogil=True)
def reduce_field(
    tp: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    dist: np.ndarray,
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
    npad = tp.shape[0]
    for s in range(npad):
        if tp[s] >= BLOCKED or s == goal:
            continue
        top = 0
        stack[top] = s
        on_stack[s] = True
        top = 1
        while top > 0:
            top -= 1
            u = stack[top]
            on_stack[u] = False
            t = tp[u]
            best = INF
            for k in range(8):
                n = u + offsets[k]
                if tp[n] < BLOCKED and dist[n] < INF:
                    cand = np.int64(dist[n]) + t * weights[k]
                    if cand < best:
                        best = cand
            if best < dist[u]:
                dist[u] = best
                reductions += 1
                for k in range(8):
                    n = u + offsets[k]
                    if tp[n] < BLOCKED and n != goal and not on_stack[n]:
                        on_stack[n] = True
                        stack[top] = n
                        top += 1
    return reductions


@njit(cache=True, boundscheck=False, nogil=True)
def descend(
    tp: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    dist: np.ndarray,
    start: int,
    goal: int,
    out: np.ndarray,
) -> int:
    """Steepest descent from ``start``: each step goes to the neighbour n minimising
    V(n) + w * T(cur) (with unit weights simply the lowest-valued neighbour). Writes the flat
    padded cells to ``out`` and returns how many; 0 when the start has no path.

    On a converged field every step satisfies V(next) = V(cur) - w * T(cur); the walk stops (and
    returns -1) if that ever fails, rather than wander on a broken field.
    """
    if tp[start] >= BLOCKED or dist[start] >= INF:
        return 0
    cur = start
    count = 0
    out[count] = cur
    count += 1
    limit = out.shape[0]
    while cur != goal:
        t = tp[cur]
        best = INF
        nxt_cell = -1
        for k in range(8):
            n = cur + offsets[k]
            if tp[n] < BLOCKED and dist[n] < INF:
                cand = np.int64(dist[n]) + t * weights[k]
                if cand < best:
                    best = cand
                    nxt_cell = n
        if nxt_cell < 0 or best != dist[cur] or count >= limit:
            return -1
        cur = nxt_cell
        out[count] = cur
        count += 1
    return count
