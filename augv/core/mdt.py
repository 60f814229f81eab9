"""Modified Distance Transform kernels (paper §2.2-2.3), compiled with Numba.

The value field satisfies V(goal) = 0 and, for every other passable cell,
V(c) = min over passable neighbours n of V(n) + w(c, n) * T(c); cells with no path keep ``INF``.
``weights[k]`` multiplies a cell's cost for a step in direction ``k``: all 1 as the paper reads,
or 10 straight / 14 diagonal for paths closer to the straight line.

Every kernel works on *padded* grids: the cost grid with a one-cell border, flattened, so that
neighbour ``k`` of flat cell ``u`` is ``u + offsets[k]`` and the grid edge is an ordinary
impassable cell: the inner loops need no bounds tests. Values stay below ``INF`` = 2**30.

- :func:`plan_fast` (:func:`pack_fast`, :func:`dial_fast`, :func:`finish_fast`,
  :func:`descend`): the production path, Dijkstra with a bucket queue (Dial's algorithm), exact
  because the costs are small positive integers. See :func:`dial_fast` for why it is fast.
- :func:`wavefront_field`: the paper's single FIFO wavefront from C_end. Exact only for constant T
  (its Figure 5); with varying T it leaves the fault line of Figure 6.
- :func:`reduce_field`: the paper's RECURSIVE_REDUCE_COST applied to every cell, written with an
  explicit stack so no grid size can overflow a call stack. Wavefront + reduce is the readable
  reference MDT (Figure 7) and converges to the same field as :func:`dial_fast`. These two work
  on one *packed* grid, each cell an int64 holding T in its high and V in its low 32 bits.
- :func:`descend`: the path by steepest descent from C_start, on either implementation's field.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import uint64 as ix  # an unsigned index: Numba emits no negative-index wraparound

INF = 2**30
BLOCKED = INF  # T of an impassable cell in the packed grid of the reference kernels
LOW = (1 << 32) - 1  # the value half of a packed cell
HIGH = ~LOW  # its cost half
CHUNK = 128  # cells taken from a bucket per scan-and-push round of dial_fast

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




# Return codes of plan_fast in place of the largest value: nothing was planned.
FEW_BUCKETS = -1  # fewer than tmax * max(weights) + 1 buckets: allocate more, call again
COST_BELOW_ONE = -2  # a passable cost below 1
OUT_OF_RANGE = -3  # cells * tmax * max(weights) >= INF: a value could reach INF
GOAL_BLOCKED = -4  # the goal cell is impassable
BUCKET_FULL = -5  # a bucket outgrew its depth: allocate deeper buckets, call again

BUCKET_ENTRIES = 1 << 22  # all buckets together hold at most this many cells: 16 MB of int32
BUCKET_DEPTH = 4096  # deeper than any front of a 75x75 grid, which has 5,777 cells in all


MAX_BUCKETS = BUCKET_ENTRIES // 2  # more, and the reference kernels plan instead


def bucket_count(tmax: int, ws: int, wd: int) -> int:
    """Buckets :func:`plan_fast` needs for costs up to ``tmax``: it runs Dial on the weights
    divided by their common factor."""
    return tmax * (max(ws, wd) // math.gcd(ws, wd)) + 1


def bucket_depth(count: int, rows: int, cols: int, deeper_than: int = 0) -> int:
    """Depth of ``count`` (<= MAX_BUCKETS) buckets for a rows x cols grid: as deep as a wide
    front needs (or twice ``deeper_than``), never deeper than the cell count (which always
    suffices), and shallow enough that rows and counts together hold at most BUCKET_ENTRIES
    int32 (16 MB) however costly the grid."""
    padded = (rows + 2) * (cols + 2)
    want = max(BUCKET_DEPTH, 8 * (rows + cols), 2 * deeper_than)
    return max(1, min(padded, want, BUCKET_ENTRIES // count - 1))


def workspace_size(padded_cells: int) -> int:
    """Length of the int32 workspace :func:`plan_fast` needs for a padded grid of this size."""
    return 4 * padded_cells + 8 * CHUNK


@njit(cache=True, boundscheck=False, nogil=True)
def pack_fast(cost: np.ndarray, impassable: int, ws: int, wd: int, tcost: np.ndarray,
              key_s: np.ndarray, key_d: np.ndarray) -> int:
    """Fill the padded grids of :func:`dial_fast` from ``cost`` (rows, cols): ``tcost`` = T, 0 on
    impassable cells and the border; ``key_s`` = V - ws*T and ``key_d`` = V - wd*T with V = INF,
    -1 on impassable cells. Returns the largest passable cost, or -1 if a passable cost is below 1
    (T >= 1 is what makes every key test in dial_fast exact). Row by row in 32 bits and without
    branches, so that it vectorises (a tenth of the instructions of the plain loop)."""
    rows, cols = cost.shape
    pc = cols + 2
    n = tcost.shape[0]
    for lo, hi in ((0, pc), (n - pc, n)):  # the border rows
        tcost[lo:hi] = 0
        key_s[lo:hi] = -1
        key_d[lo:hi] = -1
    top = np.int32(INF)
    w1 = np.int32(ws)
    w2 = np.int32(wd)
    zero = np.int32(0)
    none = np.int32(-1)
    tmax = zero
    low = zero
    for r in range(rows):
        base = (r + 1) * pc + 1
        for j in (base - 1, base + cols):  # the border columns
            tcost[j] = 0
            key_s[j] = -1
            key_d[j] = -1
        crow = cost[r]
        trow = tcost[base : base + cols]
        srow = key_s[base : base + cols]
        drow = key_d[base : base + cols]
        for c in range(cols):
            x = crow[c]  # tested in its own dtype: a cast first could wrap a wall into a road
            ok = x < impassable
            low |= np.int32(ok & (x < 1))
            tt = np.int32(x) if ok else zero
            trow[c] = tt
            srow[c] = (top - w1 * tt) if ok else none
            drow[c] = (top - w2 * tt) if ok else none
            tmax = max(tmax, tt)
    return -1 if low else tmax


@njit(cache=True, boundscheck=False, nogil=True)
def dial_fast(tcost: np.ndarray, key_s: np.ndarray, key_d: np.ndarray, pc: int, ws: int, wd: int,
              goal: int, nb: int, top: np.ndarray, bucket: np.ndarray, stage_s: np.ndarray,
              stage_d: np.ndarray) -> bool:
    """Exact value field by Dial's bucket queue, held as keys: V = key_s + ws*T = key_d + wd*T.

    A cell u settled at value d improves its straight neighbour v iff d + ws*T(v) < V(v), that is
    iff key_s[v] > d (key_d for a diagonal one): one load and one compare per neighbour, and
    impassable cells (key -1) and settled ones fail it without a test of their own. Bucket
    ``b`` = d mod ``nb`` (nb = tmax * max(ws, wd) + 1, so a step never wraps onto the bucket being
    emptied) is row ``b`` of ``bucket``, ``top[b]`` deep. Each round takes up to CHUNK cells of
    the bucket and first only *stages* the neighbours that pass the test, counting them without a
    branch; a second loop re-tests each (two cells of the round may share a neighbour), lowers its
    keys and pushes it. Whether a neighbour improves is random on a real grid, and as a branch it
    mispredicted about once per cell; staged, the scan has no data-dependent branch and the push
    loop's test nearly always passes (measured at 75x75, unit weights: 32 us against 51 us for
    the same loop with the test as a branch, and 74 us for a 64-bit packed cost/value cell).

    A bucket only ever holds cells of one value, each at most once, so a depth of the cell count
    always suffices; returns False (nothing valid) if a bucket outgrows ``bucket``'s depth. A
    stale entry (a cell improved after its push) is scanned once more and finds nothing to
    improve, so it needs no test either.
    """
    cap = bucket.shape[1]
    for i in range(nb):
        top[ix(i)] = 0
    t = np.int64(tcost[ix(goal)])
    key_s[ix(goal)] = -ws * t
    key_d[ix(goal)] = -wd * t
    bucket[0, 0] = goal
    top[0] = 1
    pending = 1
    d = 0
    b = 0
    while pending > 0:
        n = np.int64(top[ix(b)])
        if n > 0:
            top[ix(b)] = 0
            pending -= n
            for first in range(0, n, CHUNK):
                ns = 0
                ndg = 0
                for j in range(first, min(n, first + CHUNK)):
                    u = np.int64(bucket[ix(b), ix(j)])
                    v = u - pc
                    stage_s[ix(ns)] = v
                    ns += key_s[ix(v)] > d
                    v = u + pc
                    stage_s[ix(ns)] = v
                    ns += key_s[ix(v)] > d
                    v = u - 1
                    stage_s[ix(ns)] = v
                    ns += key_s[ix(v)] > d
                    v = u + 1
                    stage_s[ix(ns)] = v
                    ns += key_s[ix(v)] > d
                    v = u - pc - 1
                    stage_d[ix(ndg)] = v
                    ndg += key_d[ix(v)] > d
                    v = u - pc + 1
                    stage_d[ix(ndg)] = v
                    ndg += key_d[ix(v)] > d
                    v = u + pc - 1
                    stage_d[ix(ndg)] = v
                    ndg += key_d[ix(v)] > d
                    v = u + pc + 1
                    stage_d[ix(ndg)] = v
                    ndg += key_d[ix(v)] > d
                for i in range(ns):
                    v = np.int64(stage_s[ix(i)])
                    if key_s[ix(v)] > d:
                        t = np.int64(tcost[ix(v)])
                        key_s[ix(v)] = d
                        key_d[ix(v)] = d + (ws - wd) * t
                        bb = b + ws * t
                        bb = bb - nb if bb >= nb else bb
                        k = np.int64(top[ix(bb)])
                        if k == cap:
                            return False
                        bucket[ix(bb), ix(k)] = v
                        top[ix(bb)] = k + 1
                        pending += 1
                # The straight loop again for the diagonal stage, written out: Numba would
                # reference-count every array handed to a shared inlined helper (measured 3x).
                for i in range(ndg):
                    v = np.int64(stage_d[ix(i)])
                    if key_d[ix(v)] > d:
                        t = np.int64(tcost[ix(v)])
                        key_d[ix(v)] = d
                        key_s[ix(v)] = d + (wd - ws) * t
                        bb = b + wd * t
                        bb = bb - nb if bb >= nb else bb
                        k = np.int64(top[ix(bb)])
                        if k == cap:
                            return False
                        bucket[ix(bb), ix(k)] = v
                        top[ix(bb)] = k + 1
                        pending += 1
        d += 1
        b += 1
        if b == nb:
            b = 0
    return True


@njit(cache=True, boundscheck=False, nogil=True)
def finish_fast(tcost: np.ndarray, key_s: np.ndarray, ws: int, scale: int,
                value: np.ndarray) -> None:
    """V = scale * (key_s + ws*T) into ``value``, INF where there is no path (an unreached
    cell's key gives INF by construction, an impassable one's -1). Kept free of a running
    maximum, which stops it vectorising (3.2 us instead of 0.9 at 75x75)."""
    w = np.int32(ws)
    k = np.int32(scale)
    inf = np.int32(INF)
    for i in range(value.shape[0]):
        v = key_s[i] + w * tcost[i]
        value[i] = v * k if (v >= 0) & (v < inf) else inf


@njit(cache=True, boundscheck=False, nogil=True)
def largest_value(value: np.ndarray) -> int:
    """The largest V below INF (0 if none)."""
    vmax = 0
    for i in range(value.shape[0]):
        v = np.int64(value[i])
        vmax = max(vmax, v if v < INF else 0)
    return vmax


@njit(cache=True, boundscheck=False, nogil=True)
def unpack_values(cell: np.ndarray, tcost: np.ndarray, value: np.ndarray) -> int:
    """The reference kernels' packed grid as the ``tcost``/``value`` grids :func:`descend`
    reads (T 0 where impassable); returns the largest finite V."""
    vmax = 0
    for i in range(cell.shape[0]):
        t = cost_of(cell[i])
        v = value_of(cell[i])
        tcost[i] = t if t < BLOCKED else 0
        value[i] = v
        vmax = max(vmax, v if v < INF else 0)
    return vmax


@njit(cache=True, boundscheck=False, nogil=True)
def descend(value: np.ndarray, tcost: np.ndarray, pc: int, ws: int, wd: int, start: int,
            goal: int, out: np.ndarray) -> int:
    """Steepest descent from ``start`` (padded flat indices): each step goes to the neighbour n
    minimising V(n) + w * T(cur) (with unit weights simply the lowest-valued neighbour); ties go
    to the first in ``DIRS`` order, straight before diagonal. Writes the (row, col) cells of the
    unpadded grid to ``out`` (N, 2) and returns how many; 0 when the start has no path.

    On a converged field every step satisfies V(next) = V(cur) - w * T(cur); the walk stops (and
    returns -1) if that ever fails, rather than wander on a broken field.
    """
    if value[ix(start)] >= INF:
        return 0
    cur = start
    r = start // pc - 1
    c = start % pc - 1
    out[0, 0] = r
    out[0, 1] = c
    count = 1
    limit = out.shape[0]
    while cur != goal:
        t = np.int64(tcost[ix(cur)])
        best = np.int64(INF)
        arg = -1
        for k in range(8):
            vn = np.int64(value[ix(cur + DIRS[k, 0] * pc + DIRS[k, 1])])
            if vn < INF:
                cand = vn + (ws if k < 4 else wd) * t
                if cand < best:
                    best = cand
                    arg = k
        if arg < 0 or best != value[ix(cur)] or count >= limit:
            return -1
        r += DIRS[arg, 0]
        c += DIRS[arg, 1]
        cur += DIRS[arg, 0] * pc + DIRS[arg, 1]
        out[count, 0] = r
        out[count, 1] = c
        count += 1
    return count


@njit(cache=True, boundscheck=False, nogil=True)
def plan_fast(cost: np.ndarray, impassable: int, limit: int, ws: int, wd: int, goal: int,
              start: int, work: np.ndarray, top: np.ndarray, bucket: np.ndarray,
              path: np.ndarray) -> tuple[int, int, int, int]:
    """One frame's planning in a single call: :func:`pack_fast`, :func:`dial_fast`,
    :func:`finish_fast` and :func:`descend` on ``work`` (int32, :func:`workspace_size` long: T,
    V, the two key grids, the stages) and the buckets (``top`` (B,), ``bucket`` (B, depth)), the
    path's (row, col) cells into ``path``.

    Returns (tmax, largest value, path length, V(start)); the path length is 0 when the start
    has no path (V(start) is then INF), -1 if the descent found an inconsistent field. ``goal``
    and ``start`` are padded flat indices. The largest value is exact only where it could reach
    ``limit`` (the caller's k): where cells * tmax * max(weights), a bound on every value, is
    below it, that bound is returned instead. In place of the largest value a negative code
    says nothing was planned: FEW_BUCKETS, BUCKET_FULL, COST_BELOW_ONE, OUT_OF_RANGE,
    GOAL_BLOCKED.
    """
    rows, cols = cost.shape
    pc = cols + 2
    n = (rows + 2) * pc
    tcost = work[0:n]
    value = work[n : 2 * n]
    key_s = work[2 * n : 3 * n]
    key_d = work[3 * n : 4 * n]
    stage_s = work[4 * n : 4 * n + 4 * CHUNK]
    stage_d = work[4 * n + 4 * CHUNK : 4 * n + 8 * CHUNK]
    # Dial walks every value from 0 to the largest: on the weights divided by their common
    # factor (5/7 for 10/14) it walks half as many, and finish_fast scales V back (-5 % time).
    scale = np.int64(np.gcd(ws, wd))
    ks = ws // scale
    kd = wd // scale
    tmax = pack_fast(cost, impassable, ks, kd, tcost, key_s, key_d)
    if tmax < 0:
        return tmax, COST_BELOW_ONE, 0, INF
    tmax = max(tmax, 1)
    wmax = max(ws, wd)
    if rows * cols * tmax * wmax >= INF:
        return tmax, OUT_OF_RANGE, 0, INF
    nb = tmax * max(ks, kd) + 1
    if nb > top.shape[0]:
        return tmax, FEW_BUCKETS, 0, INF
    if tcost[ix(goal)] == 0:
        return tmax, GOAL_BLOCKED, 0, INF
    if not dial_fast(tcost, key_s, key_d, pc, ks, kd, goal, nb, top, bucket, stage_s, stage_d):
        return tmax, BUCKET_FULL, 0, INF
    finish_fast(tcost, key_s, ks, scale, value)
    bound = rows * cols * tmax * wmax
    vmax = bound if bound < limit else largest_value(value)
    count = descend(value, tcost, pc, ws, wd, start, goal, path)
    return tmax, vmax, count, value[ix(start)]
