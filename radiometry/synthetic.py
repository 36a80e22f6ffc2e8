"""Synthetic exposure brackets with known ground truth: scene radiance, response, noise, codes.

A scene radiance map (relative irradiance at the sensor, arbitrary units) is exposed for each
time, passed through a sensor noise model (photon shot noise and read noise, in electrons),
clipped at the full well, mapped through a known camera response and quantised to any bit depth.
Tests and the bundled sample bracket use it as ground truth; the raw-correction code can reuse
:func:`sensor_capture`, :func:`add_sensor_noise` and :func:`quantize` (``response=None`` gives a
linear raw-like capture).

Conventions: the normalised exposure ``X = irradiance * exposure_s`` is 1 at saturation (full
well); a response is a callable mapping ``X`` in [0, 1] to a normalised code value in [0, 1].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "RESPONSES",
    "SensorNoise",
    "add_sensor_noise",
    "filmic_response",
    "gamma_response",
    "inverse_response_table",
    "log_response",
    "quantize",
    "render_bracket",
    "sensor_capture",
    "srgb_response",
    "synthetic_scene",
]

Response = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def gamma_response(gamma: float = 2.2) -> Response:
    """``f(X) = X^(1/gamma)``: a pure power-law response."""
    if gamma <= 0:
        raise ValueError(f"expected a positive gamma, got {gamma}")
    return lambda x: np.power(np.clip(x, 0.0, 1.0), 1.0 / gamma)


def srgb_response() -> Response:
    """The sRGB encoding (IEC 61966-2-1): 12.92 X below 0.0031308, then 1.055 X^(1/2.4) - 0.055."""

    def f(x: NDArray[np.float64]) -> NDArray[np.float64]:
        x = np.clip(x, 0.0, 1.0)
        return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)

    return f


def log_response(k: float = 60.0) -> Response:
    """``f(X) = ln(1 + k X) / ln(1 + k)``: a log-like (video "log" profile) response."""
    return lambda x: np.log1p(k * np.clip(x, 0.0, 1.0)) / np.log1p(k)


def filmic_response(toe: float = 0.02, gamma: float = 2.0) -> Response:
    """An S-shaped film-like response: a power law with a toe and a highlight shoulder.

    ``y = X^(1/gamma)``, then ``f = y^2 (3 - 2y)`` blended with ``y`` (shoulder), and a toe that
    lifts the blacks: ``f <- (f + toe) / (1 + toe) - toe * (1 - X) / (1 + toe)``.
    Monotone on [0, 1] with f(0) = 0 and f(1) = 1.
    """

    def f(x: NDArray[np.float64]) -> NDArray[np.float64]:
        x = np.clip(x, 0.0, 1.0)
        y = np.power(x, 1.0 / gamma)
        s = 0.6 * y + 0.4 * y * y * (3.0 - 2.0 * y)
        return (s + toe * x) / (1.0 + toe)

    return f


#: Named responses for tests and the sample generator.
RESPONSES: dict[str, Callable[[], Response]] = {
    "gamma2.2": lambda: gamma_response(2.2),
    "srgb": srgb_response,
    "log60": lambda: log_response(60.0),
    "filmic": filmic_response,
}


def inverse_response_table(
    response: Response, bits: int, levels: int | None = None
) -> NDArray[np.float64]:
    """True inverse response at code-level centres: ``f^{-1}(code / (2^bits - 1))``.

    Parameters
    ----------
    response : callable
        Forward response on [0, 1].
    bits : int
        Bit depth of the codes.
    levels : int, optional
        Levels (bins of codes) as a :class:`~camoptics.radiometry.response.curve.ResponseCurve` stores them.

    Returns
    -------
    ndarray (levels,)
        Relative linear exposure (X = 1 at saturation) at each level centre.
    """
    top = 2**bits - 1
    L = 2**bits if levels is None else int(levels)
    x = np.concatenate(([0.0], np.logspace(-9, 0, 200001)))
    y = response(x)
    centres = (
        (np.arange(L) + 0.5) * (2**bits / L) - 0.5
        if L != 2**bits
        else np.arange(L, dtype=np.float64)
    )
    return np.interp(centres / top, y, x)


@dataclass(frozen=True)
class SensorNoise:
    """Sensor noise model in electrons.

    Attributes
    ----------
    full_well_e : float
        Electrons at saturation (X = 1).
    read_noise_e : float
        Standard deviation of the read noise, electrons RMS.
    shot_noise : bool
        Apply Poisson photon shot noise.
    """

    full_well_e: float = 20000.0
    read_noise_e: float = 4.0
    shot_noise: bool = True


def add_sensor_noise(
    exposure: ArrayLike, noise: SensorNoise | None, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Noisy normalised exposure: Poisson shot noise on ``X * full_well`` electrons, read noise.

    ``exposure`` is the normalised exposure X (1 = full well); the result is in the same unit,
    not clipped. ``noise=None`` returns the input unchanged.
    """
    x = np.asarray(exposure, dtype=np.float64)
    if noise is None:
        return x.copy()
    fw = float(noise.full_well_e)
    e = np.clip(x, 0.0, None) * fw
    if noise.shot_noise:
        e = rng.poisson(np.minimum(e, 1e12)).astype(np.float64)
    if noise.read_noise_e > 0:
        e = e + rng.normal(0.0, noise.read_noise_e, size=e.shape)
    return e / fw


