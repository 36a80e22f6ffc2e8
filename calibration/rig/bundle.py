"""The numerical core of the rig bundle adjustment: a Levenberg-Marquardt solver on a sparse,
analytic Jacobian, and the covariance of its solution with the correlation of the corner errors
of one frame allowed for.

The solver is Levenberg-Marquardt as Madsen et al. give it [1]_, on the sparse structure of
bundle adjustment [2]_; the covariance is the cluster-robust sandwich of Liang and Zeger [3]_.
The rig problem is small in parameters (9-15 intrinsics a camera, 6 a camera pose, 6 a board
pose: a few hundred) and large in residuals (thousands), with a sparse Jacobian. The normal
matrix ``J^T J`` is therefore formed (by one dense product up to :data:`DENSE_NORMAL_MAX` Jacobian
entries, by sparse products beyond) and solved densely: each iteration costs one analytic
Jacobian and a Cholesky factorisation of a few-hundred-square matrix.
:func:`scipy.optimize.least_squares` with ``jac_sparsity`` spent most of its time in finite
differences and in LSMR's inner iterations (measured on the 3-camera benchmark rig: 2.9 of its
3.7 s in LSMR, 0.8 s in finite differences).

References
----------
.. [1] K. Madsen, H. B. Nielsen, O. Tingleff, "Methods for non-linear least squares problems",
   2nd ed., IMM, DTU, 2004, section 3.2 and algorithm 3.16 (the damping update of Nielsen).
.. [2] B. Triggs, P. McLauchlan, R. Hartley, A. Fitzgibbon, "Bundle Adjustment - A Modern
   Synthesis", LNCS 1883, 2000, section 10 (covariance of the estimate).
.. [3] K.-Y. Liang and S. L. Zeger, "Longitudinal data analysis using generalized linear
   models", Biometrika 73(1), 1986, and A. C. Cameron and D. L. Miller, "A practitioner's guide
   to cluster-robust inference", J. Human Resources 50(2), 2015, section IV (the sandwich over
   clusters and its small-sample factor).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["DENSE_NORMAL_MAX", "LMResult", "levenberg_marquardt", "normal_equations", "solution_covariance"]


@dataclass(frozen=True)
class LMResult:
    """Result of :func:`levenberg_marquardt`: the solution, its residuals and Jacobian (sparse,
    free columns), the iterations and whether a convergence test was met."""

    x: NDArray[np.float64]
    fun: NDArray[np.float64]
    jac: Any
    iterations: int
    converged: bool


def levenberg_marquardt(
    fun: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    jac: Callable[[NDArray[np.float64]], Any],
    x0: NDArray[np.float64],
    *,
    max_iterations: int = 100,
    ftol: float = 1e-10,
    xtol: float = 1e-10,
) -> LMResult:
    """Minimise ``|fun(x)|^2`` by Levenberg-Marquardt with Marquardt's diagonal scaling.

    Parameters
    ----------
    fun : callable
        Residuals ``(m,)``; a non-finite entry makes a step fail (it is retried with more
        damping).
    jac : callable
        Jacobian ``(m, n)``, a scipy sparse matrix or an array.
    x0 : ndarray, shape (n,)
    max_iterations : int
        Jacobian evaluations at most.
    ftol, xtol : float
        Stop when an accepted step lowers the cost by less than ``ftol`` relative, or changes
        ``x`` by less than ``xtol (|x| + xtol)``.

    Returns
    -------
    LMResult
    """
    x = np.asarray(x0, np.float64).copy()
    r = fun(x)
    cost = float(r @ r)
    mu = None
    nu = 2.0
    converged = False
    it = 0
    J = None
    while it < max_iterations:
        it += 1
        J = jac(x)
        A, g = normal_equations(J, r)
        d = np.maximum(np.diag(A).copy(), 1e-300)
        if mu is None:
            # nearly Gauss-Newton first: the rig's initialisation is close, and a damping of
            # 1e-3 of the diagonal took 10-11 iterations where this takes 4 (same optimum)
            mu = 1e-8
        accepted = False
        while not accepted:
            try:
                L = np.linalg.cholesky(A + mu * np.diag(d))
                dx = -np.linalg.solve(L.T, np.linalg.solve(L, g))
            except np.linalg.LinAlgError:
                mu *= nu
                nu *= 2.0
                if mu > 1e16:
                    return LMResult(x, r, J, it, False)
                continue
            x_new = x + dx
            r_new = fun(x_new)
            cost_new = float(r_new @ r_new) if np.all(np.isfinite(r_new)) else math.inf
            # gain ratio (Madsen et al. eq. 3.14): actual over predicted reduction
            predicted = float(dx @ (mu * d * dx - g))
            rho = (cost - cost_new) / predicted if predicted > 0 else -1.0
            if rho > 0:
                accepted = True
                small_step = np.linalg.norm(dx) <= xtol * (np.linalg.norm(x) + xtol)
                small_gain = cost - cost_new <= ftol * cost
                x, r, cost = x_new, r_new, cost_new
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                if small_step or small_gain:
                    converged = True
            else:
                mu *= nu
                nu *= 2.0
                if mu > 1e16:  # no step lowers the cost: at the minimum to working precision
                    return LMResult(x, r, jac(x), it, True)
        if converged:
            break
    return LMResult(x, r, jac(x) if converged else J, it, converged)


#: Largest Jacobian (rows x columns) whose normal matrix is formed densely: below it one BLAS
#: product beats scipy's sparse ``J^T J`` (measured, one thread: 0.12 against 0.86 ms for the
#: 648 x 44 single-camera fisheye problem of the rendered rig sample, 1.5 against 6.4 ms for its
#: 2916 x 92 joint problem; even at 9720 x 218, 30 frames of three cameras).
DENSE_NORMAL_MAX = 2_000_000


def normal_equations(J: Any, r: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``J^T J`` (dense) and ``J^T r`` of a sparse or dense Jacobian: densely below
    :data:`DENSE_NORMAL_MAX` entries, else by sparse products."""
    if hasattr(J, "toarray") and J.shape[0] * J.shape[1] <= DENSE_NORMAL_MAX:
        J = J.toarray()
    if hasattr(J, "toarray"):
        return np.asarray((J.T @ J).toarray()), np.asarray(J.T @ r).ravel()
    J = np.asarray(J)
    return J.T @ J, J.T @ r


