"""Merge an exposure bracket into scene radiance, and read/write HDR files.

:func:`merge_hdr` linearises every exposure with a :class:`~camoptics.radiometry.response.curve.ResponseCurve`
(or takes linear raw/float data as it is), then forms the weighted estimate of the relative scene
irradiance per pixel and channel. Three weightings:

* ``"robertson"`` (default with a response): the maximum-likelihood estimate of Robertson,
  Borman & Stevenson (2003, eq. 8) [1]_, ``E = sum_j w_j t_j X_j / sum_j w_j t_j^2`` with ``X_j``
  the linearised value: longer exposures, which collect more light and so have a better
  signal-to-noise ratio, weigh more (the ``t_j^2`` factor);
* ``"debevec"``: Debevec & Malik (1997, eq. 6) [2]_, the hat-weighted mean of ``ln X_j - ln t_j``;
* ``"noise"`` (default for linear input): the noise-optimal weights of Granados et al. (2010) [3]_
  and Hasinoff et al. (2010) [4]_ for linear raw values, ``w_j = t_j^2 / var(X_j)`` with the
  sensor's variance ``var(X) = a X + b`` (shot noise and read noise, in normalised units), estimated
  from the bracket itself (:func:`estimate_linear_noise`): where read noise matters the short
  exposures weigh less than their ``t_j``, and in the shot-noise limit the estimate is the
  photon count ``sum X_j / sum t_j`` over the unclipped frames.

Which samples count is decided as in the response calibration, by
``camoptics.radiometry.response._stack.observation_mask()``: for coded input the black and saturation
levels are found from the histogram spikes of the bracket itself (or given as codes), and a
pixel is no observation at an exposure longer than one where it was already saturated; for
linear input a sample at or above ``saturation`` x the white level is clipped (with the same
rule along the exposures). A pixel clipped in every exposure takes the value of the shortest
exposure (saturated: a lower bound) or the longest (black), and is counted in the result, so
the output is always finite.

Alignment and ghosts: ``align=True`` registers the exposures to the middle one with OpenCV's
median-threshold-bitmap alignment (Ward 2003 [5]_, ``cv2.createAlignMTB``; integer translations).
``ghost_threshold_stops`` flags pixels whose well-exposed estimates disagree with the merged
value by more than that many stops (moving content) and takes them from the one best-exposed
frame instead.

File formats (:func:`write_hdr`, :func:`read_hdr`):

* OpenEXR ``.exr`` through the ``OpenEXR`` package (the Academy Software Foundation's binding;
  OpenCV's build here has no EXR codec): 32-bit float channels (exact) or 16-bit half
  (``exr_type="half"``: 11 significant bits, a relative rounding error <= 2^-11 = 0.05 %, and a
  range of 6.1e-5 .. 65504 for normal values; the map is scaled so that its maximum is within
  that range only if asked, see :func:`write_hdr`);
* Radiance RGBE ``.hdr`` (OpenCV's writer): an 8-bit mantissa per channel sharing the exponent
  of the pixel's largest channel, so a channel is kept to within 1/256 .. 1/128 of the *largest*
  channel of its pixel (up to 0.8 %, and much more, relatively, for a channel far below the
  pixel's largest); our reader also accepts headers that start with lines before
  ``#?RADIANCE``, as Debevec's memorial.hdr does;
* float32 ``.tif``/``.tiff`` (exact).

References
----------
.. [1] M. A. Robertson, S. Borman, R. L. Stevenson, J. Electronic Imaging 12(2), 2003, eq. (8).
.. [2] P. E. Debevec, J. Malik, SIGGRAPH 1997, eq. (6).
.. [3] M. Granados, B. Ajdin, M. Wand, C. Theobalt, H.-P. Seidel, H. P. A. Lensch, "Optimal HDR
   reconstruction with linear digital cameras", CVPR 2010.
.. [4] S. W. Hasinoff, F. Durand, W. T. Freeman, "Noise-optimal capture for high dynamic range
   photography", CVPR 2010.
.. [5] G. Ward, "Real pixels", Graphics Gems II, 1991 (the RGBE encoding).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.response import (
    ClipLevels,
    ResponseCurve,
    channel_names,
    check_times,
    clip_histograms,
    detect_clip_levels,
)

__all__ = [
    "HDRMerge",
    "align_mtb",
    "estimate_linear_noise",
    "merge_hdr",
    "merge_raw",
    "read_hdr",
    "write_hdr",
]

WEIGHTINGS = ("robertson", "debevec", "noise")


@dataclass(frozen=True, eq=False)
class HDRMerge:
    """Result of :func:`merge_hdr`.

    Attributes
    ----------
    radiance : ndarray of float32, shape (H, W[, C])
        Relative scene irradiance (linear; arbitrary common scale: a linearised value of 1 at
        an exposure of 1 s maps to 1).
    weight_sum : ndarray of float32, shape (H, W[, C])
        Sum of the merge weights (0 where the pixel was clipped in every exposure).
    ghost_mask : ndarray of bool (H, W) or None
        Pixels taken from one frame because the exposures disagreed.
    info : dict
        What was done: response used (or ``"none (linear input)"``), weighting, clipping levels,
        noise model, shifts of the alignment in pixels, counts of clipped pixels.
    """

    radiance: NDArray[np.float32]
    weight_sum: NDArray[np.float32]
    ghost_mask: NDArray[np.bool_] | None
    info: dict[str, Any] = field(default_factory=dict)


def _code_weights(
    levels01: NDArray[np.floating[Any]], weighting: str, black: float | NDArray[np.float64],
    saturation: float | NDArray[np.float64],
) -> NDArray[np.float64]:
    """Weights of normalised values in [0, 1]: hat (Debevec) or Gaussian (Robertson).

    The shape is laid over the valid range ``(black, saturation)``, zero outside it.
    """
    span = np.maximum(np.asarray(saturation) - np.asarray(black), 1e-12)
    x = (levels01 - black) / span
    if weighting == "debevec":
        w = 1.0 - np.abs(2.0 * x - 1.0)
    else:
        w = np.exp(-4.0 * (x - 0.5) ** 2 / 0.25)
    return np.where((levels01 <= black) | (levels01 >= saturation), 0.0, w)


def estimate_linear_noise(
    linear: Sequence[NDArray[np.floating[Any]]],
    times_s: NDArray[np.float64],
    saturation: float,
    *,
    max_pixels: int = 200000,
    seed: int = 0,
) -> tuple[float, float]:
    """Sensor noise ``var(X) = a X + b`` of linear (raw) data, from the bracket itself.

    For consecutive exposures ``j, j+1`` (time ratio ``k``) of a static scene the difference
    ``r = X_{j+1} - k X_j`` has zero mean and variance ``a (X_{j+1} + k^2 X_j) + b (1 + k^2)``.
    Pairs below ``saturation`` in both frames are binned by level; a robust variance per bin
    (1.4826 MAD, squared: edges and misregistration are outliers) is fitted by non-negative
    least squares in ``(a, b)``.

    Returns
    -------
    a, b : float
        Shot-noise slope and read-noise variance, in normalised units (white = 1); ``(1, 0)``
        (pure shot noise: only the ratio ``b / a`` matters to the weights) when the bracket does
        not constrain them.
    """
    from scipy.optimize import nnls

    rng = np.random.default_rng(seed)
    order = np.argsort(times_s)
    rows_a, rows_b, vals = [], [], []
    for j0, j1 in itertools.pairwise(order):
        x0 = np.asarray(linear[j0], dtype=np.float64).ravel()
        x1 = np.asarray(linear[j1], dtype=np.float64).ravel()
        if x0.size > max_pixels:
            pick = rng.choice(x0.size, max_pixels, replace=False)
            x0, x1 = x0[pick], x1[pick]
        k = float(times_s[j1] / times_s[j0])
        ok = (x0 > 0) & (x1 < saturation) & (x0 < saturation)
        x0, x1 = x0[ok], x1[ok]
        if x1.size < 1000:
            continue
        r = x1 - k * x0
        edges = np.quantile(x1, np.linspace(0.02, 0.98, 17))
        idx = np.digitize(x1, edges[1:-1])
        for bin_ in range(16):
            sel = idx == bin_
            if np.count_nonzero(sel) < 200:
                continue
            rr = r[sel]
            mad = 1.4826 * float(np.median(np.abs(rr - np.median(rr))))
            rows_a.append(float(np.mean(x1[sel] + k * k * x0[sel])))
            rows_b.append(1.0 + k * k)
            vals.append(mad * mad)
    if len(vals) < 3:
        return 1.0, 0.0
    A = np.column_stack([rows_a, rows_b])
    v = np.asarray(vals)
    scale = 1.0 / np.maximum(v, 1e-300)  # relative error: every level counts alike
    coef, _ = nnls(A * np.sqrt(scale)[:, None], np.sqrt(scale) * v)
    a, b = float(coef[0]), float(coef[1])
    if not a > 0:
        return 1.0, 0.0
    return a, b


def _sorted_clip_levels(
    imgs: Sequence[NDArray[Any]], bit_depth: int, black: int | None, saturation: int | None
) -> ClipLevels:
    """Clipping levels of coded images (codes), found on the calibration's pixels and levels."""
    L = 2**bit_depth
    n_ch = min(imgs[0].shape[2], 3) if imgs[0].ndim == 3 else 1
    if L > 1024:  # histogram on 1024 bins of codes, levels mapped back to codes
        step = L // 1024
        hist, partner = clip_histograms(imgs, bit_depth, 1024, partners=True)
        clip = detect_clip_levels(
            hist,
            partner=partner,
            black=None if black is None else int(black) // step,
            saturation=None if saturation is None else int(saturation) // step,
            channels=channel_names(n_ch),
            code_of_level=lambda k: int(k) * step,
        )
        return ClipLevels(
            black=tuple(b * step + step - 1 for b in clip.black),
            saturation=tuple(v * step for v in clip.saturation),
            black_source=clip.black_source,
            saturation_source=clip.saturation_source,
            notes=clip.notes,
        )
    hist, partner = clip_histograms(imgs, bit_depth, L, partners=True)
    return detect_clip_levels(
        hist, partner=partner, black=black, saturation=saturation, channels=channel_names(n_ch),
    )


