"""Shared machinery of the response methods: checks, clipping levels, the observation mask, sampling.

Private to :mod:`camoptics.radiometry.response` and :mod:`camoptics.radiometry.hdr`; the method modules (one per
paper) build on it. The pieces every method shares, so that they see the same data:

* :func:`detect_clip_levels`: the black and saturation levels of each channel, found from the
  data as the spike at each occupied end of the frames' histograms, followed inwards by its
  profile across the frames (or given by the caller), on the same pixels for every method and
  for the merge (:func:`clip_histograms`);
* :func:`observation_mask`: which (pixel, exposure) samples are observations at all. A code at
  or above the saturation level, or at or below the black level, is not; nor is a pixel at an
  exposure longer than one at which it was already saturated (or shorter than one at which it
  was already black), whatever it reads there;
* :func:`code_weights`: the hat weight over the valid code range, zero at both clipping levels;
* :func:`sample_pixels`: a value-stratified sample of pixels with their design weights.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.response.curve import code_range_levels, level_positions

__all__ = [
    "ClipLevels",
    "Stack",
    "channel_sample",
    "check_times",
    "clip_histograms",
    "code_weights",
    "default_levels",
    "detect_clip_levels",
    "hat_weights",
    "interpolate_unobserved",
    "level_positions",
    "observation_mask",
    "prepare_stack",
    "response_kernel",
    "sample_matrix",
    "sample_pixels",
]

def default_levels(bit_depth: int) -> int:
    """Levels a curve is fitted on: one per code up to 10 bits, else 1024 bins of codes."""
    return int(min(2**bit_depth, 1024))


def hat_weights(levels: int, black: int = 0, saturation: int | None = None) -> NDArray[np.float64]:
    """Debevec & Malik's hat weight over the valid levels, zero at and beyond both clip levels.

    ``w(k) = min(k - black, saturation - k) / ((saturation - black) / 2)`` for
    ``black < k < saturation`` and 0 elsewhere: eq. (4) of [1]_ (there with ``black = 0`` and
    ``saturation = L - 1``), rescaled to a maximum of 1.

    References
    ----------
    .. [1] P. E. Debevec, J. Malik, "Recovering High Dynamic Range Radiance Maps from
       Photographs", SIGGRAPH 1997, eq. (4).
    """
    sat = levels - 1 if saturation is None else int(saturation)
    k = np.arange(levels, dtype=np.float64)
    half = max((sat - black) / 2.0, 1.0)
    w = np.minimum(k - black, sat - k) / half
    return np.clip(w, 0.0, None)


def code_weights(clip: ClipLevels, levels: int) -> NDArray[np.float64]:
    """Hat weights per channel, shape ``(C, levels)``, zero outside each channel's valid range."""
    return np.stack(
        [hat_weights(levels, b, s) for b, s in zip(clip.black, clip.saturation, strict=True)]
    )


# --- clipping levels --------------------------------------------------------------------------


@dataclass(frozen=True)
class ClipLevels:
    """Black and saturation levels per channel, in fitted levels (codes for 8-bit data).

    A sample at level ``<= black[c]`` or ``>= saturation[c]`` is not an observation.

    Attributes
    ----------
    black, saturation : tuple of int
        Per channel.
    black_source, saturation_source : str
        ``"histogram spike"`` (found in the data), ``"user"`` (given), or ``"end level"`` (no
        spike found: only the end level itself is excluded).
    notes : tuple of str
        One line per spike found, naming it (for the warnings of a report).
    """

    black: tuple[int, ...]
    saturation: tuple[int, ...]
    black_source: str = "end level"
    saturation_source: str = "end level"
    notes: tuple[str, ...] = ()

    def codes(self, bit_depth: int, levels: int) -> dict[str, Any]:
        """The levels as input codes (first code of the level), JSON-able."""
        step = 2**bit_depth // levels
        return {
            "black_code": [int(b) * step + step - 1 for b in self.black],
            "saturation_code": [int(s) * step for s in self.saturation],
            "black_source": self.black_source,
            "saturation_source": self.saturation_source,
        }


#: A level next to a clipping spike is treated as clipped when more than this fraction of its
#: readings (all frames) are expected to be clipped pixels that noise spread there
#: (:func:`_end_spike`).
CLIP_CONTAMINATION = 0.1

#: Fraction of the pooled samples beyond which the histogram's occupied end is taken: a black
#: pedestal (film base, a scanner's or video black level) sits above code 0.
OCCUPIED_FRACTION = 1e-4


def _end_trend(h: NDArray[np.float64], start: int, w: int) -> NDArray[np.float64]:
    """The histograms' own trend at distances ``d = 0..start+w-1`` from the end of ``h`` (..., L).

    ``h`` is read backwards (``h[..., -1]`` is the end level). A straight line in
    ``(d, log(1 + count))`` is fitted over ``start + w <= d < start + 4w`` and extrapolated
    towards the end, capped at the largest count of that window (a spike is an excess over what
    the neighbourhood shows, not over a trend run away).
    """
    L = h.shape[-1]
    x = np.arange(start + w, start + 4 * w, dtype=np.float64)
    ref = h[..., L - 1 - x.astype(np.intp)]
    y = np.log1p(ref)
    xm = x.mean()
    ym = y.mean(axis=-1, keepdims=True)
    slope = ((x - xm) * (y - ym)).sum(axis=-1, keepdims=True) / np.sum((x - xm) ** 2)
    d_end = np.arange(start + w, dtype=np.float64)
    ext = np.expm1(ym + slope * (d_end - xm))
    return np.clip(ext, 0.0, ref.max(axis=-1, keepdims=True))


def trend_window(levels: int) -> int:
    """Width of the window the histograms' trend beyond a clip is fitted on: 12 levels per 256."""
    return max(4, round(12 * levels / 256))


