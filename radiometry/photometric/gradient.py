"""Gradient space: conversions between normals, gradients (p, q), spherical and stereographic
coordinates, the angles i, e, g, and height maps to gradients.

Everything is in the viewer frame of ``docs/conventions.md``: x right, y up, z towards the viewer;
the surface is ``z = z(x, y)``, ``p = dz/dx``, ``q = dz/dy`` and the unit normal is
``n = (-p, -q, 1) / sqrt(1 + p^2 + q^2)``, pointing towards the viewer ``v = (0, 0, 1)``.
Light directions point from the surface towards the light.

Woodham [1]_ writes the normal as ``[p, q, -1]`` in a left-handed frame looking down -z; the
formulas for ``(p, q)``, ``(f, g)`` (eqs. 5-7) and the reflectance maps (eqs. 11-13) are the same in
both frames because they only use dot products of normals with light and view vectors, which carry
the same sign convention. In our frame:

- the gradient of a light ``s`` is ``(p_s, q_s) = (-s_x / s_z, -s_y / s_z)``: the surface whose
  normal points at the light has gradient ``(p_s, q_s)``;
- stereographic coordinates (Ikeuchi and Horn [2]_) are ``(f, g) = -2 (n_x, n_y) / (1 + n_z)``, so
  on the occluding
  contour (``n_z = 0``) ``f^2 + g^2 = 4`` and ``(f, g) = -2 u`` where ``u`` is the outward normal
  of the silhouette in the image plane (viewer frame, y up).

Image rows increase downwards while viewer y increases upwards: pixel ``(row r, column c)`` sits at
viewer ``x = (c - (W - 1) / 2) * spacing``, ``y = ((H - 1) / 2 - r) * spacing``. Hence
``q = dz/dy = -(dz/d row) / spacing``; :func:`height_to_gradients` applies that sign.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining shape from shading", in *Image
   Understanding 1984*, eqs. 1-7 (angles, gradient, spherical and stereographic coordinates).
.. [2] K. Ikeuchi and B. K. P. Horn, "Numerical shape from shading and occluding boundaries",
   *Artificial Intelligence* 17, 141-184, 1981 (stereographic coordinates, occluding contour).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "VIEW",
    "cos_angles",
    "gradient_to_light",
    "gradients_to_normals",
    "gradients_to_spherical",
    "gradients_to_stereographic",
    "height_to_gradients",
    "height_to_normals",
    "incidence_emittance_phase",
    "light_to_gradient",
    "normalize",
    "normals_to_gradients",
    "normals_to_stereographic",
    "pixel_grid",
    "spherical_to_gradients",
    "stereographic_to_gradients",
    "stereographic_to_normals",
]

#: The viewing direction of the orthographic viewer frame (towards the viewer).
VIEW = np.array([0.0, 0.0, 1.0])


def _vectors(v: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(
            f"{name}: expected an array of 3-vectors with shape (..., 3), got {a.shape}"
        )
    return a


def _pair(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[Any, Any]:
    """Python floats for scalar inputs (docs/conventions.md), the arrays otherwise."""
    if a.ndim == 0 and b.ndim == 0:
        return float(a), float(b)
    return a, b


def normalize(v: ArrayLike) -> NDArray[np.float64]:
    """Unit vectors along the last axis; zero vectors stay zero.

    Parameters
    ----------
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3), float64
    """
    a = _vectors(v, "vectors")
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    return np.divide(a, norm, out=np.zeros_like(a), where=norm > 0)


def gradients_to_normals(p: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Unit normals ``(-p, -q, 1) / sqrt(1 + p^2 + q^2)`` from the gradient (Woodham eq. 5).

    Parameters
    ----------
    p, q : array_like
        ``dz/dx`` and ``dz/dy`` (dimensionless), broadcastable to each other.

    Returns
    -------
    ndarray, shape (..., 3)
        Unit normals in the viewer frame, pointing towards the viewer (n_z > 0).
    """
    p, q = np.broadcast_arrays(np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64))
    s = np.sqrt(1.0 + p * p + q * q)
    return np.stack([-p / s, -q / s, 1.0 / s], axis=-1)


