"""The certificate's kernels (Numba): the body against convex pieces, the waypoint rule, grid
distances, and a lattice search over (x, y, heading) for a forward-only vehicle.

Reference point: the **rear axle centre** (the bicycle model's: a motion of constant steering is
a circular arc of it, radius ``wheelbase / tan(steer)``); the body is ``length`` long from
``wheelbase`` ahead of it (the front axle) backwards, ``2·hw`` wide. Headings are
counter-clockwise from x. Nothing here knows the navigation: this module imports only NumPy and
Numba, so that the certificate is a check independent of the cost map, the planner and the rest
(the import contract in ``pyproject.toml`` holds it to that).

**Clearance tests** are exact against the true polygons, decomposed into convex pieces: the
distance of a convex polygon to a convex piece is found by the separating-axis gap (a lower
bound) and, where that is below the threshold, the least vertex-to-edge distance (the exact
distance between disjoint convex polygons; zero when no axis separates them). A straight motion
is checked as one polygon, the rectangle it sweeps (exact). An arc is cut into sub-steps short
enough that the farthest body point's sagitta is at most :data:`SAG_M`; each sub-step is
checked as the convex hull of the body at its
two ends, the threshold raised by the sagitta of the farthest body point's arc: every point of
the body between the two ends lies within that of the hull, so the test is conservative.

**The waypoint rule** is the tracker's (``augv.core.waypoints``: within the radius, passed
along the leg, the corner cut; the last one by the arrival radius or passed along the last
leg), evaluated on the front axle at every sample of a motion (at most :data:`SAMPLE_M` apart).

**The search** is a weighted A* on a lattice: headings are ``nh`` exact bins (the start's own
heading too), motions are straights of a few lengths and arcs to the next bin left or right at
each curvature of ``kappas`` (none above the vehicle's largest); a state is kept
unless its (cell, heading bin) was reached before with at least as many waypoints passed (from
the same pose, having passed more is never worse: passing a waypoint depends on the position
only). States from which the disc inscribed in the body cannot reach the next waypoint's
region at all (``reach``) are pruned: that test over-approximates what the body can do, so no
way is lost by it.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit

SAG_M = 0.002  # an arc's sub-steps are short enough that its sagitta stays below this
MAX_SUB = 15  # an arc turns at most MAX_SUB sub-steps
SAMPLE_M = 0.25  # the waypoint rule is evaluated this often along a motion
TOL = 1e-9  # a clearance equal to the margin, up to rounding, is kept

FOUND, EXHAUSTED, BUDGET = 1, 0, -1


# --- geometry ---------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _rect(x: float, y: float, th: float, back: float, front: float, hw: float,
          qx: np.ndarray, qy: np.ndarray, at: int) -> None:
    """The four corners (counter-clockwise) of the rectangle from ``back`` to ``front`` along
    the heading and ``±hw`` across it, about (x, y), into ``q[at:at + 4]``."""
    c, s = math.cos(th), math.sin(th)
    lx = (back, front, front, back)
    ly = (-hw, -hw, hw, hw)
    for i in range(4):
        qx[at + i] = x + c * lx[i] - s * ly[i]
        qy[at + i] = y + s * lx[i] + c * ly[i]


@njit(cache=True, nogil=True)
def _hull(px: np.ndarray, py: np.ndarray, n: int, hx: np.ndarray, hy: np.ndarray,
          order: np.ndarray) -> int:
    """Andrew's monotone chain on the first ``n`` points (``h`` and ``order`` hold 2n): the
    hull counter-clockwise into ``h``; returns its vertex count."""
    for i in range(n):
        order[i] = i
    for i in range(1, n):  # insertion sort by (x, y)
        j = i
        while j > 0 and (px[order[j - 1]] > px[order[j]] or (
                px[order[j - 1]] == px[order[j]] and py[order[j - 1]] > py[order[j]])):
            order[j - 1], order[j] = order[j], order[j - 1]
            j -= 1
    m = 0
    for t in range(2):
        base = m
        for idx in range(n):
            i = order[idx] if t == 0 else order[n - 1 - idx]
            while m >= base + 2 and ((hx[m - 1] - hx[m - 2]) * (py[i] - hy[m - 2])
                                     - (hy[m - 1] - hy[m - 2]) * (px[i] - hx[m - 2])) <= 0.0:
                m -= 1
            hx[m] = px[i]
            hy[m] = py[i]
            m += 1
        m -= 1  # the last point of each chain is the first of the other
    return m


@njit(cache=True, nogil=True)
def _cells(lo_x: float, lo_y: float, hi_x: float, hi_y: float,
           grid: np.ndarray) -> tuple[int, int, int, int, int]:
    """The columns and rows (first, last) of the pieces' grid a box covers, and its width."""
    x0, y0, size = grid[0], grid[1], grid[2]
    gnx, gny = int(grid[3]), int(grid[4])
    return (max(0, math.floor((lo_x - x0) / size)), min(gnx - 1, math.floor((hi_x - x0) / size)),
            max(0, math.floor((lo_y - y0) / size)), min(gny - 1, math.floor((hi_y - y0) / size)),
            gnx)


