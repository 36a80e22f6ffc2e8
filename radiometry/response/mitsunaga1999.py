"""Mitsunaga & Nayar (1999) radiometric self-calibration: polynomial inverse response.

The inverse response is a polynomial in the normalised code ``M`` in [0, 1],
``f(M) = sum_{n=0}^{N} c_n M^n`` with ``f(1) = 1`` (eq. 3 of [1]_); here ``f(0) = 0`` is
imposed as well (code 0 is black), so ``f(M) = M^N + sum_{n=1}^{N-1} c_n (M^n - M^N)``.
For consecutive exposures ``q, q+1`` of a pixel with ratio ``R_q = e_q / e_{q+1}`` the paper's
error (eq. 4) is ``sum [f(M_{p,q}) - R_q f(M_{p,q+1})]^2``: an *absolute* error on the linear
scale, which lets the dark end go almost free (a residual of 0.001 is nothing at the top and a
factor of two at code 10). We minimise the same model in **relative** error, the log-domain
residual

``r_pq = ln f(M_{p,q}) - ln f(M_{p,q+1}) - ln R_q``,

by Gauss-Newton from the paper's linear least-squares solution, with a step halving that keeps
``f`` positive at every observed code. Only pairs whose two samples are both observations
(``camoptics.radiometry.response._stack.observation_mask()``: between the clipping levels found in the
data, not already saturated at a shorter exposure) count, weighted by the product of their hat
weights. The order ``N`` is the one with the lowest held-out re-projection error among the
fits monotone over the observed codes in 5..250: fitted on the pairs of half the pixels, judged
by how well it predicts the codes of the other half from their merged exposures (the figure the
quality report uses). The held-out pairs' own log-domain error chose order 9 on taipei, whose
night scene leaves few pairs above code 200: 1.4-3 stops above Debevec's curve at codes
220-235; the re-projection choice (order 6) is within 0.03-0.08 stops of it over 20..235.

**Every pair, not only consecutive ones.** The pairs are all ``(q, q')``, ``q < q'``, of a
pixel's observations, with ratio ``e_q / e_q'``. With consecutive pairs only, a dark code is
tied to the rest of the curve through chains of pairs whose darker sample is near black and
noisy on both sides (errors in variables: shot and read noise before the curve are 10-25 % of
the exposure at codes 10-20), and the fit put +0.02-0.08 in ln at codes 10-20 on five of six
renders (rendered without any noise: 0.001). Every pair ties each dark code directly to the
well-exposed frames of the same pixel; it is Debevec and Malik's objective with each pixel's log
exposure eliminated (for hat weights ``w_q``, ``sum_q w_q (g_q - ln E - ln t_q)^2`` at its
optimal ``ln E`` is ``sum_{q<q'} w_q w_q' (g_q - g_q' - ln t_q/t_q')^2 / sum_q w_q``).
What remains at the toe is the bias every method here has (the mean log exposure of the samples
reading a code is not the curve at that code), removed with the same first-order correction as
Debevec's and Robertson's curves (``noise_correction``). Pairs with equal levels and exposures
are merged and the Gauss-Newton normal matrix is built over the levels (see ``_solve_coeffs``),
so a fit costs one pass over the distinct pairs per iteration.

**Inverse-variance weights.** Code noise of one size ``s`` gives the log residual of a pair a
variance ``s^2 (g'(M_a)^2 + g'(M_b)^2)``, ``g = ln f``: at a toe (``g' = 1/M``) a pair is tens
of times noisier than at mid-range, and the unweighted fit trades the toe for it (on memorial
the held-out choice fell to order 1). After the first fit each pair is weighted by the hat
weights over that variance from the current curve, refitted, twice (:data:`REWEIGHT`); this is
iteratively reweighted least squares with the weights held fixed in each solve.

With ``refine_ratios=True`` the consecutive exposure ratios are refined from the given
(approximate) ones by alternating with their closed-form log-domain update (the weighted
least-squares fit of the mean ``ln f(M_q) - ln f(M_q')`` of every exposure pair by the sum of the
consecutive log ratios between them, shared by the colour channels because the exposure is), with
the total span of the bracket kept at its given value (see ``_fit()``). It is off by default: with
exact times it only adds freedom along the exponential ambiguity of Grossberg and Nayar [2]_.

References
----------
.. [1] T. Mitsunaga, S. K. Nayar, "Radiometric Self Calibration", Proc. IEEE CVPR 1999,
   pp. 374-380, eqs. (3)-(7).
.. [2] M. D. Grossberg, S. K. Nayar, "Determining the camera response from images: what is
   knowable?", IEEE TPAMI 25(11):1455-1467, 2003 (the exponential ambiguity).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import isotonic_regression

from camoptics.core.batch import single_threaded_blas
from camoptics.radiometry.response._stack import (
    channel_sample,
    code_weights,
    prepare_stack,
)
from camoptics.radiometry.response.curve import ResponseCurve, code_range_levels, normalize_inverse_response
from camoptics.radiometry.response.quality import (
    errors_in_variables_correction,
    estimate_noise_codes,
    judging_samples,
    quality_report,
    reprojection_residuals,
)

__all__ = ["ORDER_TOLERANCE", "calibrate_mitsunaga1999", "polynomial_inverse_response"]

#: Relative excess of held-out error within which a lower polynomial order is preferred (0: the
#: best; 0.01 made the six rendered brackets of the tests worse, 0.005-0.018 -> 0.008-0.019,
#: measured with consecutive pairs and the held-out pairs' error).
ORDER_TOLERANCE = 0.0

#: Rounds of the inverse-variance reweighting of the pairs (module notes). Worst channel, codes
#: 10..245, six rendered brackets of the tests at two scene seeds: 0 rounds 0.0046-0.0195, 1-2
#: rounds 0.0034-0.0187 (better on all twelve); memorial: the held-out order 1 -> 4 (1 stop RMS
#: from Debevec's curve -> 0.03-0.15); frobisher the same or better; taipei worse (module notes).
#: Those were consecutive pairs; with every pair (and the noise correction): 0 rounds
#: 0.0108 / 0.0083 worst over the six renders at the test seeds / scene seeds + 7, 2 rounds
#: 0.0085 / 0.0083; memorial 0.010-0.037 -> 0.007-0.024 stops from Debevec's curve, frobisher
#: 0.009-0.070 -> 0.014-0.021; taipei 0.18-0.71 -> 0.38-0.75 (worse, as before).
REWEIGHT = 2

def polynomial_inverse_response(M: ArrayLike, coeffs: ArrayLike) -> NDArray[np.float64]:
    """``f(M) = M^N + sum_{n=1}^{N-1} c_n (M^n - M^N)``, ``f(0) = 0``, ``f(1) = 1`` (eq. 3 of [1]).

    ``coeffs`` are ``c_1..c_{N-1}`` (empty for the linear response ``N = 1``).
    """
    M = np.asarray(M, dtype=np.float64)
    c = np.asarray(coeffs, dtype=np.float64).ravel()
    base, B = _basis(M, c.size + 1)
    out = base + B @ c
    return float(out) if out.ndim == 0 else out  # type: ignore[return-value]  # scalar in, float out


def _basis(M: NDArray[np.float64], N: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``M^N`` and the columns ``M^n - M^N`` (n = 1..N-1), so ``f = M^N + B c``."""
    powers = M[..., None] ** np.arange(1, N + 1)
    MN = powers[..., -1]
    return MN, powers[..., :-1] - MN[..., None]