def normals_to_gradients(normals: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient ``(p, q) = (-n_x / n_z, -n_y / n_z)`` of normals (need not be unit).

    Normals with ``n_z <= 0`` (on or beyond the occluding contour) have no finite gradient; they
    give ``inf`` / ``nan`` and are best handled in stereographic coordinates.

    Returns
    -------
    p, q : ndarray, shape (...)
    """
    n = _vectors(normals, "normals")
    with np.errstate(divide="ignore", invalid="ignore"):
        return -n[..., 0] / n[..., 2], -n[..., 1] / n[..., 2]


def gradients_to_stereographic(
    p: ArrayLike, q: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Stereographic ``f = 2p / (1 + sqrt(1 + p^2 + q^2))``, ``g`` likewise (Woodham eq. 7).

    This is eq. 7, ``2p (sqrt(1 + p^2 + q^2) - 1) / (p^2 + q^2)``, written without the 0/0 at
    ``p = q = 0``. Visible orientations map inside the disc ``f^2 + g^2 < 4``.

    Examples
    --------
    >>> f, g = gradients_to_stereographic(0.75, 0.0)   # sqrt(1 + 0.75^2) = 1.25
    >>> round(float(f), 6), round(float(g), 6)
    (0.666667, 0.0)
    """
    p, q = np.broadcast_arrays(np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64))
    d = 1.0 + np.sqrt(1.0 + p * p + q * q)
    return _pair(2.0 * p / d, 2.0 * q / d)


