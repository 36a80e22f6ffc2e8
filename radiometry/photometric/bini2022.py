"""Bilateral normal integration (Cao et al. 2022): depth that keeps its discontinuities.

Every pixel ``i`` constrains the depth difference to each of its neighbours ``j`` along an axis
with its *own* normal, once forwards and once backwards (one-sided differences):

    s_i (z_{i+1} - z_i) = s_i g_i     (weight w_i),
    s_i (z_i - z_{i-1}) = s_i g_i     (weight 1 - w_i),

where ``g`` is the gradient of the height (orthographic) or of the log depth (perspective,
:func:`camoptics.radiometry.photometric.integrate.log_depth_gradients`) and ``s_i`` the factor that puts the
equation in units of the normal (``n_z``, or ``f |n_c . r|`` in perspective): the form
``n_z dz = -n_x`` of the paper [1]_. With ``w = 1/2`` both sides count equally and the solution is
the smooth (quadratic) one. Bilateral weights

    w_i = sigmoid(k ((s_i d_i^-)^2 - (s_i d_i^+)^2)),   d^+ / d^- = forward / backward difference,

move a pixel's trust to the side where the current surface is continuous: across a depth
discontinuity the one-sided difference is large and its equation is switched off. The weighted
least-squares problem is solved by iteratively reweighted least squares (IRLS) until the energy
changes by less than ``tol`` (relative). Each step is a weighted graph-Laplacian system, solved
by conjugate gradients preconditioned with a sparse LU factorisation of an earlier step's matrix
(refactorised when the weights have moved enough that CG needs more than 40 iterations), to a
relative residual of 1e-6.

One hyper-parameter, ``k`` (the paper's default 2; ``k = 0`` is smooth integration). Pixels that
the weights cut off from the rest keep an arbitrary depth offset, as in the paper.

References
----------
.. [1] X. Cao, H. Santo, B. Shi, F. Okura, Y. Matsushita, "Bilateral normal integration",
   ECCV 2022, eqs. 7-14 (one-sided differences, sigmoid weights, IRLS) and section 4.2
   (perspective: the equations in log depth).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["bilateral_integration"]


def _pairs(mask: NDArray[np.bool_]) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """Neighbour pairs (a, b = the next pixel along the axis) inside the mask, and their axis
    (0: along columns, 1: along rows)."""
    h, w = mask.shape
    index = -np.ones((h, w), np.intp)
    index[mask] = np.arange(int(mask.sum()))
    pu = mask[:, :-1] & mask[:, 1:]
    pv = mask[:-1, :] & mask[1:, :]
    a = np.concatenate([index[:, :-1][pu], index[:-1, :][pv]])
    b = np.concatenate([index[:, 1:][pu], index[1:, :][pv]])
    axis = np.concatenate([np.zeros(int(pu.sum()), np.intp), np.ones(int(pv.sum()), np.intp)])
    return a, b, axis


def bilateral_integration(
    g: NDArray[np.float64], scale: NDArray[np.float64], mask: NDArray[np.bool_], *,
    k: float = 2.0, iterations: int = 100, tol: float = 1e-4,
) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """Solve the bilateral integration problem (module docstring).

    Parameters
    ----------
    g : (2, H, W)
        The target differences per pixel along columns (``g[0]``) and rows (``g[1]``): height
        per pixel, or log depth per pixel.
    scale : (2, H, W)
        The factor taking each pixel's equations to normal units (> 0).
    mask : (H, W) bool
        The domain.
    k : float
        Sigmoid sharpness (Cao et al.: 2; 0 = smooth).
    iterations : int
        Most IRLS steps.
    tol : float
        Stop when the weighted energy changes by less than this (relative).

    Returns
    -------
    z : (H, W) the solution (0 outside the mask; the constant is set to the mean over the mask)
    info : dict with ``iterations``, ``energy``, ``discontinuity_pairs`` (pairs whose total weight
        fell below 0.1 of a smooth pair's) and the per-pixel forward weights ``weights`` (2, H, W)
    """
    from camoptics.core.batch import single_threaded_blas

    # CG's vector operations are small: one BLAS thread (a shared 2-core machine ran the
    # 25k-pixel DiLiGenT cow 129 s with OpenBLAS's pool spinning, far less with one thread).
    with single_threaded_blas():
        return _bilateral_integration(g, scale, mask, k=k, iterations=iterations, tol=tol)


def _bilateral_integration(
    g: NDArray[np.float64], scale: NDArray[np.float64], mask: NDArray[np.bool_], *,
    k: float, iterations: int, tol: float,
) -> tuple[NDArray[np.float64], dict[str, Any]]:
    import pyamg
    import scipy.sparse as sp
    from scipy.sparse.linalg import cg
    from scipy.special import expit

    rebuild = 4

    n = int(mask.sum())
    a, b, axis = _pairs(mask)
    gm = np.stack([g[0][mask], g[1][mask]])  # (2, N)
    sm = np.stack([scale[0][mask], scale[1][mask]])
    ga, gb, sa, sb = gm[axis, a], gm[axis, b], sm[axis, a], sm[axis, b]
    # Equations in normal units: weight s^2 on each one-sided difference.
    sa2, sb2 = sa * sa, sb * sb
    norm = float(np.median(np.r_[sa2, sb2])) if a.size else 1.0
    sa2, sb2 = sa2 / norm, sb2 / norm
    ne = a.size
    rows = np.r_[np.arange(ne), np.arange(ne)]
    E = sp.csr_matrix((np.r_[-np.ones(ne), np.ones(ne)], (rows, np.r_[a, b])), shape=(ne, n))
    Et = E.T.tocsr()
    # The Laplacian's sparsity is fixed; its values are E^T diag(c) E for the pair weights c.
    ridge = 1e-9 * sp.identity(n, format="csr")
    w_fwd = np.full((2, n), 0.5)
    z = np.zeros(n)
    ml = pre = None
    energy_old = None
    info: dict[str, Any] = {"iterations": 0}
    for it in range(1, max(1, iterations) + 1):
        c_f = w_fwd[axis, a] * sa2  # forward equation of pixel a
        c_b = (1.0 - w_fwd[axis, b]) * sb2  # backward equation of pixel b
        c = c_f + c_b
        t = (c_f * ga + c_b * gb) / np.maximum(c, 1e-300)
        A = (Et @ sp.diags(c) @ E + ridge).tocsr()
        rhs = Et @ (c * t)
        if ml is None or it % rebuild == 0:
            ml = pyamg.ruge_stuben_solver(A, max_coarse=400, coarse_solver="splu")
            pre = ml.aspreconditioner(cycle="V")
        z, _ = cg(A, rhs, x0=z, M=pre, rtol=1e-7, maxiter=300)
        d = E @ z  # z_b - z_a per pair
        energy = float(np.sum(c_f * (d - ga) ** 2 + c_b * (d - gb) ** 2))
        s_f = np.zeros((2, n))
        s_b = np.zeros((2, n))
        s_f[axis, a] = d * sa  # pixel a's forward difference, normal units
        s_b[axis, b] = d * sb  # pixel b's backward difference
        w_fwd = expit(k * (s_b * s_b - s_f * s_f))
        info["iterations"] = it
        if energy_old is not None and abs(energy - energy_old) <= tol * max(energy_old, 1e-300):
            break
        energy_old = energy
    info["energy"] = energy
    pair_w = w_fwd[axis, a] + (1.0 - w_fwd[axis, b])
    info["discontinuity_pairs"] = int(np.sum(pair_w < 0.1))
    out = np.zeros(mask.shape)
    out[mask] = z - z.mean()
    weights = np.zeros((2, *mask.shape))
    weights[0][mask], weights[1][mask] = w_fwd[0], w_fwd[1]
    info["weights"] = weights
    return out, info
