"""The thin lens: the Gaussian lens law, magnification, two-lens systems, apertures, angle of view.

All lengths in metres, angles in radians. Distances are measured from the lens: the object
distance ``o`` in front of it, the image distance ``i`` behind it, both positive for a real object
and a real image. An object at infinity is ``math.inf``. The lens law, magnification, two-lens
systems and f-number follow the lecture [1]_ and Szeliski [2]_; the angle of view and its
close-focus correction Kingslake [3]_.

References
----------
.. [1] K. M. Captain, lecture notes "Cameras, lenses, radiometry and reflectance", EC-364 Computer
   Vision, SVNIT Surat, slides 33-41 ("Gaussian Lens (Thin Lens) Law", "Two Lens System",
   "f-number of lens"): ``1/i + 1/o = 1/f``, magnification ``m = i / o``, two-lens systems
   ``m = (i2/o2)(i1/o1)`` and zooming, f-number ``N = f / D``.
.. [2] R. Szeliski, *Computer Vision: Algorithms and Applications*, 2nd ed., section 2.2.3.
.. [3] R. Kingslake, *Optics in Photography*, SPIE Press, 1992 (angle of view, bellows
   correction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.optics._checks import beyond_focal, positive, scalar_or_array

__all__ = [
    "FULL_FRAME_DIAGONAL_M",
    "AngleOfView",
    "TwoLensSystem",
    "angle_of_view",
    "aperture_diameter",
    "crop_factor",
    "equivalent_focal_length",
    "f_number",
    "focal_length_from_distances",
    "focal_length_px",
    "image_distance",
    "magnification",
    "object_distance",
    "two_lens_system",
]

#: Diagonal of the 36 x 24 mm full-frame format, metres (the reference of the crop factor).
FULL_FRAME_DIAGONAL_M: float = math.hypot(0.036, 0.024)

Float = float | NDArray[np.float64]


def image_distance(focal_length: ArrayLike, object_distance: ArrayLike) -> Float:
    """Image distance ``i = f o / (o - f)`` from the Gaussian lens law [1].

    Parameters
    ----------
    focal_length : float or array_like
        ``f`` in metres.
    object_distance : float or array_like
        ``o`` in metres, ``o > f`` (``inf`` gives ``i = f``).

    Returns
    -------
    float or ndarray
        ``i`` in metres.

    Examples
    --------
    >>> round(image_distance(0.05, 3.0) * 1e3, 3)  # 1 / (1/f - 1/o) = 50.847 mm
    50.847
    """
    f = positive(focal_length, "focal length")
    o = positive(object_distance, "object distance", allow_inf=True)
    beyond_focal(o, f)
    with np.errstate(invalid="ignore"):
        i = np.where(np.isinf(o), f, f * o / (o - f))
    return scalar_or_array(i)


def object_distance(focal_length: ArrayLike, image_distance: ArrayLike) -> Float:
    """Object distance ``o = f i / (i - f)`` that focuses at image distance ``i`` (``i > f``)."""
    f = positive(focal_length, "focal length")
    i = positive(image_distance, "image distance", allow_inf=True)
    beyond_focal(i, f, "image distance")
    with np.errstate(invalid="ignore"):
        o = np.where(np.isinf(i), f, f * i / (i - f))
    return scalar_or_array(o)


def focal_length_from_distances(object_distance: ArrayLike, image_distance: ArrayLike) -> Float:
    """Focal length ``f = o i / (o + i)`` of a lens that images ``o`` at ``i`` [1]."""
    o = positive(object_distance, "object distance", allow_inf=True)
    i = positive(image_distance, "image distance")
    with np.errstate(invalid="ignore"):
        f = np.where(np.isinf(o), i, o * i / (o + i))
    return scalar_or_array(f)


def magnification(focal_length: ArrayLike, object_distance: ArrayLike) -> Float:
    """Lateral magnification ``m = i / o = f / (o - f)`` (image size / object size) [1].

    The image is inverted; this is the size ratio, positive. ``m = 0`` for ``o = inf``.

    Examples
    --------
    >>> round(magnification(0.05, 3.0), 6)  # about 1:59
    0.016949
    """
    f = positive(focal_length, "focal length")
    o = positive(object_distance, "object distance", allow_inf=True)
    beyond_focal(o, f)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.where(np.isinf(o), 0.0, f / (o - f))
    return scalar_or_array(m)


@dataclass(frozen=True)
class TwoLensSystem:
    """Image formation by two thin lenses ``d`` apart (all lengths in metres).

    Attributes
    ----------
    image_distance_1 : float
        ``i1``, behind lens 1.
    object_distance_2 : float
        ``o2 = d - i1``, in front of lens 2; negative when the first image lies behind lens 2
        (a virtual object).
    image_distance_2 : float
        ``i2``, behind lens 2: the final image position; negative for a virtual final image.
    magnification : float
        ``(i2 / o2)(i1 / o1)``, signed: positive for an upright final image, as the course's
        product of the two lenses' magnifications [1].
    object_to_image_m : float
        Object to final image, ``o1 + d + i2``.
    """

    image_distance_1: float
    object_distance_2: float
    image_distance_2: float
    magnification: float
    object_to_image_m: float


def _signed_image(f: float, o: float) -> float:
    """Gaussian law with signs: real object o > 0, virtual object o < 0; returns i (may be < 0)."""
    if math.isinf(o):
        return f
    if math.isclose(o, f, rel_tol=1e-12, abs_tol=0.0):  # at the focal point, up to rounding
        return math.inf
    return f * o / (o - f)


def two_lens_system(f1: float, f2: float, separation: float, object_distance: float) -> TwoLensSystem:
    """Final image of two thin lenses ``separation`` apart: the zoom principle [1].

    Lens 1 images the object at ``i1``; that image is the object of lens 2 at ``o2 = d - i1``.
    The total magnification is the product ``(i2/o2)(i1/o1)``; moving the lenses changes it while
    the object-to-image distance can be held (zooming).

    Parameters
    ----------
    f1, f2 : float
        Focal lengths in metres (negative for a diverging lens).
    separation : float
        Lens spacing ``d`` in metres (> 0).
    object_distance : float
        ``o1`` in front of lens 1, metres (``inf`` allowed).

    Returns
    -------
    TwoLensSystem

    Examples
    --------
    >>> s = two_lens_system(0.1, 0.1, 0.4, 0.2)  # 1:1 relay twice: upright, m = 1
    >>> round(s.image_distance_2, 6), round(s.magnification, 6)
    (0.2, 1.0)
    """
    for name, v in (("f1", f1), ("f2", f2)):
        if not math.isfinite(v) or v == 0:
            raise ValueError(f"{name} must be a finite non-zero focal length in metres, got {v}")
    if not (separation > 0 and math.isfinite(separation)):
        raise ValueError(f"lens separation must be a positive finite length in metres, got {separation}")
    if not object_distance > 0:
        raise ValueError(f"object distance must be a positive length in metres, got {object_distance}")
    i1 = _signed_image(f1, object_distance)
    if math.isinf(i1):
        raise ValueError("the object sits at the focal point of lens 1: its image is at infinity")
    o2 = separation - i1
    if o2 == 0:
        raise ValueError("the first image falls exactly on lens 2; the system has no defined image")
    i2 = _signed_image(f2, o2)
    if math.isinf(i2):
        raise ValueError("the intermediate image sits at the focal point of lens 2: the final image is at infinity")
    m1 = 0.0 if math.isinf(object_distance) else -i1 / object_distance
    m2 = -i2 / o2
    return TwoLensSystem(i1, o2, i2, m1 * m2, object_distance + separation + i2)


def aperture_diameter(focal_length: ArrayLike, f_number: ArrayLike) -> Float:
    """Entrance-pupil diameter ``D = f / N`` in metres [1]."""
    f = positive(focal_length, "focal length")
    n = positive(f_number, "f-number", unit="")
    return scalar_or_array(f / n)


def f_number(focal_length: ArrayLike, aperture_diameter: ArrayLike) -> Float:
    """f-number ``N = f / D`` [1]."""
    f = positive(focal_length, "focal length")
    d = positive(aperture_diameter, "aperture diameter")
    return scalar_or_array(f / d)


@dataclass(frozen=True)
class AngleOfView:
    """Angles of view in radians (horizontal, vertical, diagonal) and the crop factor."""

    horizontal: Float
    vertical: Float
    diagonal: Float
    crop_factor: Float


def angle_of_view(
    focal_length: ArrayLike,
    sensor_width: ArrayLike,
    sensor_height: ArrayLike,
    focus_distance: ArrayLike = math.inf,
) -> AngleOfView:
    """Angle of view ``2 arctan(d / (2 i))`` of a rectilinear lens on a sensor [3].

    ``i`` is the image distance: ``f`` when focused at infinity, ``f (1 + m)`` when focused
    closer (the close-focus or bellows correction).

    Parameters
    ----------
    focal_length : float or array_like
        ``f`` in metres.
    sensor_width, sensor_height : float or array_like
        Sensor size in metres.
    focus_distance : float or array_like
        Focus distance in metres (default infinity).

    Returns
    -------
    AngleOfView
        Radians.

    Examples
    --------
    >>> a = angle_of_view(0.05, 0.036, 0.024)  # 39.6, 27.0, 46.8 degrees in published tables
    >>> [round(float(np.degrees(v)), 1) for v in (a.horizontal, a.vertical, a.diagonal)]
    [39.6, 27.0, 46.8]
    """
    f = positive(focal_length, "focal length")
    w = positive(sensor_width, "sensor width")
    h = positive(sensor_height, "sensor height")
    i = np.asarray(image_distance(f, focus_distance))
    diag = np.hypot(w, h)
    return AngleOfView(
        horizontal=scalar_or_array(2 * np.arctan(w / (2 * i))),
        vertical=scalar_or_array(2 * np.arctan(h / (2 * i))),
        diagonal=scalar_or_array(2 * np.arctan(diag / (2 * i))),
        crop_factor=scalar_or_array(FULL_FRAME_DIAGONAL_M / diag),
    )


def crop_factor(sensor_width: ArrayLike, sensor_height: ArrayLike) -> Float:
    """Crop factor: full-frame diagonal (43.27 mm) / sensor diagonal.

    Examples
    --------
    >>> round(crop_factor(0.0236, 0.0157), 3)  # Nikon DX, 23.6 x 15.7 mm
    1.526
    """
    w = positive(sensor_width, "sensor width")
    h = positive(sensor_height, "sensor height")
    return scalar_or_array(FULL_FRAME_DIAGONAL_M / np.hypot(w, h))


def equivalent_focal_length(focal_length: ArrayLike, sensor_width: ArrayLike, sensor_height: ArrayLike) -> Float:
    """35 mm-equivalent focal length ``f x crop``: same angle of view on full frame."""
    f = positive(focal_length, "focal length")
    return scalar_or_array(f * np.asarray(crop_factor(sensor_width, sensor_height)))


def focal_length_px(focal_length: ArrayLike, pixel_pitch: ArrayLike) -> Float:
    """Focal length in pixels ``f / pitch`` (what calibration reports as fx, fy).

    Examples
    --------
    >>> round(focal_length_px(0.05, 0.036 / 6000), 2)  # f W_px / W = 8333.33 px (mrcal's how-to-calibrate)
    8333.33
    """
    f = positive(focal_length, "focal length")
    p = positive(pixel_pitch, "pixel pitch")
    return scalar_or_array(f / p)
