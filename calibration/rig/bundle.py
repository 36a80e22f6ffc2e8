"""The numerical core of the rig bundle adjustment: a Levenberg-Marquardt solver on a sparse,
analytic Jacobian, and the covariance of its solution with the correlation of the corner errors
of one frame allowed for.

The solver is Levenberg-Marquardt as Madsen et al. give it [1]_, on the sparse structure of
bundle adjustment [2]_; the covariance is the cluster-robust sandwich of Liang and Zeger [3]_.
The rig problem is small in parameters (9-15 intrinsics a camera, 6 a camera pose, 6 a board
pose: a few hundred) and large in residuals (thousands), with a sparse Jacobian. The normal
matrix ``J^T J`` is therefore formed and solved densely: each iteration costs one analytic
Jacobian and a Cholesky factorisation of a few-hundred-square matrix. The rig's Jacobian comes
as a :class:`BlockJacobian` (per camera, its rows with the camera's columns and the board pose
of each row's frame), whose normal matrix is formed from the blocks; a sparse or dense Jacobian
by one dense product up to :data:`DENSE_NORMAL_MAX` entries, by sparse products beyond.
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

__all__ = [
    "DENSE_NORMAL_MAX",
    "BlockJacobian",
    "BlockLayout",
    "JacobianBlock",
    "LMResult",
    "levenberg_marquardt",
    "normal_equations",
    "solution_covariance",
]


class BlockLayout:
    """The structure of a :class:`JacobianBlock`: rows of a Jacobian whose non-zeros share the
    same ``fixed`` columns and ``ng`` columns that depend on the row's group (in the rig: one
    camera's rows; its intrinsics, extrinsics and the board warp fixed, the board pose of the
    row's frame by group), with the index arrays of :meth:`BlockJacobian.normal_equations`
    computed once.

    Parameters
    ----------
    rows : ndarray of int, shape (R,)
        Row of each of the block's rows in the Jacobian, sorted by group (each group one run).
    fixed : ndarray of int, shape (nf,)
        Columns (of the full ``n``-parameter vector) of the first ``nf`` values of every row.
    starts : ndarray of int, shape (G,)
        Start of each group's run in ``rows``.
    group_cols : ndarray of int, shape (G, ng)
        Columns of the last ``ng`` values of each group's rows; distinct groups, distinct
        columns, none of them fixed.
    n : int
        Columns of the full parameter vector.
    """

    def __init__(
        self,
        rows: NDArray[np.int64],
        fixed: NDArray[np.int64],
        starts: NDArray[np.int64],
        group_cols: NDArray[np.int64],
        n: int,
    ) -> None:
        self.rows, self.fixed, self.starts, self.group_cols, self.n = rows, fixed, starts, group_cols, n
        R, G, nf = rows.size, group_cols.shape[0], fixed.size
        sizes = np.diff(np.append(starts, R))
        #: group of each row, its place in the group's run, the longest run
        self.group = np.repeat(np.arange(G), sizes)
        self.pos = np.arange(R) - starts[self.group]
        self.run = int(sizes.max(initial=0))
        #: columns of every value, (R, nf + ng)
        self.cols = np.concatenate([np.broadcast_to(fixed, (R, nf)), group_cols[self.group]], axis=1)
        # flat indices into the (n, n) normal matrix: fixed x fixed; every column of a group's
        # rows x its group columns; the group columns x fixed
        self.ff = (fixed[:, None] * n + fixed[None, :]).ravel()
        gc = np.concatenate([np.broadcast_to(fixed, (G, nf)), group_cols], axis=1)
        self.xg = (gc[:, :, None] * n + group_cols[:, None, :]).ravel()
        self.gf = (group_cols[:, :, None] * n + fixed[None, None, :]).ravel()


@dataclass(frozen=True)
class JacobianBlock:
    """One row block of a :class:`BlockJacobian`: its :class:`BlockLayout` and its values
    ``(R, nf + ng)``, the ``nf`` fixed columns first, then the group's ``ng``."""

    layout: BlockLayout
    values: NDArray[np.float64]


