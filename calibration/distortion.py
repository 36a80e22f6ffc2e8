"""Lens distortion: OpenCV's radial-tangential family and the Kannala-Brandt fisheye.

Everything here works on *normalised* coordinates (the pinhole image plane at z = 1, before the
camera matrix); :class:`camoptics.calibration.models.CameraModel` adds the camera matrix and the image.

Forward maps follow OpenCV [1]_ exactly (``cv::projectPoints`` and ``cv::fisheye::projectPoints``).
The radial-tangential terms are Brown's [3]_, the fisheye model Kannala and Brandt's [2]_ and
the sensor tilt OpenCV's ``computeTiltProjectionMatrix`` [4]_. The inverse maps use a vectorised
Newton iteration with the analytic Jacobian, iterated to
convergence, rather than the fixed-count fixed-point iteration of ``cv::undistortPoints``, so that
``distort(undistort(q)) == q`` to machine precision wherever the map is invertible.

The *valid region* is where the map is monotone along rays from the optical axis and locally
invertible (positive Jacobian determinant, positive rational denominator). A rational model whose
numerator and denominator nearly cancel (``CALIB_RATIONAL_MODEL`` on OpenCV's ``left*.jpg`` gives
k1 = -24, k2 = 147) folds over inside the image; :func:`valid_field_angles` finds the fold.

Coefficient order is OpenCV's: ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tx, ty]]]])``
and, for the fisheye, ``(k1, k2, k3, k4)`` (``docs/conventions.md``).

References
----------
.. [1] OpenCV, "Camera Calibration and 3D Reconstruction", ``cv::projectPoints`` (calib3d module
   documentation, detailed description: the distortion model with k1..k6, p1, p2, s1..s4, tx, ty).
.. [2] J. Kannala and S. S. Brandt, "A generic camera model and calibration method for
   conventional, wide-angle, and fish-eye lenses", IEEE TPAMI 28(8), 2006, eq. (6).
.. [3] D. C. Brown, "Decentering distortion of lenses", Photogrammetric Engineering 32(3), 1966.
.. [4] OpenCV ``modules/calib3d/src/distortion_model.hpp``: ``computeTiltProjectionMatrix``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration import splined as _spl

__all__ = [
    "LENS_MODELS",
    "ValidAngles",
    "coefficient_names",
    "distort",
    "distorted_to_rays",
    "have_extension",
    "lens_model_for_count",
    "pixels_to_distorted",
    "pixels_to_rays",
    "rays_to_distorted",
    "tilt_matrix",
    "undistort",
    "valid_field_angles",
]

#: Number of coefficients of each lens model, in OpenCV order.
LENS_MODELS: dict[str, int] = {
    "opencv4": 4,
    "opencv5": 5,
    "opencv8": 8,
    "opencv12": 12,
    "opencv14": 14,
    "fisheye": 4,
}

_PINHOLE_NAMES = (
    "k1",
    "k2",
    "p1",
    "p2",
    "k3",
    "k4",
    "k5",
    "k6",
    "s1",
    "s2",
    "s3",
    "s4",
    "tx",
    "ty",
)
_FISHEYE_NAMES = ("k1", "k2", "k3", "k4")

_NEWTON_MAX_ITER = 50
_NEWTON_TOL = 1e-15  # on the residual in normalised units (1e-15 * f ~ 1e-12 px)
_FINAL_TOL = 1e-12  # the residual a converged point must reach (relative to max(1, |q|))
_MAX_HALVINGS = 8  # step halvings per Newton step where the residual grew
_USE_EXTENSION = True  # False: the numpy fallback (the tests compare the two)
_THREAD_MIN = 1 << 15  # points per thread below which the C kernel runs on one thread
# Points per block of the numpy path of pixels_to_rays: a block's temporaries (1 MB each) are
# reused from malloc's heap, where 2.5-MB ones for 640x480 at once were fresh pages every call
# (9 of 17 ms went to pixels to coordinates and the valid-region test at once).
_NUMPY_BLOCK = 1 << 17


def coefficient_names(lens_model: str) -> tuple[str, ...]:
    """Names of the distortion coefficients of ``lens_model``, in storage order.

    >>> coefficient_names("opencv5")
    ('k1', 'k2', 'p1', 'p2', 'k3')
    """
    n = check_lens_model(lens_model)
    if _spl.is_splined(lens_model):
        return _spl.SplineConfig.parse(lens_model).coefficient_names()
    return _FISHEYE_NAMES if lens_model == "fisheye" else _PINHOLE_NAMES[:n]


def lens_model_for_count(n: int, *, fisheye: bool = False) -> str:
    """The lens-model name for ``n`` OpenCV coefficients (4, 5, 8, 12 or 14; 4 for the fisheye)."""
    if fisheye:
        if n != 4:
            raise ValueError(f"expected 4 fisheye coefficients (k1..k4), got {n}")
        return "fisheye"
    for name, count in LENS_MODELS.items():
        if name != "fisheye" and count == n:
            return name
    raise ValueError(f"expected 4, 5, 8, 12 or 14 distortion coefficients, got {n}")


def check_lens_model(lens_model: str) -> int:
    """The number of distortion coefficients of ``lens_model``; a ``ValueError`` naming the
    valid models if it is none of them."""
    if _spl.is_splined(lens_model):
        return _spl.SplineConfig.parse(lens_model).n_coefficients
    try:
        return LENS_MODELS[lens_model]
    except KeyError:
        raise ValueError(
            f'lens model "{lens_model}" is invalid, it must be one of {sorted(LENS_MODELS)} '
            "or splined_order=3_Nx=NX_Ny=NY_fov_x_deg=DEG"
        ) from None


def _full_pinhole(dist: ArrayLike) -> NDArray[np.float64]:
    """Pad a 4..14-coefficient vector to 14 (missing terms are zero)."""
    d = np.asarray(dist, dtype=np.float64).ravel()
    out = np.zeros(14)
    out[: d.size] = d
    return out


def check_distortion(dist: ArrayLike, lens_model: str) -> NDArray[np.float64]:
    """``dist`` as a float64 vector, checked to hold ``lens_model``'s number of finite
    coefficients."""
    n = check_lens_model(lens_model)
    d = np.asarray(dist, dtype=np.float64).ravel()
    if d.size != n:
        raise ValueError(
            f"lens model {lens_model} expects {n} distortion coefficients, got {d.size}"
        )
    if not np.all(np.isfinite(d)):
        raise ValueError(f"distortion coefficients must be finite, got {d.tolist()}")
    return d


def _last2(a: ArrayLike, what: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f"{what} must have shape (..., 2), got {arr.shape}")
    return arr


# --------------------------------------------------------------------------------------------
# Tilted sensor (Scheimpflug) homography, OpenCV's computeTiltProjectionMatrix [4]


def tilt_matrix(tx: float, ty: float) -> NDArray[np.float64]:
    """OpenCV's 3x3 tilt projection matrix for sensor tilt angles ``tx``, ``ty`` (radians).

    ``[x_t, y_t, 1] ~ M @ [x'', y'', 1]`` maps distorted normalised coordinates onto the tilted
    sensor ([4]: ``matTilt = matProjZ * matRotY * matRotX``).
    """
    ctx, stx, cty, sty = np.cos(tx), np.sin(tx), np.cos(ty), np.sin(ty)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, ctx, stx], [0.0, -stx, ctx]])
    rot_y = np.array([[cty, 0.0, -sty], [0.0, 1.0, 0.0], [sty, 0.0, cty]])
    rot_xy = rot_y @ rot_x
    proj_z = np.array(
        [[rot_xy[2, 2], 0.0, -rot_xy[0, 2]], [0.0, rot_xy[2, 2], -rot_xy[1, 2]], [0.0, 0.0, 1.0]]
    )
    return proj_z @ rot_xy


def _apply_h(M: NDArray[np.floating[Any]], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    w = M[2, 0] * xy[..., 0] + M[2, 1] * xy[..., 1] + M[2, 2]
    w = np.where(w != 0.0, w, 1.0)  # OpenCV: invProj = vecTilt(2) ? 1/vecTilt(2) : 1
    x = (M[0, 0] * xy[..., 0] + M[0, 1] * xy[..., 1] + M[0, 2]) / w
    y = (M[1, 0] * xy[..., 0] + M[1, 1] * xy[..., 1] + M[1, 2]) / w
    return np.stack([x, y], axis=-1)


# --------------------------------------------------------------------------------------------
# Radial-tangential (Brown-Conrady with OpenCV's rational and thin-prism terms) [1], [3]


def _rt_map(
    x: NDArray[np.float64], y: NDArray[np.float64], d: NDArray[np.float64], jac: bool = False
) -> tuple[NDArray[np.float64], ...]:
    """x'' and y'' of [1] (before the tilt), optionally with the 2x2 Jacobian entries.

    Terms whose coefficients are all zero (rational denominator, thin prism) are skipped: the
    result is the same and most models need neither.
    """
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[:12]
    rational = k4 != 0.0 or k5 != 0.0 or k6 != 0.0
    prism = s1 != 0.0 or s2 != 0.0 or s3 != 0.0 or s4 != 0.0
    x2, y2, xy = x * x, y * y, x * y
    r2 = x2 + y2
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if rational:
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        rad = num / den
    else:
        den = None
        rad = num
    xd = x * rad + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2)
    yd = y * rad + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy
    if prism:
        r4 = r2 * r2
        xd = xd + s1 * r2 + s2 * r4
        yd = yd + s3 * r2 + s4 * r4
    if not jac:
        return xd, yd
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    if rational:
        dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
        drad = (dnum - rad * dden) / den  # d rad / d r2
    else:
        drad = dnum
        den = np.ones_like(r2)
    t = 2.0 * drad
    cross = t * xy + 2.0 * (p1 * x + p2 * y)
    j00 = rad + t * x2 + 2.0 * p1 * y + 6.0 * p2 * x
    j11 = rad + t * y2 + 6.0 * p1 * y + 2.0 * p2 * x
    j01 = cross
    j10 = cross
    if prism:
        sx = 2.0 * (s1 + 2.0 * s2 * r2)  # 2 d(prism_x) / d r2
        sy = 2.0 * (s3 + 2.0 * s4 * r2)
        j00 = j00 + x * sx
        j01 = j01 + y * sx
        j10 = j10 + x * sy
        j11 = j11 + y * sy
    return xd, yd, j00, j01, j10, j11, den


def _fe_theta_d(theta: NDArray[np.float64], k: NDArray[np.float64]) -> NDArray[np.float64]:
    t2 = theta * theta
    return theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def _fe_dtheta_d(theta: NDArray[np.float64], k: NDArray[np.float64]) -> NDArray[np.float64]:
    t2 = theta * theta
    return 1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))


# --------------------------------------------------------------------------------------------
# Public forward and inverse maps


def rays_to_distorted(rays: ArrayLike, dist: ArrayLike, lens_model: str) -> NDArray[np.float64]:
    """Map camera-frame directions to distorted normalised coordinates.

    Parameters
    ----------
    rays : array_like, shape (..., 3)
        Points or directions in the camera frame (x right, y down, z forward); any length unit.
    dist : array_like
        Coefficients in OpenCV order, as many as ``lens_model`` takes.
    lens_model : str
        One of :data:`LENS_MODELS`.

    Returns
    -------
    ndarray, shape (..., 2)
        Distorted normalised coordinates (multiply by the camera matrix to get pixels). For the
        pinhole models, points with ``z <= 0`` give NaN. The fisheye uses ``theta = atan2(r, z)``,
        equal to OpenCV's ``atan(r / z)`` for ``z > 0`` and defined beyond 90 degrees.

    References
    ----------
    .. [1] OpenCV ``cv::projectPoints`` and ``cv::fisheye::projectPoints``.
    """
    p = np.asarray(rays, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"rays must have shape (..., 3), got {p.shape}")
    d = check_distortion(dist, lens_model)
    if _spl.is_splined(lens_model):
        return _spl.splined_project(p, d, _spl.SplineConfig.parse(lens_model))[0]
    X, Y, Z = p[..., 0], p[..., 1], p[..., 2]
    if lens_model == "fisheye":
        r = np.hypot(X, Y)
        theta = np.arctan2(r, Z)
        theta_d = _fe_theta_d(theta, d)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(r > 0.0, theta_d / np.where(r > 0.0, r, 1.0), 0.0)
        return np.stack([X * scale, Y * scale], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        zs = np.where(Z > 0.0, Z, np.nan)
        xy = np.stack([X / zs, Y / zs], axis=-1)
    return distort(xy, d, lens_model)


def distort(xy: ArrayLike, dist: ArrayLike, lens_model: str) -> NDArray[np.float64]:
    """Distort ideal normalised coordinates ``(x/z, y/z)`` (pinhole models, or the fisheye).

    Parameters
    ----------
    xy : array_like, shape (..., 2)
        Undistorted normalised coordinates (dimensionless, tangent of the field angle).
    dist, lens_model
        As in :func:`rays_to_distorted`.

    Returns
    -------
    ndarray, shape (..., 2)
        Distorted normalised coordinates, including the sensor tilt for ``opencv14``.
    """
    q = _last2(xy, "normalised points")
    d = check_distortion(dist, lens_model)
    if lens_model == "fisheye" or _spl.is_splined(lens_model):
        return rays_to_distorted(
            np.concatenate([q, np.ones((*q.shape[:-1], 1))], -1), d, lens_model
        )
    full = _full_pinhole(d)
    xd, yd = _rt_map(q[..., 0], q[..., 1], full)
    out = np.stack([xd, yd], axis=-1)
    if lens_model == "opencv14" and (full[12] != 0.0 or full[13] != 0.0):
        out = _apply_h(tilt_matrix(full[12], full[13]), out)
    return out


def distorted_to_rays(
    xy_distorted: ArrayLike,
    dist: ArrayLike,
    lens_model: str,
    *,
    max_angle: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Invert :func:`rays_to_distorted` by Newton's method: distorted coordinates to unit rays.

    Parameters
    ----------
    xy_distorted : array_like, shape (..., 2)
        Distorted normalised coordinates (``K^-1 @ pixel``).
    dist, lens_model
        As in :func:`rays_to_distorted`.
    max_angle : float, optional
        Largest field angle (radians) the solution may have; solutions beyond it (on the far side
        of a fold) are reported as not converged. Default: no limit for the pinhole models, the
        end of the monotone range of ``theta_d`` for the fisheye.

    Returns
    -------
    rays : ndarray, shape (..., 3)
        Unit direction vectors in the camera frame (z > 0 for the pinhole models).
    converged : ndarray of bool, shape (...)
        True where the iteration converged to a forward residual below 1e-15 (normalised) and
        within ``max_angle``. Rays where it is False are NaN.

    Notes
    -----
    The pinhole inverse solves ``f(x, y) = q`` with the 2x2 analytic Jacobian of [1] (Brown
    [3] plus OpenCV's rational and thin-prism terms), starting at ``q`` and halving steps that
    increase the residual. The sensor tilt is undone first by its exact inverse homography. The
    fisheye inverse solves the scalar ``theta_d(theta) = |q|`` of Kannala-Brandt [2] eq. (6).

    With the optional C kernel (``camoptics.calibration._distc``, see :func:`have_extension`)
    the pinhole inverse of 256 points or more starts instead from a bilinear interpolation of
    exact solutions on a coarse grid (one node per 32 points) and takes two Newton steps; a
    point that has not converged then is solved from ``q`` as above. Inside the valid region
    the map is one-to-one, so both reach the same root (the tests compare the rays to 1e-14 and
    the flags exactly). Large inputs run in blocks on one thread per CPU (the GIL is released).
    """
    q = _last2(xy_distorted, "distorted normalised points")
    d = check_distortion(dist, lens_model)
    shape = q.shape[:-1]
    q = q.reshape(-1, 2)
    with np.errstate(all="ignore"):  # divergent points end as not converged, not as warnings
        if _spl.is_splined(lens_model):
            rays, ok = _spl.splined_unproject(q, d, _spl.SplineConfig.parse(lens_model))
            if max_angle is not None:
                ok &= np.arccos(np.clip(rays[:, 2], -1.0, 1.0)) <= max_angle
        elif lens_model == "fisheye":
            if max_angle is None:  # the monotone range of theta_d: beyond it there is no inverse
                max_angle = float(valid_field_angles(d, "fisheye", n_directions=1).theta_max[0])
            rays, ok = _fisheye_inverse(q, d, max_angle)
        else:
            rays, ok = _pinhole_inverse(q, d, lens_model, max_angle)
    rays[~ok] = np.nan
    return rays.reshape(*shape, 3), ok.reshape(shape)


