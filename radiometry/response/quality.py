"""Figures of merit of a fitted response curve, and the test that says when it fails.

A curve *explains* a bracket when the codes it predicts for the sample pixels (from their
merged exposure) differ from the observed codes by about the noise of the images. The noise
is measured on the images themselves, independently of any curve: Immerkaer's [1]_ operator
``M = [[1,-2,1],[-2,4,-2],[1,-2,1]]`` annihilates locally planar image content and passes
white noise with gain ``sum(M^2) = 36``, so ``1.4826 median|M * I| / 6`` is a robust estimate
of the noise standard deviation in codes at the low-contrast pixels the methods sample.
The merged exposure of a pixel is Debevec and Malik's [2]_. The re-projection residuals get the
same robust statistic; their ratio to the noise (with the
``sqrt(1 - 1/n)`` a pixel's own merged estimate takes away) is ``reprojection_noise_ratio``.
When it exceeds :data:`EXPLAIN_RATIO` in a channel the report says that the curve does not
explain the data (wrong exposure times, motion, misregistration, or a curve that failed).

References
----------
.. [1] J. Immerkaer, "Fast Noise Variance Estimation", Computer Vision and Image
   Understanding 64(2):300-302, 1996.
.. [2] P. E. Debevec, J. Malik, SIGGRAPH 1997, eq. (6) (the merged log exposure).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.radiometry.response._stack import Stack, code_weights
from camoptics.radiometry.response.curve import ResponseQuality, code_range_levels

__all__ = [
    "EXPLAIN_RATIO",
    "errors_in_variables_correction",
    "estimate_noise_codes",
    "judging_samples",
    "quality_report",
    "reprojection_residuals",
]

#: A channel whose robust re-projection residual is more than this many times the image noise
#: is reported as not explained by the curve. Measured (Debevec, Robertson): 0.6-0.84 on the six
#: rendered brackets of the tests, 0.82-1.06 on taipei, 0.79-1.23 on frobisher; one exposure
#: time of a rendered bracket wrong by half a stop 1.0-2.0, by a stop 3.6-4.3. Memorial gives
#: 2.9-3.8: its times are a film camera's nominal shutter speeds (Mitsunaga's polynomial, which
#: cannot follow that film's curve, 15-21).
EXPLAIN_RATIO = 2.5

_M = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float64)


def estimate_noise_codes(
    stack: Stack, channel: int, idx: NDArray[np.intp], obs: NDArray[np.bool_], n_max: int = 600
) -> float:
    """Robust noise standard deviation (input codes) at sample pixels, from the images.

    Immerkaer's estimate at two scales, pixels and 2x2 block means (scaled by 2), the larger
    of the two: for white noise they agree, for noise correlated over neighbouring pixels the
    pixel scale underestimates it.

    Parameters
    ----------
    stack : Stack
    channel : int
    idx : ndarray (N,)
        Flat full-image indices of the sample pixels.
    obs : ndarray of bool (N, P)
        Observation mask; only observations whose 3x3 neighbourhood is unclipped count.
    n_max : int
        At most this many pixels are used (evenly spaced through the sample).
    """
    H, W = stack.shape
    if not stack.images or H < 6 or W < 6:
        return float("nan")
    step = max(1, idx.size // n_max)
    sel = np.arange(0, idx.size, step)
    r, col = np.divmod(idx[sel], W)
    inner = (r > 1) & (r < H - 4) & (col > 1) & (col < W - 4)
    sel, r, col = sel[inner], r[inner], col[inner]
    if sel.size == 0:
        return float("nan")
    scale = 2**stack.bit_depth // stack.levels
    lo = (stack.clip.black[channel] + 1) * scale
    hi = stack.clip.saturation[channel] * scale
    nch = 1 if stack.images[0].ndim == 2 else stack.images[0].shape[2]
    found = _immerkaer_kernel(stack, channel, r, col, obs[sel], lo, hi, nch)
    if found is None:
        found = _immerkaer_numpy(stack, channel, r, col, obs[sel], lo, hi, nch, W)
    a1, a2 = found
    if a1.size < 20:
        return float("nan")
    # white noise: the 2x2 means have half its sigma; noise correlated over a few pixels
    # (demosaicing, film grain, resampling, JPEG) keeps more of it at the coarser scale
    s1 = 1.4826 * float(np.median(a1)) / 6.0
    s2 = 2.0 * 1.4826 * float(np.median(a2)) / 6.0
    return max(s1, s2)


def _immerkaer_kernel(
    stack: Stack, channel: int, r: NDArray[np.intp], col: NDArray[np.intp], obs: NDArray[np.bool_],
    lo: int, hi: int, nch: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """:func:`_immerkaer_numpy` in the compiled kernel (the same values), or None without it."""
    from camoptics.radiometry.response._stack import response_kernel

    kernel = response_kernel()
    ims = stack.images
    if kernel is None or any(im.dtype not in (np.uint8, np.uint16) for im in ims):
        return None
    H, W = stack.shape
    m = r.size
    r64, c64 = np.ascontiguousarray(r, np.int64), np.ascontiguousarray(col, np.int64)
    take = np.ascontiguousarray(obs.T).view(np.uint8)  # (P, m)
    a1, a2 = np.empty(len(ims) * m), np.empty(len(ims) * m)
    k = 0
    for j, im in enumerate(ims):
        k += kernel.immerkaer(
            np.ascontiguousarray(im), im.dtype.itemsize, H, W, nch, 0 if nch == 1 else channel, r64, c64,
            take[j], int(lo), int(hi), a1[k:], a2[k:],
        )
    return a1[:k], a2[:k]


def _immerkaer_numpy(
    stack: Stack, channel: int, r: NDArray[np.intp], col: NDArray[np.intp], obs: NDArray[np.bool_],
    lo: int, hi: int, nch: int, W: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Immerkaer's operator at the observations' 6x6 neighbourhoods whose codes are in [lo, hi).

    ``|M * centre 3x3|`` and ``|M * 3x3 of 2x2 block means|``, frame after frame.
    """
    offs = np.arange(-2, 4)
    # flat offsets of the 6x6 neighbourhoods into each image's buffer, found once for all frames
    flat = ((r[:, None, None] + offs[None, :, None]) * W + (col[:, None, None] + offs[None, None, :]))
    flat = flat * nch + (0 if nch == 1 else channel)
    m3 = _M.ravel().astype(np.float32)
    # every frame's 6x6 neighbourhoods of the pixels (one index array for all frames), then the
    # observations' only, frame after frame, and every step below once on all of them
    nbhd = np.empty((len(stack.images), *flat.shape), dtype=stack.images[0].dtype)
    for j, im in enumerate(stack.images):
        buf = im.reshape(-1) if im.flags.c_contiguous else np.ascontiguousarray(im).reshape(-1)
        np.take(buf, flat, out=nbhd[j])
    raw = nbhd[obs.T]
    # M on the centre 3x3 (scale 1) and on the 3x3 of 2x2 block means
    flat36 = raw.reshape(-1, 36)
    ok = (flat36.min(axis=1) >= lo) & (flat36.max(axis=1) < hi)
    # float32 is exact here: integer codes, sums of at most 16 of them times 4 (so the order
    # of the sums does not matter)
    patch = raw[ok].astype(np.float32)
    c3 = patch[:, 1:4, 1:4].reshape(-1, 9)
    rows = patch[:, 0::2, :] + patch[:, 1::2, :]
    blocks = (rows[:, :, 0::2] + rows[:, :, 1::2]) * np.float32(0.25)
    a1 = np.abs(c3 @ m3).astype(np.float64)
    a2 = np.abs(blocks.reshape(-1, 9) @ m3).astype(np.float64)
    return a1, a2