@dataclass(frozen=True)
class BlockJacobian:
    """A sparse Jacobian as :class:`JacobianBlock` row blocks, over the columns ``free`` of an
    ``n``-parameter vector: ``shape = (m, free.size)``.

    Its normal matrix is formed from the blocks (:meth:`normal_equations`): per block one dense
    product of the fixed columns, and the products of each group's columns with every column of
    its rows as one batched product over the groups (the rows padded to the longest run). On the
    rendered rig sample's joint problem (3996 x 121) ~0.7 ms where the dense ``J^T J`` took
    3.4 ms and the dense Jacobian's assembly 1.5 ms more (``np.add.reduceat`` over the rows'
    outer products took 6x as long as the batched product).
    """

    blocks: tuple[JacobianBlock, ...]
    m: int
    n: int
    free: NDArray[np.int64]

    @property
    def shape(self) -> tuple[int, int]:
        """``(m, free.size)``."""
        return self.m, int(self.free.size)

    def normal_equations(self, r: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``J^T J`` (dense) and ``J^T r`` over the free columns, for residuals ``r`` (m,)."""
        n = self.n
        Af = np.zeros(n * n)
        g = np.zeros(n)
        for b in self.blocks:
            lay, V = b.layout, b.values
            nf = lay.fixed.size
            rr = r[lay.rows]
            Vf = V[:, :nf]
            Af[lay.ff] += (Vf.T @ Vf).ravel()
            g[lay.fixed] += rr @ Vf
            G = lay.group_cols.shape[0]
            Vp = np.zeros((G, lay.run, V.shape[1]))
            Vp[lay.group, lay.pos] = V
            rp = np.zeros((G, lay.run))
            rp[lay.group, lay.pos] = rr
            Vg = Vp[:, :, nf:]
            Og = Vp.transpose(0, 2, 1) @ Vg  # (G, nf + ng, ng)
            Af[lay.xg] += Og.ravel()
            Af[lay.gf] += Og[:, :nf, :].transpose(0, 2, 1).ravel()
            g[lay.group_cols.ravel()] += (rp[:, None, :] @ Vg).ravel()
        A = Af.reshape(n, n)
        if self.free.size == n:
            return A, g
        return A[np.ix_(self.free, self.free)], g[self.free]

    def cluster_scores(self, r: NDArray[np.float64], labels: NDArray[np.int64], G: int) -> NDArray[np.float64]:
        """``S[c] = sum_{i in cluster c} r_i J_i`` (``(G, free.size)``), ``labels`` the cluster
        (``0..G-1``) of every row."""
        n = self.n
        S = np.zeros(G * n)
        for b in self.blocks:
            lay = b.layout
            W = b.values * r[lay.rows][:, None]
            S += np.bincount((labels[lay.rows][:, None] * n + lay.cols).ravel(), W.ravel(), G * n)
        return S.reshape(G, n)[:, self.free]

    def toarray(self) -> NDArray[np.float64]:
        """The dense ``(m, free.size)`` array."""
        J = np.zeros((self.m, self.n))
        for b in self.blocks:
            J[b.layout.rows[:, None], b.layout.cols] = b.values
        return J[:, self.free]


@dataclass(frozen=True)
class LMResult:
    """Result of :func:`levenberg_marquardt`: the solution, its residuals and Jacobian (as
    ``jac`` returned it), the iterations and whether a convergence test was met."""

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
    final_jacobian: bool = True,
) -> LMResult:
    """Minimise ``|fun(x)|^2`` by Levenberg-Marquardt with Marquardt's diagonal scaling.

    Parameters
    ----------
    fun : callable
        Residuals ``(m,)``; a non-finite entry makes a step fail (it is retried with more
        damping).
    jac : callable
        Jacobian ``(m, n)``: a :class:`BlockJacobian`, a scipy sparse matrix or an array.
    x0 : ndarray, shape (n,)
    max_iterations : int
        Jacobian evaluations at most.
    ftol, xtol : float
        Stop when an accepted step lowers the cost by less than ``ftol`` relative, or changes
        ``x`` by less than ``xtol (|x| + xtol)``.
    final_jacobian : bool
        Evaluate the Jacobian at the solution (for its covariance). Without it ``LMResult.jac``
        is the last one evaluated, at the point before the last step.

    Returns
    -------
    LMResult
    """
    from scipy.linalg import cho_factor, cho_solve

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
                # LAPACK's Cholesky and its triangular solves (np.linalg.solve on the factors
                # took two LU factorisations more, 0.3 ms an iteration at 121 parameters)
                dx = -cho_solve(cho_factor(A + mu * np.diag(d), lower=True, check_finite=False), g,
                                check_finite=False)  # fmt: skip
            except np.linalg.LinAlgError:  # not positive definite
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
                    return LMResult(x, r, jac(x) if final_jacobian else J, it, True)
        if converged:
            break
    return LMResult(x, r, jac(x) if converged and final_jacobian else J, it, converged)


#: Largest Jacobian (rows x columns) whose normal matrix is formed densely: below it one BLAS
#: product beats scipy's sparse ``J^T J`` (measured, one thread: 0.12 against 0.86 ms for the
#: 648 x 44 single-camera fisheye problem of the rendered rig sample, 1.5 against 6.4 ms for its
#: 2916 x 92 joint problem; even at 9720 x 218, 30 frames of three cameras).
DENSE_NORMAL_MAX = 2_000_000


def normal_equations(J: Any, r: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``J^T J`` (dense) and ``J^T r`` of a :class:`BlockJacobian` (from its blocks), a sparse or
    a dense Jacobian: densely below :data:`DENSE_NORMAL_MAX` entries, else by sparse products."""
    if isinstance(J, BlockJacobian):
        return J.normal_equations(r)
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
    J : BlockJacobian, sparse matrix or ndarray, shape (m, n)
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
    if isinstance(J, BlockJacobian):
        S = J.cluster_scores(np.asarray(r, np.float64), g.astype(np.int64), G)
    else:
        C = csr_matrix((np.asarray(r, np.float64), (g, np.arange(m))), shape=(G, m))
        S = C @ J
        S = S.toarray() if hasattr(S, "toarray") else np.asarray(S)
    meat = S.T @ S * (G / max(1, G - 1)) * ((m - 1) / dof)
    cov_cluster = inv @ meat @ inv
    return cov_iid, cov_cluster, math.sqrt(sigma2)
