"""Tilted lenses (Scheimpflug): the hinge line and the plane of sharp focus.

Geometry in the camera's vertical plane, lengths in metres and angles in radians. The lens is
tilted by ``tilt`` about a horizontal axis through its centre; the sensor stays perpendicular to
the camera's line of sight. Merklinger's [1]_ hinge rule: the plane of focus, the lens's front focal
plane and the plane through the lens parallel to the sensor meet in one line, the *hinge line*,
at distance ``J = f / sin(tilt)`` from the lens (below it for a forward, downward tilt). With
Scheimpflug's rule [2]_ (the sensor plane, the lens plane and the plane of focus meet in one line)
it fixes the plane of focus.

References
----------
.. [1] H. M. Merklinger, *Focusing the View Camera*, 1996, chapters 3-5 (hinge rule,
   ``J = f / sin(theta)``).
.. [2] T. Scheimpflug, British patent 1196/1904.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.optics._checks import as_float, positive, scalar_or_array

__all__ = ["FocusPlane", "focus_plane", "hinge_distance", "tilt_for_hinge"]

Float = float | NDArray[np.float64]


def _tilt(tilt: ArrayLike) -> NDArray[np.float64]:
    t = as_float(tilt, "lens tilt")
    if np.any((t <= 0) | (t >= np.pi / 2)):
        raise ValueError(f"lens tilt must be an angle in (0, pi/2) radians, got {t}")
    return t


def hinge_distance(focal_length: ArrayLike, tilt: ArrayLike) -> Float:
    """Hinge distance ``J = f / sin(tilt)`` from the lens centre to the hinge line [1].

    Examples
    --------
    >>> round(hinge_distance(0.09, np.radians(3.0)), 3)  # 90 mm lens tilted 3 degrees
    1.72
    """
    f = positive(focal_length, "focal length")
    return scalar_or_array(f / np.sin(_tilt(tilt)))


def tilt_for_hinge(focal_length: ArrayLike, hinge: ArrayLike) -> Float:
    """The tilt ``asin(f / J)`` that puts the hinge line at distance ``J`` (``J > f``).

    For a plane of focus along the ground with the camera at height ``h``, ``J = h``.
    """
    f = positive(focal_length, "focal length")
    J = positive(hinge, "hinge distance")
    if np.any(J <= f):
        raise ValueError(f"hinge distance must exceed the focal length {f} m, got {J} m")
    return scalar_or_array(np.arcsin(f / J))


@dataclass(frozen=True)
class FocusPlane:
    """The plane of sharp focus of a tilted lens.

    Attributes
    ----------
    hinge_distance : float
        ``J`` in metres, measured from the lens in the plane parallel to the sensor.
    angle_to_sensor_plane : float
        Angle between the plane of focus and the sensor-parallel plane, radians
        (``atan(s / J)``; it tends to pi/2, a plane along the line of sight, as J -> 0).
    angle_to_line_of_sight : float
        ``pi/2 - angle_to_sensor_plane``, radians: how steeply the plane crosses the line of sight.
    focus_distance : float
        Where the plane crosses the line of sight, metres.
    """

    hinge_distance: Float
    angle_to_sensor_plane: Float
    angle_to_line_of_sight: Float
    focus_distance: Float


def focus_plane(focal_length: ArrayLike, tilt: ArrayLike, focus_distance: ArrayLike) -> FocusPlane:
    """Plane of focus through the hinge line and the point focused on the line of sight [1].

    Parameters
    ----------
    focal_length : float or array_like
        Metres.
    tilt : float or array_like
        Lens tilt in radians, in (0, pi/2).
    focus_distance : float or array_like
        Distance along the line of sight where the plane of focus crosses it, metres.

    Returns
    -------
    FocusPlane

    Examples
    --------
    >>> p = focus_plane(0.05, np.radians(5.0), 10.0)
    >>> round(p.hinge_distance, 4), round(float(np.degrees(p.angle_to_line_of_sight)), 3)
    (0.5737, 3.283)
    """
    J = np.asarray(hinge_distance(focal_length, tilt))
    s = positive(focus_distance, "focus distance")
    a = np.arctan2(s, J)
    return FocusPlane(scalar_or_array(J), scalar_or_array(a), scalar_or_array(np.pi / 2 - a), scalar_or_array(s))