@dataclass
class _Pairs:
    """Consecutive observed pairs of one channel: codes in [0, 1], weights, exposure pair."""

    Ma: NDArray[np.float64]
    Mb: NDArray[np.float64]
    wt: NDArray[np.float64]
    q: NDArray[np.intp]
    levels: int

    def subset(self, sel: NDArray[np.bool_]) -> _Pairs:
        return _Pairs(self.Ma[sel], self.Mb[sel], self.wt[sel], self.q[sel], self.levels)

    def levels_ab(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The two samples' levels (integers)."""
        top = self.levels - 1.0
        return np.rint(self.Ma * top).astype(np.int64), np.rint(self.Mb * top).astype(np.int64)

    def merged(self) -> _Pairs:
        """The same pairs with equal (level a, level b, exposure pair) merged, weights summed.

        Exact for every fit here: a pair's residual, Jacobian and reweighting depend only on
        its two levels and its exposure pair, so the weighted sums are unchanged while the
        number of rows falls to the distinct triples (70,000 pairs of 10,000 pixels -> ~11,000
        on a 7-exposure bracket).
        """
        levels = self.levels
        top = levels - 1.0
        za, zb = self.levels_ab()
        key = (self.q.astype(np.int64) * levels + za) * levels + zb
        u, inv = np.unique(key, return_inverse=True)
        # cast: numpy's stubs type bincount as intp, also with float weights (then it returns float64)
        wt = cast("NDArray[np.float64]", np.bincount(inv.ravel(), weights=self.wt, minlength=u.size))
        return _Pairs(
            (u // levels % levels) / top, (u % levels) / top, wt, (u // levels**2).astype(np.intp), levels
        )


def _basis_slope(M: NDArray[np.float64], N: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Derivatives of :func:`_basis` in ``M``: ``N M^(N-1)`` and ``n M^(n-1) - N M^(N-1)``."""
    n = np.arange(1, N + 1)
    d = n * M[..., None] ** (n - 1)
    dN = d[..., -1]
    return dN, d[..., :-1] - dN[..., None]


def _solve_coeffs(
    pairs: _Pairs,
    logR: NDArray[np.float64],
    N: int,
    n_iter: int = 30,
    start: NDArray[np.float64] | None = None,
    reweight: int | None = None,
) -> NDArray[np.float64]:
    """Coefficients minimising the weighted log-domain pair residuals for fixed ratios.

    Gauss-Newton from ``start`` (the previous ratios' solution) or from the paper's linear
    least-squares solution; then ``reweight`` rounds (:data:`REWEIGHT` by default) in which
    each pair's weight is divided by the variance of its residual under code noise of one
    size, ``g'(M_a)^2 + g'(M_b)^2`` with ``g = ln f`` from the current curve (module notes).

    The codes are levels, so ``f``, ``ln f`` and the Jacobian rows ``B(M)/f(M)`` are tables
    over the levels, and the Gauss-Newton normal matrix ``sum w (a_{z_a} - a_{z_b})(...)^T`` is
    ``A^T (D - H - H^T) A`` with ``H`` the (levels x levels) table of pair weights and ``D`` the
    diagonal of its row and column sums: each iteration costs one pass over the pairs.
    """
    if N == 1:
        return np.zeros(0)
    reweight = REWEIGHT if reweight is None else int(reweight)
    L = pairs.levels
    za, zb = pairs.levels_ab()
    grid = np.arange(L) / (L - 1.0)
    gN, gB = _basis(grid, N)
    dN, dB = _basis_slope(grid, N)
    used = np.zeros(L, bool)
    used[za] = True
    used[zb] = True
    lr = logR[pairs.q]
    wt = pairs.wt
    if start is None:
        # the paper's linear solution, weighted by 1/f_a^2 of the identity curve (relative error)
        R = np.exp(lr)
        inv_a = 1.0 / np.maximum(pairs.Ma, 1e-3)
        A = (gB[za] - R[:, None] * gB[zb]) * inv_a[:, None]
        b = -(gN[za] - R * gN[zb]) * inv_a
        sw = np.sqrt(wt)
        c = np.asarray(np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)[0], np.float64)
    else:
        c = start

    F = NDArray[np.float64]

    def residual(cc: F) -> tuple[F, F] | None:
        """Residuals per pair and ``f`` per level (None where ``f <= 0`` at a used level)."""
        f = gN + gB @ cc
        if np.any(f[used] <= 0):
            return None
        g = np.log(np.where(used, f, 1.0))
        return g[za] - g[zb] - lr, f

    cur = residual(c)
    if cur is None:  # start from the identity curve instead
        c = np.zeros(N - 1)
        c[0] = 1.0 if N > 1 else 0.0
        cur = residual(c)
        if cur is None:
            return c
    key = za * L + zb
    for round_ in range(reweight + 1):
        if round_ > 0:
            f = cur[1]
            slope2 = np.where(used, ((dN + dB @ c) / np.where(used, f, 1.0)) ** 2, 0.0)
            var = slope2[za] + slope2[zb]
            wt = pairs.wt / np.maximum(var, 1e-12 * float(np.max(var)))
        Hm = np.bincount(key, weights=wt, minlength=L * L).reshape(L, L)
        lap = np.diag(Hm.sum(axis=0) + Hm.sum(axis=1)) - Hm - Hm.T
        cost = float(np.sum(wt * cur[0] ** 2))
        for _ in range(n_iter):
            r, f = cur
            At = gB / np.where(used, f, 1.0)[:, None]
            wr = wt * r
            grad = At.T @ (np.bincount(za, weights=wr, minlength=L) - np.bincount(zb, weights=wr, minlength=L))
            JTJ = At.T @ lap @ At
            sc = np.sqrt(np.maximum(np.diag(JTJ), 1e-300))
            step = -np.linalg.lstsq(JTJ / np.outer(sc, sc), grad / sc, rcond=1e-13)[0] / sc
            t = 1.0
            while t > 1e-4:
                trial = residual(c + t * step)
                if trial is not None:
                    new_cost = float(np.sum(wt * trial[0] ** 2))
                    if new_cost <= cost:
                        break
                t *= 0.5
            else:
                break
            c = c + t * step
            done = cost - new_cost <= 1e-10 * max(cost, 1e-300)
            cur, cost = trial, new_cost
            if done:
                break
    return c


def _fit(
    channels: list[_Pairs],
    span: NDArray[np.float64],
    rho0: NDArray[np.float64],
    N: int,
    refine: bool,
    n_iter: int = 30,
) -> tuple[list[NDArray[np.float64]], NDArray[np.float64]]:
    """Alternate coefficients (per channel) and shared consecutive log ratios ``rho``.

    ``span`` (J, P-1) says which consecutive steps each exposure pair ``j`` spans: its log ratio
    is ``span @ rho``. The ratio update is the weighted least-squares ``rho`` for the mean of
    ``ln f(M_a) - ln f(M_b)`` of each exposure pair, followed by a gauge fix: ``rho`` is
    rescaled so that its sum (the total exposure span of the bracket) keeps its given value.
    Without it the iteration drifts along the exponential ambiguity ``(f, R) -> (f^gamma,
    R^gamma)`` that ratios-only data cannot resolve (Grossberg & Nayar, PAMI 2003).
    """
    rho = rho0.copy()
    total0 = float(np.sum(rho0))
    coeffs: list[NDArray[np.float64]] = []
    for it in range(n_iter if refine else 1):
        logR = span @ rho
        coeffs = [
            _solve_coeffs(p, logR, N, start=None if it == 0 else c)
            for p, c in zip(channels, coeffs if coeffs else [None] * len(channels), strict=True)
        ]
        if not refine:
            break
        num = np.zeros(span.shape[0])
        den = np.zeros(span.shape[0])
        for p, c in zip(channels, coeffs, strict=True):
            d = np.log(np.maximum(polynomial_inverse_response(p.Ma, c), 1e-300)) - np.log(
                np.maximum(polynomial_inverse_response(p.Mb, c), 1e-300)
            )
            num += np.bincount(p.q, weights=p.wt * d, minlength=span.shape[0])
            den += np.bincount(p.q, weights=p.wt, minlength=span.shape[0])
        # normal equations of sum_j den_j (num_j / den_j - span_j rho)^2; a step no pair spans
        # keeps its given value
        seen = (span * den[:, None]).sum(axis=0) > 0
        A = span[:, seen] * np.sqrt(den)[:, None]
        b = (num - den * (span[:, ~seen] @ rho[~seen])) / np.sqrt(np.where(den > 0, den, 1.0))
        new = rho.copy()
        new[seen] = np.linalg.lstsq(A, b, rcond=None)[0]
        if abs(new.sum()) > 0:
            new *= total0 / new.sum()
        done = np.max(np.abs(new - rho)) < 1e-5
        rho = new
        if done:
            break
    return coeffs, rho


def _reprojection_error(
    coeffs: list[NDArray[np.float64]],
    zs: list[tuple[NDArray[np.intp], NDArray[np.bool_]]],
    train_pixels: list[NDArray[np.bool_]],
    grid: NDArray[np.float64],
    times_s: NDArray[np.float64],
    W: NDArray[np.float64],
) -> float:
    """Mean squared re-projection residual (levels) of the held-out pixels, summed over channels.

    Each held-out pixel's log exposure is merged from its observations with the fitted curve
    and its codes predicted back (:func:`~camoptics.radiometry.response.quality.reprojection_residuals`,
    the figure the quality report judges a curve by): an error in the codes, where the noise is,
    so a curve bent where few pairs are (the top of a night scene) is seen in the codes of
    the pixels read there, which the pairs' log-domain error weighted by their inverse variance
    hardly counts.
    """
    tot = 0.0
    for c, (cc, (z, obs), tr) in enumerate(zip(coeffs, zs, train_pixels, strict=True)):
        g = np.log(np.maximum(polynomial_inverse_response(grid, cc), 1e-300))
        res, _, _ = reprojection_residuals(g, z[~tr], obs[~tr], times_s, W[c])
        tot += float(np.mean(res**2)) if res.size else 0.0
    return tot


def _monotone(c: NDArray[np.float64], grid: NDArray[np.float64]) -> bool:
    """Increasing and positive on ``grid`` (the observed codes the curve is judged on)."""
    f = polynomial_inverse_response(grid, c)
    return bool(np.all(np.diff(f) > 0) and f[0] > 0)


def calibrate_mitsunaga1999(
    images: Sequence[ArrayLike],
    exposure_times: ArrayLike,
    *,
    order: int | None = None,
    max_order: int = 10,
    refine_ratios: bool = False,
    samples: int = 10000,
    mask: ArrayLike | None = None,
    black: int | None = None,
    saturation: int | None = None,
    bit_depth: int | None = None,
    levels: int | None = None,
    seed: int = 0,
    noise_correction: bool = True,
) -> ResponseCurve:
    """Polynomial inverse response fitted in relative error, optionally refining exposure ratios.

    Parameters
    ----------
    images : sequence of array_like, each (H, W) or (H, W, C)
        Integer-coded exposures of a static scene.
    exposure_times : array_like, shape (P,)
        Exposure times in seconds (nominal ones with ``refine_ratios``).
    order : int, optional
        Polynomial order ``N``; chosen by held-out error over ``1..max_order`` when omitted.
    max_order : int
        Highest order tried.
    refine_ratios : bool
        Refine the exposure ratios from the given (approximate) ones: the self-calibration of
        [1]_, for times known only nominally. Off by default: with exact times (EXIF of a
        modern camera, or a lab list) refinement only adds freedom along the exponential
        ambiguity of [2]_.
    samples, mask, black, saturation, bit_depth, levels, seed
        As in :func:`camoptics.radiometry.response.debevec1997.calibrate_debevec1997`.
    noise_correction : bool
        Remove the first-order bias that noise in the observed codes puts on the fitted curve
        (:func:`~camoptics.radiometry.response.quality.errors_in_variables_correction`, as in
        Debevec's and Robertson's fits; the noise measured per code from the re-projection
        residuals, capped at twice the image noise).

    Returns
    -------
    ResponseCurve
        ``parameters`` holds the coefficients per channel, the order, and the refined ratios;
        ``exposure_times_s`` the refined times (anchored at the shortest given time).

    References
    ----------
    .. [1] T. Mitsunaga, S. K. Nayar, CVPR 1999, eqs. (3)-(7).
    .. [2] M. D. Grossberg, S. K. Nayar, TPAMI 25(11), 2003.
    """
    rng = np.random.default_rng(seed)
    stack = prepare_stack(
        images, exposure_times, bit_depth=bit_depth, levels=levels, mask=mask,
        black=black, saturation=saturation, population=8 * samples, rng=rng,
    )
    L = stack.levels
    P = stack.n_exposures
    W = code_weights(stack.clip, L)
    t = stack.times_s
    # every pair (a, b), a < b, of exposures: its log ratio ln(t_a / t_b) spans steps a..b-1
    ab = [(a, b) for a in range(P - 1) for b in range(a + 1, P)]
    span = np.zeros((len(ab), P - 1))
    for j, (a, b) in enumerate(ab):
        span[j, a:b] = 1.0
    rho0 = np.log(t[:-1] / t[1:])
    full, zs, index, halves, pix_halves = [], [], [], [], []
    for c in range(stack.n_channels):
        z, obs, dw, idx = channel_sample(stack, c, samples, rng, 0.25)
        zs.append((z, obs))
        index.append(idx)
        M = z / (L - 1.0)
        wz = W[c][z] * obs * dw[:, None]
        a_, b_ = np.array(ab).T
        wt = W[c][z[:, a_]] * wz[:, b_] * obs[:, a_]
        q = np.broadcast_to(np.arange(len(ab))[None, :], wt.shape)
        keep = wt > 0
        full.append(_Pairs(M[:, a_][keep], M[:, b_][keep], wt[keep], q[keep], L))
        # the held-out half is drawn per pixel: the pairs of one pixel share its observations'
        # noise, so a split of the pairs would see a curve bent to that noise as a better fit
        pix_half = cast("NDArray[np.bool_]", rng.random(z.shape[0]) < 0.5)  # stubs: a bool for an int size
        pix_halves.append(pix_half)
        halves.append(np.broadcast_to(pix_half[:, None], wt.shape)[keep])
    # the order is chosen on two random halves of the pixels, the chosen order fitted on all of
    # them; each set merged into its distinct (level, level, exposure pair) rows (exact)
    train = [p.subset(h).merged() for p, h in zip(full, halves, strict=True)]
    full = [p.merged() for p in full]
    grid = np.arange(L) / (L - 1.0)
    lo, hi = code_range_levels(L, 5, 250)
    # monotone where the data are: codes 5..250 inside each channel's observed range (at or
    # below the black level the curve is black, whatever the polynomial does there)
    ranges = [
        slice(max(lo, b + 1), min(hi, s - 1) + 1)
        for b, s in zip(stack.clip.black, stack.clip.saturation, strict=True)
    ]
    with single_threaded_blas():
        if order is None:
            errs: dict[int, float] = {}
            for N in range(1, max_order + 1):
                co, lr = _fit(train, span, rho0, N, refine_ratios)
                if all(_monotone(cc, grid[r]) for cc, r in zip(co, ranges, strict=True)):
                    t_n = np.concatenate(([t[0]], t[0] / np.cumprod(np.exp(lr))))  # refined or given
                    errs[N] = _reprojection_error(co, zs, pix_halves, grid, t_n, W)
            # the lowest held-out re-projection error among the fits monotone over the observed
            # codes in 5..250
            if errs:
                e_min = min(errs.values())
                order = min(N for N, e in errs.items() if e <= e_min * (1.0 + ORDER_TOLERANCE))
            else:
                order = 3
        order = int(order)
        if order < 1:
            raise ValueError(f"expected a polynomial order >= 1, got {order}")
        coeffs, rho = _fit(full, span, rho0, order, refine_ratios)
        inv = np.stack([polynomial_inverse_response(grid, c) for c in coeffs], axis=1)
        floor = 1e-6 * np.max(inv[-1])
        inv = np.maximum(inv, floor)  # the polynomial may dip to or below 0 at the darkest codes
        for ch, (b, s) in enumerate(zip(stack.clip.black, stack.clip.saturation, strict=True)):
            # outside the observed levels (no data) the curve is held monotone, not extrapolated
            inv[: b + 2, ch] = np.minimum.accumulate(inv[: b + 2, ch][::-1])[::-1]
            inv[s - 1 :, ch] = np.maximum.accumulate(inv[s - 1 :, ch])
        noise = [estimate_noise_codes(stack, c, index[c], zs[c][1]) for c in range(len(zs))]
        if noise_correction:
            scale = 2**stack.bit_depth / L
            for c in range(len(zs)):
                # the fit estimates, per code, the mean log exposure of the samples reading it:
                # the same first-order noise bias as Debevec's and Robertson's curves, removed
                # the same way (noise measured from the re-projection, capped at twice the image's)
                g, _ = errors_in_variables_correction(
                    np.log(inv[:, c]), zs[c][0], zs[c][1], t, W[c], sigma_cap=2.0 * noise[c] / scale
                )
                if np.any(np.diff(g) < 0):
                    g = isotonic_regression(g).x
                inv[:, c] = np.exp(g - g[L // 2])
        inv = normalize_inverse_response(inv)
        R = np.exp(rho)
        R0 = np.exp(rho0)
        t_ref = np.concatenate(([t[0]], t[0] / np.cumprod(R)))
        warn = []
        if np.any(np.abs(np.log2(R / R0)) > 0.25):
            warn.append(
                "refined exposure ratios differ from the given ones by more than 0.25 stops; "
                "the curve and ratios trade off (check with refine_ratios=False)"
            )
        quality = quality_report(
            inv, zs, stack, weighting="hat (both codes of a pair) over the valid code range",
            sample_index=index, extra_warnings=warn, times_s=t_ref,
            noise_codes=noise,
            check_samples=judging_samples(stack, samples, seed),
        )
    return ResponseCurve(
        bit_depth=stack.bit_depth,
        method="mitsunaga1999",
        inverse_response=inv,
        channels=stack.channels,
        quality=quality,
        exposure_times_s=tuple(float(v) for v in t_ref),
        parameters={
            "order": order,
            "coefficients": [c.tolist() for c in coeffs],
            "coefficients_meaning": "c_1..c_{N-1} of f(M) = M^N + sum c_n (M^n - M^N), "
            "M = level/(levels-1)",
            "error": "relative (log-domain) pair residuals",
            "exposure_ratios": R.tolist(),
            "exposure_ratios_given": R0.tolist(),
            "refine_ratios": refine_ratios,
            "samples": samples,
            "seed": seed,
            **stack.clip.codes(stack.bit_depth, stack.levels),
        },
    )