@njit(cache=True, nogil=True)
def _any_near(lo_x: float, lo_y: float, hi_x: float, hi_y: float, limit: float,
              bbox: np.ndarray, grid: np.ndarray, cells: np.ndarray, items: np.ndarray) -> bool:
    """Is any piece's box within ``limit`` of the box given? (False: nothing can be nearer.)"""
    c0, c1, r0, r1, gnx = _cells(lo_x, lo_y, hi_x, hi_y, grid)
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            cell = r * gnx + c
            for t in range(cells[cell], cells[cell + 1]):
                p = items[t]
                if not (bbox[p, 0] - hi_x >= limit or lo_x - bbox[p, 2] >= limit
                        or bbox[p, 1] - hi_y >= limit or lo_y - bbox[p, 3] >= limit):
                    return True
    return False


@njit(cache=True, nogil=True)
def _point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    ex, ey = bx - ax, by - ay
    ll = ex * ex + ey * ey
    f = 0.0 if ll == 0.0 else min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / ll))
    return math.hypot(px - ax - f * ex, py - ay - f * ey)


@njit(cache=True, nogil=True)
def _gap(ax: np.ndarray, ay: np.ndarray, na: int, bx: np.ndarray, by: np.ndarray, b0: int,
         nb: int) -> float:
    """The largest separation of A from B over A's outward edge normals (both counter-
    clockwise): > 0 means they are at least that far apart."""
    best = -math.inf
    for i in range(na):
        j = (i + 1) % na
        ex, ey = ax[j] - ax[i], ay[j] - ay[i]
        ln = math.hypot(ex, ey)
        if ln == 0.0:
            continue
        nx, ny = ey / ln, -ex / ln
        edge = ax[i] * nx + ay[i] * ny
        lo = math.inf
        for k in range(nb):
            lo = min(lo, bx[b0 + k] * nx + by[b0 + k] * ny)
        best = max(best, lo - edge)
    return best


@njit(cache=True, nogil=True)
def convex_closer(ax: np.ndarray, ay: np.ndarray, na: int, bx: np.ndarray, by: np.ndarray, b0: int,
            nb: int, limit: float) -> bool:
    """Is convex polygon A (``a[:na]``) nearer than ``limit`` to convex polygon B
    (``b[b0:b0 + nb]``), both counter-clockwise? The separating-axis gap over both's edge
    normals is a lower bound of the distance (no axis: they meet); below the limit, the least
    vertex-to-edge distance is the distance of disjoint convex polygons."""
    g = max(_gap(ax, ay, na, bx, by, b0, nb), _gap(bx[b0:b0 + nb], by[b0:b0 + nb], nb, ax, ay,
                                                   0, na))
    if g >= limit:
        return False
    if g <= 0.0:
        return True
    for i in range(na):
        j = (i + 1) % na
        for k in range(nb):
            if _point_segment(bx[b0 + k], by[b0 + k], ax[i], ay[i], ax[j], ay[j]) < limit:
                return True
    for k in range(nb):
        kk = b0 + (k + 1) % nb
        for i in range(na):
            if _point_segment(ax[i], ay[i], bx[b0 + k], by[b0 + k], bx[kk], by[kk]) < limit:
                return True
    return False


