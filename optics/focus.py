"""Focus: blur circles, depth of field, hyperfocal distance, and the settings for a sharp range.

Thin-lens model, all lengths in metres. ``f`` focal length, ``N`` f-number, aperture
``D = f / N``, ``s`` (the lecture's ``o``) the focus distance, ``c`` the acceptable circle of
confusion. The exact forms follow the lecture [1]_ and DOFMaster (Greenleaf 1950 [2]_); the ``s >>
f`` approximations are available with ``approximate=True``. The hyperfocal distance is
Kingslake's [3]_.

References
----------
.. [1] K. M. Captain, lecture notes "Cameras, lenses, radiometry and reflectance", EC-364 Computer
   Vision, SVNIT Surat, slides 42-56 ("Lens Defocus", "Blur Circle", "Depth of Field", "Hyperfocal
   Distance"): blur circle ``b = D f (o - o') / (o' (o - f))``, depth of field
   ``o2 - o1 = 2 o f^2 c N (o - f) / (f^4 - c^2 N^2 (o - f)^2)``, hyperfocal distance
   ``h = f^2 / (N c) + f``.
.. [2] A. E. Greenleaf, *Photographic Optics*, Macmillan, 1950, pp. 25-27 (as quoted by
   DOFMaster, http://www.dofmaster.com/equations.html).
.. [3] R. Kingslake, *Optics in Photography*, SPIE Press, 1992 (hyperfocal distance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.optics._checks import beyond_focal, positive, scalar_or_array

__all__ = [
    "DepthOfField",
    "FocusSetting",
    "blur_circle",
    "blur_px",
    "depth_of_field",
    "focus_for_range",
    "hyperfocal_distance",
]

Float = float | NDArray[np.float64]


def blur_circle(
    focal_length: ArrayLike,
    f_number: ArrayLike,
    focus_distance: ArrayLike,
    object_distance: ArrayLike,
) -> Float:
    """Signed blur-circle diameter ``b = D f (o - o') / (o' (o - f))`` [1].

    Parameters
    ----------
    focal_length : float or array_like
        ``f`` in metres.
    f_number : float or array_like
        ``N`` (dimensionless); the aperture is ``D = f / N``.
    focus_distance : float or array_like
        ``o``, where the lens is focused, metres (``> f``; ``inf`` allowed).
    object_distance : float or array_like
        ``o'``, where the object is, metres (``> f``; ``inf`` allowed).

    Returns
    -------
    float or ndarray
        Diameter on the sensor in metres: positive for objects nearer than the focus, negative
        beyond it, zero in focus. A background at infinity gives ``-D f / (o - f)``.

    Examples
    --------
    >>> round(blur_circle(0.05, 8, 3.0, float('inf')) * 1e3, 5)  # |b| = D f / (o - f) = 0.10593 mm
    -0.10593
    """
    f = positive(focal_length, "focal length")
    n = positive(f_number, "f-number", unit="")
    o = positive(focus_distance, "focus distance", allow_inf=True)
    op = positive(object_distance, "object distance", allow_inf=True)
    beyond_focal(o, f, "focus distance")
    beyond_focal(op, f)
    d = f / n
    o, op, f, d = np.broadcast_arrays(o, op, f, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        finite = d * f * (o - op) / (op * (o - f))
        b = np.where(
            np.isinf(o) & np.isinf(op),
            0.0,
            np.where(np.isinf(op), -d * f / (o - f), np.where(np.isinf(o), d * f / op, finite)),
        )
    return scalar_or_array(b)


def blur_px(blur_diameter: ArrayLike, pixel_pitch: ArrayLike) -> Float:
    """Blur-circle size in pixels, ``|b| / pitch`` (a size, so unsigned).

    Parameters
    ----------
    blur_diameter : float or array_like
        Blur diameter in metres (either sign).
    pixel_pitch : float or array_like
        Pixel pitch in metres.
    """
    p = positive(pixel_pitch, "pixel pitch")
    return scalar_or_array(np.abs(np.asarray(blur_diameter, dtype=np.float64)) / p)


def hyperfocal_distance(
    focal_length: ArrayLike, f_number: ArrayLike, coc: ArrayLike, *, approximate: bool = False
) -> Float:
    """Hyperfocal distance ``H = f^2 / (N c) + f`` (``f^2 / (N c)`` when ``approximate``) [1] [3].

    Focused at ``H``, everything from ``H / 2`` to infinity is sharp.

    Parameters
    ----------
    focal_length : float or array_like
        ``f`` in metres.
    f_number : float or array_like
        ``N``.
    coc : float or array_like
        Circle of confusion ``c`` in metres.
    approximate : bool
        Drop the ``+ f`` term.

    Examples
    --------
    >>> round(hyperfocal_distance(0.05, 8, 0.03e-3) * 1e3, 2)  # 10467 mm (Wikipedia, "Hyperfocal distance")
    10466.67
    """
    f = positive(focal_length, "focal length")
    n = positive(f_number, "f-number", unit="")
    c = positive(coc, "circle of confusion")
    h = f * f / (n * c)
    return scalar_or_array(h if approximate else h + f)


@dataclass(frozen=True)
class DepthOfField:
    """Near and far limits of acceptable sharpness, metres (``inf`` beyond the hyperfocal distance).

    Attributes
    ----------
    near, far : float or ndarray
        Limits measured from the lens.
    total : float or ndarray
        ``far - near`` (``inf`` when ``far`` is).
    hyperfocal : float or ndarray
        The hyperfocal distance used.
    """

    near: Float
    far: Float
    total: Float
    hyperfocal: Float


def depth_of_field(
    focal_length: ArrayLike,
    f_number: ArrayLike,
    focus_distance: ArrayLike,
    coc: ArrayLike,
    *,
    approximate: bool = False,
) -> DepthOfField:
    """Depth of field of a thin lens focused at ``s`` [1] [2].

    Exact: ``near = s (H - f) / (H + s - 2 f)``, ``far = s (H - f) / (H - s)`` (infinite for
    ``s >= H``), with ``H = f^2/(N c) + f``; these equal the lecture's ``o1``, ``o2`` where the
    blur circle equals ``c``. With ``approximate`` (``s >> f``): ``near = H s / (H + s)``,
    ``far = H s / (H - s)`` with ``H = f^2 / (N c)``.

    Parameters
    ----------
    focal_length : float or array_like
        ``f`` in metres.
    f_number : float or array_like
        ``N``.
    focus_distance : float or array_like
        ``s`` in metres (``> f``; ``inf`` allowed).
    coc : float or array_like
        Circle of confusion ``c`` in metres.
    approximate : bool
        Use the ``s >> f`` forms.

    Returns
    -------
    DepthOfField

    Examples
    --------
    >>> d = depth_of_field(0.05, 8, 3.0, 0.03e-3)  # 50 mm f/8 focused at 3 m
    >>> round(d.near, 4), round(d.far, 4), round(d.total, 4)
    (2.3379, 4.1853, 1.8474)
    """
    f = positive(focal_length, "focal length")
    s = positive(focus_distance, "focus distance", allow_inf=True)
    beyond_focal(s, f, "focus distance")
    H = np.asarray(hyperfocal_distance(f, f_number, coc, approximate=approximate))
    s, H, f = np.broadcast_arrays(s, H, f)
    with np.errstate(invalid="ignore", divide="ignore"):
        if approximate:
            near = np.where(np.isinf(s), H, H * s / (H + s))
            far = np.where(s >= H, np.inf, H * s / (H - s))
        else:
            near = np.where(np.isinf(s), H - f, s * (H - f) / (H + s - 2 * f))
            far = np.where(s >= H, np.inf, s * (H - f) / (H - s))
        total = np.where(np.isinf(far), np.inf, far - near)
    return DepthOfField(scalar_or_array(near), scalar_or_array(far), scalar_or_array(total), scalar_or_array(H))


@dataclass(frozen=True)
class FocusSetting:
    """Where to focus and which f-number holds a near..far range sharp (metres).

    Attributes
    ----------
    focus_distance : float
        The harmonic mean ``2 n F / (n + F)`` (``2 n`` for ``F = inf``).
    f_number : float
        The largest aperture (smallest ``N``) that keeps the blur at both limits at ``c``.
    """

    focus_distance: Float
    f_number: Float


def focus_for_range(
    near: ArrayLike, far: ArrayLike, focal_length: ArrayLike, coc: ArrayLike
) -> FocusSetting:
    """Focus distance and f-number that make exactly ``near..far`` sharp (exact thin lens).

    From the exact limits, ``1/near + 1/far = 2/s`` and ``1/near - 1/far = 2 (s - f) N c / (s f^2)``,
    so ``s`` is the harmonic mean of the limits and ``N = f^2 s (1/near - 1/far) / (2 c (s - f))``.

    Parameters
    ----------
    near, far : float or array_like
        The range in metres, ``f < near < far`` (``far`` may be ``inf``).
    focal_length : float or array_like
        ``f`` in metres.
    coc : float or array_like
        Circle of confusion in metres.

    Examples
    --------
    >>> fs = focus_for_range(2.3379, 4.1853, 0.05, 0.03e-3)  # inverts the depth_of_field example
    >>> round(fs.focus_distance, 3), round(fs.f_number, 2)
    (3.0, 8.0)
    """
    f = positive(focal_length, "focal length")
    c = positive(coc, "circle of confusion")
    n = positive(near, "near limit")
    F = positive(far, "far limit", allow_inf=True)
    beyond_focal(n, f, "near limit")
    if np.any(~(F > n)):
        raise ValueError(f"far limit must exceed the near limit, got near {n} m and far {F} m")
    inv_far = np.where(np.isinf(F), 0.0, 1.0 / np.where(np.isinf(F), 1.0, F))
    s = 2.0 / (1.0 / n + inv_far)
    N = f * f * s * (1.0 / n - inv_far) / (2.0 * c * (s - f))
    return FocusSetting(scalar_or_array(s), scalar_or_array(N))
