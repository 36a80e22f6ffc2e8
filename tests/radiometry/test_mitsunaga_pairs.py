"""Mitsunaga-Nayar's pair fit: merged pairs and the level-table Gauss-Newton are exact.

The references are computed here directly from the pairs (no shared code with the solver):
the weighted sum of squared log-domain pair residuals and its gradient by central differences.
"""

from __future__ import annotations

import numpy as np

from camoptics.radiometry.response.mitsunaga1999 import (
    _Pairs,
    _solve_coeffs,
    polynomial_inverse_response,
)


def _pairs(rng: np.random.Generator, n: int = 4000, levels: int = 256) -> tuple[_Pairs, np.ndarray]:
    """Pairs of a gamma-2.2 curve, exposures 1 stop apart (3 exposure pairs), 1 code of noise."""
    logR = np.log(np.array([0.5, 0.25, 0.5]))  # (0, 1), (0, 2), (1, 2) of 3 exposures
    q = rng.integers(0, 3, n)
    xa = rng.uniform(0.01, 0.24, n)
    xb = xa / np.exp(logR[q])
    code = lambda x: np.clip(np.rint(255 * x ** (1 / 2.2) + rng.normal(0, 1, x.shape)), 1, 254)  # noqa: E731
    za, zb = code(xa), code(xb)
    wt = rng.uniform(0.5, 1.0, n)
    return _Pairs(za / 255.0, zb / 255.0, wt, q.astype(np.intp), levels), logR


def _cost(p: _Pairs, logR: np.ndarray, c: np.ndarray) -> float:
    fa = polynomial_inverse_response(p.Ma, c)
    fb = polynomial_inverse_response(p.Mb, c)
    return float(np.sum(p.wt * (np.log(fa) - np.log(fb) - logR[p.q]) ** 2))


def test_merged_pairs_give_the_same_fit_and_cost() -> None:
    p, logR = _pairs(np.random.default_rng(3))
    m = p.merged()
    assert m.wt.size < p.wt.size
    assert np.isclose(m.wt.sum(), p.wt.sum(), rtol=1e-12)
    c_full = _solve_coeffs(p, logR, 5, reweight=0)
    c_merged = _solve_coeffs(m, logR, 5, reweight=0)
    np.testing.assert_allclose(c_merged, c_full, rtol=1e-8, atol=1e-10)
    assert np.isclose(_cost(m, logR, c_full), _cost(p, logR, c_full), rtol=1e-12)


def test_level_table_gauss_newton_reaches_a_stationary_point_of_the_pair_cost() -> None:
    # the solver builds the normal matrix over levels (A^T (D - H - H^T) A); the reference is the
    # gradient of the per-pair cost by central differences, zero at the optimum (relative 1e-5)
    p, logR = _pairs(np.random.default_rng(4))
    c = _solve_coeffs(p, logR, 5, reweight=0)
    h = 1e-6
    grad = np.array([
        (_cost(p, logR, c + h * e) - _cost(p, logR, c - h * e)) / (2 * h) for e in np.eye(c.size)
    ])
    scale = np.array([
        abs(_cost(p, logR, c + 1e-2 * e) - _cost(p, logR, c)) / 1e-2 for e in np.eye(c.size)
    ])
    assert np.all(np.abs(grad) <= 1e-5 * np.maximum(scale, 1.0)), (grad, scale)
    # and the fitted curve is the gamma-2.2 one within 1 % at mid-codes (the data's curve)
    M = np.linspace(0.3, 0.9, 7)
    f = polynomial_inverse_response(M, c)
    np.testing.assert_allclose(f, M**2.2, rtol=0.01)
