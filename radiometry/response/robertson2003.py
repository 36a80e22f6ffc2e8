"""Robertson, Borman & Stevenson (2003): iterative maximum-likelihood response, regularised.

Alternates the two closed-form steps of [1]_ (section 3):

* irradiance, eq. (8): ``E_i = sum_j w(z_ij) t_j I(z_ij) / sum_j w(z_ij) t_j^2``;
* response, eq. (10): ``I(m) = mean over {(i, j): z_ij = m} of t_j E_i``;

with the paper's Gaussian-like weight ``w(z) = exp(-4 (z - c)^2 / c^2)``, here centred on the
valid code range and zero outside it and for non-observations
(``camoptics.radiometry.response._stack.observation_mask()``).

The paper's iteration has no term that ties neighbouring levels together, so on real 8-bit
data each level's estimate follows its own noise, the curve is jagged (54-75 decreasing steps
from OpenCV on frobisher) and it does not settle; and a bracket with a constant exposure ratio
leaves the curve free up to a function periodic in log exposure, which only a prior on its
smoothness removes. Here the response step is **regularised**: the per-level estimates
``ln I(m)`` (eq. 10, with the log-normal correction ``-v_m / 2`` for the spread ``v_m`` of
``ln t_j E_i`` at that level, since a level's arithmetic mean of exposures overstates its
typical value by that much) are smoothed by the penalised least-squares fit

``min sum_m a_m (u_m - ln I(m))^2 + lambda sum_m w_m^2 (u_{m-1} - 2 u_m + u_{m+1})^2``,

with ``a_m`` the level's squared hat weights summed over its observations and ``lambda`` the
same data-scaled ratio ``kappa`` as :mod:`~camoptics.radiometry.response.debevec1997` (a pentadiagonal
solve), then kept monotone (weighted isotonic regression). The iteration is then a fixed map;
Anderson acceleration [2]_ (depth 12) reaches ``tol`` in 9-13 iterations on the rendered brackets of
the tests and 7-24 on memorial, taipei and frobisher (the plain iteration: 45-300). The
converged curve gets the errors-in-variables correction of
:func:`~camoptics.radiometry.response.quality.errors_in_variables_correction`. Levels that no pixel
shows are filled by the smoother (never NaN, unlike OpenCV's ``CalibrateRobertson``:
opencv/opencv#18180).

References
----------
.. [1] M. A. Robertson, S. Borman, R. L. Stevenson, "Estimation-theoretic approach to dynamic
   range enhancement using multiple exposures", J. Electronic Imaging 12(2):219-228, 2003,
   eqs. (8)-(10); first in Proc. ICIP 1999, "Dynamic range improvement through multiple
   exposures".
.. [2] H. F. Walker, P. Ni, "Anderson acceleration for fixed-point iterations", SIAM J. Numer.
   Anal. 49(4):1715-1735, 2011.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import isotonic_regression

from camoptics.core.batch import single_threaded_blas
from camoptics.radiometry.response._stack import (
    ClipLevels,
    channel_sample,
    code_weights,
    prepare_stack,
)
from camoptics.radiometry.response.curve import ResponseCurve, normalize_inverse_response
from camoptics.radiometry.response.quality import (
    errors_in_variables_correction,
    estimate_noise_codes,
    quality_report,
)

__all__ = ["DEFAULT_KAPPA", "calibrate_robertson2003", "robertson_weights", "solve_robertson"]

#: Smoothness-to-data weight ratio of the regularised response step: the same ratio, weights and
#: second-difference penalty as :data:`camoptics.radiometry.response.debevec1997.DEFAULT_KAPPA`.
DEFAULT_KAPPA = 1000.0

SMOOTH_FLOOR = 0.1


def robertson_weights(levels: int, black: int = 0, saturation: int | None = None) -> NDArray[np.float64]:
    """Robertson et al.'s weight ``exp(-4 (z - c)^2 / h^2)`` on the valid range, 0 outside.

    ``c`` is the middle and ``h`` the half-width of the valid range ``(black, saturation)``
    (the paper's ``c = h = (L-1)/2`` for ``black = 0``, ``saturation = L - 1``).
    """
    sat = levels - 1 if saturation is None else int(saturation)
    c = (black + sat) / 2.0
    h = max((sat - black) / 2.0, 1.0)
    z = np.arange(levels, dtype=np.float64)
    w = np.exp(-4.0 * (z - c) ** 2 / h**2)
    w[(z <= black) | (z >= sat)] = 0.0
    return w


def _penalised_fit(
    y: NDArray[np.float64], a: NDArray[np.float64], lam: float, ws: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``argmin sum a (u - y)^2 + lam sum ws^2 (D2 u)^2``: a pentadiagonal (banded) solve."""
    L = y.size
    # D2^T diag(ws^2) D2 in upper banded storage (3 super-diagonals... 2), plus diag(a)
    q = ws**2
    d0 = np.zeros(L)
    d1 = np.zeros(L - 1)
    d2 = np.zeros(L - 2)
    for k, c in enumerate((1.0, -2.0, 1.0)):
        d0[k : k + L - 2] += c * c * q
    for k, (c0, c1) in enumerate(((1.0, -2.0), (-2.0, 1.0))):
        d1[k : k + L - 2] += c0 * c1 * q
    d2[:] += 1.0 * 1.0 * q
    ab = np.zeros((3, L))
    ab[2] = a + lam * d0
    ab[1, 1:] = lam * d1
    ab[0, 2:] = lam * d2
    ab[2] += 1e-12 * max(float(ab[2].max()), 1e-300)
    return scipy.linalg.solveh_banded(ab, a * y, check_finite=False)


def solve_robertson(
    z: NDArray[np.intp],
    obs: NDArray[np.bool_],
    times_s: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    max_iter: int = 100,
    tol: float = 1e-5,
    design_weight: NDArray[np.float64] | None = None,
    regularise: bool = True,
    monotone: bool = True,
    smooth_weights: NDArray[np.float64] | None = None,
    kappa: float = DEFAULT_KAPPA,
) -> tuple[NDArray[np.float64], int, bool, float | None]:
    """Iterate eqs. (8) and (10) of [1] on sample levels ``z`` (N, P) (module notes).

    Parameters
    ----------
    z, obs : ndarray (N, P)
        Sample levels and their observation mask.
    times_s : ndarray (P,)
    w : ndarray (L,)
        Robertson's weights (:func:`robertson_weights`).
    max_iter, tol : int, float
        Iteration budget and the RMS change of ``ln I`` that ends it.
    design_weight : ndarray (N,), optional
        The sampler's per-pixel weights.
    regularise, monotone : bool
        Smooth (and keep monotone) the response step.
    smooth_weights : ndarray (L,), optional
        Per-level data weights of the smoothing (the hat over the valid range by default).
    kappa : float
        Smoothness-to-data weight ratio.

    Returns
    -------
    inverse response ``I`` (L,) with ``I(L//2) = 1``, iterations used, whether the change fell
    below ``tol``, and the smoothness weight (None unregularised).
    """
    L = w.size
    mid = L // 2
    dw = np.ones(z.shape[0]) if design_weight is None else np.asarray(design_weight, np.float64)
    ww = w[z] * obs
    tz = np.broadcast_to(times_s[None, :], z.shape)
    den = (ww * tz**2).sum(axis=1)
    okp = den > 0
    z, ww, tz, dw, obsk, den = z[okp], ww[okp], tz[okp], dw[okp], obs[okp], den[okp]
    if z.shape[0] == 0:
        raise ValueError("expected pixels with mid-range codes in at least two exposures, got none")
    wt = ww * tz / den[:, None]  # E_i = sum_j wt_ij I(z_ij), eq. (8)
    rows, cols = np.nonzero(obsk)
    zo = z[rows, cols]
    dwo = dw[rows]
    to = tz[rows, cols]
    n = np.bincount(zo, weights=dwo, minlength=L)
    seen = n > 0
    if smooth_weights is None:
        from camoptics.radiometry.response._stack import hat_weights

        smooth_weights = hat_weights(L)
    hw = smooth_weights
    a = np.bincount(zo, weights=dwo * hw[zo] ** 2, minlength=L)
    ws = np.maximum(hw[1:-1], SMOOTH_FLOOR * float(hw.max()))
    lam = kappa * float(a.sum()) / float(np.sum(ws**2)) * (L / 256.0) ** 4
    levels = np.arange(L, dtype=np.float64)

    def step(u: NDArray[np.float64]) -> NDArray[np.float64]:
        inv = np.exp(u)
        E = (wt * inv[z]).sum(axis=1)  # eq. (8)
        x = to * E[rows]
        s = np.bincount(zo, weights=dwo * x, minlength=L)
        I_new = np.where(seen, s / np.where(seen, n, 1.0), 0.0)  # eq. (10)
        pos = seen & (I_new > 0)
        if not np.any(pos):
            raise ValueError(
                "expected pixels with mid-range codes in at least two exposures, got none"
            )
        if not regularise:
            from camoptics.radiometry.response._stack import interpolate_unobserved

            un = interpolate_unobserved(np.log(np.where(pos, I_new, 1.0)), pos)
        else:
            # log of the level's mean exposure, less half its log-variance (log-normal spread)
            lx = np.log(np.maximum(x, 1e-300))
            m1 = np.bincount(zo, weights=dwo * lx, minlength=L)
            m2 = np.bincount(zo, weights=dwo * lx * lx, minlength=L)
            mean = np.where(pos, m1 / np.where(pos, n, 1.0), 0.0)
            var = np.maximum(np.where(pos, m2 / np.where(pos, n, 1.0) - mean**2, 0.0), 0.0)
            y = np.where(pos, np.log(np.where(pos, I_new, 1.0)) - 0.5 * var, 0.0)
            un = _penalised_fit(y, np.where(pos, a, 0.0), lam, ws)
            if monotone and np.any(np.diff(un) < 0):
                un = isotonic_regression(un, weights=a + 1e-9 * float(a.max()) + 1e-300).x
        return un - un[mid]

    # start: the line through the observed range (the paper's start), I(mid) = 1
    u = np.log(np.maximum(levels, 0.5) / mid)
    # Anderson acceleration (depth 12) of the fixed-point map: same fixed point, fewer iterations
    # (frobisher, 3 frames 3 stops apart: 22-24 iterations, against 110-206 at depth 4)
    hist_u: list[NDArray[np.float64]] = []
    hist_f: list[NDArray[np.float64]] = []
    it, converged = 0, False
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        fu = step(u)
        change = float(np.sqrt(np.mean((fu[seen] - u[seen]) ** 2)))
        if change < tol:
            u = fu
            converged = True
            break
        hist_u.append(u)
        hist_f.append(fu)
        if len(hist_u) > 12:
            hist_u.pop(0)
            hist_f.pop(0)
        u_next = fu
        if regularise and len(hist_u) >= 2:
            G = np.stack([f - x for f, x in zip(hist_f, hist_u, strict=True)], axis=1)
            dG = np.diff(G, axis=1)
            coef = np.linalg.lstsq(dG, G[:, -1], rcond=None)[0]
            F = np.stack(hist_f, axis=1)
            cand = F[:, -1] - np.diff(F, axis=1) @ coef
            if np.all(np.isfinite(cand)):
                u_next = cand - cand[mid]
                if monotone:
                    u_next = np.maximum.accumulate(u_next)
                    u_next -= u_next[mid]
        u = u_next
    return np.exp(u), it, converged, (lam if regularise else None)


def calibrate_robertson2003(
    images: Sequence[ArrayLike],
    exposure_times: ArrayLike,
    *,
    samples: int | None = 20000,
    max_iter: int = 100,
    tol: float = 1e-5,
    regularise: bool = True,
    monotone: bool = True,
    kappa: float = DEFAULT_KAPPA,
    noise_correction: bool = True,
    mask: ArrayLike | None = None,
    black: int | None = None,
    saturation: int | None = None,
    bit_depth: int | None = None,
    levels: int | None = None,
    seed: int = 0,
) -> ResponseCurve:
    """Recover the inverse response by Robertson, Borman & Stevenson's iterative estimator.

    Parameters
    ----------
    images : sequence of array_like, each (H, W) or (H, W, C)
        Integer-coded exposures of a static scene.
    exposure_times : array_like, shape (P,)
        Seconds, strictly monotone in image order.
    samples : int or None
        Sample pixels per channel (value-stratified), or ``None`` for every valid pixel.
    max_iter, tol : int, float
        Iteration limit and the RMS change of ``ln I`` (natural log) that stops it.
    regularise : bool
        Smooth the response step (module notes). ``False`` is the paper's iteration (levels
        no pixel shows are then interpolated in ``ln I``).
    monotone : bool
        Keep the regularised curve non-decreasing (isotonic regression in each iteration).
    kappa : float
        Smoothness-to-data weight ratio of the regularised response step.
    noise_correction : bool
        The errors-in-variables correction of the converged curve, as in
        :func:`~camoptics.radiometry.response.debevec1997.calibrate_debevec1997`.
    mask, black, saturation, bit_depth, levels, seed
        As in :func:`camoptics.radiometry.response.debevec1997.calibrate_debevec1997`.

    Returns
    -------
    ResponseCurve
        Never NaN. ``parameters["iterations"]`` and ``["converged"]`` per channel.

    References
    ----------
    .. [1] M. A. Robertson, S. Borman, R. L. Stevenson, J. Electronic Imaging 12(2), 2003.
    """
    rng = np.random.default_rng(seed)
    stack = prepare_stack(
        images, exposure_times, bit_depth=bit_depth, levels=levels, mask=mask,
        black=black, saturation=saturation, population=None if samples is None else 8 * samples,
        rng=rng,
    )
    L = stack.levels
    Is, zs, index, iters, conv, lams, noise = [], [], [], [], [], [], []
    scale = 2**stack.bit_depth / L
    Wr = _weights(stack.clip, L)
    Wh = code_weights(stack.clip, L)
    with single_threaded_blas():
        for c in range(stack.n_channels):
            z, obs, dw, idx = channel_sample(stack, c, samples, rng, 0.0)
            inv_c, it, ok, lam = solve_robertson(
                z, obs, stack.times_s, Wr[c], max_iter=max_iter, tol=tol, design_weight=dw,
                regularise=regularise, monotone=monotone, smooth_weights=Wh[c], kappa=kappa,
            )
            sigma = estimate_noise_codes(stack, c, idx, obs)
            noise.append(sigma)
            if noise_correction and regularise:
                g, _ = errors_in_variables_correction(
                    np.log(inv_c), z, obs, stack.times_s, Wh[c], sigma_cap=2.0 * sigma / scale
                )
                if monotone and np.any(np.diff(g) < 0):
                    g = isotonic_regression(g).x
                inv_c = np.exp(g - g[L // 2])
            Is.append(inv_c)
            zs.append((z, obs))
            index.append(idx)
            iters.append(it)
            conv.append(ok)
            lams.append(lam)
        inv = normalize_inverse_response(np.stack(Is, axis=1))
        warn = (
            []
            if all(conv)
            else [f"Robertson iteration stopped at max_iter={max_iter} before converging"]
        )
        q = quality_report(
            inv, zs, stack,
            weighting="Robertson et al. exp(-4 (z-c)^2/h^2) over the valid code range",
            sample_index=index, extra_warnings=warn, noise_codes=noise,
            smoothness_lambda=None if not regularise else [float(v) for v in lams if v is not None],
        )
    return ResponseCurve(
        bit_depth=stack.bit_depth,
        method="robertson2003",
        inverse_response=inv,
        channels=stack.channels,
        quality=q,
        exposure_times_s=tuple(float(t) for t in stack.times_s),
        parameters={
            "samples": samples,
            "max_iter": max_iter,
            "tol": tol,
            "iterations": iters,
            "converged": conv,
            "regularise": regularise,
            "monotone": monotone,
            "noise_correction": bool(noise_correction and regularise),
            "seed": seed,
            **stack.clip.codes(stack.bit_depth, stack.levels),
        },
    )


def _weights(clip: ClipLevels, L: int) -> NDArray[np.float64]:
    return np.stack(
        [robertson_weights(L, b, s) for b, s in zip(clip.black, clip.saturation, strict=True)]
    )