def _merge_clip_levels(
    imgs: Sequence[NDArray[Any]],
    order: NDArray[np.intp],
    response: ResponseCurve,
    black: float | None,
    saturation: float | None,
) -> ClipLevels:
    """The clipping levels of a merge: the response's own (found when it was calibrated, on
    the pixels it was calibrated on, e.g. with a registration border masked), else found in
    this bracket; ``black`` / ``saturation`` override either end."""
    q = response.quality
    n_ch = imgs[0].shape[2] if imgs[0].ndim == 3 else 1
    n_ch = min(n_ch, 3)
    if q is not None and len(q.black_code) == n_ch == len(q.saturation_code):
        blk = tuple(int(black) for _ in range(n_ch)) if black is not None else tuple(q.black_code)
        sat = (
            tuple(int(saturation) for _ in range(n_ch))
            if saturation is not None else tuple(q.saturation_code)
        )
        src = q.clip_sources if len(q.clip_sources) == 2 else ("response", "response")
        return ClipLevels(
            black=blk,
            saturation=sat,
            black_source="user" if black is not None else f"response curve ({src[0]})",
            saturation_source="user" if saturation is not None else f"response curve ({src[1]})",
        )
    return _sorted_clip_levels(
        [imgs[k] for k in order], response.bit_depth,
        None if black is None else int(black), None if saturation is None else int(saturation),
    )


