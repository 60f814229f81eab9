"""Independent value-field oracles: scikit-image MCP and scipy csgraph Dijkstra.

Neither shares code with augv. Both compute the node-weighted 8-connected shortest-path field
that the converged MDT is (DESIGN.md, "The grid and the MDT").
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import skimage.graph

IMPASSABLE = 9999


def mcp_field(cost: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Unit diagonal weight; inf where unreachable."""
    c = cost.astype(float)
    c[cost >= IMPASSABLE] = np.inf
    c[goal] = 0.0
    values, _ = skimage.graph.MCP(c, fully_connected=True).find_costs([goal])
    values = np.asarray(values, dtype=float)
    values[cost >= IMPASSABLE] = np.inf
    return values


def csgraph_field(cost: np.ndarray, goal: tuple[int, int], diagonal: str) -> np.ndarray:
    """Edge u -> v weighted T[v] (x10 straight, x14 diagonal when ``diagonal == "1.4"``),
    Dijkstra from the goal; inf where unreachable."""
    rows, cols = cost.shape
    passable = cost < IMPASSABLE
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, wts = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            straight = dr == 0 or dc == 0
            w = 1 if diagonal == "1" else (10 if straight else 14)
            r0, r1 = max(0, -dr), rows - max(0, dr)
            c0, c1 = max(0, -dc), cols - max(0, dc)
            if r0 >= r1 or c0 >= c1:
                continue
            u = idx[r0:r1, c0:c1]
            v = idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            ok = passable[r0:r1, c0:c1] & passable[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            src.append(u[ok])
            dst.append(v[ok])
            wts.append(cost[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok].astype(float) * w)
    n = rows * cols
    if src:
        graph = scipy.sparse.csr_matrix(
            (np.concatenate(wts), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)
        )
    else:
        graph = scipy.sparse.csr_matrix((n, n))
    d = scipy.sparse.csgraph.dijkstra(graph, directed=True, indices=goal[0] * cols + goal[1])
    return np.asarray(d).reshape(rows, cols)