@njit(cache=True, nogil=True)
def polygon_closer(qx: np.ndarray, qy: np.ndarray, nq: int, limit: float, vx: np.ndarray,
                   vy: np.ndarray, start: np.ndarray, bbox: np.ndarray, grid: np.ndarray,
                   cells: np.ndarray, items: np.ndarray, stamp: np.ndarray) -> bool:
    """Is convex polygon ``q[:nq]`` nearer than ``limit`` to any piece? The pieces are found
    through a uniform grid: ``grid = [x0, y0, size, nx, ny]``, cell c lists
    ``items[cells[c]:cells[c + 1]]``, each piece entered in every cell its box, grown by the
    largest limit asked, touches. ``stamp[p]`` marks piece p seen by the query numbered
    ``stamp[-1]`` (counted up here)."""
    stamp[-1] += 1
    qid = stamp[-1]
    lo_x, lo_y, hi_x, hi_y = math.inf, math.inf, -math.inf, -math.inf
    for i in range(nq):
        lo_x = min(lo_x, qx[i])
        hi_x = max(hi_x, qx[i])
        lo_y = min(lo_y, qy[i])
        hi_y = max(hi_y, qy[i])
    c0, c1, r0, r1, gnx = _cells(lo_x, lo_y, hi_x, hi_y, grid)
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            cell = r * gnx + c
            for t in range(cells[cell], cells[cell + 1]):
                p = items[t]
                if stamp[p] == qid:
                    continue
                stamp[p] = qid
                if (bbox[p, 0] - hi_x >= limit or lo_x - bbox[p, 2] >= limit
                        or bbox[p, 1] - hi_y >= limit or lo_y - bbox[p, 3] >= limit):
                    continue
                if convex_closer(qx, qy, nq, vx, vy, start[p], start[p + 1] - start[p], limit):
                    return True
    return False


# --- the waypoint rule ------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def passed(k: int, px: float, py: float, pts: np.ndarray, sx: float, sy: float,
           acceptance: float, arrival: float, zone: float) -> bool:
    """Is waypoint ``k`` passed at (px, py)? The tracker's rules 2-5 (``augv.core.waypoints``),
    with (sx, sy) where the vehicle was first seen (the leg to waypoint 0 starts there)."""
    n = pts.shape[0]
    last = k == n - 1
    wx, wy = pts[k, 0], pts[k, 1]
    if math.hypot(px - wx, py - wy) <= (arrival if last else acceptance):
        return True
    ax, ay = (sx, sy) if k == 0 else (pts[k - 1, 0], pts[k - 1, 1])
    de, dn = wx - ax, wy - ay
    length = math.hypot(de, dn)
    s = 0.0 if length == 0.0 else ((px - ax) * de + (py - ay) * dn) / length
    if s >= length:
        return True
    if last or s < max(0.0, length - zone):
        return False
    return (_point_segment(px, py, wx, wy, pts[k + 1, 0], pts[k + 1, 1])
            < _point_segment(px, py, ax, ay, wx, wy))


@njit(cache=True, nogil=True)
def first_index(pts: np.ndarray, sx: float, sy: float, acceptance: float, arrival: float,
                start_radius: float, zone: float) -> int:
    """The waypoint active after the tracker's first update at (sx, sy) (rule 1, then every
    waypoint already passed there); ``n`` when that update arrives."""
    n = pts.shape[0]
    k = 0
    if _point_segment(sx, sy, pts[0, 0], pts[0, 1], pts[1, 0], pts[1, 1]) <= start_radius:
        k = 1
    while k < n and passed(k, sx, sy, pts, sx, sy, acceptance, arrival, zone):
        k += 1
    return k


# --- grid distances ---------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def grid_distance(free: np.ndarray, target: np.ndarray, res: float) -> np.ndarray:
    """The 8-connected path length (m) through ``free`` cells to the nearest free ``target``
    cell; inf where none is reachable. Fast sweeping: the four raster orders in turn, again
    until nothing changes (the fixed point is Dijkstra's result on the same graph)."""
    ny, nx = free.shape
    dist = np.full((ny, nx), np.inf)
    for r in range(ny):
        for c in range(nx):
            if free[r, c] and target[r, c]:
                dist[r, c] = 0.0
    diag = res * math.sqrt(2.0)
    changed = True
    while changed:
        changed = False
        for order in range(4):
            dr = 1 if order < 2 else -1
            dc = 1 if order % 2 == 0 else -1
            r = 0 if dr == 1 else ny - 1
            for _ in range(ny):
                c = 0 if dc == 1 else nx - 1
                for _ in range(nx):
                    if free[r, c]:
                        best = dist[r, c]
                        rr = r - dr
                        if 0 <= rr < ny:
                            best = min(best, dist[rr, c] + res)
                            cc = c - 1
                            if cc >= 0:
                                best = min(best, dist[rr, cc] + diag)
                            cc = c + 1
                            if cc < nx:
                                best = min(best, dist[rr, cc] + diag)
                        cc = c - dc
                        if 0 <= cc < nx:
                            best = min(best, dist[r, cc] + res)
                        if best < dist[r, c]:
                            dist[r, c] = best
                            changed = True
                    c += dc
                r += dr
    return dist


