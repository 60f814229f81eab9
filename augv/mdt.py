"""Modified Distance Transform kernels (paper §2.2-2.3), compiled with Numba.

All kernels work on a *padded* flat grid: the cost grid with a one-cell border, flattened, where
every impassable cell and the border hold -1. Neighbour ``k`` of flat cell ``u`` is
``u + offsets[k]``; the border makes the grid edge an ordinary impassable cell, so the inner loops
need no bounds tests. ``weights[k]`` multiplies a cell's cost for a step in direction ``k``: all 1
as the paper reads, or 10 straight / 14 diagonal for paths closer to the straight line.

The value field they compute satisfies V(goal) = 0 and, for every other passable cell,
V(c) = min over passable neighbours n of V(n) + w(c, n) * T(c); cells with no path keep ``inf``.

- :func:`dial_field`: the production kernel, Dijkstra with a bucket queue (Dial's algorithm), exact
  because the costs are small positive integers; every cell is settled once.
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
    """Copy ``cost`` (rows, cols) into the padded flat ``out``; returns the largest passable cost.

    Cells with cost >= ``impassable`` and the border become -1.
    """
    rows, cols = cost.shape
    pc = cols + 2
    out[:] = -1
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
def dial_field(
    tp: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    tmax: int,
    inf: int,
    dist: np.ndarray,
    head: np.ndarray,
    nxt: np.ndarray,
    item: np.ndarray,
) -> int:
    """Exact value field by Dial's bucket queue; returns the largest finite value.

    ``dist`` (padded flat) receives the field. ``head`` must have at least tmax*max(weights) + 1
    entries; ``nxt`` and ``item`` at least 8 * len(tp) + 1 (every successful relaxation pushes
    once). Buckets are stacks threaded through ``nxt``: within one bucket all entries share the
    same value, so their order does not matter.
    """
    wmax = 0
    for k in range(8):
        if weights[k] > wmax:
            wmax = weights[k]
    nb = tmax * wmax + 1
    dist[:] = inf
    head[:nb] = -1
    dist[goal] = 0
    item[0] = goal
    nxt[0] = -1
    head[0] = 0
    used = 1
    pending = 1
    d = 0
    last = 0
    while pending > 0:
        b = d % nb
        while head[b] != -1:
            p = head[b]
            head[b] = nxt[p]
            pending -= 1
            u = item[p]
            # An entry in bucket b was pushed with a value in [d, d + nb) congruent to d, i.e. d
            # itself; if dist[u] is no longer d, a shorter path superseded it.
            if dist[u] != d:
                continue
            last = d
            for k in range(8):
                v = u + offsets[k]
                tv = tp[v]
                if tv < 0:
                    continue
                nd = d + tv * weights[k]
                if nd < dist[v]:
                    dist[v] = nd
                    bb = nd % nb
                    item[used] = v
                    nxt[used] = head[bb]
                    head[bb] = used
                    used += 1
                    pending += 1
        d += 1
    return last


@njit(cache=True, boundscheck=False, nogil=True)
def wavefront_field(
    tp: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    inf: int,
    dist: np.ndarray,
    queue: np.ndarray,
    processed: np.ndarray,
) -> None:
    """The paper's FIFO expansion from C_end: each cell is valued once, when it is popped, from
    the neighbours valued before it (its §2.2 steps up to the recursive part)."""
    dist[:] = inf
    processed[:] = False
    dist[goal] = 0
    processed[goal] = True
    qh = 0
    qt = 0
    for k in range(8):
        v = goal + offsets[k]
        if tp[v] >= 0 and not processed[v]:
            processed[v] = True
            queue[qt] = v
            qt += 1
    while qh < qt:
        u = queue[qh]
        qh += 1
        t = tp[u]
        best = inf
        for k in range(8):
            n = u + offsets[k]
            if tp[n] >= 0 and dist[n] < inf:
                cand = dist[n] + t * weights[k]
                if cand < best:
                    best = cand
        dist[u] = best
        for k in range(8):
            n = u + offsets[k]
            if tp[n] >= 0 and not processed[n]:
                processed[n] = True
                queue[qt] = n
                qt += 1


@njit(cache=True, boundscheck=False, nogil=True)
def reduce_field(
    tp: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    goal: int,
    inf: int,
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
        if tp[s] < 0 or s == goal:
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
            best = inf
            for k in range(8):
                n = u + offsets[k]
                if tp[n] >= 0 and dist[n] < inf:
                    cand = dist[n] + t * weights[k]
                    if cand < best:
                        best = cand
            if best < dist[u]:
                dist[u] = best
                reductions += 1
                for k in range(8):
                    n = u + offsets[k]
                    if tp[n] >= 0 and n != goal and not on_stack[n]:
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
    inf: int,
    out: np.ndarray,
) -> int:
    """Steepest descent from ``start``: each step goes to the neighbour n minimising
    V(n) + w * T(cur) (with unit weights simply the lowest-valued neighbour). Writes the flat
    padded cells to ``out`` and returns how many; 0 when the start has no path.

    On a converged field every step satisfies V(next) = V(cur) - w * T(cur); the walk stops (and
    returns -1) if that ever fails, rather than wander on a broken field.
    """
    if tp[start] < 0 or dist[start] >= inf:
        return 0
    cur = start
    count = 0
    out[count] = cur
    count += 1
    limit = out.shape[0]
    while cur != goal:
        t = tp[cur]
        best = inf
        nxt_cell = -1
        for k in range(8):
            n = cur + offsets[k]
            if tp[n] >= 0 and dist[n] < inf:
                cand = dist[n] + t * weights[k]
                if cand < best:
                    best = cand
                    nxt_cell = n
        if nxt_cell < 0 or best != dist[cur] or count >= limit:
            return -1
        cur = nxt_cell
        out[count] = cur
        count += 1
    return count
