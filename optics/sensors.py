"""Sensor formats: sizes, crop factors and the default circle of confusion (diagonal / 1500).

The table lives in ``data/sensor_formats.csv`` (installed as ``camoptics_data``); see
``data/README.md`` for its sources. Lengths in metres. The circle of confusion is the modern
form of the Zeiss formula [1]_; a crop factor is Lensfun's [2]_ (full-frame diagonal over the
sensor's).

References
----------
.. [1] "Zeiss formula", d/1000 traditional and d/1500 modern standards for the circle of
   confusion (https://wikimili.com/en/Zeiss_formula); dof24.com uses d/1500.
.. [2] Lensfun manual, "Declaring cameras": ``<cropfactor>`` is "the ratio between the standard
   film frame diagonal (36x24mm) and camera sensor diagonal"
   (https://lensfun.github.io/manual/latest/el_camera.html).
"""

from __future__ import annotations

import csv
import functools
import math
import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.optics._checks import positive, scalar_or_array
from camoptics.optics.thinlens import FULL_FRAME_DIAGONAL_M
from camoptics.optics.units import parse_length

__all__ = [
    "COC_DIAGONAL_DIVISOR",
    "SensorFormat",
    "pixel_pitch",
    "sensor_format",
    "sensor_formats",
    "sensor_size_from_crop_factor",
]

#: The circle of confusion of a format is its diagonal divided by this (the d/1500 standard).
COC_DIAGONAL_DIVISOR = 1500.0


@dataclass(frozen=True)
class SensorFormat:
    """A sensor format (metres).

    Attributes
    ----------
    name : str
        Canonical name (``full-frame``), or ``WxH`` for a custom size.
    width, height : float
        Active-area size in metres.
    description : str
        Which cameras use it.
    aliases : tuple of str
        Other accepted names.
    """

    name: str
    width: float
    height: float
    description: str = ""
    aliases: tuple[str, ...] = ()

    @property
    def diagonal(self) -> float:
        """Diagonal in metres."""
        return math.hypot(self.width, self.height)

    @property
    def crop_factor(self) -> float:
        """Full-frame diagonal / this diagonal."""
        return FULL_FRAME_DIAGONAL_M / self.diagonal

    @property
    def coc(self) -> float:
        """Default circle of confusion, ``diagonal / 1500``, metres [1]."""
        return self.diagonal / COC_DIAGONAL_DIVISOR


@functools.lru_cache(maxsize=1)
def sensor_formats() -> tuple[SensorFormat, ...]:
    """All formats of the bundled table, in table order."""
    from camoptics import data as camoptics_data

    out = []
    with open(camoptics_data.path("sensor_formats.csv"), newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            out.append(
                SensorFormat(
                    name=row["name"],
                    width=float(row["width_mm"]) * 1e-3,
                    height=float(row["height_mm"]) * 1e-3,
                    description=row["description"],
                    aliases=tuple(a for a in row["aliases"].split(";") if a),
                )
            )
    return tuple(out)


_SIZE = re.compile(r"^\s*([\d.]+)\s*[x×]\s*([\d.]+)\s*([a-zµ]*)\s*$", re.IGNORECASE)


def sensor_format(name: str) -> SensorFormat:
    """Look a format up by name or alias (case-insensitive), or parse a size ``36x24mm``.

    Raises
    ------
    ValueError
        When the name is unknown; the message lists the known names.

    Examples
    --------
    >>> round(sensor_format("full-frame").coc * 1e3, 4)
    0.0288
    >>> sensor_format("6.4x4.8mm").width
    0.0064
    """
    key = name.strip().lower()
    for fmt in sensor_formats():
        if key == fmt.name or key in fmt.aliases:
            return fmt
    m = _SIZE.match(key)
    if m:
        unit = m[3] or "mm"
        w = parse_length(m[1] + unit)
        h = parse_length(m[2] + unit)
        if w <= 0 or h <= 0:
            raise ValueError(f"sensor size must be positive, got {name!r}")
        return SensorFormat(name=f"{m[1]}x{m[2]}{unit}", width=w, height=h, description="custom size")
    names = ", ".join(f.name for f in sensor_formats())
    raise ValueError(f"unknown sensor format {name!r}; expected one of {names}, or a size like 36x24mm")


def sensor_size_from_crop_factor(
    crop_factor: ArrayLike, aspect_ratio: ArrayLike = 1.5
) -> tuple[float | NDArray[np.float64], float | NDArray[np.float64]]:
    """Width and height of a sensor with a crop factor and an aspect ratio, in metres [2].

    The diagonal is ``43.27 mm / crop``; with ``a = width / height`` the sides are
    ``height = diagonal / sqrt(1 + a^2)`` and ``width = a * height``. A crop factor alone (what
    Lensfun records of a body) fixes only the diagonal: the aspect ratio must come from elsewhere
    (the image's pixel aspect, or 3:2 for a 35 mm-style sensor).

    Parameters
    ----------
    crop_factor : float or array_like
        Full-frame diagonal / sensor diagonal (dimensionless, > 0).
    aspect_ratio : float or array_like
        ``width / height`` (> 0; 1.5 for 3:2, 4/3 for 4:3).

    Returns
    -------
    (width, height) : floats or ndarrays
        Metres.

    Examples
    --------
    >>> w, h = sensor_size_from_crop_factor(1.0, 1.5)  # full frame: 36 x 24 mm
    >>> round(w * 1e3, 6), round(h * 1e3, 6)
    (36.0, 24.0)
    """
    k = positive(crop_factor, "crop factor", unit="")
    a = positive(aspect_ratio, "aspect ratio", unit="")
    diagonal = FULL_FRAME_DIAGONAL_M / k
    height = diagonal / np.sqrt(1.0 + a * a)
    return scalar_or_array(a * height), scalar_or_array(height)


def pixel_pitch(sensor_length: ArrayLike, pixels: ArrayLike) -> float | NDArray[np.float64]:
    """Pixel pitch ``sensor length / pixel count`` in metres (square pixels assumed).

    Parameters
    ----------
    sensor_length : float or array_like
        A side of the imaged area in metres.
    pixels : float or array_like
        The number of pixels along that side.

    Examples
    --------
    >>> round(pixel_pitch(0.036, 6000) * 1e6, 3)  # 36 mm over 6000 px: 6 um
    6.0
    """
    s = positive(sensor_length, "sensor length")
    n = positive(pixels, "pixel count", unit="px")
    return scalar_or_array(s / n)
