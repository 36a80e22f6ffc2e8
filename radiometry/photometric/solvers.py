"""Per-pixel solvers of the Lambertian reading equations ``M = S b`` on reading matrices.

Every function here takes unit light directions ``S`` (K, 3) and a reading matrix ``M`` (K, P)
(:mod:`.readings`) and returns a :class:`ReadingFit` for all ``P`` pixels at once: the batched
3 x 3 normal equations of every pixel come from one matrix product of the (P, K) weights with the
(K, 9) outer products ``s_k s_k^T``, solved in closed form (no Python loop over pixels).

``"ls"`` (:func:`solve_ls`)
    least squares with one pseudo-inverse ``S^+`` (Woodham 1980 [1]_).
``"shadow"`` (:func:`solve_shadow`)
    weighted least squares keeping readings above a shadow threshold and below a saturation level.
``"trimmed"`` (:func:`solve_trimmed`)
    rank trimming: per pixel the darkest and brightest fractions of the readings are dropped
    (30 % / 30 %), then least squares on the rest.
``"irls"`` (:func:`solve_irls`)
    iteratively reweighted least squares, an M-estimator (Huber 1981 [2]_) with a Tukey biweight,
    Cauchy or L1 loss (``loss=``; L1 is the sparse-error regression of Ikehata et al. 2012 [3]_
    solved by IRLS), the attached shadow (``n . s <= 0``) excluded, started from the rank-trimmed
    solution. It assumes the outliers are a minority of each pixel's readings.

The default robust method is in :mod:`.robust`.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining surface orientation from multiple
   images", Optical Engineering 19(1), 139-144, 1980.
.. [2] P. J. Huber, *Robust Statistics*, Wiley, 1981.
.. [3] S. Ikehata, D. Wipf, Y. Matsushita, K. Aizawa, "Robust photometric stereo using sparse
   regression", CVPR 2012.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ReadingFit",
    "rank_trim_weights",
    "solve_irls",
    "solve_ls",
    "solve_shadow",
    "solve_trimmed",
    "weighted_least_squares",
]


@dataclass(frozen=True)
class ReadingFit:
    """The solution of one solver for all pixels.

    Attributes
    ----------
    b : ndarray, shape (P, 3), float64
        ``rho n`` per pixel (0 where ill-conditioned).
    weights : ndarray, shape (K, P), float32, or None
        The weight of every reading in the final solve (None: all readings, weight 1).
    ill_conditioned : ndarray of bool, shape (P,)
        Pixels whose weighted 3 x 3 system was singular (near-coplanar kept lights).
    """

    b: NDArray[np.float64]
    weights: NDArray[np.float32] | None
    ill_conditioned: NDArray[np.bool_]


def weighted_least_squares(
    S: NDArray[np.float64], M: NDArray[np.floating[Any]], W: NDArray[np.floating[Any]]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Per-pixel ``min_b sum_k W_kp (M_kp - s_k.b_p)^2``, all pixels at once.

    Returns ``b`` (P, 3) and the ill-conditioned pixels (determinant of the weighted ``S^T S``
    below 1e-6 of the cube of its mean eigenvalue), which get ``b = 0``. The symmetric 3 x 3
    systems are solved by their adjugate (closed form), about 5x faster than a batched LAPACK
    solve at these sizes.
    """
    # float32 products (sums of at most K terms of size <= 1: 1e-7 relative), float64 solve
    SS = np.einsum("ki,kj->kij", S, S).reshape(-1, 9)[:, [0, 1, 2, 4, 5, 8]].astype(np.float32)
    W32 = W.astype(np.float32, copy=False)
    a, b_, c, d, e, f = (SS.T @ W32).astype(np.float64)  # upper triangle of sum_k w s s^T
    r0, r1, r2 = (S.T.astype(np.float32) @ (W32 * M)).astype(np.float64)
    c00 = d * f - e * e
    c01 = c * e - b_ * f
    c02 = b_ * e - c * d
    c11 = a * f - c * c
    c12 = b_ * c - a * e
    c22 = a * d - b_ * b_
    det = a * c00 + b_ * c01 + c * c02
    tr = (a + d + f) / 3.0
    bad = ~(det > 1e-6 * np.maximum(tr, 1e-300) ** 3)
    inv = np.where(bad, 0.0, 1.0 / np.where(bad, 1.0, det))
    x = np.stack(
        [c00 * r0 + c01 * r1 + c02 * r2, c01 * r0 + c11 * r1 + c12 * r2,
         c02 * r0 + c12 * r1 + c22 * r2], axis=1,
    ) * inv[:, None]
    return x, bad


def solve_ls(S: NDArray[np.float64], M: NDArray[np.float32], **_: Any) -> ReadingFit:
    """Least squares with one pseudo-inverse ``b = S^+ M`` (Woodham 1980)."""
    pinv = np.linalg.pinv(S).astype(np.float32)
    b = (pinv @ M).T.astype(np.float64)
    return ReadingFit(b, None, np.zeros(M.shape[1], bool))


def solve_shadow(
    S: NDArray[np.float64], M: NDArray[np.float32], *, shadow_threshold: float = 0.005,
    shadow_reference: str = "global", saturation: float | None = None, **_: Any,
) -> ReadingFit:
    """Keep readings above ``shadow_threshold`` x the brightest reading of all masked pixels
    (``shadow_reference="global"``; DiLiGenT ball 3.19 deg) or of the pixel itself
    (``"pixel"``; 4.14 deg), and below ``saturation`` (image units) when given."""
    if shadow_reference == "global":
        peak = np.asarray(M.max() if M.size else 0.0)
    elif shadow_reference == "pixel":
        peak = M.max(axis=0, keepdims=True)
    else:
        raise ValueError(
            f'"{shadow_reference}" shadow_reference is invalid, it must be one of global, pixel'
        )
    keep = M > shadow_threshold * peak
    if saturation is not None:
        keep &= M < saturation
    W = keep.astype(np.float32)
    b, bad = weighted_least_squares(S, M, W)
    return ReadingFit(b, W, bad)