def align_mtb(
    images: Sequence[ArrayLike],
    *,
    reference: int | None = None,
    max_bits: int = 6,
    exclude_range: int = 4,
) -> tuple[list[NDArray[Any]], list[tuple[int, int]]]:
    """Translate exposures onto a reference with median-threshold bitmaps (Ward 2003).

    Parameters
    ----------
    images : sequence of arrays (H, W[, C]), any integer or float dtype
    reference : int, optional
        Index of the reference exposure (default: the middle one).
    max_bits : int
        Pyramid depth of ``cv2.createAlignMTB`` (search range 2**max_bits pixels).
    exclude_range : int
        Noise band around the median excluded from the bitmaps (8-bit codes).

    Returns
    -------
    aligned : list of arrays (same dtypes), shifts : list of (dx, dy) in pixels.

    References
    ----------
    .. [1] G. Ward, "Fast, Robust Image Registration for Compositing High Dynamic Range
       Photographs from Hand-Held Exposures", J. Graphics Tools 8(2), 2003.
    """
    import cv2

    imgs = [np.asarray(im) for im in images]
    ref = len(imgs) // 2 if reference is None else int(reference)
    mtb = cv2.createAlignMTB(max_bits, exclude_range, True)

    def grey8(im: NDArray[Any]) -> NDArray[np.uint8]:
        a = im.astype(np.float64)
        if a.ndim == 3:
            a = a[..., :3].mean(axis=2)
        top = (
            255.0
            if im.dtype == np.uint8
            else (65535.0 if im.dtype == np.uint16 else max(float(a.max()), 1e-12))
        )
        return np.clip(a / top * 255.0 + 0.5, 0, 255).astype(np.uint8)

    g_ref = grey8(imgs[ref])
    out, shifts = [], []
    for k, im in enumerate(imgs):
        if k == ref:
            out.append(im)
            shifts.append((0, 0))
            continue
        dx, dy = (int(v) for v in mtb.calculateShift(g_ref, grey8(im)))
        M = np.array([[1, 0, dx], [0, 1, dy]], np.float32)
        warped = cv2.warpAffine(
            im,
            M,
            (im.shape[1], im.shape[0]),
            flags=cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_REPLICATE,
        )
        out.append(warped)
        shifts.append((dx, dy))
    return out, shifts


