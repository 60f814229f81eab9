"""Independent value-field oracles: scikit-image MCP and scipy csgraph Dijkstra.

Neither shares code with the project: the csgraph oracle's graph is built here, from the
definition of the field the converged MDT is (a node-weighted 8-connected shortest-path field,
see ``augv.core.planner``): V(goal) = 0 and a step into a cell from a neighbour costs that cell's
T, times 1 for every step (diagonal "1"), or 10 straight and 14 diagonal (diagonal "1.4").
Dijkstra from the goal along edges u -> v weighted by the destination v's T gives V everywhere.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import skimage.graph

IMPASSABLE = 9999
NEIGHBOURS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]


def mcp_field(cost: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Unit diagonal weight; inf where unreachable."""
    c = cost.astype(float)
    c[cost >= IMPASSABLE] = np.inf
    c[goal] = 0.0
    values, _ = skimage.graph.MCP(c, fully_connected=True).find_costs([goal])
    values = np.asarray(values, dtype=float)
    values[cost >= IMPASSABLE] = np.inf
    return values


def node_weighted_graph(cost: np.ndarray, diagonal: str) -> scipy.sparse.csr_matrix:
    """Every ordered pair (u, v) of passable 8-neighbours is an edge u -> v of weight
    T[v] * (1, or 10 straight / 14 diagonal); nodes are the flat indices r * cols + c."""
    straight, diag = {"1": (1, 1), "1.4": (10, 14)}[diagonal]
    rows, cols = cost.shape
    r, c = np.nonzero(cost < IMPASSABLE)  # the passable cells, as coordinates
    src, dst, weight = [], [], []
    for dr, dc in NEIGHBOURS:
        nr, nc = r + dr, c + dc
        inside = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
        ur, uc, vr, vc = r[inside], c[inside], nr[inside], nc[inside]
        open_ = cost[vr, vc] < IMPASSABLE
        ur, uc, vr, vc = ur[open_], uc[open_], vr[open_], vc[open_]
        src.append(ur * cols + uc)
        dst.append(vr * cols + vc)
        weight.append(cost[vr, vc].astype(float) * (diag if dr and dc else straight))
    n = rows * cols
    return scipy.sparse.csr_matrix(
        (np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)
    )


def csgraph_field(cost: np.ndarray, goal: tuple[int, int], diagonal: str) -> np.ndarray:
    """Dijkstra from the goal over :func:`node_weighted_graph`; inf where unreachable."""
    graph = node_weighted_graph(cost, diagonal)
    source = goal[0] * cost.shape[1] + goal[1]
    d = scipy.sparse.csgraph.dijkstra(graph, directed=True, indices=source)
    return np.asarray(d).reshape(cost.shape)
