"""Debevec & Malik (1997) response recovery: our own sparse least-squares solver.

The method fits ``g(z) = ln f^{-1}(z)`` on code levels and ``ln E_i`` for sample pixels so that
``g(z_ij) = ln E_i + ln t_j`` (eq. 2 of [1]_), with hat weights and a weighted second-difference
smoothness term (eq. 3). Differences from OpenCV's ``CalibrateDebevec``:

* **Only observations count.** Weights are the hat of eq. (4) over the valid code range
  (zero at the black and saturation levels found in the data,
  ``camoptics.radiometry.response._stack.detect_clip_levels()``), and a pixel is no observation at an
  exposure longer than one where it was already saturated
  (``camoptics.radiometry.response._stack.observation_mask()``): a clipped pixel that reads 252
  because of noise added after the clip no longer pulls the top of the curve.
* **Value-stratified sampling** (``camoptics.radiometry.response._stack.sample_pixels()``) that
  guarantees ``N (P - 1) > levels``, instead of a fixed grid of ~70 pixels.
* **Sparse normal equations, reduced exactly.** Its normal equations are block-diagonal in the
  ``ln E_i`` unknowns, which are eliminated exactly (Schur complement), leaving an ``L x L``
  system in ``g`` assembled from the observations alone. The cost is linear in the number of
  observations.
* **Smoothness: a fixed ratio by default, cross-validation on request.** ``calibrate_debevec1997``
  uses ``smoothness="auto"``: a fixed smoothness-to-data ratio ``DEFAULT_KAPPA`` (1000, the
  lowest worst case of 1000-10000 over the six rendered brackets of the tests at two scene
  seeds); ``smoothness="cv"`` cross-validates it, which picks kappa 1-37 there and is worse
  (0.007-0.043 RMS ln): held-out pixels share the noise-in-the-codes bias and cannot see the
  ambiguity periodic in log exposure that only the smoothness removes (README, "Response"). The
  weight is parametrised as ``lambda^2 = kappa * sum(w_ij^2) / sum(w_k^2) * (L/256)^4`` (a
  ratio ``kappa`` between the total smoothness and data weights, the ``L^4`` factor making it
  independent of the number of levels). With ``"cv"``, ``kappa`` is the value whose curve,
  fitted on one half of the sample pixels, best explains the other half (cross-validation [3]_:
  two-fold, both ways, on a log grid refined by a parabola); the held-out error needs no extra
  solve: after eliminating the held-out pixels' own ``ln E_i`` it is the quadratic form
  ``g^T H_B g - 2 c_B^T g + K_B`` of their reduced normal equations. ``"lcurve"`` takes the
  corner of the L-curve (Hansen 1992 [2]_); a number is Debevec's lambda itself.
* **Monotonicity as a constraint in the solve** (``monotone=True``): when the unconstrained
  curve has a decreasing step, ``g`` is re-solved in its increments ``d_k = g(k+1) - g(k)``
  with the gauge ``g(mid) = 0`` as the quadratic program ``min |R d - y|^2, d >= 0`` (``R``
  the Cholesky factor of the reduced normal matrix), with :func:`scipy.optimize.nnls`
  (Lawson-Hanson non-negative least squares).

References
----------
.. [1] P. E. Debevec, J. Malik, "Recovering High Dynamic Range Radiance Maps from Photographs",
   Proc. SIGGRAPH 1997, pp. 369-378, eqs. (2)-(4) and the gsolve listing in its appendix.
.. [2] P. C. Hansen, "Analysis of discrete ill-posed problems by means of the L-curve",
   SIAM Review 34(4):561-580, 1992.
.. [3] T. Hastie, R. Tibshirani, J. Friedman, "The Elements of Statistical Learning", 2nd ed.,
   Springer 2009, section 7.10 (cross-validation).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from camoptics.core.batch import single_threaded_blas
from camoptics.radiometry.response._stack import (
    channel_sample,
    code_weights,
    prepare_stack,
    response_kernel,
)
from camoptics.radiometry.response.curve import ResponseCurve, normalize_inverse_response
from camoptics.radiometry.response.quality import (
    errors_in_variables_correction,
    estimate_noise_codes,
    judging_samples,
    quality_report,
)

__all__ = ["DEFAULT_KAPPA", "KAPPA_GRID", "calibrate_debevec1997", "solve_g"]

#: Smoothness-to-data weight ratio of ``smoothness="auto"`` (the rule before cross-validation).
DEFAULT_KAPPA = 1000.0

#: The log grid ``kappa`` is cross-validated on (then refined by a parabola through the best
#: three points).
KAPPA_GRID = tuple(float(v) for v in np.logspace(0, 5, 11))

#: Floor of the smoothness weights, as a fraction of their largest (the hat weight 6 levels in
#: from a clipping level, per 256): it keeps the levels beyond the valid range smooth (they are
#: extrapolated from it, linearly in ``g``) without stiffening the toe and shoulder inside it.
#: Measured (worst channel, codes 10..245, six renders x three scenes x two sampler seeds):
#: floors 0 / 0.02 / 0.05 / 0.1 give mean 0.0041 / 0.0040 / 0.0041 / 0.0049, worst 0.0082 /
#: 0.0082 / 0.0082 / 0.0081; the bundled end-to-end sample (codes 5..250) 0.0092 / 0.0091 /
#: 0.0072 / 0.0127: 0.1 stiffened its toe (-0.04 to -0.07 in ln at codes 6-10).
SMOOTH_FLOOR = 0.05


def reduced_normal_equations(
    z: NDArray[np.intp],
    a: NDArray[np.float64],
    log_t: NDArray[np.float64],
    L: int,
    constant: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """Data part of the normal equations in ``g`` after eliminating ``ln E_i`` exactly.

    The data rows ``sqrt(a_ij) (g[z_ij] - ln E_i) = sqrt(a_ij) ln t_j`` (``a_ij`` the squared
    weight of observation ``ij``, 0 for a non-observation) give normal equations whose
    ``ln E_i`` block is diagonal; with ``U`` the sparse ``N x L`` matrix of ``a_ij`` at
    ``(i, z_ij)`` and ``s_i = sum_j a_ij``,
    ``H = diag(sum a at z) - U^T diag(1/s) U`` and the matching right-hand side.

    With ``constant=False`` the constant ``K`` (needed only to compare residuals, by the
    L-curve and the cross-validation) is not computed and returned as NaN.

    Returns
    -------
    H : ndarray (L, L), c : ndarray (L,), total_weight : float, K : float
        The data term is ``g^T H g - 2 c^T g + K``; ``total_weight = sum(a_ij)``.
    """
    s = a.sum(axis=1)
    keep = s > 0
    if not keep.all():
        z, a, s = z[keep], a[keep], s[keep]
    nz = a > 0
    # observations, pixel by pixel (a boolean mask reads them in the order of np.nonzero)
    per_pixel = np.count_nonzero(nz, axis=1)
    rows = np.repeat(np.arange(z.shape[0]), per_pixel)
    cols = z[nz]
    vals = a[nz]
    inv_s = np.repeat(1.0 / s, per_pixel)
    M = _pair_matrix(rows, cols, vals, inv_s, z.shape[1], L)
    ab = a * log_t[None, :]
    abs_ = ab.sum(axis=1)
    kernel = response_kernel()
    if kernel is not None:
        # the three bincounts below in one pass, the same sums in the same order; the pair table
        # symmetrised in blocks (numpy's transposed read misses the cache)
        diag, c1, c2 = np.zeros(L), np.zeros(L), np.zeros(L)
        N, P = z.shape
        kernel.rne_vectors(
            np.ascontiguousarray(z, np.int64), np.ascontiguousarray(a, np.float64),
            np.ascontiguousarray(log_t, np.float64), np.ascontiguousarray(s, np.float64),
            np.ascontiguousarray(abs_, np.float64), N, P, L, diag, c1, c2,
        )
        c = c1 - c2
        H = M
        kernel.reduce_pairs(H, diag, L)
    else:
        # diagonal: sum a_ij - a_ij^2 / s_i (the pairs of an observation with itself)
        diag = cast("NDArray[np.float64]", np.bincount(cols, weights=vals - vals * vals * inv_s, minlength=L))
        H = M + M.T
        np.negative(H, out=H)
        H[np.diag_indices(L)] += diag
        # c = sum_ij a_ij ln t_j e_z - sum_i (sum_j a_ij ln t_j) a_i / s_i
        c = cast("NDArray[np.float64]", np.bincount(cols, weights=ab[nz], minlength=L) - np.bincount(
            cols, weights=(a * (abs_ / s)[:, None])[nz], minlength=L
        ))
    K = float(np.sum(ab * log_t[None, :]) - np.sum(abs_**2 / s)) if constant else float("nan")
    return H, c, float(vals.sum()), K


def _pair_matrix(
    rows: NDArray[np.intp], cols: NDArray[np.intp], vals: NDArray[np.float64],
    inv_s: NDArray[np.float64], P: int, L: int,
) -> NDArray[np.float64]:
    """``sum_i a_i a_i^T / s_i`` over the pairs of different observations of each pixel.

    The pairs are entries ``d`` apart in the pixel-ordered list of observations: one bincount
    on ``L * L`` (no work on non-observations), or the same sums in the same order in the
    compiled kernel (``camoptics.radiometry.response._histc``, when it was built).
    """
    kernel = response_kernel()
    if kernel is not None:
        M = np.zeros((L, L))
        kernel.pair_products(
            np.ascontiguousarray(rows, np.int64), np.ascontiguousarray(cols, np.int64),
            np.ascontiguousarray(vals, np.float64),
            np.ascontiguousarray(inv_s, np.float64), P, L, M,
        )
        return M
    flat_parts, w_parts = [], []
    for d in range(1, P):
        e = np.flatnonzero(rows[:-d] == rows[d:])
        if e.size == 0:
            break
        flat_parts.append(cols[e] * L + cols[e + d])
        w_parts.append(vals[e] * vals[e + d] * inv_s[e])
    if not flat_parts:
        return np.zeros((L, L))
    # cast: numpy's stubs type bincount as intp, also with float weights (then it returns float64)
    return cast("NDArray[np.float64]", np.bincount(
        np.concatenate(flat_parts), weights=np.concatenate(w_parts), minlength=L * L
    ).reshape(L, L))


def smoothness_matrix(L: int, w: NDArray[np.float64]) -> NDArray[np.float64]:
    """``D2^T diag(w^2) D2``: weighted second differences at levels 1..L-2 (eq. 3 of [1]).

    ``w`` is floored at a tenth of its maximum so that levels outside the valid code range are
    still smooth (they are then extrapolated from the fitted range, linearly in ``g``).
    """
    ws = np.maximum(w[1:-1], SMOOTH_FLOOR * float(w.max()))
    q = ws**2
    stencil = (1.0, -2.0, 1.0)
    out = np.zeros((L, L))
    r = np.arange(L - 2)
    # the pentadiagonal product, stencil pair by stencil pair (rows r of D2 touch r..r+2)
    for i, ci in enumerate(stencil):
        for j, cj in enumerate(stencil):
            out[r + i, r + j] += (ci * cj) * q
    return out


def _lam2(kappa: float, total: float, w: NDArray[np.float64], L: int) -> float:
    ws = np.maximum(w[1:-1], SMOOTH_FLOOR * float(w.max()))
    return kappa * total / float(np.sum(ws**2)) * (L / 256.0) ** 4


def _solve_free(H: NDArray[np.float64], c: NDArray[np.float64], mid: int) -> NDArray[np.float64]:
    """Minimiser of ``g^T H g - 2 c^T g`` with ``g(mid) = 0`` (drop that row and column)."""
    n = H.shape[0] - 1

    def without_mid() -> NDArray[np.float64]:
        # one copy without row and column mid, row by row; H is exactly symmetric (the pair table
        # is symmetrised, the smoothness stencil is), so its transpose, the Fortran-ordered view
        # LAPACK takes without a copy, is the same matrix
        Hk = np.empty((n, n))
        Hk[:mid, :mid] = H[:mid, :mid]
        Hk[:mid, mid:] = H[:mid, mid + 1 :]
        Hk[mid:, :mid] = H[mid + 1 :, :mid]
        Hk[mid:, mid:] = H[mid + 1 :, mid + 1 :]
        Hk[np.diag_indices_from(Hk)] += 1e-10 * float(np.trace(Hk)) / n
        return Hk.T

    ck = np.delete(c, mid)
    # one LAPACK call (Cholesky factor and solve): scipy.linalg.solve's checks cost more than
    # the 255 x 255 factorisation itself
    _, gk, info = scipy.linalg.lapack.dposv(without_mid(), ck, overwrite_a=1)
    if info != 0:  # not positive definite to working precision: LU with partial pivoting
        gk = scipy.linalg.solve(without_mid(), ck, check_finite=False)
    return np.insert(gk, mid, 0.0)


def _quad(H: NDArray[np.float64], c: NDArray[np.float64], K: float, g: NDArray[np.float64]) -> float:
    return float(g @ H @ g - 2.0 * c @ g + K)


def cross_validate_kappa(
    folds: Sequence[tuple[NDArray[np.float64], NDArray[np.float64], float, float]],
    S: NDArray[np.float64],
    w: NDArray[np.float64],
    L: int,
    grid: Sequence[float] = KAPPA_GRID,
) -> tuple[float, NDArray[np.float64]]:
    """Two-fold cross-validated smoothness ratio ``kappa`` (module notes).

    ``folds`` are the reduced normal equations ``(H, c, total, K)`` of two disjoint halves of
    the sample pixels. Returns the chosen ``kappa`` and the held-out error on ``grid``.
    """
    mid = L // 2
    err = np.zeros(len(grid))
    for k, kappa in enumerate(grid):
        for a, b in ((0, 1), (1, 0)):
            Ha, ca, ta, _ = folds[a]
            Hb, cb, _, Kb = folds[b]
            g = _solve_free(Ha + _lam2(kappa, ta, w, L) * S, ca, mid)
            err[k] += _quad(Hb, cb, Kb, g)
    x = np.log(np.asarray(grid))
    k = int(np.argmin(err))
    if 0 < k < len(grid) - 1:
        y0, y1, y2 = err[k - 1], err[k], err[k + 1]
        den = y0 - 2.0 * y1 + y2
        step = 0.5 * (y0 - y2) / den if den > 0 else 0.0
        return float(np.exp(x[k] + np.clip(step, -0.5, 0.5) * (x[1] - x[0]))), err
    return float(grid[k]), err


def _increments_basis(L: int) -> NDArray[np.float64]:
    """Matrix ``C`` (L x L-1) with ``g = C d``, ``d_k = g(k+1) - g(k)``, ``g(L//2) = 0``."""
    mid = L // 2
    C = np.zeros((L, L - 1))
    rows = np.arange(L)[:, None]
    cols = np.arange(L - 1)[None, :]
    C[(cols >= mid) & (cols < rows)] = 1.0  # z > mid: g(z) = sum_{k=mid}^{z-1} d_k
    C[(cols < mid) & (cols >= rows)] = -1.0  # z < mid: g(z) = -sum_{k=z}^{mid-1} d_k
    return C


def _solve_monotone(H: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Minimiser of ``g^T H g - 2 c^T g`` over non-decreasing ``g`` with ``g(mid) = 0``."""
    L = H.shape[0]
    C = _increments_basis(L)
    Hd = C.T @ H @ C
    cd = C.T @ c
    ridge = 1e-10 * float(np.trace(Hd)) / Hd.shape[0]
    Hd[np.diag_indices_from(Hd)] += ridge
    R = scipy.linalg.cholesky(Hd, lower=False, check_finite=False)
    # min |R d - y|^2 subject to d >= 0, with R^T y = c_d: non-negative least squares
    # (Lawson & Hanson), the same minimiser as the quadratic program in d
    y = scipy.linalg.solve_triangular(R, cd, trans="T", lower=False, check_finite=False)
    d, _ = nnls(R, y, maxiter=50 * R.shape[1])
    return C @ d


def _lcurve_kappa(
    H: NDArray[np.float64], c: NDArray[np.float64], K: float, S: NDArray[np.float64],
    total: float, w: NDArray[np.float64], L: int, n: int = 31,
) -> float:
    """``kappa`` at the corner of the L-curve: maximum curvature of (log residual, log roughness)."""
    grid = DEFAULT_KAPPA * np.logspace(-3, 3, n)
    rho, eta = np.empty(n), np.empty(n)
    for k, kappa in enumerate(grid):
        g = _solve_free(H + _lam2(kappa, total, w, L) * S, c, L // 2)
        rho[k] = max(_quad(H, c, K, g), 1e-300)
        eta[k] = max(float(g @ S @ g), 1e-300)
    x, y, t = np.log(rho), np.log(eta), np.log(grid)
    dx, dy = np.gradient(x, t), np.gradient(y, t)
    ddx, ddy = np.gradient(dx, t), np.gradient(dy, t)
    curv = (dx * ddy - ddx * dy) / np.maximum((dx**2 + dy**2) ** 1.5, 1e-300)
    return float(grid[int(np.argmax(curv[1:-1])) + 1])


def solve_g(
    z: NDArray[np.intp],
    obs: NDArray[np.bool_],
    times_s: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    smoothness: float | str = "cv",
    kappa: float = DEFAULT_KAPPA,
    monotone: bool = True,
    design_weight: NDArray[np.float64] | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[NDArray[np.float64], float, float]:
    """Solve for ``g = ln f^{-1}`` on ``L = w.size`` levels from sample levels ``z`` (N, P).

    Parameters
    ----------
    z : ndarray of int, shape (N, P)
        Code levels of N sample pixels in P exposures.
    obs : ndarray of bool, shape (N, P)
        Which of them are observations (``camoptics.radiometry.response._stack.observation_mask()``).
    times_s : ndarray, shape (P,)
        Exposure times in seconds.
    w : ndarray, shape (L,)
        Code weights (hat over the valid range).
    smoothness : "cv", "auto", "lcurve" or float
        How the smoothness weight is chosen (module notes), or Debevec's lambda itself (with
        weights normalised to 1 at mid-range).
    kappa : float
        Smoothness-to-data weight ratio of the ``"auto"`` rule.
    monotone : bool
        Constrain ``g`` to be non-decreasing.
    design_weight : ndarray (N,), optional
        Per-pixel weight of the equations (the sampler's inverse inclusion probability).
    rng : numpy.random.Generator, optional
        Splits the pixels into the two cross-validation folds.

    Returns
    -------
    g : ndarray (L,), with ``g(L//2) = 0``; lambda : float used; kappa : float used
    """
    L = w.size
    a = (w[z] * obs) ** 2
    if design_weight is not None:
        a = a * design_weight[:, None]
    log_t = np.log(times_s)
    S = smoothness_matrix(L, w)
    H, c, total, K = reduced_normal_equations(z, a, log_t, L, constant=smoothness == "lcurve")
    if smoothness == "cv":
        rng = np.random.default_rng(0) if rng is None else rng
        fold = rng.random(z.shape[0]) < 0.5
        folds = [reduced_normal_equations(z[f], a[f], log_t, L) for f in (fold, ~fold)]
        kappa, _ = cross_validate_kappa(folds, S, w, L)
        lam2 = _lam2(kappa, total, w, L)
    elif smoothness == "auto":
        lam2 = _lam2(kappa, total, w, L)
    elif smoothness == "lcurve":
        kappa = _lcurve_kappa(H, c, K, S, total, w, L)
        lam2 = _lam2(kappa, total, w, L)
    else:
        try:
            lam = float(smoothness)
        except (TypeError, ValueError):
            lam = float("nan")
        if not np.isfinite(lam) or lam < 0:
            raise ValueError(
                f"expected smoothness 'cv', 'auto', 'lcurve' or a non-negative number, "
                f"got {smoothness!r}"
            )
        lam2 = lam**2
        kappa = lam2 / max(_lam2(1.0, total, w, L), 1e-300)
    Hl = H + lam2 * S
    g = _solve_free(Hl, c, L // 2)
    if monotone and np.any(np.diff(g) < 0):
        g = _solve_monotone(Hl, c)
    return g, float(np.sqrt(lam2)), float(kappa)


def calibrate_debevec1997(
    images: Sequence[ArrayLike],
    exposure_times: ArrayLike,
    *,
    samples: int = 5000,
    smoothness: float | str = "auto",
    kappa: float = DEFAULT_KAPPA,
    monotone: bool = True,
    mask: ArrayLike | None = None,
    black: int | None = None,
    saturation: int | None = None,
    bit_depth: int | None = None,
    levels: int | None = None,
    exclude_edges: float = 0.25,
    noise_correction: bool = True,
    seed: int = 0,
) -> ResponseCurve:
    """Recover the inverse response of a camera from a bracket (Debevec & Malik 1997).

    Parameters
    ----------
    images : sequence of array_like, each (H, W) or (H, W, C)
        Integer-coded exposures of a static scene (8-bit, or 10-16-bit).
    exposure_times : array_like, shape (P,)
        Exposure times in seconds, strictly monotone in image order.
    samples : int
        Target number of sample pixels per channel (raised to satisfy ``N (P-1) > levels``),
        cut where the pixels are seen in more than 5 exposures on average so that the sample
        holds about ``5 * samples`` observations. 5000 was the best of 1000-5000 on the six
        rendered brackets of the tests (worst channel 0.0046-0.0080 RMS ln error; 1000:
        0.0047-0.0099), and moves the real curves by <= 0.011 stops RMS from 20000 samples.
    smoothness : "auto", "cv", "lcurve" or float
        The fixed-ratio rule (default, ``kappa``), cross-validated smoothness, the L-curve
        corner, or Debevec's lambda (module notes).
    kappa : float
        Smoothness/data weight ratio of the ``"auto"`` rule.
    monotone : bool
        Constrain the curve to be non-decreasing inside the solve.
    mask : array_like of bool, (H, W), optional
        True where pixels may be sampled.
    black, saturation : int, optional
        Codes at or below / at or above which a sample is clipped; found from the histograms
        (the spike at each end) when omitted.
    bit_depth, levels : int, optional
        Bits per sample (from the dtype by default) and fitted levels (<= 1024 by default).
    exclude_edges : float
        Fraction of highest-contrast pixels not sampled.
    noise_correction : bool
        Remove the first-order bias that noise in the observed codes puts on the fitted curve
        (:func:`~camoptics.radiometry.response.quality.errors_in_variables_correction`; the noise is
        measured per code from the re-projection residuals, capped at twice the image noise).
        On the six rendered brackets of the tests it takes the worst channel's error from
        0.0046-0.0080 to 0.0035-0.0060 (the toes: -0.03 in ln at code 12 before).
    seed : int
        Seed of the sampler and of the cross-validation folds.

    Returns
    -------
    ResponseCurve

    References
    ----------
    .. [1] P. E. Debevec, J. Malik, SIGGRAPH 1997, eqs. (2)-(4).
    """
    rng = np.random.default_rng(seed)
    stack = prepare_stack(
        images, exposure_times, bit_depth=bit_depth, levels=levels, mask=mask,
        black=black, saturation=saturation, population=4 * samples, rng=rng,
    )
    gs, samples_used, index, noise = [], [], [], []
    lams, kappas = [], []
    scale = 2**stack.bit_depth / stack.levels
    W = code_weights(stack.clip, stack.levels)
    with single_threaded_blas():
        for c in range(stack.n_channels):
            z, obs, dw, idx = channel_sample(
                stack, c, samples, rng, exclude_edges, max_observations=5 * samples
            )
            g, lam, kap = solve_g(
                z, obs, stack.times_s, W[c], smoothness=smoothness, kappa=kappa,
                monotone=monotone, design_weight=dw, rng=rng,
            )
            sigma = estimate_noise_codes(stack, c, idx, obs)
            noise.append(sigma)
            if noise_correction:
                g = _corrected(g, z, obs, stack.times_s, W[c], 2.0 * sigma / scale, monotone)
            gs.append(g)
            samples_used.append((z, obs))
            index.append(idx)
            lams.append(lam)
            kappas.append(kap)
        inv = normalize_inverse_response(np.exp(np.stack(gs, axis=1)))
        q = quality_report(
            inv, samples_used, stack, smoothness_lambda=lams, smoothness_kappa=kappas,
            sample_index=index, noise_codes=noise,
            weighting="hat (Debevec & Malik eq. 4) over the valid code range",
            check_samples=judging_samples(stack, samples, seed),
        )
    params: dict[str, Any] = {
        "samples_requested": int(samples),
        "smoothness": smoothness if isinstance(smoothness, str) else float(smoothness),
        "kappa": kappas,
        "monotone": bool(monotone),
        "seed": int(seed),
        "exclude_edges": float(exclude_edges),
        "noise_correction": bool(noise_correction),
        **stack.clip.codes(stack.bit_depth, stack.levels),
    }
    return ResponseCurve(
        bit_depth=stack.bit_depth,
        method="debevec1997",
        inverse_response=inv,
        channels=stack.channels,
        quality=q,
        exposure_times_s=tuple(float(t) for t in stack.times_s),
        parameters=params,
    )


def _corrected(
    g: NDArray[np.float64],
    z: NDArray[np.intp],
    obs: NDArray[np.bool_],
    times_s: NDArray[np.float64],
    w: NDArray[np.float64],
    sigma_cap: float,
    monotone: bool,
) -> NDArray[np.float64]:
    """``g`` with the errors-in-variables correction, kept monotone and with ``g(mid) = 0``."""
    from scipy.optimize import isotonic_regression

    gc, _ = errors_in_variables_correction(g, z, obs, times_s, w, sigma_cap=sigma_cap)
    if monotone and np.any(np.diff(gc) < 0):
        gc = isotonic_regression(gc).x
    return gc - gc[gc.size // 2]
