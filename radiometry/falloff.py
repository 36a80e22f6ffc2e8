"""Radiometry of image formation: solid angle, intensity, irradiance, radiance, cos^4 falloff.

The functions follow the derivation of the lecture notes [2]_ (slides 97-116) and Horn's
*Robot Vision* chapter 10 [1]_. All quantities are SI: metres, square metres, steradians, watts,
radians.

The image irradiance of a scene patch of radiance L seen at angle alpha off the optical axis is

    E = L (pi / 4) (d / f)^2 cos^4(alpha)                                   (Horn eq. 10.6)

so a perfect thin lens darkens the image towards its corners as cos^4(alpha) (natural
vignetting). :func:`natural_falloff` evaluates that factor per pixel from a calibrated
:class:`camoptics.calibration.models.CameraModel`, using each pixel's real ray angle (distortion
included) rather than a radial guess ``atan(r / f)``.

References
----------
.. [1] B. K. P. Horn, *Robot Vision*, MIT Press 1986, sections 10.2-10.5 (eq. 10.6).
.. [2] K. M. Captain, lecture notes "Cameras, lenses, radiometry and reflectance", EC-364 Computer
   Vision, SVNIT Surat, slides 97-116: solid angle dw = dA cos(theta)
   / r^2, radiant intensity J = dPhi / dw, irradiance E = J cos(theta) / r^2, radiance
   L = d^2 Phi / (dA cos(theta) dw), and E = L (pi/4) (d/f)^2 cos^4(alpha).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "cos4_falloff",
    "image_irradiance",
    "irradiance_from_point_source",
    "lens_solid_angle",
    "natural_falloff",
    "radiance",
    "radiant_intensity",
    "solid_angle",
]


def _positive(name: str, value: ArrayLike, unit: str) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=np.float64)
    if np.any(~np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"{name} must be positive and finite in {unit}, got {value!s}")
    return a


def solid_angle(area_m2: ArrayLike, distance_m: ArrayLike, theta_rad: ArrayLike = 0.0) -> Any:
    """Solid angle of a small patch seen from a point: ``dw = dA cos(theta) / r^2``.

    Parameters
    ----------
    area_m2 : array_like
        Patch area dA in square metres.
    distance_m : array_like
        Distance r from the point to the patch in metres.
    theta_rad : array_like
        Angle between the patch normal and the line of sight, radians.

    Returns
    -------
    float or ndarray
        Solid angle in steradians.

    References
    ----------
    .. [1] Course lecture, slide 97 ("Solid Angle in 3D").

    Examples
    --------
    >>> round(solid_angle(1e-4, 1.0), 12)
    0.0001
    """
    r = _positive("distance_m", distance_m, "metres")
    out = np.asarray(area_m2, dtype=np.float64) * np.cos(theta_rad) / r**2
    return float(out) if out.ndim == 0 else out


def radiant_intensity(flux_w: ArrayLike, solid_angle_sr: ArrayLike) -> Any:
    """Radiant intensity ``J = dPhi / dw``: flux per unit solid angle, W/sr.

    Parameters
    ----------
    flux_w : array_like
        Flux dPhi emitted into the solid angle, watts.
    solid_angle_sr : array_like
        The solid angle dw, steradians.

    References
    ----------
    .. [1] Course lecture, slide 99 ("Radiant Intensity").

    Examples
    --------
    >>> radiant_intensity(4 * np.pi, 4 * np.pi)  # an isotropic 4 pi W source
    1.0
    """
    w = _positive("solid_angle_sr", solid_angle_sr, "steradians")
    out = np.asarray(flux_w, dtype=np.float64) / w
    return float(out) if out.ndim == 0 else out


def irradiance_from_point_source(intensity_w_sr: ArrayLike, distance_m: ArrayLike, theta_rad: ArrayLike = 0.0) -> Any:
    """Irradiance of a surface lit by a point source: ``E = J cos(theta) / r^2``, W/m^2.

    Parameters
    ----------
    intensity_w_sr : array_like
        Radiant intensity J of the source towards the surface, W/sr.
    distance_m : array_like
        Source-surface distance r, metres.
    theta_rad : array_like
        Angle between the surface normal and the direction to the source, radians.

    References
    ----------
    .. [1] Course lecture, slides 100-101 ("Surface Irradiance"): E = J dw / dA.

    Examples
    --------
    >>> irradiance_from_point_source(10.0, 2.0)
    2.5
    """
    r = _positive("distance_m", distance_m, "metres")
    out = np.asarray(intensity_w_sr, dtype=np.float64) * np.cos(theta_rad) / r**2
    return float(out) if out.ndim == 0 else out


def radiance(flux_w: ArrayLike, area_m2: ArrayLike, solid_angle_sr: ArrayLike, theta_rad: ArrayLike = 0.0) -> Any:
    """Radiance ``L = d^2 Phi / (dA cos(theta) dw)``: flux per foreshortened area per steradian.

    Parameters
    ----------
    flux_w : array_like
        Flux d^2 Phi, watts.
    area_m2 : array_like
        Emitting area dA, square metres.
    solid_angle_sr : array_like
        Solid angle dw of the emitted beam, steradians.
    theta_rad : array_like
        Angle between the surface normal and the emission direction, radians (< pi / 2).

    Returns
    -------
    float or ndarray
        Radiance in W m^-2 sr^-1.

    References
    ----------
    .. [1] Course lecture, slide 102 ("Surface Radiance").
    """
    a = _positive("area_m2", area_m2, "square metres")
    w = _positive("solid_angle_sr", solid_angle_sr, "steradians")
    c = np.cos(np.asarray(theta_rad, dtype=np.float64))
    if np.any(c <= 0):
        raise ValueError(f"theta_rad must be below pi/2 (a foreshortened area > 0), got {theta_rad!s}")
    out = np.asarray(flux_w, dtype=np.float64) / (a * c * w)
    return float(out) if out.ndim == 0 else out


def lens_solid_angle(aperture_m: ArrayLike, depth_m: ArrayLike, alpha_rad: ArrayLike = 0.0) -> Any:
    """Solid angle of the lens seen from a scene point: ``(pi d^2 / 4) cos(a) / (z / cos(a))^2``.

    Parameters
    ----------
    aperture_m : array_like
        Lens (entrance pupil) diameter d, metres.
    depth_m : array_like
        Depth z of the scene point along the optical axis, metres.
    alpha_rad : array_like
        Angle of the line of sight to the optical axis, radians.

    Returns
    -------
    float or ndarray
        Steradians.

    References
    ----------
    .. [1] Course lecture, slide 109, eq. (2); Horn, *Robot Vision*, eq. 10.4.
    """
    d = _positive("aperture_m", aperture_m, "metres")
    z = _positive("depth_m", depth_m, "metres")
    c = np.cos(np.asarray(alpha_rad, dtype=np.float64))
    out = np.pi * d**2 / 4.0 * c / (z / c) ** 2
    return float(out) if out.ndim == 0 else out


def image_irradiance(
    radiance_w_m2_sr: ArrayLike,
    alpha_rad: ArrayLike = 0.0,
    *,
    aperture_m: ArrayLike | None = None,
    focal_length_m: ArrayLike | None = None,
    f_number: ArrayLike | None = None,
) -> Any:
    """Image irradiance from scene radiance: ``E = L (pi / 4) (d / f)^2 cos^4(alpha)``.

    Give either the aperture diameter and the focal length, or the f-number ``N = f / d``.
    The result does not depend on the scene depth (lecture slides 113-116).

    Parameters
    ----------
    radiance_w_m2_sr : array_like
        Scene radiance L, W m^-2 sr^-1.
    alpha_rad : array_like
        Angle of the pixel's line of sight to the optical axis, radians.
    aperture_m, focal_length_m : array_like, optional
        Lens diameter d and (effective) focal length f, metres.
    f_number : array_like, optional
        N = f / d (dimensionless).

    Returns
    -------
    float or ndarray
        Image irradiance E, W/m^2.

    References
    ----------
    .. [1] Horn, *Robot Vision*, eq. 10.6; course lecture slides 107-112.

    Examples
    --------
    >>> round(image_irradiance(1.0, f_number=1.0), 6)  # pi / 4 on axis at f/1
    0.785398
    >>> round(image_irradiance(1.0, np.pi / 4, f_number=2.0) / image_irradiance(1.0, f_number=2.0), 6)
    0.25
    """
    if f_number is not None:
        if aperture_m is not None or focal_length_m is not None:
            raise ValueError("give either f_number or aperture_m and focal_length_m, got both")
        ratio = 1.0 / _positive("f_number", f_number, "(dimensionless)")
    elif aperture_m is not None and focal_length_m is not None:
        ratio = _positive("aperture_m", aperture_m, "metres") / _positive("focal_length_m", focal_length_m, "metres")
    else:
        raise ValueError("expected f_number, or aperture_m and focal_length_m; got neither")
    out = np.asarray(radiance_w_m2_sr, dtype=np.float64) * np.pi / 4.0 * ratio**2 * np.cos(alpha_rad) ** 4
    return float(out) if out.ndim == 0 else out


def cos4_falloff(ray_angle_rad: ArrayLike) -> Any:
    """The natural falloff ``cos^4(alpha)`` relative to the optical axis (1 on axis).

    Parameters
    ----------
    ray_angle_rad : array_like
        Angle of each pixel's ray to the optical axis, radians (any shape; NaN stays NaN).

    Returns
    -------
    float or ndarray
        Relative irradiance, same shape, in (0, 1].

    References
    ----------
    .. [1] Horn, *Robot Vision*, eq. 10.6.
    """
    a = np.asarray(ray_angle_rad, dtype=np.float64)
    out = np.cos(a) ** 4
    return float(out) if out.ndim == 0 else out


def natural_falloff(camera: Any) -> NDArray[np.float64]:
    """Per-pixel cos^4 falloff of a calibrated camera, from its real ray angles.

    Parameters
    ----------
    camera : camoptics.calibration.models.CameraModel
        Anything with ``ray_angles() -> (H, W)`` radians (distortion included; NaN outside
        the model's valid region).

    Returns
    -------
    ndarray
        ``(H, W)`` float64 relative irradiance cos^4(alpha); pixels outside the valid region
        take the value of the nearest valid one (so a division never produces inf or NaN).
    """
    angles = np.asarray(camera.ray_angles(), dtype=np.float64)
    bad = ~np.isfinite(angles)
    if bad.all():
        raise ValueError("the camera model has no pixel with a valid ray angle")
    if bad.any():
        from scipy import ndimage

        idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
        angles = angles[tuple(idx)]
    return cos4_falloff(angles)
