"""The node-weighted 8-connected grid as a scipy sparse graph (a benchmark peer and a test oracle).

Edge u -> v carries T[v], times 10 for a straight step and 14 for a diagonal one when
``diagonal == "1.4"``: Dijkstra from the goal over this graph gives exactly the MDT's field.
"""

from __future__ import annotations

from typing import Any

import numpy as np

IMPASSABLE = 9999


def grid_graph(cost: np.ndarray, diagonal: str = "1") -> Any:
    """A ``scipy.sparse.csr_matrix``; scipy is a test extra, so it is imported here."""
    import scipy.sparse

    rows, cols = cost.shape
    passable = cost < IMPASSABLE
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, wts = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if not (dr or dc):
                continue
            straight = dr == 0 or dc == 0
            w = 1 if diagonal == "1" else (10 if straight else 14)
            r0, r1 = max(0, -dr), rows - max(0, dr)
            c0, c1 = max(0, -dc), cols - max(0, dc)
            if r0 >= r1 or c0 >= c1:
                continue
            ok = passable[r0:r1, c0:c1] & passable[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            src.append(idx[r0:r1, c0:c1][ok])
            dst.append(idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok])
            wts.append(cost[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok].astype(float) * w)
    n = rows * cols
    if not src:
        return scipy.sparse.csr_matrix((n, n))
    return scipy.sparse.csr_matrix(
        (np.concatenate(wts), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)
    )
