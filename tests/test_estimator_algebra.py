"""The estimator's covariance kernels against the textbook formulas in NumPy matrix algebra."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.estimator import NX, _joseph, _mahalanobis2, _propagate


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 2]))
def test_joseph_update_is_the_textbook_one(seed: int, m: int) -> None:
    rng = np.random.default_rng(seed)
    P, x = _spd(rng, NX), rng.normal(size=NX)
    H, R, nu = rng.normal(size=(m, NX)), _spd(rng, m), rng.normal(size=m)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    ikh = np.eye(NX) - K @ H
    want_P = ikh @ P @ ikh.T + K @ R @ K.T
    want_x = x + K @ nu
    want_d2 = float(nu @ np.linalg.inv(S) @ nu)
    P1, x1 = P.copy(), x.copy()
    code, d2 = _joseph(P1, x1, H, R, nu, -1.0)
    assert code == 0 and abs(d2 - want_d2) < 1e-9 * max(1.0, want_d2)
    assert np.allclose(P1, want_P, rtol=1e-9, atol=1e-9) and np.allclose(P1, P1.T)
    assert np.allclose(x1, want_x, rtol=1e-9, atol=1e-9)
    assert abs(_mahalanobis2(nu, S) - want_d2) < 1e-9 * max(1.0, want_d2)
    # outside the gate nothing changes
    P2, x2 = P.copy(), x.copy()
    assert _joseph(P2, x2, H, R, nu, want_d2 * 0.5)[0] == 1
    assert np.array_equal(P2, P) and np.array_equal(x2, x)


def test_a_singular_innovation_is_refused_untouched() -> None:
    P, x = np.zeros((NX, NX)), np.ones(NX)
    H, R, nu = np.zeros((2, NX)), np.zeros((2, 2)), np.ones(2)
    assert _joseph(P, x, H, R, nu, -1.0)[0] == 2
    assert np.array_equal(x, np.ones(NX)) and not P.any()


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_propagation_is_f_p_ft_plus_q(seed: int) -> None:
    rng = np.random.default_rng(seed)
    P, F, q = _spd(rng, NX), rng.normal(size=(NX, NX)), rng.uniform(0, 1, NX)
    F[rng.uniform(size=(NX, NX)) < 0.5] = 0.0  # sparse, as the filter's is
    want = F @ P @ F.T + np.diag(q)
    _propagate(P, F, q)
    assert np.allclose(P, want, rtol=1e-12, atol=1e-9)
