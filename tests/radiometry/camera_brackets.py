"""Exposure brackets rendered the way a camera makes them, independently of the bundled sample.

The generator here is separate from :mod:`camoptics.radiometry.synthetic` (which renders the bundled
``data/response_sample``): its own scenes, its own tone curves, and the pathologies of real
8-bit brackets that the bundled sample lacks:

* **noise after clipping**: the sensor clips at its full well, the tone curve is applied, and
  then noise is added in the code domain (demosaicing, sharpening and JPEG coding act after the
  clip in a camera), so a saturated pixel reads 250-255 rather than exactly 255 and a black one
  reads 0-4;
* photon shot noise and read noise before the clip (electrons), different per bracket;
* 5 to 9 exposures spaced 1 to 2 stops apart, at a random start;
* tone curves of the usual families: sRGB and Rec. 709 (power laws with a linear toe), a filmic
  curve (Hable's "Uncharted 2" operator), a log curve with a linear toe (ARRI LogC-like), a
  logistic S-curve in log exposure, and Reinhard's global operator under a display gamma.

The truth of each bracket is the inverse of its tone curve at every 8-bit code,
``f^{-1}(code / 255)``, on the normalised exposure axis (1 = full well).

References
----------
.. [1] IEC 61966-2-1:1999 (sRGB); ITU-R BT.709-6 (Rec. 709 OETF).
.. [2] J. Hable, "Filmic Tonemapping Operators", GDC 2010 (the "Uncharted 2" curve).
.. [3] ARRI, "ALEXA Log C Curve: Usage in VFX", 2017 (the LogC form: a linear toe and
   ``c log10(a x + b) + d``).
.. [4] E. Reinhard, M. Stark, P. Shirley, J. Ferwerda, "Photographic Tone Reproduction for
   Digital Images", SIGGRAPH 2002, eq. (4).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

ToneCurve = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def _normalised(f: Callable[[NDArray[np.float64]], NDArray[np.float64]]) -> ToneCurve:
    lo, hi = float(f(np.array([0.0]))[0]), float(f(np.array([1.0]))[0])
    return lambda x: (f(np.clip(x, 0.0, 1.0)) - lo) / (hi - lo)


def _srgb_encode(x: NDArray[np.float64]) -> NDArray[np.float64]:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_curve() -> ToneCurve:
    """IEC 61966-2-1: ``12.92 x`` below 0.0031308, ``1.055 x^(1/2.4) - 0.055`` above."""
    return _normalised(_srgb_encode)


def rec709_curve() -> ToneCurve:
    """ITU-R BT.709 OETF: ``4.5 x`` below 0.018, ``1.099 x^0.45 - 0.099`` above."""
    return _normalised(lambda x: np.where(x < 0.018, 4.5 * x, 1.099 * np.power(x, 0.45) - 0.099))


def hable_curve(exposure_bias: float = 2.0, white: float = 11.2) -> ToneCurve:
    """Hable's filmic operator ``h(bias x) / h(white)``, then the sRGB encoding (linear toe)."""
    A, B, C, D, E, F = 0.15, 0.50, 0.10, 0.20, 0.02, 0.30

    def h(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return ((x * (A * x + C * B) + D * E) / (x * (A * x + B) + D * F)) - E / F

    hw = float(h(np.array([white]))[0])
    return _normalised(lambda x: _srgb_encode(h(exposure_bias * x) / hw))


def logc_curve(a: float = 200.0, cut: float = 0.002) -> ToneCurve:
    """A log curve with a linear toe, LogC-like: ``log10(a x + 1)`` above ``cut``, linear below.

    The toe's slope makes the two pieces meet with a continuous value and slope.
    """
    slope = a / ((a * cut + 1.0) * np.log(10.0))
    v_cut = np.log10(a * cut + 1.0)
    return _normalised(
        lambda x: np.where(x > cut, np.log10(a * x + 1.0), v_cut + slope * (x - cut))
    )


def s_curve(p: float = 1.35) -> ToneCurve:
    """A contrast S-curve on sRGB-encoded values: ``y^p / (y^p + (1 - y)^p)``, ``y = sRGB(x)``."""

    def f(x: NDArray[np.float64]) -> NDArray[np.float64]:
        y = _srgb_encode(x)
        return y**p / (y**p + (1.0 - y) ** p)

    return _normalised(f)


def reinhard_curve(key: float = 4.0, white: float = 4.0) -> ToneCurve:
    """Reinhard's global operator ``L (1 + L / Lw^2) / (1 + L)`` on ``L = key x``, then sRGB."""
    return _normalised(
        lambda x: _srgb_encode(
            (key * x) * (1.0 + key * x / white**2) / (1.0 + key * x) / (1.0 + 1.0 / white)
        )
    )


@dataclass(frozen=True)
class BracketSpec:
    """One rendered bracket: tone curve, exposures, noise, scene seed.

    Attributes
    ----------
    name : str
    curve : callable () -> ToneCurve
    n_exposures : int
    stops_apart : float
        Spacing of the exposures in stops.
    seed : int
        Seed of the scene and of every noise draw.
    full_well_e, read_noise_e : float
        Sensor noise before the clip (electrons).
    code_noise : float
        Standard deviation of the noise added after the tone curve, in 8-bit codes.
    dynamic_range_stops : float
        Span of the scene radiance.
    shape : (int, int)
        Image size (H, W).
    """

    name: str
    curve: Callable[[], ToneCurve]
    n_exposures: int
    stops_apart: float
    seed: int
    full_well_e: float = 20000.0
    read_noise_e: float = 4.0
    code_noise: float = 1.2
    dynamic_range_stops: float = 14.0
    shape: tuple[int, int] = (360, 480)


#: The brackets of the acceptance tests (issue 16): six tone-curve families, 5-9 exposures.
BRACKETS: tuple[BracketSpec, ...] = (
    BracketSpec("srgb-7", srgb_curve, 7, 1.5, seed=101, code_noise=1.0),
    BracketSpec("rec709-6", rec709_curve, 6, 1.5, seed=202, code_noise=1.2, full_well_e=12000),
    BracketSpec("hable-8", hable_curve, 8, 1.0, seed=303, code_noise=0.9),
    BracketSpec("logc-7", logc_curve, 7, 1.5, seed=404, code_noise=1.0, read_noise_e=3.0),
    BracketSpec("s-curve-9", s_curve, 9, 1.0, seed=505, code_noise=1.0),
    BracketSpec("reinhard-5", reinhard_curve, 5, 1.5, seed=606, code_noise=1.2, full_well_e=30000),
)


def render_scene(shape: tuple[int, int], dynamic_range_stops: float, seed: int) -> NDArray[np.float64]:
    """A scene radiance map (H, W, 3), maximum 1: smooth blobs, flat regions, texture, tints.

    log2 radiance is a sum of random Gaussian blobs and a tilted plane, overlaid by random
    rectangles of constant radiance (the flat regions a calibration samples best) and a weak
    pixel texture; each channel gets its own tint, so the channels' histograms differ.
    """
    rng = np.random.default_rng(seed)
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W] / max(H, W)
    field = rng.normal() * xx + rng.normal() * yy
    for _ in range(12):
        cy, cx = rng.uniform(0, H / max(H, W)), rng.uniform(0, W / max(H, W))
        r = rng.uniform(0.03, 0.25)
        field = field + rng.normal() * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r))
    for _ in range(25):
        h, w = rng.integers(H // 20, H // 5), rng.integers(W // 20, W // 5)
        y0, x0 = rng.integers(0, H - h), rng.integers(0, W - w)
        field[y0 : y0 + h, x0 : x0 + w] = rng.uniform(field.min(), field.max())
    field = field + 0.02 * rng.normal(size=field.shape)
    field = (field - field.min()) / (field.max() - field.min())
    log2E = dynamic_range_stops * (field - 1.0)
    tint = rng.uniform(-0.6, 0.6, size=3)
    out = np.exp2(log2E[..., None] + tint[None, None, :])
    return out / out.max()


def render(spec: BracketSpec) -> tuple[list[NDArray[np.uint8]], list[float], NDArray[np.float64]]:
    """Render a bracket: 8-bit RGB images, exposure times (s), the true inverse response (256,).

    The brightest scene point saturates at the middle exposure time; the darkest is below black
    in the shortest exposures.
    """
    rng = np.random.default_rng(spec.seed + 1)
    scene = render_scene(spec.shape, spec.dynamic_range_stops, spec.seed)
    t0 = 2.0 ** rng.uniform(-10, -6)
    times = [t0 * 2.0 ** (spec.stops_apart * k) for k in range(spec.n_exposures)]
    scale = 1.0 / (scene.max() * float(np.median(times)))
    f = spec.curve()
    imgs = []
    for t in times:
        x = scene * scale * t
        electrons = rng.poisson(np.minimum(x, 4.0) * spec.full_well_e).astype(np.float64)
        electrons += rng.normal(0.0, spec.read_noise_e, size=x.shape)
        x = np.clip(electrons / spec.full_well_e, 0.0, 1.0)  # the sensor clips at its full well
        codes = 255.0 * f(x) + rng.normal(0.0, spec.code_noise, size=x.shape)  # noise after clip
        imgs.append(np.clip(np.rint(codes), 0, 255).astype(np.uint8))
    return imgs, times, inverse_curve_table(f)


def inverse_curve_table(f: ToneCurve) -> NDArray[np.float64]:
    """``f^{-1}(code / 255)`` for codes 0..255 (normalised exposure, 1 = full well)."""
    x = np.concatenate(([0.0], np.logspace(-12, 0, 400001)))
    y = f(x)
    return np.interp(np.arange(256) / 255.0, y, x)


def rms_ln_error(
    inv_est: NDArray[np.float64], truth: NDArray[np.float64], lo: int = 10, hi: int = 245
) -> NDArray[np.float64]:
    """Per-channel RMS of ``ln(estimate) - ln(truth)`` over codes ``lo..hi``, offset removed."""
    d = np.log(inv_est[lo : hi + 1]) - np.log(truth[lo : hi + 1])[:, None]
    d -= d.mean(axis=0)
    return np.sqrt(np.mean(d**2, axis=0))
