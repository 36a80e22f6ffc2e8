"""Diffraction and exposure: Airy disk, diffraction-limited aperture, sharpest aperture, EV.

All lengths in metres. The Airy disk is Born and Wolf's [1]_, the exposure values those of
ISO 2720 and ISO 12232 [2]_, and the sharpest aperture balances defocus against diffraction as
Merklinger does [3]_.

References
----------
.. [1] M. Born and E. Wolf, *Principles of Optics*, 7th ed., section 8.5.2: the first dark ring
   of the Airy pattern at ``sin(theta) = 1.22 lambda / D``, i.e. a disk of diameter
   ``2.44 lambda N`` on the sensor.
.. [2] ISO 2720:1974 and ISO 12232:2006 (exposure value); colour-hdri
   ``colour_hdri/exposure/dsc.py::exposure_value_100``.
.. [3] H. M. Merklinger, "The scheimpflug principle" and "Depth of field revisited" (combining
   defocus and diffraction blur in quadrature).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.optics._checks import beyond_focal, positive, scalar_or_array
from camoptics.optics.focus import focus_for_range

__all__ = [
    "SharpestAperture",
    "airy_disk_diameter",
    "diffraction_limited_f_number",
    "exposure_value",
    "exposure_value_100",
    "sharpest_aperture",
]

Float = float | NDArray[np.float64]


def airy_disk_diameter(f_number: ArrayLike, wavelength: ArrayLike = 550e-9) -> Float:
    """Airy disk diameter ``2.44 lambda N`` (to the first dark ring) on the sensor [1].

    Examples
    --------
    >>> round(airy_disk_diameter(3.3, 550e-9) / 2 * 1e3, 4)  # radius 1.22 lambda N = 0.0022 mm
    0.0022
    """
    n = positive(f_number, "f-number", unit="")
    lam = positive(wavelength, "wavelength")
    return scalar_or_array(2.44 * lam * n)


def diffraction_limited_f_number(
    pixel_pitch: ArrayLike, wavelength: ArrayLike = 550e-9, pixels: ArrayLike = 1.0
) -> Float:
    """The f-number at which the Airy disk diameter reaches ``pixels`` pixel pitches.

    ``N = pixels * pitch / (2.44 lambda)``; stopping down further makes diffraction blur larger
    than that many pixels.

    Parameters
    ----------
    pixel_pitch : float or array_like
        Metres.
    wavelength : float or array_like
        Metres.
    pixels : float or array_like
        How many pixels the Airy disk may span (1 by default; 2 is a common, laxer criterion).
    """
    p = positive(pixel_pitch, "pixel pitch")
    lam = positive(wavelength, "wavelength")
    k = positive(pixels, "pixels", unit="px")
    return scalar_or_array(k * p / (2.44 * lam))


@dataclass(frozen=True)
class SharpestAperture:
    """The f-number that minimises the combined blur over a depth range (metres).

    Attributes
    ----------
    f_number : float
        ``sqrt(A / B)``, where defocus blur at the limits is ``A / N`` and diffraction ``B N``.
    focus_distance : float
        Harmonic mean of the range limits.
    defocus_blur_m, diffraction_blur_m, total_blur_m : float
        The blur diameters at that f-number; ``total`` combines them as chosen.
    """

    f_number: Float
    focus_distance: Float
    defocus_blur_m: Float
    diffraction_blur_m: Float
    total_blur_m: Float


def sharpest_aperture(
    near: ArrayLike,
    far: ArrayLike,
    focal_length: ArrayLike,
    wavelength: ArrayLike = 550e-9,
    *,
    combine: Literal["quadrature", "sum"] = "quadrature",
) -> SharpestAperture:
    """The f-number giving the least blur over ``near..far``, defocus and diffraction combined.

    Focus at the harmonic mean ``s`` of the limits (which equalises defocus at both ends). The
    defocus blur there is ``A / N`` with ``A = f^2 (s - near) / (near (s - f))`` (the lecture's
    blur circle), the Airy disk is ``B N`` with ``B = 2.44 lambda``. Both ``sqrt((A/N)^2 + (BN)^2)``
    and ``A/N + BN`` are least at ``N = sqrt(A / B)`` [3].

    Parameters
    ----------
    near, far : float or array_like
        Range to hold sharp, metres (``far`` may be ``inf``).
    focal_length : float or array_like
        Metres.
    wavelength : float or array_like
        Metres.
    combine : {"quadrature", "sum"}
        How to add the two blurs.
    """
    if combine not in ("quadrature", "sum"):
        raise ValueError(f"combine must be 'quadrature' or 'sum', got {combine!r}")
    f = positive(focal_length, "focal length")
    lam = positive(wavelength, "wavelength")
    n = positive(near, "near limit")
    beyond_focal(n, f, "near limit")
    # focus_for_range with c = 1 gives the focus distance; the f-number depends on c, unused here.
    s = np.asarray(focus_for_range(n, far, f, 1.0).focus_distance)
    A = f * f * (s - n) / (n * (s - f))
    B = 2.44 * lam
    N = np.sqrt(A / B)
    defocus = A / N
    diffraction = B * N
    total = np.hypot(defocus, diffraction) if combine == "quadrature" else defocus + diffraction
    return SharpestAperture(*(scalar_or_array(np.asarray(v)) for v in (N, s, defocus, diffraction, total)))


def exposure_value(f_number: ArrayLike, exposure_time: ArrayLike) -> Float:
    """Exposure value ``EV = log2(N^2 / t)``; EV 0 is f/1 at 1 s [2].

    Examples
    --------
    >>> round(exposure_value(8, 1 / 250), 3)  # the nominal "EV 14 = 1/250 at f/8", exactly 13.966
    13.966
    """
    n = positive(f_number, "f-number", unit="")
    t = positive(exposure_time, "exposure time", unit="s")
    return scalar_or_array(np.log2(n * n / t))


def exposure_value_100(f_number: ArrayLike, exposure_time: ArrayLike, iso: ArrayLike = 100) -> Float:
    """ISO-normalised exposure value ``EV100 = log2(N^2 / t) - log2(S / 100)`` [2].

    Examples
    --------
    >>> round(exposure_value_100(8, 1 / 250, 400), 7)  # colour-hdri doctest: 11.9657842
    11.9657843
    """
    s = positive(iso, "ISO speed", unit="")
    return scalar_or_array(np.asarray(exposure_value(f_number, exposure_time)) - np.log2(s / 100.0))