def merge_hdr(
    images: Sequence[ArrayLike],
    exposure_times: ArrayLike,
    response: ResponseCurve | None = None,
    *,
    weighting: str | None = None,
    black: float | None = None,
    saturation: float | None = None,
    align: bool = False,
    ghost_threshold_stops: float | None = None,
    white_level: float | None = None,
    clipped: Sequence[NDArray[np.bool_]] | None = None,
    noise: tuple[float, float] | None = None,
) -> HDRMerge:
    """Merge a bracket into relative scene radiance (float32).

    Parameters
    ----------
    images : sequence of arrays (H, W[, C])
        Integer codes (with ``response``), or linear data without one: float images in [0, 1]
        or integer raw data scaled by ``white_level``.
    exposure_times : array_like (P,)
        Exposure times in seconds, strictly monotone in image order.
    response : ResponseCurve, optional
        Inverse response; ``None`` means the input is already linear (raw), and ``info`` says so.
    weighting : {"robertson", "debevec", "noise"}, optional
        Robertson's ML weighting (default with a response), Debevec & Malik's log-domain hat
        average, or the noise-optimal weights for linear data (default without a response).
    black, saturation : float, optional
        With a response: input codes at or below / at or above which a sample is clipped;
        when omitted, the levels the response was calibrated with (its
        ``quality.black_code`` / ``saturation_code``), or, for a response without them, the
        levels found in this bracket as in the calibration.
        Linear input: fractions of the white level (default 0 and 0.98).
    align : bool
        Align the exposures with :func:`align_mtb` first.
    ghost_threshold_stops : float, optional
        Flag and repair ghosts whose estimates disagree by more than this (stops).
    white_level : float, optional
        Saturation code of integer linear (raw) data; default the dtype maximum.
    clipped : sequence of bool arrays, optional
        Linear input: samples known to be saturated (e.g. ``DecodedRaw.saturated``, (H, W) or
        the image's shape), excluded in addition to the level test.
    noise : (a, b), optional
        The ``"noise"`` weighting's variance model ``var(X) = a X + b`` (normalised units);
        estimated from the bracket when omitted (:func:`estimate_linear_noise`).

    Returns
    -------
    HDRMerge

    References
    ----------
    .. [1] M. A. Robertson, S. Borman, R. L. Stevenson, J. Electronic Imaging 12(2), 2003, eq. (8).
    .. [2] P. E. Debevec, J. Malik, SIGGRAPH 1997, eq. (6).
    .. [3] M. Granados et al., CVPR 2010; S. W. Hasinoff et al., CVPR 2010.
    """
    if weighting is None:
        weighting = "robertson" if response is not None else "noise"
    if weighting not in WEIGHTINGS:
        raise ValueError(
            f'"{weighting}" weighting is invalid, it must be one of {list(WEIGHTINGS)}'
        )
    imgs = [np.asarray(im) for im in images]
    if len(imgs) < 1:
        raise ValueError("expected at least 1 image to merge, got 0")
    for k, im in enumerate(imgs):
        if im.shape != imgs[0].shape:
            raise ValueError(
                f"expected all images the same shape {imgs[0].shape}, got {im.shape} for image {k}"
            )
    if len(imgs) == 1:
        t = np.asarray(exposure_times, dtype=np.float64).ravel()
        if t.size != 1 or not t[0] > 0:
            raise ValueError(f"expected one positive exposure time, got {t.tolist()}")
    else:
        t = check_times(exposure_times, len(imgs))
    info: dict[str, Any] = {"n_exposures": len(imgs), "weighting": weighting}
    if align and len(imgs) > 1:
        imgs, shifts = align_mtb(imgs)
        info["alignment_shifts_px"] = [list(s) for s in shifts]
    order = np.argsort(t, kind="stable")
    # normalised codes (for the weights), linearised values X_j, and the clipping levels
    if response is not None:
        if not np.issubdtype(imgs[0].dtype, np.integer):
            raise ValueError(
                f"expected integer codes to linearise with a response, got dtype {imgs[0].dtype}"
            )
        top = float(2**response.bit_depth - 1)
        info["response"] = response.method
        clip = _merge_clip_levels(imgs, order, response, black, saturation)
        lo = np.asarray(clip.black, np.float64) / top
        hi = np.asarray(clip.saturation, np.float64) / top
        info["black_code"] = list(clip.black)
        info["saturation_code"] = list(clip.saturation)
        info["clip_sources"] = [clip.black_source, clip.saturation_source]
        if clip.notes:
            info["clip_notes"] = list(clip.notes)
        lin = [response.linearize(im) for im in imgs]
        codes01 = [im.astype(np.float32) / np.float32(top) for im in imgs]
        if weighting == "noise":
            raise ValueError('expected weighting "robertson" or "debevec" with a response, got "noise"')
    else:
        info["response"] = (
            "none (linear input: raw or already linearised data, merged without a response)"
        )
        if np.issubdtype(imgs[0].dtype, np.integer):
            wl = float(np.iinfo(imgs[0].dtype).max if white_level is None else white_level)
            codes01 = [im.astype(np.float32) / np.float32(wl) for im in imgs]
        else:
            codes01 = [im.astype(np.float32) for im in imgs]
        lin = codes01
        lo = np.asarray(0.0 if black is None else black, np.float64)
        hi = np.asarray(0.98 if saturation is None else saturation, np.float64)
        info["black_fraction"] = float(lo)
        info["saturation_fraction"] = float(hi)
    shape = lin[0].shape
    n_ch = shape[2] if len(shape) == 3 else 1
    lo_b = np.broadcast_to(lo, (n_ch,)).reshape((n_ch,) if len(shape) == 3 else ())
    hi_b = np.broadcast_to(hi, (n_ch,)).reshape((n_ch,) if len(shape) == 3 else ())
    # the observation mask along exposures (as camoptics.radiometry.response._stack.observation_mask):
    # saturated at a shorter exposure -> not an observation at any longer one, and the same
    # for black towards the shorter exposures
    valid = cast("list[NDArray[np.bool_]]", [None] * len(imgs))  # the loop over order fills every j
    sat_before = np.zeros(shape, bool)
    for j in order:
        sat_j = codes01[j] >= hi_b
        if clipped is not None and clipped[j] is not None:
            cj = np.asarray(clipped[j], bool)
            sat_j = sat_j | (cj[..., None] if cj.ndim == len(shape) - 1 else cj)
        sat_before |= sat_j
        valid[j] = ~sat_before & (codes01[j] > lo_b)
    blk_after = np.zeros(shape, bool)
    for j in order[::-1]:
        blk_after |= codes01[j] <= lo_b
        valid[j] &= ~blk_after
    tt = t.astype(np.float64)
    num = np.zeros(shape, np.float64)
    den = np.zeros(shape, np.float64)
    if weighting == "noise":
        if noise is None:
            noise = estimate_linear_noise(lin, tt, float(np.min(hi_b)))
        a_n, b_n = (float(v) for v in noise)
        info["noise_model"] = {"variance": "a X + b (normalised units)", "a": a_n, "b": b_n}
        # first pass: shot-noise-limited weights (w = t: the photon count), then Granados et
        # al.'s weights t^2 / var at the exposure that pass predicts
        E0n = np.zeros(shape, np.float64)
        E0d = np.zeros(shape, np.float64)
        for j in range(len(lin)):
            v = valid[j]
            E0n += np.where(v, lin[j], 0.0)
            E0d += np.where(v, tt[j], 0.0)
        E0 = np.where(E0d > 0, E0n / np.where(E0d > 0, E0d, 1.0), 0.0)
        for j in range(len(lin)):
            var = a_n * np.maximum(E0 * tt[j], 0.0) + b_n
            w = np.where(valid[j], tt[j] ** 2 / np.maximum(var, 1e-30), 0.0)
            num += w * (lin[j] / tt[j])
            den += w
        ok = den > 0
        E = np.where(ok, num / np.where(ok, den, 1.0), 0.0)
        # report the weight in units of the shot-noise-limited weight of a 1 s exposure
        den = den * (a_n * np.maximum(E, 1e-30) + b_n)
    else:
        for j in range(len(lin)):
            w = np.where(valid[j], _code_weights(codes01[j], weighting, lo_b, hi_b), 0.0)
            X = np.maximum(lin[j], 1e-30)
            if weighting == "robertson":
                num += w * tt[j] * X
                den += w * tt[j] ** 2
            else:
                num += w * (np.log(X) - np.log(tt[j]))
                den += w
        ok = den > 0
        if weighting == "robertson":
            E = np.where(ok, num / np.where(ok, den, 1.0), 0.0)
        else:
            E = np.where(ok, np.exp(num / np.where(ok, den, 1.0)), 0.0)
    # pixels clipped everywhere: bright -> shortest exposure, dark -> longest
    j_short, j_long = int(order[0]), int(order[-1])
    bright = ~ok & (codes01[j_short] >= hi_b)
    dark = ~ok & ~bright
    E = np.where(bright, lin[j_short] / t[j_short], E)
    E = np.where(dark, lin[j_long] / t[j_long], E)
    info["clipped_bright_samples"] = int(bright.sum())
    info["clipped_dark_samples"] = int(dark.sum())
    ghost = None
    if ghost_threshold_stops is not None and len(lin) > 1:
        dev = np.zeros(E.shape[:2], np.float64)
        best_w = np.full(E.shape[:2], -1.0)
        best = np.zeros(E.shape[:2], np.intp)
        logE = np.log2(np.maximum(E, 1e-30))
        for j in range(len(lin)):
            w = np.where(valid[j], _code_weights(codes01[j], "debevec", lo_b, hi_b), 0.0)
            est = np.log2(np.maximum(lin[j], 1e-30) / t[j])
            d = np.where(w > 0.2, np.abs(est - logE), 0.0)
            dev = np.maximum(dev, d.max(axis=-1) if d.ndim == 3 else d)
            wm = w.min(axis=-1) if w.ndim == 3 else w
            better = wm > best_w
            best_w = np.where(better, wm, best_w)
            best = np.where(better, j, best)
        ghost = dev > float(ghost_threshold_stops)
        if np.any(ghost):
            single = np.zeros_like(E)
            for j in range(len(lin)):
                sel = ghost & (best == j)
                single[sel] = (lin[j] / t[j])[sel]
            E = np.where(ghost[..., None] if E.ndim == 3 else ghost, single, E)
        info["ghost_pixels"] = int(ghost.sum())
    return HDRMerge(
        radiance=E.astype(np.float32),
        weight_sum=den.astype(np.float32),
        ghost_mask=ghost,
        info=info,
    )