# --- the motions ------------------------------------------------------------------------------

# a motion's row in the table: what it does and the box of everything it sweeps
KAPPA, LENGTH, BIN, DX, DY, HEADING, LIMIT, LO_X, LO_Y, HI_X, HI_Y, CX, CY, RHO = range(14)


@njit(cache=True, nogil=True)
def motion_table(headings: np.ndarray, nh: int, kappas: np.ndarray, straights: np.ndarray,
                 body: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                            np.ndarray, np.ndarray]:
    """Every motion from every heading, relative to the rear axle where it starts: rows 0..nh-1
    are the bins (heading b·2π/nh), row nh the start's own heading ``headings[nh]``. The
    motions: a straight of each length in ``straights``, then for each curvature an arc to the
    next bin left, then right.

    Returns (info (B, M, 14) as :data:`KAPPA`..., hulls (H, 8, 2) and their vertex counts (H,),
    each motion's hulls (B, M, 2): first and count, its front-axle samples (S, 2) and
    (B, M, 2)). An arc's hulls are its sub-steps' (the body at both ends); a straight's one
    hull is the rectangle it sweeps. ``LIMIT`` is the margin, raised on an arc by the sagitta
    of its sub-steps; ``CX``, ``CY``, ``RHO`` the circle round everything it sweeps."""
    wb, back, hw, margin = body[0], body[1], body[2], body[3]
    rows = headings.shape[0]
    nst = straights.shape[0]
    moves = nst + 2 * kappas.shape[0]
    dth = 2.0 * math.pi / nh
    max_len = straights.max()
    for i in range(kappas.shape[0]):
        max_len = max(max_len, dth / kappas[i])
    per = math.ceil(max_len / SAMPLE_M) + 2
    info = np.full((rows, moves, 14), np.nan)
    hulls = np.zeros((rows * moves * MAX_SUB, 8, 2))
    hull_n = np.zeros(rows * moves * MAX_SUB, np.int64)
    mhull = np.zeros((rows, moves, 2), np.int64)
    samples = np.zeros((rows * moves * per, 2))
    msamp = np.zeros((rows, moves, 2), np.int64)
    qx, qy = np.empty(4 * (MAX_SUB + 1)), np.empty(4 * (MAX_SUB + 1))
    hx, hy = np.empty(16), np.empty(16)
    order = np.empty(16, np.int64)
    nhull = 0
    nsamp = 0
    for b in range(rows):
        th = headings[b]
        for m in range(moves):
            if m < nst:
                kappa, length, nb, th1 = 0.0, straights[m], b, th
            else:
                kappa = kappas[(m - nst) // 2]
                left = (m - nst) % 2 == 0
                if b < nh:
                    nb = (b + 1) % nh if left else (b - 1) % nh
                    turn = dth if left else -dth
                else:
                    up = math.floor(th / dth) + 1
                    down = math.ceil(th / dth) - 1
                    nb = up % nh if left else down % nh
                    turn = up * dth - th if left else down * dth - th
                if not left:
                    kappa = -kappa
                length = turn / kappa
                th1 = th + turn
            nsub = 1
            if kappa != 0.0:  # sub-steps short enough that the sagitta stays below SAG_M
                reach = math.hypot(1.0 / abs(kappa) + hw, max(wb, -back))
                step = 2.0 * math.acos(1.0 - SAG_M / reach)
                nsub = max(1, math.ceil(abs(kappa * length) / step - 1e-9))
            if nsub > MAX_SUB:
                continue
            if kappa == 0.0:
                ex, ey = length * math.cos(th), length * math.sin(th)
                _rect(0.0, 0.0, th, back, wb + length, hw, qx, qy, 0)
                for i in range(4):
                    hulls[nhull, i, 0] = qx[i]
                    hulls[nhull, i, 1] = qy[i]
                hull_n[nhull] = 4
                limit = margin
                lo_x, lo_y = qx[:4].min(), qy[:4].min()
                hi_x, hi_y = qx[:4].max(), qy[:4].max()
                mhull[b, m, 0], mhull[b, m, 1] = nhull, 1
                nhull += 1
            else:
                turn = kappa * length
                reach = math.hypot(1.0 / abs(kappa) + hw, max(wb, -back))
                limit = margin + reach * (1.0 - math.cos(abs(turn) / nsub / 2.0))
                for j in range(nsub + 1):
                    t1 = th + turn * j / nsub
                    _rect((math.sin(t1) - math.sin(th)) / kappa,
                          -(math.cos(t1) - math.cos(th)) / kappa, t1, back, wb, hw, qx, qy,
                          4 * j)
                lo_x, lo_y = qx[:4 * nsub + 4].min(), qy[:4 * nsub + 4].min()
                hi_x, hi_y = qx[:4 * nsub + 4].max(), qy[:4 * nsub + 4].max()
                mhull[b, m, 0], mhull[b, m, 1] = nhull, nsub
                for j in range(nsub):
                    cnt = _hull(qx[4 * j:4 * j + 8], qy[4 * j:4 * j + 8], 8, hx, hy, order)
                    for i in range(cnt):
                        hulls[nhull, i, 0] = hx[i]
                        hulls[nhull, i, 1] = hy[i]
                    hull_n[nhull] = cnt
                    nhull += 1
                ex = (math.sin(th1) - math.sin(th)) / kappa
                ey = -(math.cos(th1) - math.cos(th)) / kappa
            ns = max(1, math.ceil(abs(length) / SAMPLE_M - 1e-9))
            msamp[b, m, 0], msamp[b, m, 1] = nsamp, ns
            for j in range(1, ns + 1):
                sj = length * j / ns
                if kappa == 0.0:
                    t, rx, ry = th, sj * math.cos(th), sj * math.sin(th)
                else:
                    t = th + kappa * sj
                    rx = (math.sin(t) - math.sin(th)) / kappa
                    ry = -(math.cos(t) - math.cos(th)) / kappa
                samples[nsamp, 0] = rx + wb * math.cos(t)
                samples[nsamp, 1] = ry + wb * math.sin(t)
                nsamp += 1
            row = info[b, m]
            row[KAPPA], row[LENGTH], row[BIN], row[DX], row[DY] = kappa, length, nb, ex, ey
            row[HEADING] = (nb * dth) if nb < nh else th1
            row[LIMIT], row[LO_X], row[LO_Y], row[HI_X], row[HI_Y] = limit, lo_x, lo_y, hi_x, hi_y
            # the circle round everything the motion sweeps: its box's centre, its farthest corner
            cx, cy = (lo_x + hi_x) / 2, (lo_y + hi_y) / 2
            rho = 0.0
            for h in range(mhull[b, m, 0], mhull[b, m, 0] + mhull[b, m, 1]):
                for i in range(hull_n[h]):
                    rho = max(rho, math.hypot(hulls[h, i, 0] - cx, hulls[h, i, 1] - cy))
            row[CX], row[CY], row[RHO] = cx, cy, rho
    return info, hulls[:nhull], hull_n[:nhull], mhull, samples[:nsamp], msamp


# --- the search -------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _may_pass(k: int, cx: float, cy: float, rho: float, pts: np.ndarray, first: np.ndarray,
              rule: np.ndarray) -> bool:
    """Could a point within ``rho`` of (cx, cy) pass waypoint ``k``? False only where no rule
    can: beyond the radius of it and short of where its leg's corner zone begins."""
    n = pts.shape[0]
    if k >= n:
        return False
    last = k == n - 1
    wx, wy = pts[k, 0], pts[k, 1]
    if math.hypot(cx - wx, cy - wy) <= (rule[1] if last else rule[0]) + rho:
        return True
    ax, ay = (first[0], first[1]) if k == 0 else (pts[k - 1, 0], pts[k - 1, 1])
    de, dn = wx - ax, wy - ay
    length = math.hypot(de, dn)
    if length == 0.0:
        return True
    s = ((cx - ax) * de + (cy - ay) * dn) / length
    return s + rho >= (length if last else max(0.0, length - rule[2]))