def quantize(values: ArrayLike, bits: int) -> NDArray[np.integer]:
    """Round normalised values in [0, 1] to ``bits``-bit integer codes (clipped; uint8/uint16)."""
    if not 1 <= bits <= 16:
        raise ValueError(f"expected a bit depth in 1..16, got {bits}")
    top = 2**bits - 1
    v = np.clip(np.rint(np.asarray(values, dtype=np.float64) * top), 0, top)
    return v.astype(np.uint8 if bits <= 8 else np.uint16)


def sensor_capture(
    irradiance: ArrayLike,
    exposure_s: float,
    response: Response | None,
    bits: int,
    *,
    noise: SensorNoise | None = SensorNoise(),
    rng: np.random.Generator | None = None,
) -> NDArray[np.integer]:
    """Render one exposure: ``quantize(f(clip(noise(irradiance * exposure_s), 0, 1)), bits)``.

    Parameters
    ----------
    irradiance : array_like
        Relative irradiance at the sensor, in units where ``irradiance * exposure_s = 1`` is
        saturation (full well) for an exposure in seconds.
    exposure_s : float
        Exposure time in seconds.
    response : callable or None
        Forward camera response on [0, 1]; ``None`` for a linear (raw) capture.
    bits : int
        Bit depth of the output codes.
    noise : SensorNoise or None
        Noise model (``None``: noise-free, quantisation only).
    rng : numpy.random.Generator, optional

    Returns
    -------
    ndarray of uint8 (bits <= 8) or uint16
    """
    if exposure_s <= 0:
        raise ValueError(f"expected a positive exposure time in seconds, got {exposure_s}")
    rng = np.random.default_rng() if rng is None else rng
    x = add_sensor_noise(np.asarray(irradiance, dtype=np.float64) * exposure_s, noise, rng)
    x = np.clip(x, 0.0, 1.0)
    y = x if response is None else response(x)
    return quantize(y, bits)