def merge_raw(
    paths: Sequence[str | os.PathLike[str]],
    exposure_times: ArrayLike | None = None,
    *,
    demosaic_method: str = "half",
    saturation: float = 0.98,
    white_level: float | str | None = None,
    noise: tuple[float, float] | None = None,
) -> HDRMerge:
    """Merge a bracket of raw files: linear raw values, noise-optimal weights, no response.

    Each file is decoded to linear camera RGB by :func:`camoptics.radiometry.raw.decode_raw` (black 0,
    white 1, no white balance, no colour conversion), with its mask of saturated samples; the
    frames are merged by :func:`merge_hdr` with ``weighting="noise"`` and those masks.

    Parameters
    ----------
    paths : sequence of path-like
        Raw files of one static scene.
    exposure_times : array_like, optional
        Seconds; from each file's EXIF ExposureTime when omitted.
    demosaic_method : str
        As :func:`camoptics.radiometry.raw.decode_raw` (``"half"``: one pixel per CFA quad, no
        interpolation).
    saturation : float
        Fraction of the white level at or above which a raw sample is clipped.
    white_level : None, "file", "measured" or float
        As :func:`camoptics.radiometry.raw.read_mosaic`.
    noise : (a, b), optional
        Variance model; estimated from the bracket when omitted.

    Returns
    -------
    HDRMerge
        ``info["raw"]`` lists the decode steps of the first file and the exposure source.
    """
    from camoptics.radiometry.raw import decode_raw

    if len(paths) < 1:
        raise ValueError("expected at least 1 raw file to merge, got 0")
    decoded = [
        decode_raw(p, demosaic_method=demosaic_method, saturation=saturation, white_level=white_level)
        for p in paths
    ]
    if exposure_times is None:
        times = [d.info.exif.exposure_s or 0.0 for d in decoded]  # None -> 0.0: refused below
        missing = [str(p) for p, v in zip(paths, times, strict=True) if not v]
        if missing:
            raise ValueError(
                f"expected an EXIF ExposureTime in every raw file (or --times), got none in "
                f"{', '.join(missing)}"
            )
        source = "EXIF ExposureTime"
    else:
        times = list(np.asarray(exposure_times, dtype=np.float64).ravel())
        source = "given"
    res = merge_hdr(
        [d.image for d in decoded], times, None, weighting="noise", saturation=saturation,
        clipped=[d.saturated for d in decoded], noise=noise,
    )
    res.info["raw"] = {
        "exposure_source": source,
        "exposure_times_s": [float(v) for v in times],
        "decode": decoded[0].steps,
    }
    return res