def undistort(xy_distorted: ArrayLike, dist: ArrayLike, lens_model: str) -> NDArray[np.float64]:
    """Ideal normalised coordinates ``(x/z, y/z)`` for distorted ones (exact inverse of
    :func:`distort`); NaN where the iteration does not converge or ``z <= 0`` (fisheye > 90 deg).
    """
    rays, _ = distorted_to_rays(xy_distorted, dist, lens_model)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(rays[..., 2] > 0.0, rays[..., 2], np.nan)
        return rays[..., :2] / z[..., None]


def pixels_to_distorted(pixels: ArrayLike, K: ArrayLike) -> NDArray[np.float64]:
    """Distorted normalised coordinates ``K^-1 @ (u, v, 1)`` of pixels.

    Parameters
    ----------
    pixels : array_like, shape (..., 2)
        Pixel coordinates ``(u, v)``, top-left pixel centre at (0, 0).
    K : array_like, shape (3, 3)
        Camera matrix ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` (pixels).

    Returns
    -------
    ndarray, shape (..., 2)
        The coordinates :func:`distorted_to_rays` takes.
    """
    p = _last2(pixels, "pixels")
    Km = np.asarray(K, dtype=np.float64)
    y = (p[..., 1] - Km[1, 2]) / Km[1, 1]
    x = (p[..., 0] - Km[0, 2] - Km[0, 1] * y) / Km[0, 0]
    return np.stack([x, y], axis=-1)