def reprojection_residuals(
    g: NDArray[np.float64],
    z: NDArray[np.intp],
    obs: NDArray[np.bool_],
    times_s: NDArray[np.float64],
    w: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """Observed minus predicted level of every observation of every sample pixel.

    The pixel's log exposure is the weighted mean ``sum w (g(z) - ln t) / sum w`` over its
    observations (eq. 6 of [2]); the prediction inverts the (monotone-ised) curve.

    Returns
    -------
    residual : ndarray (M,)
        In levels, for the M observations of pixels with at least two.
    n_obs : ndarray (M,)
        Observations of the residual's pixel (its ``sqrt(1 - 1/n)`` factor).
    level : ndarray (M,)
        Observed level.
    """
    lg = np.maximum.accumulate(g)
    ww = w[z] * obs
    s = ww.sum(axis=1)
    n = obs.sum(axis=1)
    ok = (s > 0) & (n >= 2)
    if not ok.all():
        ww, zz, oo, s, n = ww[ok], z[ok], obs[ok], s[ok], n[ok]
    else:
        zz, oo = z, obs
    lt = np.log(times_s)[None, :]
    lnE = (ww * (lg[zz] - lt)).sum(axis=1) / s
    pred = np.interp((lnE[:, None] + lt)[oo], lg, np.arange(g.size, dtype=np.float64))
    nn = np.repeat(n, n)  # each observation carries its pixel's count (rows in order)
    zo = zz[oo]
    return zo - pred, nn, zo


def errors_in_variables_correction(
    g: NDArray[np.float64],
    z: NDArray[np.intp],
    obs: NDArray[np.bool_],
    times_s: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    sigma_cap: float | None = None,
    n_max: int = 2500,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """First-order correction of a log curve for the noise in the observed codes.

    A method that fits ``g(z) = ln(E t)`` on observed codes estimates, at each code, the mean
    log exposure of the samples that read that code. With noise of variance ``s(z)^2`` (codes)
    added to the code (after the tone curve in a camera), and log exposures locally uniform,
    that mean is ``g(z) + 1.5 s^2 g''(z) + O(s^4)`` (a Laplace expansion of the posterior of the
    log exposure given the code), not ``g(z)``: at a linear toe (``g'' = -1/z^2``) with 1.6 codes
    of noise, -0.03 in ln at code 12. The correction subtracts that term, with ``s(z)^2``
    measured on the data as the variance of the re-projection residuals per 8 levels (with the
    ``n / (n - 1)`` of a pixel's own estimate), optionally capped at ``sigma_cap^2`` (residuals
    beyond the noise, e.g. from wrong exposure times, are not noise), faded out where few
    samples read a code, limited to 0.05 in ln, and ``g''`` from ``g``.

    Returns
    -------
    corrected g (L,), and the noise standard deviation per level used (levels).
    """
    L = g.size
    sub = slice(None) if z.shape[0] <= n_max else slice(0, None, z.shape[0] // n_max + 1)
    res, nn, lev = reprojection_residuals(g, z[sub], obs[sub], times_s, w)
    nb = (L + 7) // 8
    b = lev // 8
    cnt = np.bincount(b, minlength=nb)
    s2 = np.bincount(b, weights=res**2 * nn / np.maximum(nn - 1, 1), minlength=nb) / np.maximum(cnt, 1)
    ok = cnt >= 30
    if not np.any(ok):
        return g, np.zeros(L)
    x = np.arange(L, dtype=np.float64)
    var = np.interp(x, np.arange(nb)[ok] * 8 + 3.5, s2[ok])
    if sigma_cap is not None and np.isfinite(sigma_cap):
        var = np.minimum(var, sigma_cap**2)
    # where few samples read a code the curve there comes from the smoothness prior, and so
    # does its g'': the correction fades out (half strength at 100 residuals per 8 levels)
    n_lvl = np.interp(x, np.arange(nb) * 8 + 3.5, cnt.astype(np.float64))
    var = var * n_lvl / (n_lvl + 100.0)
    g2 = np.gradient(np.gradient(g))
    # a first-order term: beyond 5 % (in ln) the expansion is not to be trusted (memorial's green
    # toe, where film base and nominal times leave large residuals, asked for 20 %)
    return g - np.clip(1.5 * var * g2, -0.05, 0.05), np.sqrt(var)


def judging_samples(
    stack: Stack, samples: int, seed: int
) -> list[tuple[NDArray[np.intp], NDArray[np.bool_]]]:
    """Per channel a sample of its own seed with the high-contrast pixels kept, to judge a fit on.

    Debevec's and Mitsunaga's fits leave out the quarter of pixels with the highest contrast
    (where registration errors and blur live); their re-projection error measured on that same
    sample does not see a frame that moved: a 12-pixel shift of one frame of the rendered
    brackets of the tests gave ratios of 1.3-1.7 (below :data:`EXPLAIN_RATIO`), 4-6 on a sample
    that keeps them.
    """
    from camoptics.radiometry.response._stack import channel_sample

    rng = np.random.default_rng([int(seed), 16])
    out = []
    for c in range(stack.n_channels):
        z, obs, _, _ = channel_sample(stack, c, min(int(samples), 2000), rng, 0.0)
        out.append((z, obs))
    return out


def quality_report(
    inverse_response: NDArray[np.float64],
    samples: Sequence[tuple[NDArray[np.intp], NDArray[np.bool_]]],
    stack: Stack,
    *,
    weighting: str,
    smoothness_lambda: Sequence[float] | None = None,
    smoothness_kappa: Sequence[float] | None = None,
    sample_index: Sequence[NDArray[np.intp]] | None = None,
    extra_warnings: Sequence[str] = (),
    times_s: NDArray[np.float64] | None = None,
    noise_codes: Sequence[float] | None = None,
    check_samples: Sequence[tuple[NDArray[np.intp], NDArray[np.bool_]]] | None = None,
) -> ResponseQuality:
    """Figures of merit of a curve on its samples (see :class:`~camoptics.radiometry.response.curve.ResponseQuality`).

    Parameters
    ----------
    inverse_response : ndarray (L, C)
    samples : sequence of (z, obs) per channel
        Sample levels (N, P) and observation masks.
    stack : Stack
    weighting : str
        Name of the weights the method used.
    smoothness_lambda, smoothness_kappa : sequence of float, optional
        Per channel, for methods with a smoothness weight.
    sample_index : sequence of ndarray, optional
        Full-image flat index of each sample pixel per channel (for the noise estimate).
    extra_warnings : sequence of str
    times_s : ndarray, optional
        Exposure times to re-project with (refined ones for self-calibrating methods).
    noise_codes : sequence of float, optional
        Image noise per channel when already measured (:func:`estimate_noise_codes`).
    check_samples : sequence of (z, obs), optional
        Samples the re-projection error and its ratio to the noise are measured on, when not
        the fit's own (:func:`judging_samples`: a fit that leaves out the high-contrast pixels
        must not be judged without them, or a moved frame goes unseen).
    """
    L = inverse_response.shape[0]
    t = stack.times_s if times_s is None else np.asarray(times_s, dtype=np.float64)
    lo5, hi250 = code_range_levels(L, 5, 250)
    lo10, hi245 = code_range_levels(L, 10, 245)
    W = code_weights(stack.clip, L)
    scale = 2**stack.bit_depth / L
    steps, rough, rep, npx, nobs, unobs, noise, ratio = [], [], [], [], [], [], [], []
    warnings = list(stack.clip.notes) + list(extra_warnings)
    P = t.size
    for c, (z, obs) in enumerate(samples):
        g = np.log(inverse_response[:, c])
        name = stack.channels[c]
        steps.append(int(np.sum(np.diff(g[lo5 : hi250 + 1]) < 0)))
        seg = g[lo10 : hi245 + 1]
        rough.append(float(np.sqrt(np.mean(np.diff(seg, 2) ** 2))) if seg.size > 2 else 0.0)
        npx.append(int(z.shape[0]))
        nobs.append(int(obs.sum()))
        seen = np.zeros(L, bool)
        seen[z[obs]] = True
        n_unseen = int(np.sum(~seen[lo5 : hi250 + 1]))
        unobs.append(n_unseen)
        if z.shape[0] == 0:
            rep.append(float("nan"))
            noise.append(float("nan"))
            ratio.append(float("nan"))
            warnings.append(f"channel {name}: no usable sample pixels")
            continue
        zc, oc = (z, obs) if check_samples is None else check_samples[c]
        sub = slice(None) if zc.shape[0] <= 2000 else slice(0, None, zc.shape[0] // 2000 + 1)
        res, nn, lev = reprojection_residuals(g, zc[sub], oc[sub], t, W[c])
        sel = (lev >= lo10) & (lev <= hi245)
        err = res[sel] * scale
        rep.append(float(np.sqrt(np.mean(err**2))) if err.size else float("nan"))
        if noise_codes is not None:
            sigma = float(noise_codes[c])
        elif sample_index is not None:
            sigma = estimate_noise_codes(stack, c, sample_index[c], obs)
        else:
            sigma = float("nan")
        noise.append(sigma)
        if err.size and np.isfinite(sigma) and sigma > 0:
            robust = 1.4826 * float(np.median(np.abs(err)))
            expected = sigma * float(np.sqrt(np.mean(1.0 - 1.0 / nn[sel])))
            # quantisation alone leaves residuals of 1/sqrt(12) code
            expected = float(np.hypot(expected, 1.0 / np.sqrt(12.0)))
            ratio.append(robust / expected)
        else:
            ratio.append(float("nan"))
        if n_unseen > 0.2 * (hi250 - lo5 + 1):
            warnings.append(
                f"channel {name}: {n_unseen} of {hi250 - lo5 + 1} code levels in 5..250 "
                "never observed; the curve there is interpolated"
            )
        if z.shape[0] * (P - 1) <= L:
            warnings.append(
                f"channel {name}: N(P-1) = {z.shape[0] * (P - 1)} <= {L} levels; "
                "the data cannot constrain every level (Debevec & Malik's condition)"
            )
    bad = [f"{stack.channels[c]} {r:.1f}x" for c, r in enumerate(ratio) if r > EXPLAIN_RATIO]
    if bad:
        warnings.append(
            "the curve does not explain the data: re-projection error "
            + ", ".join(bad)
            + f" the image noise ({', '.join(f'{v:.2g}' for v in noise)} codes; expected "
            f"<= {EXPLAIN_RATIO:g}x). Check the exposure times, motion and registration"
        )
    if P == 2:
        warnings.append(
            "only 2 exposures: the curve is weakly constrained; 3 or more are recommended"
        )
    span = float(np.log2(t.max() / t.min()))
    if span < 2.0:
        warnings.append(
            f"exposures span only {span:.2g} stops; expected at least 2 stops for a usable curve"
        )
    clip_codes: dict[str, Any] = stack.clip.codes(stack.bit_depth, stack.levels)
    return ResponseQuality(
        decreasing_steps=tuple(steps),
        roughness=tuple(rough),
        reprojection_rms_codes=tuple(rep),
        n_pixels=tuple(npx),
        n_observations=tuple(nobs),
        unobserved_levels=tuple(unobs),
        smoothness_lambda=None if smoothness_lambda is None else tuple(map(float, smoothness_lambda)),
        weighting=weighting,
        warnings=tuple(dict.fromkeys(warnings)),
        noise_codes=tuple(noise),
        reprojection_noise_ratio=tuple(ratio),
        smoothness_kappa=None if smoothness_kappa is None else tuple(map(float, smoothness_kappa)),
        black_code=tuple(clip_codes["black_code"]),
        saturation_code=tuple(clip_codes["saturation_code"]),
        clip_sources=(stack.clip.black_source, stack.clip.saturation_source),
    )