# --- files -------------------------------------------------------------------------------------


def write_hdr(
    path: str | os.PathLike[str], radiance: ArrayLike, *, exr_type: str = "half"
) -> Path:
    """Write float radiance (RGB, or one channel) as ``.exr``, ``.hdr`` (RGBE) or float32 ``.tif``.

    Parameters
    ----------
    path : path-like
        Output file; the suffix chooses the format (module notes: precision of each).
    radiance : array_like (H, W[, 3])
        Finite, non-negative linear values.
    exr_type : {"half", "float"}
        Pixel type of an ``.exr``: 16-bit half (relative rounding <= 2^-11, values up to 65504)
        or 32-bit float (exact).

    Raises
    ------
    ValueError
        For an unknown suffix or pixel type, non-finite values, or values beyond half's range.
    """
    from camoptics.core.io import atomic_path, write_image

    p = Path(path)
    img = np.asarray(radiance, dtype=np.float32)
    if not np.all(np.isfinite(img)):
        raise ValueError("expected finite radiance values, got NaN or inf")
    suffix = p.suffix.lower()
    if suffix in (".tif", ".tiff"):
        return write_image(p, img)
    if suffix == ".exr":
        return _write_exr(p, img, exr_type)
    if suffix not in (".hdr", ".pic"):
        raise ValueError(f"expected an output file ending in .exr, .hdr or .tif, got {p.name}")
    import cv2

    out = img
    if img.ndim == 2:
        out = np.repeat(img[..., None], 3, axis=2)
    # cast: OpenCV's stubs type every result as MatLike, without the dtype
    out = cast("NDArray[np.float32]", cv2.cvtColor(np.ascontiguousarray(out[..., :3]), cv2.COLOR_RGB2BGR))
    with atomic_path(p) as tmp:
        if not cv2.imwrite(str(tmp), out):
            raise ValueError(f"{p}: OpenCV could not write this {suffix} file")
    return p