def stereographic_to_gradients(
    f: ArrayLike, g: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient from stereographic coordinates: ``p = 4f / (4 - f^2 - g^2)``, ``q`` likewise.

    The inverse of eq. 7; infinite on the occluding contour ``f^2 + g^2 = 4``.
    """
    f, g = np.broadcast_arrays(np.asarray(f, dtype=np.float64), np.asarray(g, dtype=np.float64))
    d = 4.0 - f * f - g * g
    with np.errstate(divide="ignore", invalid="ignore"):
        return _pair(4.0 * f / d, 4.0 * g / d)


def stereographic_to_normals(f: ArrayLike, g: ArrayLike) -> NDArray[np.float64]:
    """Unit normals ``(-4f, -4g, 4 - f^2 - g^2) / (4 + f^2 + g^2)`` from ``(f, g)``.

    Defined on the whole plane: ``f^2 + g^2 = 4`` is the occluding contour (``n_z = 0``), outside
    it the normal faces away from the viewer.
    """
    f, g = np.broadcast_arrays(np.asarray(f, dtype=np.float64), np.asarray(g, dtype=np.float64))
    r2 = f * f + g * g
    d = 4.0 + r2
    return np.stack([-4.0 * f / d, -4.0 * g / d, (4.0 - r2) / d], axis=-1)


def normals_to_stereographic(
    normals: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Stereographic ``(f, g) = -2 (n_x, n_y) / (1 + n_z)`` of unit normals.

    Finite for every normal except ``n = (0, 0, -1)`` (projected from the south pole).
    """
    n = normalize(normals)
    d = 1.0 + n[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return -2.0 * n[..., 0] / d, -2.0 * n[..., 1] / d


def gradients_to_spherical(
    p: ArrayLike, q: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Spherical coordinates ``(theta, phi)`` of a gradient, inverting Woodham eq. 6.

    ``p = cos(theta) tan(phi)``, ``q = sin(theta) tan(phi)``: ``phi`` (radians, in [0, pi/2)) is
    the polar angle of the normal from the viewing direction, i.e. the emittance angle e;
    ``theta`` (radians, in (-pi, pi]) is the azimuth of the gradient, measured counter-clockwise
    from +x. In the viewer frame the normal's own azimuth is ``theta + pi`` (it is ~(-p, -q, 1)).
    """
    p, q = np.broadcast_arrays(np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64))
    return _pair(np.arctan2(q, p), np.arctan(np.hypot(p, q)))


def spherical_to_gradients(
    theta: ArrayLike, phi: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient ``(cos(theta) tan(phi), sin(theta) tan(phi))`` (Woodham eq. 6), radians."""
    theta = np.asarray(theta, dtype=np.float64)
    t = np.tan(np.asarray(phi, dtype=np.float64))
    return _pair(np.cos(theta) * t, np.sin(theta) * t)


def light_to_gradient(light: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient ``(p_s, q_s)`` of a light direction: the orientation of a surface facing it.

    ``(p_s, q_s) = (-s_x / s_z, -s_y / s_z)``; Woodham's Figure 11 source ``(0.7, 0.3)`` is the
    light ``(-0.7, -0.3, 1) / sqrt(1.58)`` in our frame.
    """
    return normals_to_gradients(light)


def gradient_to_light(ps: ArrayLike, qs: ArrayLike) -> NDArray[np.float64]:
    """Unit light direction ``(-p_s, -q_s, 1) / sqrt(1 + p_s^2 + q_s^2)`` of a source gradient."""
    return gradients_to_normals(ps, qs)


def cos_angles(
    normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Cosines of the incidence, emittance and phase angles (Woodham Figure 7).

    Parameters
    ----------
    normals, light, view : array_like, shape (..., 3)
        Surface normals, directions towards the light and towards the viewer; broadcast against
        each other and normalised here.

    Returns
    -------
    cos_i, cos_e, cos_g : ndarray
        ``n.s``, ``n.v`` and ``s.v`` (signed: negative ``cos_i`` means the light is behind the
        surface, an attached shadow).
    """
    n, s, v = np.broadcast_arrays(normalize(normals), normalize(light), normalize(view))
    return (
        np.sum(n * s, axis=-1),
        np.sum(n * v, axis=-1),
        np.sum(s * v, axis=-1),
    )


def incidence_emittance_phase(
    normals: ArrayLike, light: ArrayLike, view: ArrayLike = VIEW
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The angles ``(i, e, g)`` in radians: incidence, emittance (emergent) and phase.

    See :func:`cos_angles`; angles are in ``[0, pi]``.
    """
    ci, ce, cg = cos_angles(normals, light, view)
    return (
        np.arccos(np.clip(ci, -1.0, 1.0)),
        np.arccos(np.clip(ce, -1.0, 1.0)),
        np.arccos(np.clip(cg, -1.0, 1.0)),
    )


def pixel_grid(
    shape: tuple[int, int], spacing: float = 1.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Viewer-frame coordinates ``(x, y)`` of pixel centres, origin at the image centre, y up.

    Parameters
    ----------
    shape : (H, W)
        Image shape.
    spacing : float
        Size of one pixel in scene units (e.g. metres per pixel).

    Returns
    -------
    x, y : ndarray, shape (H, W)
        ``x = (c - (W - 1) / 2) * spacing`` and ``y = ((H - 1) / 2 - r) * spacing``: row 0 is the
        top of the image, the largest y.
    """
    h, w = shape
    c = (np.arange(w) - (w - 1) / 2.0) * spacing
    r = ((h - 1) / 2.0 - np.arange(h)) * spacing
    return np.meshgrid(c, r)


def _diff_axis(z: NDArray[np.float64], valid: NDArray[np.bool_], axis: int) -> NDArray[np.float64]:
    """d z / d index along ``axis``: central where both neighbours are valid, else one-sided."""
    zf = np.moveaxis(z, axis, 0)
    vf = np.moveaxis(valid, axis, 0)
    n = zf.shape[0]
    out = np.zeros_like(zf)
    if n < 2:
        return np.moveaxis(out, 0, axis)
    fwd_ok = np.zeros_like(vf)
    bwd_ok = np.zeros_like(vf)
    fwd_ok[:-1] = vf[:-1] & vf[1:]
    bwd_ok[1:] = vf[1:] & vf[:-1]
    fwd = np.zeros_like(zf)
    bwd = np.zeros_like(zf)
    fwd[:-1] = zf[1:] - zf[:-1]
    bwd[1:] = zf[1:] - zf[:-1]
    both = fwd_ok & bwd_ok
    out = np.where(both, 0.5 * (fwd + bwd), np.where(fwd_ok, fwd, np.where(bwd_ok, bwd, 0.0)))
    out[~vf] = 0.0
    return np.moveaxis(out, 0, axis)


def height_to_gradients(
    height: ArrayLike, spacing: float = 1.0, mask: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient ``(p, q)`` of a height map by central differences, in the viewer frame.

    Parameters
    ----------
    height : array_like, shape (H, W)
        Height ``z`` towards the viewer at each pixel, in the same unit as ``spacing``; row 0 is
        the top of the image.
    spacing : float
        Pixel size in the unit of ``height`` (so that p and q are dimensionless).
    mask : array_like of bool, shape (H, W), optional
        Valid pixels. Differences never reach across the mask edge: a pixel with only one valid
        neighbour along an axis uses the one-sided difference, with none it gets 0.

    Returns
    -------
    p, q : ndarray, shape (H, W)
        ``p = dz/dx`` (x along columns, to the right) and ``q = dz/dy`` with y **up**, i.e.
        ``q = -(z[r + 1, c] - z[r - 1, c]) / (2 spacing)``: the sign flips because the row index
        increases downwards. 0 outside the mask.
    """
    z = np.asarray(height, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"height: expected a (H, W) array, got shape {z.shape}")
    if not spacing > 0:
        raise ValueError(f"spacing: expected a positive pixel size, got {spacing}")
    valid = np.ones(z.shape, bool) if mask is None else np.asarray(mask, dtype=bool)
    if valid.shape != z.shape:
        raise ValueError(f"mask: expected shape {z.shape} like the height map, got {valid.shape}")
    p = _diff_axis(z, valid, axis=1) / spacing
    q = -_diff_axis(z, valid, axis=0) / spacing
    return p, q


def height_to_normals(
    height: ArrayLike, spacing: float = 1.0, mask: ArrayLike | None = None
) -> NDArray[np.float32]:
    """Unit normals ``(H, W, 3)`` float32 of a height map (see :func:`height_to_gradients`).

    Pixels outside ``mask`` are 0, as in ``docs/conventions.md``.
    """
    p, q = height_to_gradients(height, spacing, mask)
    n = gradients_to_normals(p, q)
    if mask is not None:
        n[~np.asarray(mask, dtype=bool)] = 0.0
    return n.astype(np.float32)
