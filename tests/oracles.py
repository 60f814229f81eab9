"""Independent value-field oracles: scikit-image MCP and scipy csgraph Dijkstra.

Neither shares code with the MDT (the graph builder is plain scipy). Both compute the
node-weighted 8-connected shortest-path field that the converged MDT is (DESIGN.md, "The grid
and the MDT").
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.csgraph
import skimage.graph

from augv.app.benchmarks.graphs import grid_graph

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
    """Dijkstra from the goal over the node-weighted graph; inf where unreachable."""
    graph = grid_graph(cost, diagonal)
    source = goal[0] * cost.shape[1] + goal[1]
    d = scipy.sparse.csgraph.dijkstra(graph, directed=True, indices=source)
    return np.asarray(d).reshape(cost.shape)