def synthetic_scene(
    shape: tuple[int, int] = (256, 384),
    *,
    dynamic_range_stops: float = 14.0,
    channels: int = 3,
    seed: int = 0,
) -> NDArray[np.float64]:
    """A smooth scene radiance map spanning ``dynamic_range_stops`` with flat patches.

    A log-radiance gradient ramp plus a grid of uniform patches at random levels, with a
    mild per-channel tint: every code of a bracket is observed, and the flat patches play the
    part of the uniform regions Debevec & Malik sample from.

    Returns
    -------
    ndarray (H, W, channels) of float64
        Relative irradiance, maximum 1 (arbitrary units).
    """
    H, W = shape
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    ramp = (xx / max(W - 1, 1)) * 0.7 + (yy / max(H - 1, 1)) * 0.3
    log2E = -dynamic_range_stops * (1.0 - ramp)
    ph, pw = max(H // 8, 1), max(W // 8, 1)
    patches = rng.uniform(-dynamic_range_stops, 0.0, size=(8, 8))
    pm = patches[np.minimum(yy // ph, 7), np.minimum(xx // pw, 7)]
    checker = ((yy // ph + xx // pw) % 2) == 0
    log2E = np.where(checker, pm, log2E)
    tint = rng.uniform(-0.4, 0.4, size=channels)
    out = np.exp2(log2E[..., None] + tint[None, None, :])
    return out / out.max()


def render_bracket(
    radiance: ArrayLike,
    exposure_times: Sequence[float],
    response: Response | None,
    *,
    bits: int = 8,
    noise: SensorNoise | None = SensorNoise(),
    seed: int = 0,
    exposure_scale: float | None = None,
) -> list[NDArray[np.integer]]:
    """Render a scene through a known response at each exposure time.

    Parameters
    ----------
    radiance : array_like (H, W[, C])
        Relative scene irradiance (e.g. :func:`synthetic_scene`).
    exposure_times : sequence of float
        Seconds.
    response : callable or None
        Forward response; ``None`` for linear (raw-like) output.
    bits : int
        Output bit depth.
    noise : SensorNoise or None
        Sensor noise.
    seed : int
        Seed of the noise.
    exposure_scale : float, optional
        Factor on ``radiance``; by default chosen so that the brightest pixel saturates at the
        middle exposure time.

    Returns
    -------
    list of integer arrays, one per exposure.
    """
    E = np.asarray(radiance, dtype=np.float64)
    t = np.asarray(exposure_times, dtype=np.float64)
    if exposure_scale is None:
        exposure_scale = 1.0 / (float(E.max()) * float(np.median(t)))
    rng = np.random.default_rng(seed)
    return [
        sensor_capture(E * exposure_scale, float(tj), response, bits, noise=noise, rng=rng)
        for tj in t
    ]


def write_sample(folder: str, *, response_name: str = "filmic", seed: int = 7) -> list[str]:
    """Write the sample bracket: 5 rendered 8-bit PNGs, ``times.txt``, ``true_response.json``.

    ``python -m camoptics.radiometry.synthetic --write-sample data/response_sample`` regenerates
    ``data/response_sample`` bit for bit (fixed seeds).
    """
    from pathlib import Path

    from camoptics.core.io import write_image, write_json

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    times = [1 / 250, 1 / 60, 1 / 15, 1 / 4, 1.0]
    scene = synthetic_scene((160, 240), dynamic_range_stops=12.0, seed=seed)
    response = RESPONSES[response_name]()
    imgs = render_bracket(scene, times, response, bits=8, seed=seed)
    written = []
    for k, im in enumerate(imgs):
        name = f"bracket_{k}.png"
        write_image(out / name, im)
        written.append(name)
    lines = ["# name exposure time (s): the bracket of data/response_sample"]
    lines += [f"{n} {t:.10g}" for n, t in zip(written, times, strict=True)]
    (out / "times.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    inv = inverse_response_table(response, 8)
    write_json(
        out / "true_response.json",
        {
            "response": response_name,
            "bit_depth": 8,
            "noise": {
                "full_well_e": SensorNoise().full_well_e,
                "read_noise_e": SensorNoise().read_noise_e,
            },
            "seed": seed,
            "inverse_response": inv.tolist(),
            "inverse_response_meaning": "true relative linear exposure (1 = saturation) "
            "of each 8-bit code",
            "generated_by": "python -m camoptics.radiometry.synthetic --write-sample data/response_sample",
        },
    )
    return [*written, "times.txt", "true_response.json"]


if __name__ == "__main__":  # pragma: no cover - the sample generator
    import argparse

    ap = argparse.ArgumentParser(description="Write the bundled synthetic response sample bracket.")
    ap.add_argument("--write-sample", metavar="DIR", required=True, help="output folder")
    args = ap.parse_args()
    for name in write_sample(args.write_sample):
        print(name)