@njit(cache=True, nogil=True)
def motion_clear(x: float, y: float, b: int, m: int, info: np.ndarray, hulls: np.ndarray,
                 hull_n: np.ndarray, mhull: np.ndarray, vx: np.ndarray, vy: np.ndarray,
                 start: np.ndarray, bbox: np.ndarray, grid: np.ndarray, cells: np.ndarray,
                 items: np.ndarray, stamp: np.ndarray, hx: np.ndarray, hy: np.ndarray,
                 far: np.ndarray, far_at: np.ndarray) -> bool:
    """Does motion ``m`` of table row ``b`` from the rear axle at (x, y) keep its ``LIMIT``
    (the margin, and an arc's sagitta) from every piece? ``h`` is scratch of 8. ``far`` is a
    lower bound of the distance to the pieces on a grid (``far_at`` = [x0, y0, res]): where it
    exceeds the circle round the motion and the limit, nothing can be near."""
    row = info[b, m]
    limit = row[LIMIT]
    fc = math.floor((x + row[CX] - far_at[0]) / far_at[2])
    fr = math.floor((y + row[CY] - far_at[1]) / far_at[2])
    if 0 <= fr < far.shape[0] and 0 <= fc < far.shape[1] and far[fr, fc] >= row[RHO] + limit:
        return True
    if not _any_near(x + row[LO_X], y + row[LO_Y], x + row[HI_X], y + row[HI_Y], limit,
                     bbox, grid, cells, items):
        return True
    h0, hn = mhull[b, m, 0], mhull[b, m, 1]
    for h in range(h0, h0 + hn):
        nv = hull_n[h]
        for v in range(nv):
            hx[v] = x + hulls[h, v, 0]
            hy[v] = y + hulls[h, v, 1]
        if polygon_closer(hx, hy, nv, limit - TOL, vx, vy, start, bbox, grid, cells, items,
                          stamp):
            return False
    return True