def rank_trim_weights(
    M: NDArray[np.float32], trim_low: float, trim_high: float
) -> NDArray[np.float32]:
    """0/1 weights keeping, per pixel, the readings ranked between the darkest ``trim_low`` and
    the brightest ``trim_high`` fractions of the K readings (and above 0)."""
    k = M.shape[0]
    lo = int(np.floor(trim_low * k))
    hi = int(np.floor(trim_high * k))
    if k - lo - hi < 3:
        raise ValueError(
            f"trimming {lo} darkest and {hi} brightest of {k} readings leaves fewer than 3; "
            "expected trim_low + trim_high < 1 - 3/K"
        )
    srt = np.sort(M.T, axis=1)  # (P, K): one sort, contiguous rows
    low = srt[:, lo] if lo > 0 else np.full(M.shape[1], -np.inf, np.float32)
    high = srt[:, k - hi - 1]
    keep = (M >= low) & (M <= high) & (M > 0)
    return keep.astype(np.float32)


def solve_trimmed(
    S: NDArray[np.float64], M: NDArray[np.float32], *, trim_low: float = 0.3,
    trim_high: float = 0.3, **_: Any,
) -> ReadingFit:
    """Rank trimming (see :func:`rank_trim_weights`), then least squares on the rest."""
    W = rank_trim_weights(M, trim_low, trim_high)
    b, bad = weighted_least_squares(S, M, W)
    return ReadingFit(b, W, bad)


def _robust_scale(absr: NDArray[np.float32], W: NDArray[np.float32]) -> NDArray[np.float32]:
    """1.4826 x the median of |r| over the readings with W > 0, per pixel (MAD scale)."""
    k = absr.shape[0]
    srt = np.sort(np.where(W > 0, absr, np.float32(np.inf)).T, axis=1)
    count = (W > 0).sum(axis=0)
    med = srt[np.arange(absr.shape[1]), np.clip((count - 1) // 2, 0, k - 1)]
    return (1.4826 * np.where(np.isfinite(med), med, 0.0)).astype(np.float32)


def _irls_weights(r: NDArray[np.float32], sigma: NDArray[np.float32], loss: str,
                  c: float) -> NDArray[np.float32]:
    u = r / (np.float32(c) * sigma)
    if loss == "tukey":
        t = 1 - u * u
        return np.where(t > 0, t * t, np.float32(0))
    # casts: numpy's stubs make 1 / float32 float64; NEP 50 keeps it float32
    if loss == "cauchy":
        return cast("NDArray[np.float32]", 1 / (1 + u * u))
    if loss == "l1":  # IRLS for the L1 (sparse-error) regression of Ikehata et al. 2012
        return cast("NDArray[np.float32]", 1 / np.maximum(np.abs(r), sigma))
    raise ValueError(f'"{loss}" loss is invalid, it must be one of tukey, cauchy, l1')


def solve_irls(
    S: NDArray[np.float64], M: NDArray[np.float32], *, trim_low: float = 0.3,
    trim_high: float = 0.3, loss: str = "tukey", tukey_c: float | None = None,
    iterations: int = 10, min_scale: float = 1e-4, **_: Any,
) -> ReadingFit:
    """IRLS M-estimator (Huber 1981) started from the rank-trimmed solution.

    ``loss="tukey"`` (biweight, c = 4.685 sigma: 95 % Gaussian efficiency), ``"cauchy"``
    (c = 2.385 sigma) or ``"l1"`` (the sparse-error regression of Ikehata et al. 2012 solved by
    IRLS). Sigma per pixel is the MAD of the current inliers' residuals, floored at
    ``min_scale`` x the pixel's brightest reading. Readings predicted in attached shadow
    (n . s <= 0) get weight 0: the linear model does not hold there. On DiLiGenT ball it gives
    1.96 deg; on the RPS bunny, whose broad specular lobes lift a third of the readings, it
    settles at 4.1 deg.
    """
    c = tukey_c if tukey_c is not None else {"tukey": 4.685, "cauchy": 2.385}.get(loss, 1.0)
    if loss not in ("tukey", "cauchy", "l1"):
        raise ValueError(f'"{loss}" loss is invalid, it must be one of tukey, cauchy, l1')
    W = rank_trim_weights(M, trim_low, trim_high)
    b, bad = weighted_least_squares(S, M, W)
    S32 = S.astype(np.float32)
    peak = np.maximum(M.max(axis=0), np.float32(1e-12))
    for _it in range(iterations):  # `_` is the **kwargs
        pred = S32 @ b.T.astype(np.float32)  # (K, P)
        r = M - pred
        lit = (pred > 0) & (M > 0)
        sigma = np.maximum(_robust_scale(np.abs(r), W), np.float32(min_scale) * peak)
        Wn = _irls_weights(r, sigma, loss, c) * lit
        b_new, bad = weighted_least_squares(S, M, Wn)
        W = Wn
        step = float(np.max(np.abs(b_new - b))) if b.size else 0.0
        b = b_new
        if step <= 1e-7 * float(peak.max()):
            break
    return ReadingFit(b, W, bad)