def pixels_to_rays(
    pixels: ArrayLike,
    K: ArrayLike,
    dist: ArrayLike,
    lens_model: str,
    *,
    max_angle: float | None = None,
    valid: ValidAngles | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Unit rays for pixels: :func:`pixels_to_distorted`, :func:`distorted_to_rays` and, with
    ``valid``, the valid-region test, in one pass.

    Parameters
    ----------
    pixels : array_like, shape (..., 2)
        Pixel coordinates ``(u, v)``.
    K : array_like, shape (3, 3)
        Camera matrix (pixels), as in :func:`pixels_to_distorted`.
    dist, lens_model, max_angle
        As in :func:`distorted_to_rays`.
    valid : ValidAngles, optional
        The valid region (:func:`valid_field_angles`); pixels outside it get NaN rays.

    Returns
    -------
    rays : ndarray, shape (..., 3)
        Unit direction vectors; NaN where the flag is False.
    ok : ndarray of bool, shape (...)
        Converged (as in :func:`distorted_to_rays`) and inside ``valid``.

    Notes
    -----
    With the C kernel, a pinhole model without sensor tilt is done point by point in C (the
    camera matrix and the polar boundary test included), so no array of the size of the input
    is made besides the result: 640x480 pixels take about 11 ms of CPU against 23 ms for the same
    steps through numpy temporaries (measured on this project's machine). Otherwise the steps
    run in numpy in blocks of ``_NUMPY_BLOCK`` (131 072) points.
    """
    p = _last2(pixels, "pixels")
    d = check_distortion(dist, lens_model)
    shape = p.shape[:-1]
    flat = p.reshape(-1, 2)
    Km = np.asarray(K, dtype=np.float64)
    if Km.shape != (3, 3):
        raise ValueError(f"the camera matrix must be 3x3, got shape {Km.shape}")
    ext = _extension()
    if lens_model != "fisheye" and not _spl.is_splined(lens_model):
        full = _full_pinhole(d)
        tilted = lens_model == "opencv14" and (full[12] != 0.0 or full[13] != 0.0)
        if ext is not None and not tilted:
            kin = np.array([Km[0, 0], Km[0, 1], Km[0, 2], Km[1, 1], Km[1, 2]])
            boundary = None if valid is None else np.concatenate(valid._polar_table())
            rays, ok = _rt_inverse_c(ext, flat, full, _r_max(max_angle), kin, boundary)
            return rays.reshape(*shape, 3), ok.reshape(shape)
    n = flat.shape[0]
    rays = np.empty((n, 3))
    ok = np.empty(n, dtype=np.bool_)
    for s in range(0, n, _NUMPY_BLOCK):
        q = pixels_to_distorted(flat[s : s + _NUMPY_BLOCK], Km)
        r, o = distorted_to_rays(q, d, lens_model, max_angle=max_angle)
        if valid is not None:
            o &= valid.contains(q)
            r[~o] = np.nan
        rays[s : s + _NUMPY_BLOCK], ok[s : s + _NUMPY_BLOCK] = r, o
    return rays.reshape(*shape, 3), ok.reshape(shape)


def _pinhole_inverse(
    q: NDArray[np.float64], d: NDArray[np.float64], lens_model: str, max_angle: float | None
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    full = _full_pinhole(d)
    target = q
    if lens_model == "opencv14" and (full[12] != 0.0 or full[13] != 0.0):
        target = _apply_h(np.linalg.inv(tilt_matrix(full[12], full[13])), target)
    r_max = _r_max(max_angle)
    ext = _extension()
    if ext is None:
        return _pinhole_inverse_numpy(target, full, r_max)
    return _rt_inverse_c(ext, target, full, r_max)


def _r_max(max_angle: float | None) -> float:
    """The largest ``|(x, y)|`` of a pinhole solution within ``max_angle``."""
    return np.inf if max_angle is None else float(np.tan(min(max_angle, np.pi / 2 - 1e-9)))


def _extension() -> Any | None:
    """The compiled kernel ``camoptics.calibration._distc``, or ``None`` (not built, or disabled
    by :data:`_USE_EXTENSION`)."""
    if not _USE_EXTENSION:
        return None
    try:
        from camoptics.calibration import _distc
    except ImportError:
        return None
    return _distc


def have_extension() -> bool:
    """Whether the pinhole inverse runs in the C kernel ``camoptics.calibration._distc`` (it was
    built at install); without it the same iteration runs in numpy, 5-10x slower."""
    return _extension() is not None


def _threads(n: int) -> int:
    """Threads for ``n`` points: one per CPU, at most one per :data:`_THREAD_MIN` points, and one
    inside a batch worker (the batch already runs one process per CPU)."""
    from camoptics.core.batch import default_workers, in_worker

    if in_worker():
        return 1
    return max(1, min(default_workers(), n // _THREAD_MIN))


def _rt_inverse_c(
    ext: Any,
    points: NDArray[np.float64],
    full: NDArray[np.float64],
    r_max: float,
    kin: NDArray[np.float64] | None = None,
    boundary: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The C kernel on ``points`` (distorted normalised, or pixels with ``kin``), in blocks on
    threads when they are many; rays are NaN where the flag is False."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    coeffs = np.ascontiguousarray(full[:12])
    n = points.shape[0]
    rays = np.empty((n, 3))
    ok = np.empty(n, dtype=np.bool_)
    workers = _threads(n)
    if workers == 1:
        ext.rt_inverse(points, coeffs, r_max, rays, ok, True, kin, boundary)
        return rays, ok
    # Several blocks a thread, taken in turn: a thread the machine's load holds back takes fewer.
    bounds = np.linspace(0, n, 4 * workers + 1).astype(int)

    def part(i: int) -> None:
        s, e = bounds[i], bounds[i + 1]
        ext.rt_inverse(points[s:e], coeffs, r_max, rays[s:e], ok[s:e], True, kin, boundary)

    from camoptics.core.batch import thread_pool

    list(thread_pool(workers, "camoptics-distc").map(part, range(len(bounds) - 1)))
    return rays, ok


def _pinhole_inverse_numpy(
    target: NDArray[np.float64], full: NDArray[np.float64], r_max: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Newton with backtracking on the active points, vectorised (the C kernel's fallback)."""
    tx, ty = target[:, 0], target[:, 1]
    finite = np.isfinite(tx) & np.isfinite(ty)
    x = np.where(finite, tx, 0.0)
    y = np.where(finite, ty, 0.0)
    # Squared norms throughout (no hypot: the C kernel's arithmetic, and cheaper).
    tol2 = _NEWTON_TOL**2 * np.maximum(1.0, x * x + y * y)
    # Newton with backtracking; one Jacobian evaluation per iteration, on the active points only.
    idx = np.flatnonzero(finite)
    fx, fy, j00, j01, j10, j11, _ = _rt_map(x[idx], y[idx], full, jac=True)
    ex, ey = fx - tx[idx], fy - ty[idx]
    err = ex * ex + ey * ey
    for _ in range(_NEWTON_MAX_ITER):
        act = err > tol2[idx]
        if not np.all(act):
            idx, ex, ey, err = idx[act], ex[act], ey[act], err[act]
            j00, j01, j10, j11 = j00[act], j01[act], j10[act], j11[act]
        if idx.size == 0:
            break
        det = j00 * j11 - j01 * j10
        det = np.where(np.abs(det) > 1e-300, det, 1e-300)
        sx = (j11 * ex - j01 * ey) / det
        sy = (-j10 * ex + j00 * ey) / det
        xi, yi = x[idx], y[idx]
        nx, ny = xi - sx, yi - sy
        fx, fy, j00, j01, j10, j11, _ = _rt_map(nx, ny, full, jac=True)
        nex, ney = fx - tx[idx], fy - ty[idx]
        nerr = nex * nex + ney * ney
        worse = ~(nerr < err)
        step = 1.0
        for _h in range(_MAX_HALVINGS):  # halve the step where the residual grew (stay on the near branch)
            if not np.any(worse):
                break
            step *= 0.5
            w = np.flatnonzero(worse)
            wx, wy = xi[w] - step * sx[w], yi[w] - step * sy[w]
            gx, gy, g00, g01, g10, g11, _ = _rt_map(wx, wy, full, jac=True)
            gex, gey = gx - tx[idx[w]], gy - ty[idx[w]]
            gerr = gex * gex + gey * gey
            better = gerr < err[w]
            nx[w], ny[w], nex[w], ney[w], nerr[w] = wx, wy, gex, gey, gerr
            j00[w], j01[w], j10[w], j11[w] = g00, g01, g10, g11
            worse[w] = ~better
        x[idx], y[idx] = nx, ny
        ex, ey, err = nex, ney, nerr
    # Final check on everything (points that hit the iteration cap are not converged).
    fx, fy = _rt_map(x, y, full)
    rx, ry = fx - tx, fy - ty
    ok = finite & (rx * rx + ry * ry <= _FINAL_TOL**2 * np.maximum(1.0, tx * tx + ty * ty))
    ok &= x * x + y * y <= r_max * r_max
    norm = np.sqrt(x * x + y * y + 1.0)
    rays = np.stack([x / norm, y / norm, 1.0 / norm], axis=-1)
    return rays, ok


def _fisheye_inverse(
    q: NDArray[np.float64], k: NDArray[np.float64], max_angle: float | None
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    theta_d = np.hypot(q[:, 0], q[:, 1])
    finite = np.isfinite(theta_d)
    td = np.where(finite, theta_d, 0.0)
    theta_hi = np.pi if max_angle is None else float(max_angle)
    # Safeguarded Newton: theta_d is increasing on [0, theta_hi] (the valid region), so keep a
    # bracket [lo, hi] around the root and bisect whenever a Newton step leaves it (near the
    # fold the derivative vanishes and plain Newton overshoots). Points beyond theta_d(theta_hi)
    # have no root and are dropped at once; converged points leave the active set.
    theta = np.clip(td, 0.0, theta_hi)
    idx = np.flatnonzero(finite & (td <= _fe_theta_d(np.array(theta_hi), k)))
    t, tdi = theta[idx], td[idx]
    lo, hi = np.zeros_like(t), np.full_like(t, theta_hi)
    for _ in range(2 * _NEWTON_MAX_ITER):
        if idx.size == 0:
            break
        g = _fe_theta_d(t, k) - tdi
        lo = np.where(g < 0.0, t, lo)
        hi = np.where(g > 0.0, t, hi)
        dg = _fe_dtheta_d(t, k)
        newton = t - g / np.where(np.abs(dg) > 1e-300, dg, 1e-300)
        nxt = np.where((newton > lo) & (newton < hi), newton, 0.5 * (lo + hi))
        moving = np.abs(nxt - t) > 1e-16 * np.maximum(1.0, t)
        theta[idx] = nxt
        idx, t, tdi, lo, hi = idx[moving], nxt[moving], tdi[moving], lo[moving], hi[moving]
    res = np.abs(_fe_theta_d(theta, k) - td)
    ok = finite & (res <= 1e-12 * np.maximum(1.0, td)) & (_fe_dtheta_d(theta, k) > 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(theta_d > 0.0, np.sin(theta) / np.where(theta_d > 0.0, theta_d, 1.0), 0.0)
    rays = np.stack([q[:, 0] * scale, q[:, 1] * scale, np.cos(theta)], axis=-1)
    return rays, ok


# --------------------------------------------------------------------------------------------
# Valid region


@dataclass(frozen=True)
class ValidAngles:
    """Where a distortion map is monotone and invertible, direction by direction.

    Attributes
    ----------
    phi : ndarray, shape (M,)
        Azimuths of the rays (radians, in the undistorted normalised plane, from +x towards +y).
    theta_max : ndarray, shape (M,)
        Largest field angle (radians) along each azimuth up to which the map is monotone; the
        search limit where no fold was found.
    boundary : ndarray, shape (M, 2)
        The distorted normalised coordinates of the boundary points (where the fold is, or the
        search limit).
    folded : ndarray of bool, shape (M,)
        True where a fold (or a zero rational denominator) was found before the search limit.
    search_limit : float
        The largest field angle examined (radians).
    """

    phi: NDArray[np.float64]
    theta_max: NDArray[np.float64]
    boundary: NDArray[np.float64]
    folded: NDArray[np.bool_]
    search_limit: float

    def _polar_table(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The boundary in polar form, sorted by azimuth and wrapped by one point each side."""
        psi_b = np.arctan2(self.boundary[:, 1], self.boundary[:, 0])
        rho_b = np.hypot(self.boundary[:, 0], self.boundary[:, 1])
        order = np.argsort(psi_b)
        psi_b, rho_b = psi_b[order], rho_b[order]
        psi_ext = np.concatenate([psi_b[-1:] - 2 * np.pi, psi_b, psi_b[:1] + 2 * np.pi])
        rho_ext = np.concatenate([rho_b[-1:], rho_b, rho_b[:1]])
        return psi_ext, rho_ext

    def contains(self, xy_distorted: ArrayLike) -> NDArray[np.bool_]:
        """True for distorted normalised points strictly inside the boundary curve (polar test)."""
        q = _last2(xy_distorted, "distorted normalised points")
        psi_ext, rho_ext = self._polar_table()
        rho_b = rho_ext[1:-1]
        # The interpolated limit is never below the smallest boundary radius: points inside that
        # circle are inside without the polar test (all of them when the map never folds).
        x, y = q[..., 0], q[..., 1]
        rho2 = x * x + y * y
        r_in = float(np.min(rho_b))
        with np.errstate(invalid="ignore"):
            out = rho2 < r_in * r_in
            rest = ~out & np.isfinite(rho2)
            if np.any(rest):
                xr, yr = x[rest], y[rest]
                out[rest] = np.hypot(xr, yr) < np.interp(np.arctan2(yr, xr), psi_ext, rho_ext)
        return out


def valid_field_angles(
    dist: ArrayLike,
    lens_model: str,
    *,
    n_directions: int = 90,
    n_samples: int = 2000,
    search_limit: float | None = None,
) -> ValidAngles:
    """Find, along rays from the optical axis, the field angle where the distortion folds.

    The map is valid along a ray at field angle ``theta`` while the distorted radius increases
    with ``theta`` (the radial derivative is positive), the Jacobian determinant of the 2-D map is
    positive and the rational denominator ``1 + k4 r^2 + k5 r^4 + k6 r^6`` is positive.

    Parameters
    ----------
    dist, lens_model
        As in :func:`rays_to_distorted`.
    n_directions : int
        Number of azimuths sampled (the radial-only models are isotropic; tangential, prism and
        tilt terms are not).
    n_samples : int
        Samples in field angle along each azimuth; the boundary is then refined by bisection.
    search_limit : float, optional
        Largest field angle examined (radians). Default 89.4 degrees for the pinhole models
        (where ``tan`` reaches 100) and 180 degrees for the fisheye.

    Returns
    -------
    ValidAngles

    References
    ----------
    .. [1] OpenCV issue #15992, "calibrateCamera does not enforce lens model constraints"
       (non-monotone rational distortion).
    .. [2] mrcal, "valid-intrinsics region" (``mrcal-show-valid-intrinsics-region``).
    """
    d = check_distortion(dist, lens_model)
    if _spl.is_splined(lens_model):
        return _splined_valid_angles(d, _spl.SplineConfig.parse(lens_model), n_directions, n_samples)
    fisheye = lens_model == "fisheye"
    full = _full_pinhole(d)
    if fisheye or not np.any(full[[2, 3, 8, 9, 10, 11, 12, 13]]):
        n_directions_eval = 1  # rotationally symmetric: one azimuth decides, copy it to all
    else:
        n_directions_eval = n_directions
    if search_limit is None:
        search_limit = np.pi if fisheye else float(np.arctan(100.0))
    phi = np.linspace(-np.pi, np.pi, n_directions, endpoint=False)
    u_all = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (M, 2)
    u = u_all if n_directions_eval == n_directions else u_all[:1]
    theta = np.linspace(0.0, search_limit, n_samples + 1)[1:]  # (N,)

    def bad(th: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(M, N) True where the map is not monotone/invertible at field angle th (M, N)."""
        if fisheye:
            return ~(_fe_dtheta_d(th, d) > 0.0)
        r = np.tan(th)
        x, y = r * u[:, :1], r * u[:, 1:]
        fx, fy, j00, j01, j10, j11, den = _rt_map(x, y, full, jac=True)
        # d/dr of the distorted radius along the ray: (f . J u) / |f|; monotone needs > 0.
        jux = j00 * u[:, :1] + j01 * u[:, 1:]
        juy = j10 * u[:, :1] + j11 * u[:, 1:]
        radial = fx * jux + fy * juy
        det = j00 * j11 - j01 * j10
        out = ~((radial > 0.0) & (det > 0.0) & (den > 0.0))
        if lens_model == "opencv14" and (full[12] != 0.0 or full[13] != 0.0):
            # The tilt homography must keep w > 0 (points stay in front of the tilted sensor).
            M = tilt_matrix(full[12], full[13])
            out |= ~(M[2, 0] * fx + M[2, 1] * fy + M[2, 2] > 0.0)
        return out

    m = u.shape[0]
    with np.errstate(all="ignore"):  # a zero rational denominator is detected, not warned about
        b = bad(np.broadcast_to(theta, (m, theta.size)))
        folded = np.asarray(b.any(axis=1))
        first = np.where(folded, b.argmax(axis=1), theta.size)
        lo = np.where(first > 0, theta[np.maximum(first - 1, 0)], 0.0)
        hi = np.where(folded, theta[np.minimum(first, theta.size - 1)], search_limit)
        # Bisection refines the fold angle of every folded azimuth at once (none folded: nothing
        # to refine, and 40 evaluations of the map saved; most fitted lenses, issue 21)
        for _ in range(40 if bool(np.any(folded)) else 0):
            mid = 0.5 * (lo + hi)
            bm = bad(mid.reshape(m, 1))[:, 0]
            hi = np.where(folded & bm, mid, hi)
            lo = np.where(folded & ~bm, mid, lo)
    theta_max = np.where(folded, lo, search_limit)
    if m != n_directions:
        theta_max = np.full(n_directions, theta_max[0])
        folded = np.full(n_directions, folded[0])
    u = u_all
    if fisheye:
        td = _fe_theta_d(theta_max, d)
        boundary = u * td[:, None]
    else:
        r = np.tan(theta_max)[:, None]
        boundary = distort(u * r, d, lens_model)
    return ValidAngles(phi, theta_max, boundary, folded, float(search_limit))


def _splined_valid_angles(
    d: NDArray[np.float64], cfg: _spl.SplineConfig, n_directions: int, n_samples: int
) -> ValidAngles:
    """:func:`valid_field_angles` of a splined model: along each azimuth of the ray, the map
    ``u -> u + du(u)`` must stay monotone (positive radial derivative and Jacobian determinant)
    and ``u`` inside the knot grid widened by one knot interval (beyond it the edge patch is
    extrapolated and means nothing)."""
    search_limit = float(np.pi * 0.999)
    phi = np.linspace(-np.pi, np.pi, n_directions, endpoint=False)
    dirs = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    theta = np.linspace(0.0, search_limit, n_samples + 1)[1:]
    h = 1.0 / cfg.segments_per_u
    lim = np.array([cfg.u_edge + h, cfg.u_edge * (cfg.ny - 3) / (cfg.nx - 3) + h])
    if cfg.order == 2:
        lim = np.array([cfg.u_edge + h, (cfg.ny - 2) * h / 2 + h])

    # the optical axis images at du(0), not at 0: measure the radius from there
    g0 = _spl.spline_correction(np.zeros(2), d, cfg)[0]

    def bad(th: NDArray[np.float64]) -> NDArray[np.bool_]:
        rho = 2.0 * np.tan(th / 2.0)
        u = rho[..., None] * dirs[:, None, :]
        du, J, _, _ = _spl.spline_correction(u, d, cfg, jac=True)
        g = u + du - g0
        a, b = 1.0 + J[..., 0, 0], J[..., 0, 1]
        c, e = J[..., 1, 0], 1.0 + J[..., 1, 1]
        gx = a * dirs[:, None, 0] + b * dirs[:, None, 1]
        gy = c * dirs[:, None, 0] + e * dirs[:, None, 1]
        radial = g[..., 0] * gx + g[..., 1] * gy
        det = a * e - b * c
        outside = np.any(np.abs(u) > lim, axis=-1)
        return ~((radial > 0.0) & (det > 0.0)) | outside

    m = n_directions
    with np.errstate(all="ignore"):
        b = bad(np.broadcast_to(theta, (m, theta.size)))
        folded = np.asarray(b.any(axis=1))
        first = np.where(folded, b.argmax(axis=1), theta.size)
        lo = np.where(first > 0, theta[np.maximum(first - 1, 0)], 0.0)
        hi = np.where(folded, theta[np.minimum(first, theta.size - 1)], search_limit)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            bm = bad(mid.reshape(m, 1))[:, 0]
            hi = np.where(folded & bm, mid, hi)
            lo = np.where(folded & ~bm, mid, lo)
    theta_max = np.where(folded, lo, search_limit)
    rho = 2.0 * np.tan(theta_max / 2.0)
    u = rho[:, None] * dirs
    boundary = u + _spl.spline_correction(u, d, cfg)[0]
    return ValidAngles(phi, theta_max, boundary, folded, search_limit)