def solution_covariance(
    J: Any, r: NDArray[np.float64], clusters: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """The covariance of a least-squares solution, for independent and for clustered errors.

    Parameters
    ----------
    J : sparse matrix or ndarray, shape (m, n)
        Jacobian of the residuals at the solution (free parameters only).
    r : ndarray, shape (m,)
        Residuals at the solution.
    clusters : ndarray of int, shape (m,)
        Cluster of each residual (here: the frame; every corner of a frame, in every camera,
        shares the board pose and the frame's detection conditions).

    Returns
    -------
    cov_iid : ndarray (n, n)
        ``sigma^2 (J^T J)^-1`` with ``sigma^2 = |r|^2 / (m - n)`` (independent errors).
    cov_cluster : ndarray (n, n)
        The sandwich ``(J^T J)^-1 (sum_g s_g s_g^T) (J^T J)^-1``, ``s_g = J_g^T r_g`` the score of
        cluster ``g``, times ``G / (G - 1) (m - 1) / (m - n)`` (CR1, Cameron and Miller 2015).
        Errors correlated within a frame (a board slightly off its pose in every camera at once,
        a detector bias shared by neighbouring corners) enter through the scores; it needs no
        model of the correlation. Close to ``cov_iid`` for independent errors.
    sigma : float
        Per-residual noise, ``sqrt(|r|^2 / (m - n))``.
    """
    m, n = J.shape
    A, _ = normal_equations(J, r)
    try:
        inv = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(A)
    dof = max(1, m - n)
    sigma2 = float(r @ r) / dof
    cov_iid = sigma2 * inv
    from scipy.sparse import csr_matrix

    labels, g = np.unique(np.asarray(clusters), return_inverse=True)
    G = labels.size
    # scores per cluster: S = C^T diag(r) J, C the (m, G) cluster indicator
    C = csr_matrix((np.asarray(r, np.float64), (g, np.arange(m))), shape=(G, m))
    S = C @ J
    S = S.toarray() if hasattr(S, "toarray") else np.asarray(S)
    meat = S.T @ S * (G / max(1, G - 1)) * ((m - 1) / dof)
    cov_cluster = inv @ meat @ inv
    return cov_iid, cov_cluster, math.sqrt(sigma2)
