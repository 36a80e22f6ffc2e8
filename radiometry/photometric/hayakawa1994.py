"""Uncalibrated photometric stereo: Hayakawa's rank-3 factorisation, and aligning ambiguous normals.

Without known lights the reading matrix ``M`` (K, P) of a Lambertian object is still of rank 3,
``M = S B`` (lights times ``rho n``), but the factorisation is defined up to any invertible
3 x 3 map. Hayakawa's [1]_ constraint that the lights have equal intensity (``|s_k| = 1``) fixes
``A A^T`` and leaves an unknown orthogonal map (a rotation or reflection of the viewer frame);
without it the integrability constraint reduces the ambiguity to the generalised bas-relief (GBR)
map of Belhumeur et al. 1999 [2]_. :func:`align_normals` maps such normals onto a reference for
evaluation.

References
----------
.. [1] H. Hayakawa, "Photometric stereo under a light source with arbitrary motion",
   JOSA A 11(11), 3079-3089, 1994.
.. [2] P. N. Belhumeur, D. J. Kriegman, A. L. Yuille, "The bas-relief ambiguity", IJCV 35(1),
   33-44, 1999.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["AMBIGUITY", "align_normals", "hayakawa_factorisation"]

#: What :func:`hayakawa_factorisation`'s normals are defined up to.
AMBIGUITY = (
    "rotation: Hayakawa rank-3 factorisation with equal light intensities fixes the "
    "normals and lights up to one unknown 3x3 orthogonal map of the viewer frame "
    "(without that constraint: any invertible 3x3 map, reduced to the generalised "
    "bas-relief (GBR) ambiguity by integrability)"
)


def hayakawa_factorisation(
    M: NDArray[np.float32],
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Rank-3 factorisation ``M ~ S B`` with the equal-intensity constraint (Hayakawa 1994).

    Returns S (K, 3) unit lights and B (P, 3) = rho n, both in the same arbitrary frame, and
    the ratio of the 4th to the 1st singular value (how far from rank 3 the data are).
    """
    # SVD through the K x K Gram matrix: M = U diag(sv) V^T with M M^T = U diag(sv^2) U^T
    # (K << P; LAPACK's SVD of the wide K x P matrix is ~20x slower here).
    M64 = M.astype(np.float64)
    evals, evecs = np.linalg.eigh(M64 @ M64.T)
    order = np.argsort(evals)[::-1]
    sv = np.sqrt(np.clip(evals[order], 0, None))
    U = evecs[:, order[:3]]
    root = np.sqrt(sv[:3])
    S_hat = U * root  # (K, 3)
    B_hat = (U.T @ M64).T / root  # (P, 3) = V_3 diag(sqrt sv)
    # s_k = A^T s_hat_k; |s_k| = 1  ->  s_hat_k^T Q s_hat_k = 1 with Q = A A^T (6 unknowns).
    a, b, c = S_hat[:, 0], S_hat[:, 1], S_hat[:, 2]
    G = np.stack([a * a, 2 * a * b, 2 * a * c, b * b, 2 * b * c, c * c], axis=1)
    qv = np.linalg.lstsq(G, np.ones(len(a)), rcond=None)[0]
    Q = np.array([[qv[0], qv[1], qv[2]], [qv[1], qv[3], qv[4]], [qv[2], qv[4], qv[5]]])
    evals, evecs = np.linalg.eigh(Q)
    if evals.min() <= 0:
        # Noise made Q indefinite: project to the nearest positive definite matrix.
        evals = np.maximum(evals, 1e-9 * evals.max())
    A = evecs * np.sqrt(evals)  # A A^T = Q
    S = S_hat @ A
    B = B_hat @ np.linalg.inv(A).T
    ratio = float(sv[3] / sv[0]) if len(sv) > 3 else 0.0
    return S, B, ratio


def align_normals(
    normals: ArrayLike, reference: ArrayLike, mask: ArrayLike | None = None, *,
    transform: str = "rotation",
) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Map normals from an ambiguous frame onto a reference (evaluation of uncalibrated results).

    Parameters
    ----------
    normals, reference : (H, W, 3) arrays
    mask : (H, W) bool, optional
    transform : {"rotation", "gbr", "linear"}
        ``"rotation"``: best orthogonal map (Kabsch / orthogonal Procrustes, reflections allowed,
        as Hayakawa's constraint leaves them); ``"gbr"``: best generalised bas-relief map
        ``G = [[1, 0, 0], [0, 1, 0], [mu, nu, lam]]`` (Belhumeur et al. 1999) in the least-squares
        sense; ``"linear"``: any 3 x 3 map.

    Returns
    -------
    aligned : (H, W, 3) float32 unit normals; T : (3, 3) with ``aligned ~ normals @ T.T``
    """
    n = np.asarray(normals, np.float64)
    r = np.asarray(reference, np.float64)
    m = np.ones(n.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    X, Y = n[m], r[m]
    if transform == "rotation":
        U, _, Vt = np.linalg.svd(Y.T @ X)
        T = U @ Vt
    elif transform == "linear":
        T = np.linalg.lstsq(X, Y, rcond=None)[0].T
    elif transform == "gbr":
        # x, y are fixed up to scale; fit the third row [mu, nu, lam] to the reference's z,
        # with the reference scaled to the estimate's length per pixel.
        sx = np.sum(X[:, :2] * Y[:, :2], axis=1) / np.maximum(np.sum(Y[:, :2] ** 2, axis=1), 1e-12)
        row = np.linalg.lstsq(X, Y[:, 2] * sx, rcond=None)[0]
        T = np.array([[1.0, 0, 0], [0, 1.0, 0], row])
    else:
        raise ValueError(
            f'"{transform}" transform is invalid, it must be one of rotation, gbr, linear'
        )
    out = n @ T.T
    length = np.linalg.norm(out, axis=-1, keepdims=True)
    out = np.where(length > 0, out / np.maximum(length, 1e-12), 0) * m[..., None]
    return out.astype(np.float32), T