def _write_exr(p: Path, img: NDArray[np.float32], exr_type: str) -> Path:
    """OpenEXR through the ``OpenEXR`` package: channels R, G, B (or Y), ZIP compression."""
    from camoptics.core.io import atomic_path

    try:
        import OpenEXR
    except ImportError as exc:  # a dependency; say what to install where it is missing
        raise ValueError(
            "writing .exr needs the OpenEXR package (pip install OpenEXR); write .hdr or .tif"
        ) from exc
    if exr_type not in ("half", "float"):
        raise ValueError(f'expected exr_type "half" or "float", got {exr_type!r}')
    data: NDArray[np.float16] | NDArray[np.float32]
    if exr_type == "half":
        top = float(np.abs(img).max()) if img.size else 0.0
        if top > 65504.0:
            raise ValueError(
                f"radiance up to {top:.4g} exceeds half's largest value 65504; "
                "scale the map or write exr_type='float'"
            )
        data = img.astype(np.float16)
    else:
        data = img
    if data.ndim == 2:
        channels = {"Y": np.ascontiguousarray(data)}
    else:
        channels = {
            name: np.ascontiguousarray(data[..., c]) for c, name in enumerate("RGB"[: data.shape[2]])
        }
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(p) as tmp:
        OpenEXR.File(header, channels).write(str(tmp))
    return p


