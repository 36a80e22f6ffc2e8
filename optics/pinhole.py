"""The pinhole camera: perspective projection, magnification, vanishing points, pinhole size.

All lengths in metres. The camera frame is x right, y down, z forward (``docs/conventions.md``);
the image plane sits at distance ``f`` behind the pinhole and image coordinates are expressed as
the upright (virtual) image at ``z = f``, so ``x' = f x / z`` with no sign flip. Projection,
magnification and vanishing points follow the lecture [1]_; the pinhole size rules are the
lecture's, Rayleigh's [2]_ and the Airy disk's [3]_.

References
----------
.. [1] K. M. Captain, lecture notes "Cameras, lenses, radiometry and reflectance", EC-364 Computer
   Vision, SVNIT Surat, slides 5-30 ("Pinhole Camera: Perspective Projection", "Image
   Magnification", "Vanishing Point", "Ideal Pinhole size").
.. [2] Lord Rayleigh, "On pin-hole photography", Phil. Mag. 31 (1891) 87-99.
.. [3] M. Born and E. Wolf, *Principles of Optics*, 7th ed., section 8.5 (the Airy pattern).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.optics._checks import as_float, positive, scalar_or_array

__all__ = [
    "PINHOLE_RULES",
    "area_ratio",
    "pinhole_diameter",
    "pinhole_magnification",
    "project_points",
    "vanishing_point",
]

#: Constants ``k`` of the optimal pinhole diameter ``d = k sqrt(f lambda)``.
PINHOLE_RULES: dict[str, float] = {
    "course": 2.0,  # the lecture's d = 2 sqrt(f lambda) [1]
    "rayleigh": 1.9,  # Rayleigh 1891 [2]
    "airy": float(np.sqrt(2.44)),  # pinhole diameter = Airy disk diameter 2.44 lambda f / d [3]
}


def project_points(points: ArrayLike, focal_length: ArrayLike) -> NDArray[np.float64]:
    """Perspective projection of 3-D points: ``x' = f x / z``, ``y' = f y / z``.

    Parameters
    ----------
    points : array_like, shape (..., 3)
        Points in the camera frame, metres; ``z > 0`` (in front of the camera).
    focal_length : float or array_like
        Pinhole-to-image-plane distance ``f`` in metres; broadcasts against ``points[..., 0]``.

    Returns
    -------
    ndarray, shape (..., 2)
        Image-plane coordinates in metres.

    Examples
    --------
    >>> project_points([0.5, -0.2, 10.0], 0.05)
    array([ 0.0025, -0.001 ])
    """
    p = as_float(points, "points")
    if p.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3), got {p.shape}")
    f = positive(focal_length, "focal length")
    z = p[..., 2]
    if np.any(z <= 0):
        raise ValueError(f"points must lie in front of the camera (z > 0 m), got z = {z[z <= 0].ravel()[:3]}")
    return np.stack([f * p[..., 0] / z, f * p[..., 1] / z], axis=-1)


def pinhole_magnification(focal_length: ArrayLike, distance: ArrayLike) -> float | NDArray[np.float64]:
    """Magnification ``m = f / z`` of a plane at depth ``z`` seen by a pinhole camera [1].

    Parameters
    ----------
    focal_length : float or array_like
        ``f`` in metres.
    distance : float or array_like
        Depth ``z`` of the object plane in metres.

    Returns
    -------
    float or ndarray
        Image length / object length (dimensionless).

    Examples
    --------
    >>> pinhole_magnification(0.05, 10.0)
    0.005
    """
    f = positive(focal_length, "focal length")
    z = positive(distance, "object distance", allow_inf=True)
    return scalar_or_array(f / z)


def area_ratio(focal_length: ArrayLike, distance: ArrayLike) -> float | NDArray[np.float64]:
    """Image area / object area ``= m^2`` for a fronto-parallel planar object [1]."""
    m = np.asarray(pinhole_magnification(focal_length, distance))
    return scalar_or_array(m * m)


def vanishing_point(direction: ArrayLike, focal_length: ArrayLike) -> NDArray[np.float64]:
    """Vanishing point ``(f lx / lz, f ly / lz)`` of 3-D lines with direction ``l`` [1].

    All parallel lines share it; it is the projection of the point at infinity along ``l``.

    Parameters
    ----------
    direction : array_like, shape (..., 3)
        Line direction ``(lx, ly, lz)`` in the camera frame (any length); ``lz != 0``.
    focal_length : float or array_like
        ``f`` in metres.

    Returns
    -------
    ndarray, shape (..., 2)
        Image-plane coordinates of the vanishing point in metres.

    Raises
    ------
    ValueError
        For directions parallel to the image plane (``lz = 0``): their vanishing point is at
        infinity.
    """
    d = as_float(direction, "direction")
    if d.shape[-1:] != (3,):
        raise ValueError(f"direction must have shape (..., 3), got {d.shape}")
    f = positive(focal_length, "focal length")
    lz = d[..., 2]
    if np.any(lz == 0):
        raise ValueError(
            "direction must not be parallel to the image plane (lz = 0): its vanishing point is at infinity"
        )
    return np.stack([f * d[..., 0] / lz, f * d[..., 1] / lz], axis=-1)


def pinhole_diameter(
    focal_length: ArrayLike,
    wavelength: ArrayLike = 550e-9,
    rule: Literal["course", "rayleigh", "airy"] = "course",
) -> float | NDArray[np.float64]:
    """Ideal pinhole diameter ``d = k sqrt(f lambda)``, balancing geometric and diffraction blur.

    Parameters
    ----------
    focal_length : float or array_like
        Pinhole-to-film distance ``f`` in metres.
    wavelength : float or array_like
        Wavelength in metres (550e-9 for green light).
    rule : {"course", "rayleigh", "airy"}
        ``course``: ``k = 2`` (the lecture [1]); ``rayleigh``: ``k = 1.9`` [2]; ``airy``:
        ``k = sqrt(2.44)``, the pinhole as wide as the Airy disk it produces [3].

    Returns
    -------
    float or ndarray
        Diameter in metres.

    Examples
    --------
    >>> round(pinhole_diameter(0.1, 550e-9, rule="airy") * 1e3, 5)  # sqrt(2.44 f lambda) = 0.366 mm
    0.36633
    """
    if rule not in PINHOLE_RULES:
        raise ValueError(f"rule must be one of {', '.join(PINHOLE_RULES)}, got {rule!r}")
    f = positive(focal_length, "focal length")
    lam = positive(wavelength, "wavelength")
    return scalar_or_array(PINHOLE_RULES[rule] * np.sqrt(f * lam))