@njit(cache=True, nogil=True)
def search(pose: np.ndarray, k0: int, pts: np.ndarray, first: np.ndarray, rule: np.ndarray,
           disc: float, vx: np.ndarray, vy: np.ndarray, start: np.ndarray,
           bbox: np.ndarray, grid: np.ndarray, cells: np.ndarray, items: np.ndarray,
           bounds: np.ndarray, field: np.ndarray, heur: np.ndarray, reach: np.ndarray,
           tail: np.ndarray, nh: int, cell: float, info: np.ndarray, hulls: np.ndarray,
           hull_n: np.ndarray, mhull: np.ndarray, samples: np.ndarray, msamp: np.ndarray,
           far: np.ndarray, far_at: np.ndarray, merge_far: float, weight: float,
           max_expansions: int) -> tuple[int, int, int, np.ndarray, np.ndarray]:
    """Weighted A* from the rear-axle ``pose`` (x, y, heading), waypoint ``k0`` active.

    ``pts`` the route, ``first`` where the vehicle was first seen (front axle), ``rule`` =
    [acceptance, arrival, corner zone]; ``disc`` the centre of the disc inscribed in the body,
    ahead of the rear axle; the pieces and their grid as :func:`polygon_closer` takes them;
    ``bounds`` the rear axle stays in; ``field`` = [x0, y0, res] of the grids ``heur`` (the
    distance to waypoint k's region, the guess) and ``reach`` (can the disc reach waypoint k's
    region at all) of shape (n, ny, nx); ``tail[k]`` the route's length from waypoint k to its
    end; the motions as :func:`motion_table` gives them (row ``nh``: the start's heading);
    ``far`` and ``far_at`` as :func:`motion_clear` takes them; where ``far`` at a state is at
    least ``merge_far`` (> 0), states are told apart on a lattice of twice the cell and heading
    bin (the finer one matters near obstacles only).

    Returns (status, goal node, expansions, nodes (m, 4): x, y, heading, parent; motions
    (m, 2): curvature, length of the motion that led to each node)."""
    n = pts.shape[0]
    acceptance, arrival, zone = rule[0], rule[1], rule[2]
    gx = math.ceil((bounds[2] - bounds[0]) / cell) + 1
    gy = math.ceil((bounds[3] - bounds[1]) / cell) + 1
    best = np.full((gy, gx, nh + 1), -1, np.int8)  # routes of < 127 points
    fny, fnx = heur.shape[1], heur.shape[2]
    moves = info.shape[1]
    cap = 4096
    nodes = np.empty((cap, 4))
    motions = np.empty((cap, 2))
    kk = np.empty(cap, np.int64)
    bins = np.empty(cap, np.int64)
    gs = np.empty(cap)
    stamp = np.full(start.shape[0], -1, np.int64)  # one per piece, and the query count
    stamp[-1] = 0
    hx, hy = np.empty(8), np.empty(8)
    dth = 2.0 * math.pi / nh
    th0 = pose[2] % (2.0 * math.pi)
    b0 = round(th0 / dth)
    bin0 = b0 % nh if abs(th0 - b0 * dth) < 1e-12 else nh
    nodes[0, 0], nodes[0, 1], nodes[0, 2], nodes[0, 3] = pose[0], pose[1], th0, -1.0
    motions[0, 0], motions[0, 1] = 0.0, 0.0
    kk[0], bins[0], gs[0] = k0, bin0, 0.0
    count = 1
    if k0 >= n:
        return FOUND, 0, 0, nodes[:1], motions[:1]
    heap = [(0.0, 0)]
    expansions = 0
    while heap:
        _, i = heapq.heappop(heap)
        expansions += 1
        if expansions > max_expansions:
            return BUDGET, -1, expansions, nodes[:count], motions[:count]
        x, y, k, b = nodes[i, 0], nodes[i, 1], kk[i], bins[i]
        for m in range(moves):
            row = info[b, m]
            if math.isnan(row[KAPPA]):
                continue
            x1, y1 = x + row[DX], y + row[DY]
            if not (bounds[0] <= x1 <= bounds[2] and bounds[1] <= y1 <= bounds[3]):
                continue
            if not motion_clear(x, y, b, m, info, hulls, hull_n, mhull, vx, vy, start, bbox,
                                grid, cells, items, stamp, hx, hy, far, far_at):
                continue
            k1 = k
            s0, sn = msamp[b, m, 0], msamp[b, m, 1]
            if not _may_pass(k, x + row[CX], y + row[CY], row[RHO], pts, first, rule):
                sn = 0  # no sample of this motion can pass waypoint k
            for t in range(s0, s0 + sn):
                fx, fy = x + samples[t, 0], y + samples[t, 1]
                while k1 < n and passed(k1, fx, fy, pts, first[0], first[1], acceptance,
                                        arrival, zone):
                    k1 += 1
                if k1 == n:
                    break
            nb = int(row[BIN])
            th1 = row[HEADING]
            if count == cap:
                cap *= 2
                nodes2 = np.empty((cap, 4))
                nodes2[:count] = nodes[:count]
                nodes = nodes2
                motions2 = np.empty((cap, 2))
                motions2[:count] = motions[:count]
                motions = motions2
                kk2 = np.empty(cap, np.int64)
                kk2[:count] = kk[:count]
                kk = kk2
                bins2 = np.empty(cap, np.int64)
                bins2[:count] = bins[:count]
                bins = bins2
                gs2 = np.empty(cap)
                gs2[:count] = gs[:count]
                gs = gs2
            j = count
            nodes[j, 0], nodes[j, 1], nodes[j, 2], nodes[j, 3] = x1, y1, th1, float(i)
            motions[j, 0], motions[j, 1] = row[KAPPA], row[LENGTH]
            kk[j], bins[j], gs[j] = k1, nb, gs[i] + abs(row[LENGTH])
            if k1 >= n:
                return FOUND, j, expansions, nodes[:j + 1], motions[:j + 1]
            cx = int((x1 - bounds[0]) / cell)
            cy = int((y1 - bounds[1]) / cell)
            kb = nb
            if merge_far > 0.0:
                qc = math.floor((x1 - far_at[0]) / far_at[2])
                qr = math.floor((y1 - far_at[1]) / far_at[2])
                if (0 <= qr < far.shape[0] and 0 <= qc < far.shape[1]
                        and far[qr, qc] >= merge_far):
                    # far from everything: states are told apart as on a lattice of twice the
                    # cell and heading bin, where nothing needs finer
                    cx, cy = cx - cx % 2, cy - cy % 2
                    if nb < nh:
                        kb = nb - nb % 2
            if best[cy, cx, kb] >= k1:
                continue
            ex = x1 + disc * math.cos(th1)
            ey = y1 + disc * math.sin(th1)
            fc = int((ex - field[0]) / field[2])
            fr = int((ey - field[1]) / field[2])
            if fc < 0 or fr < 0 or fc >= fnx or fr >= fny or not reach[k1, fr, fc]:
                continue
            best[cy, cx, kb] = k1
            h = heur[k1, fr, fc]
            if not math.isfinite(h):
                h = 1e6
            count += 1
            heapq.heappush(heap, (gs[j] + weight * (h + tail[k1]), j))
    return EXHAUSTED, -1, expansions, nodes[:count], motions[:count]