def _read_exr(p: Path) -> NDArray[np.float32]:
    try:
        import OpenEXR
    except ImportError as exc:
        raise ValueError("reading .exr needs the OpenEXR package (pip install OpenEXR)") from exc
    try:
        ch = OpenEXR.File(str(p)).channels()
    except Exception as exc:  # the binding raises its own error types for damaged files
        raise ValueError(f"{p}: not a readable OpenEXR file ({exc})") from None
    if "RGB" in ch:
        return np.asarray(ch["RGB"].pixels, dtype=np.float32)
    if "RGBA" in ch:
        return np.asarray(ch["RGBA"].pixels[..., :3], dtype=np.float32)
    if all(k in ch for k in "RGB"):
        return np.stack([np.asarray(ch[k].pixels, np.float32) for k in "RGB"], axis=-1)
    if "Y" in ch:
        return np.asarray(ch["Y"].pixels, dtype=np.float32)
    raise ValueError(f"{p}: expected R, G, B or Y channels in the EXR, got {sorted(ch)}")


def read_hdr(path: str | os.PathLike[str]) -> NDArray[np.float32]:
    """Read a Radiance ``.hdr``, ``.exr`` or float ``.tif`` as float32 RGB.

    Radiance files whose header has lines before ``#?RADIANCE`` (Debevec's memorial.hdr starts
    with ``VIEW=``), which OpenCV refuses, are read after moving the magic line to the front.
    """
    import cv2

    from camoptics.core.io import read_image

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"HDR file not found: {p}")
    if p.suffix.lower() in (".tif", ".tiff"):
        return np.asarray(read_image(p), dtype=np.float32)
    if p.suffix.lower() == ".exr":
        return _read_exr(p)
    buf = p.read_bytes()
    if p.suffix.lower() in (".hdr", ".pic") and not buf.startswith(b"#?"):
        k = buf.find(b"#?RADIANCE\n")
        if k < 0:
            k = buf.find(b"#?RGBE\n")
        if k < 0:
            raise ValueError(f"{p}: expected a Radiance header with #?RADIANCE, found none")
        end = buf.find(b"\n", k) + 1
        buf = buf[k:end] + buf[:k] + buf[end:]
    img = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"{p}: OpenCV cannot decode this HDR file")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return np.asarray(img, dtype=np.float32)
