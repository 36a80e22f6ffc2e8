"""Lamp strengths: estimating unknown light intensities together with the normals, and noticing
when intensities that were not given look unequal.

With distant lights of unknown strengths ``e_k`` a Lambertian reading is ``I_kp = e_k s_k . b_p``,
so the reading matrix is ``M = diag(e) S B``. For K >= 4 lights (Cho et al. [3]_) in general
position the only ambiguity left is one global scale (it moves the albedo, not the normals):
``diag(e) S = diag(e') S A`` forces ``A`` to map each ``s_k`` onto a multiple of itself, i.e. ``A =
c I``.

Closed form for a given set of inlier readings: with ``u_k = 1 / e_k`` every inlier satisfies
``u_k M_kp - s_k . b_p = 0``, linear in ``(u, b)``. Eliminating each pixel's ``b_p`` (least squares
over its own inliers ``W_p``) leaves ``sum_p |(I - P_p) D_p u|^2`` with ``D_p = diag(M_p)`` and
``P_p`` the projector onto the span of the pixel's inlier lights, i.e. the quadratic form

    A = diag(sum_p w_kp M_kp^2) - G G^T,   G = [D_1 Q_1, ..., D_P Q_P],  Q_p Q_p^T = P_p,

a K x K matrix built with one matrix product; ``u`` is its eigenvector of the smallest
eigenvalue. The inliers come from the chosen solver (the robust method's band), so the estimate
alternates, as PSBox's [1]_ and Quéau et al.'s [2]_ refinements of the lighting do: solve the
normals with the current strengths, recompute the strengths in closed form from the readings the
solver kept, until they move by less than 0.1 % (3-10 rounds on the renders of the tests).
Strengths are returned with a geometric mean of 1.

References
----------
.. [1] Y. Xiong, "PSBox: a Matlab toolbox for photometric stereo", 2014 (light-strength
   estimation by alternation).
.. [2] Y. Quéau, T. Wu, F. Lauze, J.-D. Durou, D. Cremers, "A non-convex variational approach to
   photometric stereo under inaccurate lighting", CVPR 2017 (lighting intensities refined with
   the normals).
.. [3] D. Cho, Y. Matsushita, Y.-W. Tai, I. S. Kweon, "Photometric stereo under non-uniform light
   intensities and exposures", ECCV 2016 (the strength ambiguity and its resolution).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.radiometry.photometric.solvers import ReadingFit

__all__ = [
    "UNEQUAL_LAMPS_RATIO",
    "estimate_intensities",
    "lamp_strengths_closed_form",
    "lamp_strengths_from_fit",
    "unequal_lamps_message",
]

#: Spread (largest / smallest estimated strength) above which missing intensities are reported
#: as looking unequal. Measured: equal lamps 1.02-1.12 on the 16- and 10-light renders of the
#: tests (highlights, shadows, noise; 10 seeds), 1.07 on the RPS bunny and on DiLiGenT ball
#: divided by its own intensities; unequal: DiLiGenT ball without them 5.87 (their true spread
#: 6.0), PSBox 2.27.
UNEQUAL_LAMPS_RATIO = 1.25


def lamp_strengths_from_fit(
    S: NDArray[np.float64], M: NDArray[np.float32], fit: ReadingFit, *, min_shade: float = 0.1,
) -> NDArray[np.float64]:
    """Relative strength of each light from one fit: the median of ``M / (s_k.b)`` over the
    readings the fit used whose predicted shading is above ``min_shade``; geometric mean 1.

    A light with no usable reading gets strength 1.
    """
    pred = S @ fit.b.T  # (K, P)
    rho = np.linalg.norm(fit.b, axis=1)
    use = (pred > min_shade * rho) & (M > 0)
    if fit.weights is not None:
        use &= fit.weights > 0
    ratio = np.where(use, M / np.where(use, pred, 1.0), np.inf)
    srt = np.sort(ratio, axis=1)
    count = use.sum(axis=1)
    med = np.where(
        count > 0,
        0.5 * (srt[np.arange(len(S)), np.clip((count - 1) // 2, 0, None)]
               + srt[np.arange(len(S)), np.clip(count // 2, 0, srt.shape[1] - 1)]),
        1.0,
    )
    med = np.where(np.isfinite(med) & (med > 0), med, 1.0)
    return med / np.exp(np.mean(np.log(med)))


def lamp_strengths_closed_form(
    S: NDArray[np.float64], M: NDArray[np.float32], W: NDArray[np.floating[Any]] | NDArray[np.bool_], *,
    chunk: int = 16384,
) -> NDArray[np.float64] | None:
    """Relative strengths (geometric mean 1) from the inlier readings ``W > 0`` in closed form
    (module docstring); None when the eigenvector is not of one sign (too few inliers)."""
    k = len(S)
    A = np.zeros((k, k))
    diag = np.zeros(k)
    for start in range(0, M.shape[1], chunk):
        w = np.asarray(W[:, start:start + chunk] > 0, np.float64)
        m = M[:, start:start + chunk].astype(np.float64)
        ok = w.sum(axis=0) >= 4
        if not ok.any():
            continue
        w, m = w[:, ok], m[:, ok]
        N = np.einsum("kp,ki,kj->pij", w, S, S)
        try:
            Linv = np.linalg.inv(np.linalg.cholesky(N))  # (P, 3, 3), N = L L^T
        except np.linalg.LinAlgError:
            keep = np.linalg.eigvalsh(N)[:, 0] > 1e-9
            w, m, N = w[:, keep], m[:, keep], N[keep]
            Linv = np.linalg.inv(np.linalg.cholesky(N))
        Q = np.sqrt(w.T)[:, :, None] * np.einsum("ki,pji->pkj", S, Linv)  # (P, K, 3)
        G = (m.T[:, :, None] * Q).transpose(1, 0, 2).reshape(k, -1)
        A -= G @ G.T
        diag += (w * m * m).sum(axis=1)
    A += np.diag(diag)
    _, vecs = np.linalg.eigh(A)
    u = vecs[:, 0]
    u = u * np.sign(u.sum())
    if not np.all(u > 0):
        return None
    e = 1.0 / u
    return e / np.exp(np.mean(np.log(e)))


def estimate_intensities(
    S: NDArray[np.float64], M: NDArray[np.float32],
    solver: Callable[..., ReadingFit], *, iterations: int = 20, tol: float = 1e-3,
    **options: Any,
) -> tuple[NDArray[np.float64], ReadingFit, int]:
    """Alternate the normals (``solver``) and the lamp strengths (see the module docstring).

    Returns
    -------
    strengths : (K,) relative intensities, geometric mean 1
    fit : the solver's fit on ``M / strengths``
    iterations : the number of alternations done
    """
    e = np.ones(len(S))
    fit = solver(S, M, **options)
    done = 0
    for _ in range(iterations):
        done += 1
        Me = (M / e[:, None]).astype(np.float32)
        W: NDArray[np.floating[Any]] | NDArray[np.bool_] | None = fit.weights
        if W is None:  # least squares: every lit reading
            W = ((S @ fit.b.T) > 0) & (Me > 0)
        step = lamp_strengths_closed_form(S, Me, W)
        if step is None:
            step = lamp_strengths_from_fit(S, Me, fit)
        e = e * step
        e /= np.exp(np.mean(np.log(e)))
        fit = solver(S, (M / e[:, None]).astype(np.float32), **options)
        if np.max(np.abs(np.log(step))) < tol:
            break
    return e, fit, done


def unequal_lamps_message(strengths: NDArray[np.float64]) -> str | None:
    """A one-line warning when estimated strengths spread more than :data:`UNEQUAL_LAMPS_RATIO`,
    else None."""
    e = np.asarray(strengths, np.float64)
    hi, lo = int(np.argmax(e)), int(np.argmin(e))
    ratio = float(e[hi] / e[lo])
    if ratio <= UNEQUAL_LAMPS_RATIO:
        return None
    return (
        f"light intensities were not given but the images suggest unequal lamps: light {hi + 1} "
        f"looks {ratio:.2f}x as strong as light {lo + 1}; give the intensities or estimate them "
        "(estimate_intensities=True, --estimate-intensities)"
    )
