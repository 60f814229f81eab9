"""The exact Euclidean distance transform of a grid mask (Felzenszwalb and Huttenlocher): the
distance from every cell's centre to the nearest set cell's centre. The cost map's clearance
and the world certificate's quick test both use it."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, boundscheck=False, nogil=True)
def _edt_1d(f: np.ndarray, d: np.ndarray, v: np.ndarray, z: np.ndarray) -> None:
    """Squared distance transform of one line of sampled values ``f`` into ``d``: the lower
    envelope of parabolas (Felzenszwalb and Huttenlocher, 2012). ``v``/``z`` are scratch."""
    n = f.shape[0]
    k = 0
    v[0] = 0
    z[0] = -np.inf
    z[1] = np.inf
    for q in range(1, n):
        p = v[k]
        s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        while s <= z[k]:  # z[0] is -inf: the loop ends at k = 0 at the latest
            k -= 1
            p = v[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        d[q] = (q - p) * (q - p) + f[p]


@njit(cache=True, boundscheck=False, nogil=True)
def _distance_cells(mask: np.ndarray, out: np.ndarray) -> None:
    """Euclidean distance, in cells, from every cell centre to the nearest set cell's centre
    (infinite where nothing is set): exact, two separable passes."""
    rows, cols = mask.shape
    big = 1e18
    n = max(rows, cols)
    f = np.empty(n)
    d = np.empty(n)
    v = np.empty(n, np.int64)
    z = np.empty(n + 1)
    tmp = np.empty((rows, cols))
    for c in range(cols):
        for r in range(rows):
            f[r] = 0.0 if mask[r, c] else big
        _edt_1d(f[:rows], d[:rows], v, z)
        for r in range(rows):
            tmp[r, c] = d[r]
    for r in range(rows):
        for c in range(cols):
            f[c] = tmp[r, c]
        _edt_1d(f[:cols], d[:cols], v, z)
        for c in range(cols):
            out[r, c] = np.sqrt(d[c]) if d[c] < big / 2 else np.inf


def distance_m(mask: np.ndarray, resolution_m: float) -> np.ndarray:
    """Euclidean distance in metres from every cell centre to the nearest cell of ``mask``."""
    out = np.empty(mask.shape, dtype=np.float64)
    _distance_cells(np.ascontiguousarray(mask, dtype=np.bool_), out)
    return out * resolution_m