def _end_peak(pooled: NDArray[np.float64]) -> int | None:
    """Distance of a clip's peak from the end of one channel's pooled histogram (read backwards).

    Step 1 of :func:`_end_spike`: the first local maximum counted from the occupied end (where
    the pooled count beyond reaches :data:`OCCUPIED_FRACTION` of all samples, at most ``L / 8``
    levels from the end), within 8 levels per 256; None when the occupied end is further in.
    """
    L = pooled.size
    total = float(pooled.sum())
    if total <= 0:
        return None
    cum = np.cumsum(pooled)
    start = int(np.searchsorted(cum, OCCUPIED_FRACTION * total, side="right"))
    if start > L // 8:
        return None
    search = max(2, round(8 * L / 256))
    p = start
    while p + 1 < start + search and pooled[p + 1] > pooled[p]:
        p += 1
    return p


def _end_spike(
    h: NDArray[np.float64],
    w: int,
    width: int,
    contamination: float | None = None,
    partner: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Clipping spike at the *end* of per-frame histograms ``h`` (P, C, L), read backwards.

    ``d`` is the distance from the end level ``h[..., -1]``.

    1. **Where.** A clip holds every pixel beyond it at one level, the *peak*: the end level
       itself (a saturated sensor, code 0 of a black one), or a pedestal above it (film base,
       a scanner's black), spread both ways by noise. The peak is the first local maximum of
       the histogram pooled over the frames, counted from its occupied end (where the pooled
       count beyond reaches :data:`OCCUPIED_FRACTION` of all samples, at most ``L / 8``
       levels from the end), within 8 levels per 256.
    2. **Which frames.** A frame *clips* when its peak holds more than twice the trend there
       (:func:`_end_trend`, fitted beyond the peak) plus 3 Poisson sigmas.
    3. **How far.** Noise added after the clip (demosaicing, sharpening, JPEG, film grain)
       spreads the clipped pixels inwards from the peak with one profile ``rho(d)`` (the
       excess at ``peak + d`` over the excess at the peak) in every clipping frame, falling
       away from the peak. Scene content near the end (a bright or dark flat region, a tone
       curve's highlight pile-up) adds an excess to some frames and not others, so the
       profile is the smallest ratio over the frames that clip heavily (at least an eighth of
       the largest peak excess), an excess below 2 Poisson sigmas counting as none. Level
       ``peak + d`` is clipped while ``rho(d) * (sum of peak excesses)``, the clipped pixels
       it is expected to hold, is more than ``contamination`` of all its readings, and ``rho``
       has not risen since ``d - 1`` (an excess that grows inwards is the scene, not the
       clip); at most ``width`` levels inwards.

    Returns
    -------
    run : ndarray (C,)
        Levels from the end that are clipped, per channel (0: no spike).
    frames : ndarray (C,)
        Clipping frames per channel.
    peak : ndarray (C,)
        Distance of the peak from the end.
    """
    c_max = CLIP_CONTAMINATION if contamination is None else contamination
    _, C, L = h.shape
    run = np.zeros(C, np.int64)
    frames = np.zeros(C, np.int64)
    peaks = np.zeros(C, np.int64)
    pooled = h.sum(axis=0)[:, ::-1]  # (C, L), index = d
    for c in range(C):
        peak = _end_peak(pooled[c])
        if peak is None:
            continue
        p = peak
        if p + 4 * w >= L // 2:
            continue
        hc = h[:, c, ::-1]  # (P, L), index = d
        ext = _end_trend(h[:, c], p, w)  # (P, p + w)
        peak_ct = hc[:, p]
        sat = peak_ct > 2.0 * ext[:, p] + 3.0 * np.sqrt(ext[:, p]) + 3.0
        js = np.flatnonzero(sat)
        if js.size == 0:
            continue
        run[c] = p + 1
        frames[c] = int(sat.sum())
        peaks[c] = p
        if partner is not None:
            frac, se = _partner_contamination(partner[:, :, c], p, w, width)
            for d in range(1, width):
                if frac[d] - 2.0 * se[d] <= c_max:  # not significantly above: an observation
                    break
                run[c] += 1
            continue
        x0 = peak_ct[js] - ext[js, p]
        total = float(x0.sum())
        js, x0 = js[x0 >= 0.125 * x0.max()], x0[x0 >= 0.125 * x0.max()]
        n, prev = 1, 1.0
        for d in range(1, min(width, w)):
            excess = hc[js, p + d] - ext[js, p + d]
            excess = np.where(excess > 2.0 * np.sqrt(ext[js, p + d] + 1.0), excess, 0.0)
            rho = float(np.min(excess / x0))
            readings = float(pooled[c, p + d])
            if rho > prev or rho * total <= c_max * readings:
                break
            n, prev = n + 1, rho
        run[c] = p + n
    return run, frames, peaks


def detect_clip_levels(
    hist: NDArray[np.float64],
    *,
    black: int | None = None,
    saturation: int | None = None,
    channels: Sequence[str] = ("R", "G", "B"),
    code_of_level: Any = None,
    partner: NDArray[np.float64] | None = None,
) -> ClipLevels:
    """Black and saturation levels of each channel from per-frame histograms.

    Parameters
    ----------
    hist : ndarray, shape (P, C, L)
        Histogram of levels of every frame and channel.
    black, saturation : int, optional
        Levels given by the caller (same for every channel): no detection at that end.
    channels : sequence of str
    code_of_level : callable, optional
        Maps a level to the input code printed in the notes (identity for 8-bit data).

    Returns
    -------
    ClipLevels
        ``saturation[c]`` is the lowest level of the top spike over the frames that have one
        (so a level clipped in any frame is clipped in all), else ``L - 1``; ``black[c]`` the
        highest level of the bottom spike, else 0.

    Notes
    -----
    A real camera clips before its tone curve and adds noise after it (demosaicing,
    sharpening, JPEG coding), so a saturated pixel reads a few codes below the top, not exactly
    the top: frobisher's three frames hold 5,381 green samples at 254 against 1,273 at 253. A
    film scan's black is its base density, read a few codes above 0 and spread by grain
    (memorial: red piles up at 13, green at 18, blue at 16; nothing below 11). The spike is
    found at the histogram's occupied end and followed inwards by its profile over the
    clipping frames (:func:`_end_spike`), at most 8 levels per 256 at the top and 3 beyond the
    peak at the bottom (a dark scene piles up in a toe in every frame, as clipped pixels do:
    wider excess there is the curve, not the clip). A smooth pile-up is not a spike: the
    bundled end-to-end sample (noise before the clip, a flat region at 253-254 in one frame)
    keeps codes 2..254 (its black spike is 0..1, its saturation 255 alone).
    """
    P, C, L = hist.shape
    w = trend_window(L)
    width, bottom_width = max(2, round(8 * L / 256)), max(2, round(3 * L / 256))
    name = code_of_level if code_of_level is not None else (lambda k: int(k))
    notes: list[str] = []
    if saturation is None:
        run_top, n_top_frames, _ = _end_spike(hist.astype(np.float64), w, width, partner=partner)
        sat = []
        for c in range(C):
            if run_top[c] > 0:
                s = L - int(run_top[c])
                frames = int(n_top_frames[c])
                clipped = int(hist[:, c, s:].sum())
                notes.append(
                    f"channel {channels[c]}: saturation spike at codes {name(s)}..{name(L - 1)} "
                    f"in {frames} of {P} frames ({clipped} samples): treated as clipped"
                )
                sat.append(s)
            else:
                sat.append(L - 1)
        sat_source = "histogram spike" if notes else "end level"
    else:
        sat = [int(saturation)] * C
        sat_source = "user"
    n_top = len(notes)
    if black is None:
        run_bot, n_bot_frames, _ = _end_spike(
            hist[..., ::-1].astype(np.float64), w, bottom_width
        )
        blk = []
        for c in range(C):
            if run_bot[c] > 0:
                b = int(run_bot[c]) - 1
                frames = int(n_bot_frames[c])
                notes.append(
                    f"channel {channels[c]}: black spike at codes {name(0)}..{name(b)} "
                    f"in {frames} of {P} frames: treated as clipped"
                )
                blk.append(b)
            else:
                blk.append(0)
        blk_source = "histogram spike" if len(notes) > n_top else "end level"
    else:
        blk = [int(black)] * C
        blk_source = "user"
    for c in range(C):
        if blk[c] >= sat[c] - 2:
            raise ValueError(
                f"channel {channels[c]}: expected the black level below the saturation level, "
                f"got black {name(blk[c])} and saturation {name(sat[c])}"
            )
    return ClipLevels(
        black=tuple(blk),
        saturation=tuple(sat),
        black_source=blk_source,
        saturation_source=sat_source,
        notes=tuple(notes),
    )


def observation_mask(
    z: NDArray[np.integer], black: int | NDArray[Any], saturation: int | NDArray[Any], axis: int = -1
) -> NDArray[np.bool_]:
    """Which samples are observations, exposures along ``axis`` sorted by increasing time.

    A sample is an observation when its level is strictly between ``black`` and ``saturation``
    and the pixel was not saturated at any shorter exposure nor black at any longer one: a pixel
    that clipped at 1/4 s is clipped at 1 s too, whatever noise makes it read there.
    ``black``/``saturation`` broadcast against one exposure's slice of ``z`` (``z`` with
    ``axis`` removed: e.g. one level per channel in the last axis of ``(N, P, C)`` data with
    ``axis=1``).
    """
    ax = axis % z.ndim
    zz = np.moveaxis(z, ax, 0)
    b = np.asarray(black)
    sv = np.asarray(saturation)
    out = np.empty(zz.shape, bool)
    # running ORs along the exposures (numpy's logical_or.accumulate is ~50x slower on bool)
    run = np.zeros(zz.shape[1:], bool)
    for j in range(zz.shape[0]):
        run |= zz[j] >= sv
        out[j] = ~run
    run[...] = False
    for j in range(zz.shape[0] - 1, -1, -1):
        run |= zz[j] <= b
        out[j] &= ~run
    return np.moveaxis(out, 0, ax)


# --- the stack ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Stack:
    """A validated exposure bracket, sorted by increasing exposure time, on a pixel population.

    The methods fit on a sample of pixels, so the bracket is kept as the codes of a regular
    subset of pixels (every ``stride``-th pixel of every ``stride``-th row, at a random offset;
    ``stride = 1`` keeps every pixel): the population the sample is drawn from.

    Attributes
    ----------
    levels_idx : ndarray of uint8 or uint16, shape (P, n, C)
        Code level of every population pixel (codes binned to ``levels``).
    pixel_index : ndarray of intp, shape (n,)
        Flat index (``row * W + col``) of each population pixel in the full image.
    times_s : ndarray, shape (P,)
        Exposure times in seconds, increasing.
    order : ndarray of int, shape (P,)
        Index of each sorted exposure in the caller's input order.
    usable : ndarray of bool, shape (n,)
        The caller's mask at the population pixels (True = may be used).
    clip : ClipLevels
        Black and saturation levels per channel.
    bit_depth, levels : int
        Input bits per sample and fitted levels.
    channels : tuple of str
    shape : (int, int)
        Full image size (H, W).
    contrast : ndarray of float32, shape (n,) or None
        Local contrast (3x3 range) of the middle exposure at the population pixels.
    images : tuple of arrays
        The input images in time order (not copied), for the quality figures' noise estimate.
    cache : dict
        Results derived from the stack once and read by several steps (the observation masks,
        the sampler's value bins). Not an argument: a copy made by ``dataclasses.replace``
        (another clip level, say) starts with an empty one.
    """

    levels_idx: NDArray[np.integer]
    pixel_index: NDArray[np.intp]
    times_s: NDArray[np.float64]
    order: NDArray[np.intp]
    usable: NDArray[np.bool_]
    clip: ClipLevels
    bit_depth: int
    levels: int
    channels: tuple[str, ...]
    shape: tuple[int, int]
    contrast: NDArray[np.float32] | None = None
    images: tuple[NDArray[Any], ...] = ()
    cache: dict[Any, Any] = field(default_factory=dict, repr=False, init=False, compare=False)

    @property
    def n_exposures(self) -> int:
        """Number of exposures P."""
        return int(self.levels_idx.shape[0])

    @property
    def n_channels(self) -> int:
        """Number of colour channels."""
        return int(self.levels_idx.shape[2])

    def code_of_level(self, level: int) -> int:
        """First input code of a level."""
        return int(level) * (2**self.bit_depth // self.levels)


def check_times(exposure_times: ArrayLike | None, n_images: int) -> NDArray[np.float64]:
    """Validate exposure times: one positive finite time per image, strictly monotone."""
    if exposure_times is None:
        raise ValueError(f"expected one exposure time per image ({n_images} images), got none")
    t = np.asarray(exposure_times, dtype=np.float64).ravel()
    if t.size != n_images:
        raise ValueError(f"expected one exposure time per image ({n_images} images), got {t.size}")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ValueError(f"expected positive finite exposure times in seconds, got {t.tolist()}")
    d = np.diff(t)
    if not (np.all(d > 0) or np.all(d < 0)):
        raise ValueError(
            "expected exposure times strictly increasing (or strictly decreasing) in image order, "
            f"got {', '.join(f'{v:.6g}' for v in t)} s"
        )
    return t


def infer_bit_depth(images: Sequence[NDArray[Any]], bit_depth: int | None) -> int:
    """Bits per sample from the dtype (uint8 -> 8, uint16 -> 16) unless given."""
    dt = images[0].dtype
    if not np.issubdtype(dt, np.integer):
        raise ValueError(
            f"expected integer-coded images (8-bit JPEG/PNG, 10-16-bit TIFF/PNG), got dtype {dt}; "
            "float images are already linear: merge them with "
            "camoptics.radiometry.hdr.merge_hdr(..., response=None)"
        )
    for k, im in enumerate(images):
        if im.dtype != dt:
            raise ValueError(f"expected every image of dtype {dt}, got {im.dtype} for image {k}")
    if bit_depth is None:
        bit_depth = 8 * dt.itemsize
    if not 1 <= bit_depth <= 16:
        raise ValueError(f"expected a bit depth in 1..16, got {bit_depth}")
    top = 2**bit_depth - 1
    if bit_depth < 8 * dt.itemsize or np.issubdtype(dt, np.signedinteger):
        for k, im in enumerate(images):
            lo, hi = int(im.min()), int(im.max())
            if hi > top or lo < 0:
                raise ValueError(
                    f"expected codes in 0..{top} for {bit_depth}-bit data, got {lo}..{hi} "
                    f"in image {k}"
                )
    return int(bit_depth)


def check_images(images: Sequence[ArrayLike]) -> list[NDArray[Any]]:
    """Arrays of one shape, (H, W) or (H, W, C), at least two."""
    imgs = [np.asarray(im) for im in images]
    if len(imgs) < 2:
        raise ValueError(f"expected an exposure bracket of at least 2 images, got {len(imgs)}")
    shape0 = imgs[0].shape
    for k, im in enumerate(imgs):
        if im.ndim not in (2, 3):
            raise ValueError(
                f"expected images of shape (H, W) or (H, W, C), got {im.shape} for image {k}"
            )
        if im.shape != shape0:
            raise ValueError(
                f"expected all images the same size, got {_size(im.shape)} for image {k} "
                f"and {_size(shape0)} for image 0"
            )
    return imgs


def channel_names(n: int) -> tuple[str, ...]:
    """``("R", "G", "B")``, ``("Y",)`` or ``("C0", "C1", ...)``."""
    return ("R", "G", "B") if n == 3 else ("Y",) if n == 1 else tuple(f"C{c}" for c in range(n))


#: Pixels the clipping levels are found on: the same for every method and for the merge
#: (:func:`camoptics.radiometry.hdr.merge_hdr`), whatever population a method samples from.
CLIP_PIXELS = 200000


def clip_histograms(
    images: Sequence[NDArray[Any]],
    bit_depth: int,
    levels: int,
    mask: ArrayLike | None = None,
    partners: bool = False,
) -> Any:
    """Level histograms ``(P, C, levels)`` of a regular subset of about :data:`CLIP_PIXELS` pixels.

    ``images`` in exposure order; ``mask`` (H, W) True where a pixel counts. With ``partners``
    also the partner statistics ``(3, P - 1, C, levels)``: the count, sum and sum of squares of
    the levels in frame ``j`` of the pixels at each level of frame ``j + 1``: ``(hist, partner)``.

    With ``partners`` (up to 256 levels), each pair of consecutive frames gives both: the
    compiled kernel ``_histc`` counts, per level of the longer frame, its pixels and the sum
    and sum of squares of their levels in the shorter one (every channel of a pair in one
    pass; the first frame's histogram with the first pair); without it, OpenCV's ``calcHist``
    makes one joint histogram per pair and channel, whose margins are the frames' histograms
    and whose rows are the partner statistics. Beyond 256 levels one histogram per frame and
    channel, and the partners where they are read (:func:`_top_partners`). The pixels are
    neither stacked nor copied.
    """
    import cv2

    H, W = images[0].shape[:2]
    s = max(1, int(np.sqrt(H * W / float(CLIP_PIXELS))))
    planes = [_level_plane(np.asarray(im)[::s, ::s], bit_depth, levels) for im in images]
    C = 1 if planes[0].ndim == 2 else planes[0].shape[2]
    m8 = None
    if mask is not None:
        m8 = np.ascontiguousarray(np.asarray(mask, dtype=bool)[::s, ::s]).view(np.uint8)
    L = int(levels)
    P = len(planes)
    hist = np.empty((P, C, L))
    v = np.arange(L, dtype=np.float64)
    if not partners or P < 2 or L > 256:
        for j, pl in enumerate(planes):
            for c in range(C):
                hist[j, c] = cv2.calcHist([pl], [c], m8, [L], [0, L]).ravel()
        if not partners:
            return hist
        return hist, _top_partners(planes, hist, m8)
    # one joint histogram per pair of consecutive frames and channel: its margins are both
    # frames' histograms, its rows the partner statistics (one pass over each pair)
    partner = np.empty((3, P - 1, C, L))
    kernel = response_kernel() if L == 256 and planes[0].dtype == np.uint8 else None
    if kernel is not None:
        # the rows' count, sum and sum of squares of each pair's joint histogram, counted
        # directly (every channel in one pass, no 256 x 256 table): integers, so the same
        # numbers as the joint histogram's margins and products with the levels
        stats = np.zeros((P - 1, 3, C, L), np.int64)
        h0 = np.zeros((C, L), np.int64)
        for j in range(P - 1):
            kernel.partner_hist(planes[j + 1], planes[j], m8, C, stats[j], h0 if j == 0 else None)
        partner[...] = stats.transpose(1, 0, 2, 3)
        hist[1:] = partner[0]
        hist[0] = h0
        return hist, partner
    for j in range(P - 1):
        for c in range(C):
            J = cv2.calcHist(
                [planes[j + 1], planes[j]], [c, C + c], m8, [L, L], [0, L, 0, L]
            ).astype(np.float64)
            rows = J.sum(axis=1)
            partner[0, j, c] = rows
            partner[1, j, c] = J @ v
            partner[2, j, c] = J @ (v * v)
            hist[j + 1, c] = rows
            if j == 0:
                hist[0, c] = J.sum(axis=0)
    return hist, partner


#: Use the compiled kernels when they were built (tests switch them off to compare).
USE_EXTENSION = True


#: The version of the compiled kernels this code calls (``_histc.VERSION``).
KERNEL_VERSION = 2


def response_kernel() -> Any | None:
    """The compiled kernels ``camoptics.radiometry.response._histc``, or ``None`` (not built at
    install, built from another version of the source, or switched off by
    :data:`USE_EXTENSION`): numpy and OpenCV compute the same."""
    if not USE_EXTENSION:
        return None
    try:
        from camoptics.radiometry.response import _histc
    except ImportError:
        return None
    return _histc if getattr(_histc, "VERSION", None) == KERNEL_VERSION else None


#: A pair of frames informs the partner test only when its longer frame holds at least this many
#: pixels at the clip's peak (:func:`_partner_contamination`).
_PARTNER_MIN_PEAK = 30


def _top_partners(
    planes: Sequence[NDArray[Any]], hist: NDArray[np.float64], m8: NDArray[np.uint8] | None
) -> NDArray[np.float64]:
    """Partner statistics of the pairs and levels :func:`_partner_contamination` reads.

    For more than 256 levels a full joint histogram per pair costs more than the pass over the
    pixels: only pairs whose longer frame holds at least :data:`_PARTNER_MIN_PEAK` pixels at
    the top peak, and only the rows of the peak and the trend window beyond it, are counted;
    the other entries are zero (the test skips them).
    """
    import cv2

    P, C, L = hist.shape
    partner = np.zeros((3, max(P - 1, 0), C, L))
    v = np.arange(L, dtype=np.float64)
    for c in range(C):
        p = _end_peak(hist[:, c, ::-1].sum(axis=0))
        if p is None:
            continue
        lo = max(0, L - p - 4 * trend_window(L))
        for j in range(P - 1):
            if hist[j + 1, c, L - 1 - p] < _PARTNER_MIN_PEAK:
                continue
            J = cv2.calcHist(
                [planes[j + 1], planes[j]], [c, C + c], m8, [L - lo, L], [lo, L, 0, L]
            ).astype(np.float64)
            partner[0, j, c, lo:] = J.sum(axis=1)
            partner[1, j, c, lo:] = J @ v
            partner[2, j, c, lo:] = J @ (v * v)
    return partner


def _level_plane(im: NDArray[Any], bit_depth: int, levels: int) -> NDArray[Any]:
    """Levels of an image (first 3 channels) as a contiguous uint8/uint16 array for calcHist."""
    if im.ndim == 3:
        im = im[..., :3]
    if levels != 2**bit_depth:
        k = int(levels).bit_length() - 1
        if levels == 2**k and im.dtype in (np.uint8, np.uint16):
            im = (im >> (bit_depth - k)).astype(np.uint16)  # the same floor, no int64 copy
        else:
            im = ((im.astype(np.int64) * levels) >> bit_depth).astype(np.uint16)
    elif im.dtype not in (np.uint8, np.uint16):
        im = im.astype(np.uint16)
    return np.ascontiguousarray(im)


def _partner_contamination(
    part: NDArray[np.float64], p: int, w: int, width: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fraction of clipped pixels at distances ``p .. p+width-1`` from the top, from their partners.

    ``part`` is one channel's partner statistics from :func:`clip_histograms`, ``(3, P - 1, L)``.
    A level's pixels are a mixture of clipped pixels, whose readings in the shorter frame are those of the
    pixels at the clip's peak ``p`` (any exposure beyond the clip), and unclipped ones, which
    read what the brightness transfer function of the pair makes of that level: a smooth
    function, extrapolated from ``p + w <= d < p + 4w`` by a weighted straight line. The
    partner mean is linear in the mixture, so the clipped fraction is
    ``(mean - transfer) / (mean at the peak - transfer)``, pooled over the pairs by count.

    Returns
    -------
    fraction, standard_error : ndarray (width,)
        ``fraction[0] = 1`` (the peak); the standard error from the partners' spread.
    """
    cnt, s1, s2 = part[0][:, ::-1], part[1][:, ::-1], part[2][:, ::-1]
    num = np.zeros(width)
    var = np.zeros(width)
    den = np.zeros(width)
    x = np.arange(p + w, p + 4 * w)
    d = np.arange(p, p + width)
    for q in range(cnt.shape[0]):
        n = cnt[q]
        if n[p] < _PARTNER_MIN_PEAK:
            continue
        ok = n[x] >= 5
        if ok.sum() < 5:
            continue
        m = s1[q] / np.maximum(n, 1.0)
        v = np.maximum(s2[q] / np.maximum(n, 1.0) - m * m, 0.0) / np.maximum(n, 1.0)
        # weighted straight line (weights = counts) in closed form
        xs, ys, ns = x[ok].astype(np.float64), m[x[ok]], n[x[ok]]
        xm, ym = float(ns @ xs) / float(ns.sum()), float(ns @ ys) / float(ns.sum())
        slope = float(ns @ ((xs - xm) * (ys - ym))) / float(ns @ (xs - xm) ** 2)
        transfer = ym + slope * (d - xm)
        gap = m[p] - transfer
        if gap[0] <= 3.0 * np.sqrt(v[p]):
            continue  # clipped pixels read no brighter than the transfer: no information
        gap = np.maximum(gap, 1e-9)
        frac = np.clip((m[d] - transfer) / gap, 0.0, 1.0)
        num += n[d] * frac
        var += n[d] ** 2 * v[d] / gap**2
        den += n[d]
    frac = np.where(den > 0, num / np.maximum(den, 1.0), 0.0)
    se = np.where(den > 0, np.sqrt(var) / np.maximum(den, 1.0), np.inf)
    frac[0], se[0] = 1.0, 0.0
    return frac, se


def prepare_stack(
    images: Sequence[ArrayLike],
    exposure_times: ArrayLike | None,
    *,
    bit_depth: int | None = None,
    levels: int | None = None,
    mask: ArrayLike | None = None,
    black: int | None = None,
    saturation: int | None = None,
    population: int | None = 80000,
    rng: np.random.Generator | None = None,
    contrast: bool = True,
) -> Stack:
    """Check a bracket, bin its codes, find its clipping levels, keep a population of pixels.

    Parameters
    ----------
    images : sequence of array_like, each (H, W) or (H, W, C)
        Integer-coded exposures of one static scene.
    exposure_times : array_like, shape (P,)
        Seconds, strictly monotone in image order.
    bit_depth : int, optional
        Bits per sample; from the dtype when omitted.
    levels : int, optional
        Levels to fit; :func:`default_levels` when omitted.
    mask : array_like of bool, shape (H, W), optional
        True where a pixel may be used (e.g. to exclude registration borders).
    black, saturation : int, optional
        Clipping levels as input codes; found from the histograms when omitted.
    population : int or None
        About this many pixels are kept (a regular subset); ``None`` keeps every pixel.
    rng : numpy.random.Generator, optional
        Draws the subset's offset.
    contrast : bool
        Also keep the local contrast of the middle exposure (for edge exclusion).
    """
    imgs = check_images(images)
    t = check_times(exposure_times, len(imgs))
    bits = infer_bit_depth(imgs, bit_depth)
    L = default_levels(bits) if levels is None else int(levels)
    if not 16 <= L <= 2**bits:
        raise ValueError(f"expected levels in 16..{2**bits} for {bits}-bit data, got {L}")
    order = np.argsort(t, kind="stable")
    H, W = imgs[0].shape[:2]
    s = 1 if population is None else max(1, int(np.sqrt(H * W / float(population))))
    rng = np.random.default_rng(0) if rng is None else rng
    oy, ox = (int(v) for v in rng.integers(0, s, size=2)) if s > 1 else (0, 0)
    first = imgs[order[0]][oy::s, ox::s]
    h, w_ = first.shape[:2]
    n_ch = 1 if first.ndim == 2 else first.shape[2]
    C = 3 if n_ch == 4 else n_ch  # drop alpha
    P = len(imgs)
    stack = np.empty((P, h, w_, C), dtype=first.dtype)
    kernel = response_kernel()
    for j, k in enumerate(order):
        im = imgs[k]
        if kernel is not None and im.dtype in (np.uint8, np.uint16) and im.flags.c_contiguous:
            kernel.subsample(im, im.dtype.itemsize, H, W, n_ch, C, oy, ox, s, stack[j])
            continue
        # channel by channel: numpy copies a strided plane several times faster than strided pixels
        sub = im[oy::s, ox::s]
        if sub.ndim == 2:
            stack[j, :, :, 0] = sub
        else:
            for c in range(C):
                stack[j, :, :, c] = sub[:, :, c]
    stack = stack.reshape(P, h * w_, C)
    if L != 2**bits:
        stack = ((stack.astype(np.int64) * L) >> bits).astype(np.uint16)
    elif stack.dtype not in (np.uint8, np.uint16):
        stack = stack.astype(np.uint16)
    stack = np.ascontiguousarray(stack)
    pix = (np.arange(oy, H, s)[:h, None] * W + np.arange(ox, W, s)[None, :w_]).ravel()
    if mask is None:
        usable = np.ones(h * w_, bool)
    else:
        m = np.asarray(mask, dtype=bool)
        if m.shape != (H, W):
            raise ValueError(f"expected a mask of shape ({H}, {W}), got {m.shape}")
        usable = np.ascontiguousarray(m[oy::s, ox::s]).ravel()
    channels = channel_names(C)
    step = 2**bits // L

    def to_level(code: int | None, what: str) -> int | None:
        if code is None:
            return None
        if not 0 <= int(code) <= 2**bits - 1:
            raise ValueError(f"expected a {what} code in 0..{2**bits - 1}, got {code}")
        return int(code) // step

    hist, partner = clip_histograms([imgs[k] for k in order], bits, L, mask, partners=True)
    clip = detect_clip_levels(
        hist,
        partner=partner,
        black=to_level(black, "black"),
        saturation=to_level(saturation, "saturation"),
        channels=channels,
        code_of_level=lambda k: int(k) * step,
    )
    con = None
    if contrast:
        import cv2

        mid = np.asarray(imgs[order[P // 2]])
        if mid.ndim == 3:
            mid = mid[..., :3]
            mid = (
                cv2.cvtColor(np.ascontiguousarray(mid), cv2.COLOR_RGB2GRAY)
                if mid.shape[2] == 3 and mid.dtype in (np.uint8, np.uint16)
                else mid.astype(np.float32).mean(axis=2)
            )
        kernel = np.ones((3, 3), np.uint8)
        # the 3x3 range at the population pixels only (taken before the conversion to float)
        dil, ero = cv2.dilate(mid, kernel)[oy::s, ox::s], cv2.erode(mid, kernel)[oy::s, ox::s]
        con = (dil.astype(np.float32) - ero.astype(np.float32)).ravel()
    return Stack(
        levels_idx=stack,
        pixel_index=pix,
        times_s=t[order],
        order=order,
        usable=usable,
        clip=clip,
        bit_depth=bits,
        levels=L,
        channels=channels,
        shape=(H, W),
        contrast=con,
        images=tuple(imgs[k] for k in order),
    )


def _size(shape: tuple[int, ...]) -> str:
    return f"{shape[1]}x{shape[0]}" + (f"x{shape[2]}" if len(shape) == 3 else "")


#: Value bins of the stratified sampler (:func:`sample_pixels`).
SAMPLER_BINS = 64


def channel_observations(stack: Stack, channel: int) -> tuple[NDArray[np.integer], NDArray[np.bool_]]:
    """Levels ``(P, n)`` of one channel and their observation mask (found once per stack).

    With the compiled kernel the same pass also counts each pixel's observations and finds the
    sampler's value bins (:func:`_inclusion_weights`), cached with the mask.
    """
    lev = stack.levels_idx
    key = ("observations", channel)
    if key not in stack.cache:
        kernel = response_kernel()
        P, n, C = lev.shape
        if kernel is not None and lev.dtype in (np.uint8, np.uint16) and lev.flags.c_contiguous:
            obs_u8 = np.empty((P, n), np.uint8)
            n_obs = np.empty(n, np.int64)
            code = np.empty((n, P), np.uint8)
            kernel.observations(
                lev, lev.dtype.itemsize, P, n, C, channel, int(stack.clip.black[channel]),
                int(stack.clip.saturation[channel]), SAMPLER_BINS, stack.levels, obs_u8, n_obs, code,
            )
            stack.cache[key] = obs_u8.view(np.bool_)
            stack.cache[("observations per pixel", channel)] = n_obs
            stack.cache[("sampler codes", channel)] = code
        else:
            stack.cache[key] = observation_mask(
                lev[:, :, channel], stack.clip.black[channel], stack.clip.saturation[channel], axis=0
            )
    obs: NDArray[np.bool_] = stack.cache[key]
    return lev[:, :, channel], obs


def no_observations_error(stack: Stack, channel: int) -> ValueError:
    """The one-line error for a channel with no pixel observed at two exposures."""
    _, obs = channel_observations(stack, channel)
    if not np.any(obs & stack.usable[None, :]):
        return ValueError(
            f"all {stack.n_exposures} images are saturated or black at every valid pixel; "
            "expected some mid-range codes"
        )
    return ValueError(
        f"channel {stack.channels[channel]}: no pixel is observed (between the black and "
        "saturation levels) in two or more exposures; expected a bracket whose exposures overlap"
    )


def sample_pixels(
    stack: Stack,
    channel: int,
    n_target: int | None,
    *,
    rng: np.random.Generator,
    exclude_edges: float = 0.25,
    max_observations: int | None = None,
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Value-stratified sample of population pixels for one channel.

    Every exposure's observations are split into 64 value bins. A pixel in bin ``b`` of
    exposure ``j`` is drawn with probability proportional to ``1 / n_jb`` (``n_jb`` = observed
    population pixels in that bin), and a pixel counts with its most favourable exposure, so
    rare codes (deep shadows, highlights) are as well represented as common ones whatever the
    histogram; this is the aim of AliceVision's and colour-hdri's samplers, done here with one
    random key per pixel (``u / max_j p_ij``) and one partial sort. Only pixels observed in two
    or more exposures carry information. The count is raised to satisfy Debevec & Malik's
    condition ``N (P - 1) > levels`` when the image has enough pixels. Pixels in the
    ``exclude_edges`` fraction of highest local contrast (3x3 range in the middle exposure) are
    skipped: Debevec & Malik advise samples from regions of low intensity variance, where small
    misregistration and blur do not matter. With ``max_observations`` the pixel count is cut so
    that the sample holds about that many observations (a 16-frame bracket whose pixels are seen
    in 14 frames needs fewer pixels than a 3-frame one; the cost of the methods grows with the
    observations, and with their pairs).

    Returns
    -------
    idx : ndarray of intp (N,)
        Sorted indices into the population (``stack.levels_idx[:, idx]``); every usable
        candidate when ``n_target`` is None.
    design_weight : ndarray (N,)
        Inverse inclusion probability of each pixel, normalised to mean 1 (Horvitz-Thompson).
        Weighting the samples' equations by it makes the sampled objective an unbiased estimate
        of the objective over all valid pixels, so the solution does not drift with the sample
        count while rare codes are still guaranteed to be seen.
    """
    lev, obs = channel_observations(stack, channel)
    P = lev.shape[0]
    L = stack.levels
    n_bins = SAMPLER_BINS
    key_n = ("observations per pixel", channel)
    if key_n not in stack.cache:
        stack.cache[key_n] = np.count_nonzero(obs, axis=0)
    n_obs = stack.cache[key_n]
    ok = stack.usable & (n_obs >= 2)
    if exclude_edges > 0 and stack.contrast is not None:
        vals = stack.contrast[ok]
        if vals.size:
            kq = int((vals.size - 1) * (1.0 - exclude_edges))
            ok &= stack.contrast <= np.partition(vals, kq)[kq]
    cand = np.flatnonzero(ok)
    if cand.size == 0:
        return cand, np.zeros(0)
    if n_target is None:
        return cand, np.ones(cand.size)
    p = _inclusion_weights(stack, channel, obs, cand, n_bins)
    need = int(np.ceil((L + 1) / max(P - 1, 1))) + 1
    if max_observations is not None:
        per_pixel = float(n_obs[cand].sum()) / cand.size
        n_target = min(int(n_target), int(max_observations / max(per_pixel, 1.0)))
    n_target = min(max(int(n_target), need), cand.size)
    key = rng.random(cand.size) / p
    if n_target < cand.size:
        pick = np.argpartition(key, n_target)[: n_target + 1]
        k = key[pick].max()  # threshold: pixel i is taken iff u_i < k p_i
        # sorted positions in the sorted candidates: the pixels in index order
        pick = np.sort(pick[key[pick] < k])
        incl = np.minimum(1.0, k * p[pick])
    else:
        pick = np.arange(cand.size)
        incl = np.ones(cand.size)
    dw = 1.0 / incl
    return cand[pick], dw / dw.mean()


def _inclusion_weights(
    stack: Stack, channel: int, obs: NDArray[np.bool_], cand: NDArray[np.intp], n_bins: int
) -> NDArray[np.float64]:
    """``max_j 1 / n_jb`` over the exposures ``j`` where each candidate is observed (0: none).

    ``n_jb`` counts the observed candidates of exposure ``j`` in value bin ``b`` (64 bins of
    levels). In the compiled kernel when it is built (two passes over the candidates' value
    bins, found once per stack by :func:`channel_observations`), else in numpy from value bins
    found once per stack; the same numbers either way.
    """
    lev_all = stack.levels_idx
    P, n, _ = lev_all.shape
    L = stack.levels
    kernel = response_kernel()
    code = stack.cache.get(("sampler codes", channel))
    if kernel is not None and code is not None and n_bins == SAMPLER_BINS:
        out = np.empty(cand.size)
        kernel.sampler_weights(
            code, P, n, n_bins, np.ascontiguousarray(cand, np.int64), np.zeros((P, n_bins), np.int64), out
        )
        return out
    key_c = ("sampler bins", channel)
    if key_c not in stack.cache:
        # per population pixel (rows) and exposure, its value bin: bin b of exposure j is
        # entry j * n_bins + b, a non-observation entry P * n_bins (probability 0)
        bin_of_level = ((np.arange(L) * n_bins) // L).astype(np.int32)
        B = np.take(bin_of_level, lev_all[:, :, channel].T)
        B += np.arange(P, dtype=np.int32) * n_bins
        B[~obs.T] = P * n_bins
        stack.cache[key_c] = np.ascontiguousarray(B)
    bins = stack.cache[key_c][cand]  # (m, P), whole rows
    counts = np.bincount(bins.ravel(), minlength=P * n_bins + 1)[: P * n_bins]
    table = np.append(1.0 / np.maximum(counts, 1.0), 0.0)
    p: NDArray[np.float64] = table[bins].max(axis=1)
    return p


def sample_matrix(
    stack: Stack, channel: int, idx: NDArray[np.intp]
) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Levels of the sampled pixels, shape (N, P), and their observation mask (N, P).

    The mask is the population's (:func:`channel_observations`) at the sampled pixels: the
    test is pixel by pixel, so it is the same as testing the sample's levels again.
    """
    lev, obs_all = channel_observations(stack, channel)
    z = np.ascontiguousarray(lev[:, idx].T).astype(np.intp)
    obs = np.ascontiguousarray(obs_all[:, idx].T)
    return z, obs


def channel_sample(
    stack: Stack,
    c: int,
    samples: int | None,
    rng: np.random.Generator,
    exclude_edges: float,
    max_observations: int | None = None,
) -> tuple[NDArray[np.intp], NDArray[np.bool_], NDArray[np.float64], NDArray[np.intp]]:
    """Sample one channel: levels (N, P), observation mask, design weights, full-image index.

    Raises the one-line error of :func:`no_observations_error` when nothing can be sampled.
    """
    idx, dw = sample_pixels(
        stack, c, samples, rng=rng, exclude_edges=exclude_edges, max_observations=max_observations
    )
    if idx.size == 0:
        raise no_observations_error(stack, c)
    z, obs = sample_matrix(stack, c, idx)
    return z, obs, dw, stack.pixel_index[idx]


def interpolate_unobserved(
    values: NDArray[np.float64], observed: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """Fill unobserved levels of a log curve: interpolate inside, extrapolate at the ends."""
    x = np.arange(values.size, dtype=np.float64)
    idx = np.flatnonzero(observed)
    if idx.size == 0:
        raise ValueError("expected at least one observed code level, got none")
    if idx.size == 1:
        return np.full_like(values, values[idx[0]])
    # extrapolate from a robust end slope (over up to 8 observed levels) rather than the last pair
    out = np.interp(x, idx, values[idx])
    for end in ("lo", "hi"):
        sel = idx[: min(8, idx.size)] if end == "lo" else idx[-min(8, idx.size) :]
        slope = np.polyfit(sel.astype(np.float64), values[sel], 1)[0] if sel.size >= 2 else 0.0
        slope = max(slope, 0.0)
        if end == "lo":
            m = x < idx[0]
            out[m] = values[idx[0]] + slope * (x[m] - idx[0])
        else:
            m = x > idx[-1]
            out[m] = values[idx[-1]] + slope * (x[m] - idx[-1])
    return out


def reprojection_check_range(levels: int) -> tuple[int, int]:
    """Levels equivalent to 8-bit codes 10..245 (the range the quality figures use)."""
    return code_range_levels(levels, 10, 245)
