"""Calibration uncertainty: parameter covariance and projection uncertainty, mrcal-style.

A low RMS says nothing about the image corners. This module propagates the noise of the observed
corners through the calibration solve to the *projection* of a fixed point, as mrcal does [1]_:

1. The Jacobian ``J = d residuals / d b`` of the reprojection residuals over the full state
   ``b = (intrinsics, rvec_0, tvec_0, ..., rvec_{M-1}, tvec_{M-1})`` (OpenCV's Rodrigues vectors
   ``T_cam_board`` for every view), evaluated at the solution (OpenCV's ``projectPoints`` gives it
   [3]_).
2. The observation noise ``sigma`` (pixels, per coordinate) estimated from the inlier residuals.
3. ``Var(b) = sigma^2 (J^T J)^-1``: the covariance of the whole state [2]_ (with a prior, the
   posterior covariance [4]_). The intrinsics' covariance
   is the intrinsics block *of that inverse* (marginalised over the poses), not the inverse of the
   intrinsics block of ``J^T J`` (which would condition on known poses and be far too small).
4. The projection of a point fixed to the camera housing. Board frames are the only physically
   fixed frames, so the point is mapped from the camera into every board frame with the solved
   poses and back with perturbed ones, averaged over boards ("mean-frames"),
   ``p_cam(b) = mean_i T_cam_board_i(b) @ T_board_i_cam(b*) @ p_cam``, then projected with the
   perturbed intrinsics. ``Var(q) = (dq/db) Var(b) (dq/db)^T``; the reported figure is the
   worst-direction standard deviation ``sqrt(lambda_max(Var(q)))`` in pixels.

At infinity (the default) only the rotations act and the averaged vector is a direction.

What ``camoptics calibrate`` reports is :func:`covariance_with_model_error`: the covariance of
the estimate when the terms it held fixed and the shrinkage of its default prior are errors to
be counted, not facts (the held terms freed and the solve repeated under a weak prior; its
posterior covariance plus the squared shift to its solution). Without held terms or a tight
prior it is :func:`parameter_covariance` itself.

Everything depends only on primitives (a :class:`~camoptics.calibration.models.CameraModel`, per-view
``rvecs``/``tvecs``, object and image points, inlier masks); :func:`calibration_covariance`
adapts a solver's ``Calibration`` object.

References
----------
.. [1] D. Kogan, mrcal documentation, "Projection uncertainty" (uncertainty.html): propagating the
   input noise to the state vector, ``Var(b) = sigma^2 (J^T J)^-1`` for an unregularised solve,
   and "Projection uncertainty: mean-frames" (uncertainty-mean-frames.html), the mean over frames
   of ``T_cf(b) T_fc(b*) p`` and the worst-direction standard deviation.
.. [2] R. Hartley and A. Zisserman, *Multiple View Geometry*, 2nd ed., 2004, sec. 5.2.4
   (covariance of the estimated parameters, ``(J^T Sigma^-1 J)^-1``) and A5.1 (marginalisation).
.. [3] OpenCV ``cv::projectPoints`` (its Jacobian output: rvec, tvec, fx, fy, cx, cy, dist) and
   ``cv::Rodrigues`` (3x9 Jacobian of the rotation matrix).
.. [4] A. Tarantola, *Inverse Problem Theory*, SIAM, 2005, sec. 3.2: the posterior covariance
   ``(J^T C_d^-1 J + C_m^-1)^-1`` of a least-squares solve with a Gaussian prior (the
   regularised solves of :mod:`camoptics.calibration.solver`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration.models import CameraModel
from camoptics.core.batch import single_threaded_blas

__all__ = [
    "NAMED_POINTS",
    "ParameterCovariance",
    "calibration_covariance",
    "calibration_primitives",
    "covariance_with_model_error",
    "named_pixels",
    "parameter_covariance",
    "project_with_jacobians",
    "projection_covariance",
    "projection_uncertainty",
    "reprojection_jacobian",
    "true_projection_error",
    "uncertainty_grid",
    "uncertainty_summary",
]

#: The named image points reported everywhere, in this order.
NAMED_POINTS = ("center", "top_left", "top_right", "bottom_left", "bottom_right")


def named_pixels(image_size: tuple[int, int]) -> dict[str, NDArray[np.float64]]:
    """Pixel coordinates of the image centre ``((W-1)/2, (H-1)/2)`` and of the centres of the four
    corner pixels (top-left = (0, 0)), in pixels."""
    w, h = image_size
    return {
        "center": np.array([(w - 1) / 2.0, (h - 1) / 2.0]),
        "top_left": np.array([0.0, 0.0]),
        "top_right": np.array([w - 1.0, 0.0]),
        "bottom_left": np.array([0.0, h - 1.0]),
        "bottom_right": np.array([w - 1.0, h - 1.0]),
    }


# --------------------------------------------------------------------------------------------
# Projection with Jacobians


def project_with_jacobians(
    model: CameraModel, rvec: ArrayLike, tvec: ArrayLike, points: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Project points of a frame through ``T_cam_frame = (rvec, tvec)`` with analytic Jacobians.

    Parameters
    ----------
    model : CameraModel
        The camera (any lens model; its skew must be 0 for the pinhole models, as OpenCV's).
    rvec, tvec : array_like, shape (3,)
        Rodrigues vector (radians) and translation (metres) of ``T_cam_frame``.
    points : array_like, shape (N, 3)
        Points in the frame, metres.

    Returns
    -------
    q : ndarray, shape (N, 2)
        Pixels.
    dq_dintrinsics : ndarray, shape (N, 2, P)
        Derivatives with respect to ``model.params`` (``fx, fy, cx, cy, *dist``).
    dq_drvec, dq_dtvec : ndarray, shape (N, 2, 3)
        Derivatives with respect to the pose.

    Notes
    -----
    ``cv2.projectPoints`` returns the Jacobian columns (rvec 3, tvec 3, fx, fy, cx, cy, dist);
    ``cv2.fisheye.projectPoints`` returns (f 2, c 2, k 4, rvec 3, tvec 3, alpha 1) [3].
    """
    P = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    n = P.shape[0]
    if model.is_splined:
        q, d_int, dq_dp = splined_pixel_jacobians(model, P @ cv2.Rodrigues(r)[0].T + t)
        d_r = np.einsum("nij,njk->nik", dq_dp, rotate_jacobian(r, P))
        return q, d_int, d_r, dq_dp
    if model.is_fisheye:
        q, J = cast("tuple[NDArray[np.float64], NDArray[np.float64]]", cv2.fisheye.projectPoints(
            P[:, None, :], r, t, model.K, model.dist, alpha=model.skew / model.fx
        ))  # cast: OpenCV's stubs type arrays as MatLike, without the dtype
        J = J.reshape(n, 2, -1)
        d_int = J[:, :, 0:8]
        d_r, d_t = J[:, :, 8:11], J[:, :, 11:14]
    else:
        if model.skew != 0.0:
            raise ValueError(f"expected a pinhole model with zero skew, got skew {model.skew}")
        q, J = cast("tuple[NDArray[np.float64], NDArray[np.float64]]", cv2.projectPoints(P, r, t, model.K, model.dist))
        J = J.reshape(n, 2, -1)
        d_r, d_t = J[:, :, 0:3], J[:, :, 3:6]
        d_int = J[:, :, 6 : 6 + len(model.param_names)]
    return q.reshape(n, 2), d_int, d_r, d_t


def splined_pixel_jacobians(
    model: CameraModel, p_cam: ArrayLike, *, sparse: bool = False
) -> tuple[Any, ...]:
    """Pixels of camera-frame points through a splined model, with ``dq/dintrinsics`` and
    ``dq/dp_cam`` (N, 2, 3).

    ``dq/dintrinsics`` is dense (N, 2, P) over ``model.params``, or with ``sparse=True`` the
    pieces ``(dq_dcore (N, 2, 4), control indices (N, S), weights (N, S))``: ``dq_x`` depends on
    ``params[4 + 2 idx]`` with weight ``fx w`` and ``dq_y`` on ``params[5 + 2 idx]`` with ``fy w``
    (:func:`camoptics.calibration.splined.spline_correction`).
    """
    from camoptics.calibration.splined import SplineConfig, splined_project

    cfg = SplineConfig.parse(model.lens_model)
    p = np.asarray(p_cam, dtype=np.float64).reshape(-1, 3)
    g, dg_dp, idx, w = splined_project(p, model.dist, cfg, jac=True)
    f = np.array([model.fx, model.fy])
    q = g * f + np.array([model.cx, model.cy])
    dq_dp = dg_dp * f[None, :, None]
    core = np.zeros((p.shape[0], 2, 4))
    core[:, 0, 0], core[:, 1, 1] = g[:, 0], g[:, 1]
    core[:, 0, 2] = core[:, 1, 3] = 1.0
    if sparse:
        return q, (core, idx, w), dq_dp
    n = p.shape[0]
    d_int = np.zeros((n, 2, 4 + model.dist.size))
    d_int[:, :, :4] = core
    rows = np.arange(n)[:, None]
    np.add.at(d_int[:, 0, :], (rows, 4 + 2 * idx), model.fx * w)
    np.add.at(d_int[:, 1, :], (rows, 5 + 2 * idx), model.fy * w)
    return q, d_int, dq_dp


def rotate_jacobian(rvec: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``d (R(rvec) x) / d rvec``, shape (N, 3, 3), from ``cv2.Rodrigues``' 3x9 Jacobian."""
    _, jac = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))
    dR = jac.reshape(3, 3, 3)  # [k, a, b] = dR_ab / d r_k
    return np.einsum("kab,nb->nak", dR, x)


# --------------------------------------------------------------------------------------------
# Covariance of the state


def _check_views(
    rvecs: ArrayLike,
    tvecs: ArrayLike,
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    inlier_masks: Sequence[ArrayLike] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], list[Any], list[Any], list[Any]]:
    R = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(tvecs, dtype=np.float64).reshape(-1, 3)
    m = R.shape[0]
    if T.shape[0] != m or len(object_points) != m or len(image_points) != m:
        raise ValueError(
            f"expected one rvec, tvec, object-point and image-point array per view, got "
            f"{R.shape[0]}, {T.shape[0]}, {len(object_points)}, {len(image_points)}"
        )
    objs, imgs, masks = [], [], []
    for i in range(m):
        o = np.asarray(object_points[i], dtype=np.float64).reshape(-1, 3)
        q = np.asarray(image_points[i], dtype=np.float64).reshape(-1, 2)
        if o.shape[0] != q.shape[0]:
            raise ValueError(
                f"view {i}: expected as many image points as object points ({o.shape[0]}), "
                f"got {q.shape[0]}"
            )
        mk = np.ones(o.shape[0], bool) if inlier_masks is None else np.asarray(inlier_masks[i], bool)
        if mk.shape != (o.shape[0],):
            raise ValueError(f"view {i}: expected an inlier mask of shape ({o.shape[0]},), got {mk.shape}")
        objs.append(o)
        imgs.append(q)
        masks.append(mk)
    return R, T, objs, imgs, masks


def reprojection_jacobian(
    model: CameraModel,
    rvecs: ArrayLike,
    tvecs: ArrayLike,
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    inlier_masks: Sequence[ArrayLike] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Residuals and their Jacobian over the full state, inlier points only.

    Parameters
    ----------
    model : CameraModel
        Solved intrinsics.
    rvecs, tvecs : array_like, shape (M, 3)
        ``T_cam_board`` of each view (Rodrigues radians, metres).
    object_points : sequence of (N_i, 3) arrays
        Board points of each view, metres.
    image_points : sequence of (N_i, 2) arrays
        Observed pixels of each view.
    inlier_masks : sequence of (N_i,) bool arrays, optional
        Points the solve used (default all).

    Returns
    -------
    residuals : ndarray, shape (2 n,)
        ``projected - observed`` in pixels, ``(x, y)`` interleaved, for the n inlier points.
    J : ndarray, shape (2 n, P + 6 M)
        Columns: ``model.param_names``, then ``(rx, ry, rz, tx, ty, tz)`` of each view.
    """
    R, T, objs, imgs, masks = _check_views(rvecs, tvecs, object_points, image_points, inlier_masks)
    p = len(model.param_names)
    m = R.shape[0]
    n_total = sum(int(mk.sum()) for mk in masks)
    J = np.zeros((2 * n_total, p + 6 * m))
    res = np.zeros(2 * n_total)
    row = 0
    for i in range(m):
        o, q_obs = objs[i][masks[i]], imgs[i][masks[i]]
        if o.shape[0] == 0:
            continue
        q, d_int, d_r, d_t = project_with_jacobians(model, R[i], T[i], o)
        k = 2 * o.shape[0]
        res[row : row + k] = (q - q_obs).ravel()
        J[row : row + k, :p] = d_int.reshape(k, p)
        J[row : row + k, p + 6 * i : p + 6 * i + 3] = d_r.reshape(k, 3)
        J[row : row + k, p + 6 * i + 3 : p + 6 * i + 6] = d_t.reshape(k, 3)
        row += k
    return res, J


def _normal_matrix(
    model: CameraModel,
    rvecs: ArrayLike,
    tvecs: ArrayLike,
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    inlier_masks: Sequence[ArrayLike] | None,
    warp_bases: Sequence[ArrayLike] | None = None,
    warp_m: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], float, int]:
    """``J^T J`` over the full state (as :func:`reprojection_jacobian`, then the two board-warp
    parameters when ``warp_bases`` are given), the residual sum of squares (px^2) and the number
    of inlier points, accumulated view by view. The object points are warped by ``warp_m``
    (metres along each view's ``warp_bases``, :func:`camoptics.calibration.solver.warp_basis`)."""
    R, T, objs, imgs, masks = _check_views(rvecs, tvecs, object_points, image_points, inlier_masks)
    p = len(model.param_names)
    m = R.shape[0]
    nw = 0 if warp_bases is None else 2
    w = np.zeros(2) if warp_m is None else np.asarray(warp_m, dtype=np.float64).reshape(2)
    N = np.zeros((p + 6 * m + nw, p + 6 * m + nw))
    ssr = 0.0
    n_obs = 0
    for i in range(m):
        o, q_obs = objs[i][masks[i]], imgs[i][masks[i]]
        if o.shape[0] == 0:
            continue
        if warp_bases is not None or warp_m is not None:
            o = o.copy()
            if warp_bases is not None:
                basis = np.asarray(warp_bases[i], dtype=np.float64).reshape(-1, 2)[masks[i]]
                o[:, 2] += basis @ w
        q, d_int, d_r, d_t = project_with_jacobians(model, R[i], T[i], o)
        k = 2 * o.shape[0]
        Ji = d_int.reshape(k, p)
        Jp = np.concatenate([d_r, d_t], axis=2).reshape(k, 6)
        sl = slice(p + 6 * i, p + 6 * i + 6)
        N[:p, :p] += Ji.T @ Ji
        N[:p, sl] = Ji.T @ Jp
        N[sl, :p] = N[:p, sl].T
        N[sl, sl] = Jp.T @ Jp
        if nw:
            Rz = cv2.Rodrigues(R[i])[0][:, 2]
            Jw = (np.einsum("nij,j->ni", d_t, Rz)[:, :, None] * basis[:, None, :]).reshape(k, 2)
            sw = slice(p + 6 * m, p + 6 * m + 2)
            N[sw, sw] += Jw.T @ Jw
            N[:p, sw] += Ji.T @ Jw
            N[sw, :p] = N[:p, sw].T
            N[sl, sw] = Jp.T @ Jw
            N[sw, sl] = N[sl, sw].T
        r = q - q_obs
        ssr += float(np.sum(r * r))
        n_obs += o.shape[0]
    return N, ssr, n_obs


@dataclass(frozen=True, eq=False)
class ParameterCovariance:
    """The covariance of a single-camera calibration's full state.

    Attributes
    ----------
    model : CameraModel
        The solved camera.
    rvecs, tvecs : ndarray, shape (M, 3)
        Solved ``T_cam_board`` per view (Rodrigues radians, metres).
    covariance : ndarray, shape (P + 6 M, P + 6 M)
        ``Var(b)`` in the units of each parameter (pixels for fx, fy, cx, cy; unitless
        distortion; radians; metres). Rows and columns of fixed parameters are zero.
    param_names : tuple of str
        Names of the state entries (``fx`` ... then ``view0.rx`` ... ``view{M-1}.tz``).
    sigma_px : float
        Observation noise per coordinate, pixels (estimated from the residuals, or given).
    n_observations : int
        Number of inlier points (each gives 2 residuals).
    n_free : int
        Number of free parameters.
    rms_px : float
        RMS per point (2-D norm) of the inlier residuals, pixels.
    warp_std_m : ndarray (2,) or None
        1-sigma of the board warp (metres) when the solve estimated it (marginalised out of
        ``covariance``).
    """

    model: CameraModel
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]
    covariance: NDArray[np.float64]
    param_names: tuple[str, ...]
    sigma_px: float
    n_observations: int
    n_free: int
    rms_px: float
    warp_std_m: NDArray[np.float64] | None = None

    @property
    def n_intrinsics(self) -> int:
        """Number of intrinsic parameters (``len(model.param_names)``)."""
        return len(self.model.param_names)

    @property
    def intrinsics_covariance(self) -> NDArray[np.float64]:
        """(P, P) marginal covariance of the intrinsics: the block of the full inverse."""
        p = self.n_intrinsics
        return self.covariance[:p, :p].copy()

    @property
    def intrinsics_std(self) -> dict[str, float]:
        """1-sigma of each intrinsic parameter (pixels for fx, fy, cx, cy)."""
        s = np.sqrt(np.clip(np.diag(self.intrinsics_covariance), 0.0, None))
        return {name: float(v) for name, v in zip(self.model.param_names, s, strict=True)}

    def to_dict(self, *, full: bool = False) -> dict[str, Any]:
        """JSON-able form: the intrinsics' marginal covariance and figures; with ``full=True``
        also the model, the poses and the whole state covariance (inverse: :meth:`from_dict`)."""
        d: dict[str, Any] = {
            "param_names": list(self.model.param_names),
            "intrinsics_covariance": self.intrinsics_covariance.tolist(),
            "intrinsics_std": self.intrinsics_std,
            "sigma_px": self.sigma_px,
            "n_observations": self.n_observations,
            "n_free": self.n_free,
            "rms_px": self.rms_px,
        }
        if full:
            d.update(
                model=self.model.to_dict(),
                rvecs=self.rvecs.tolist(),
                tvecs=self.tvecs.tolist(),
                state_names=list(self.param_names),
                covariance=self.covariance.tolist(),
            )
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ParameterCovariance:
        """Rebuild from :meth:`to_dict` with ``full=True``."""
        missing = [k for k in ("model", "rvecs", "tvecs", "state_names", "covariance") if k not in d]
        if missing:
            raise ValueError(f"expected a full ParameterCovariance dict (to_dict(full=True)), missing {missing}")
        return cls(
            model=CameraModel.from_dict(d["model"]),
            rvecs=np.asarray(d["rvecs"], np.float64).reshape(-1, 3),
            tvecs=np.asarray(d["tvecs"], np.float64).reshape(-1, 3),
            covariance=np.asarray(d["covariance"], np.float64),
            param_names=tuple(d["state_names"]),
            sigma_px=float(d["sigma_px"]),
            n_observations=int(d["n_observations"]),
            n_free=int(d["n_free"]),
            rms_px=float(d["rms_px"]),
        )


def parameter_covariance(
    model: CameraModel,
    rvecs: ArrayLike,
    tvecs: ArrayLike,
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    inlier_masks: Sequence[ArrayLike] | None = None,
    *,
    sigma_px: float | None = None,
    fixed: Sequence[str] = (),
    fix_aspect_ratio: bool = False,
    dof_correction: bool = True,
    prior: Any = None,
    warp_bases: Sequence[ArrayLike] | None = None,
    warp_m: ArrayLike | None = None,
) -> ParameterCovariance:
    """Covariance of the full calibration state, ``sigma^2 (J^T J)^-1``.

    Parameters
    ----------
    model, rvecs, tvecs, object_points, image_points, inlier_masks
        As :func:`reprojection_jacobian`: the solution and the inlier observations it fits.
    sigma_px : float, optional
        Observation noise per coordinate, pixels. Default: estimated from the inlier residuals,
        ``sqrt(sum r^2 / (2 n - n_free))`` (``dof_correction=True``, the unbiased estimate) or
        ``sqrt(sum r^2 / (2 n))`` (mrcal's choice; ~3 % smaller on 13 views of 54 corners).
    fixed : sequence of str
        Intrinsic parameter names the solve held fixed (e.g. ``("k3",)`` for CALIB_FIX_K3); they
        get zero variance.
    fix_aspect_ratio : bool
        The solve kept ``fy / fx`` fixed (OpenCV's CALIB_FIX_ASPECT_RATIO): ``fy`` moves with
        ``fx`` (one parameter, ``fy = (fy/fx) fx``), so its variance is ``(fy/fx)^2 Var(fx)``.
    dof_correction : bool
        See ``sigma_px``.
    prior : camoptics.calibration.solver.Prior, optional
        The regularisation of the solve (a Gaussian prior ``L theta - b ~ N(0, I)`` on the
        intrinsics). The covariance is then the posterior one, ``(J^T J / sigma^2 + L^T L)^-1``
        [4]: it holds the spread of the estimate *and* the mean square of the bias the prior
        introduces (for lenses drawn from the prior), so a strong prior does not make the
        uncertainty dishonestly small. The noise estimate's degrees of freedom are ``2 n`` minus
        the effective number of parameters ``tr((J^T J + sigma^2 L^T L)^-1 J^T J)``.
    warp_bases : sequence of (N_i, 2) arrays, optional
        The solve also estimated the board warp (:func:`camoptics.calibration.solver.warp_basis` of each
        view's object points): it joins the state and is marginalised out of the result (its
        1-sigma goes to ``warp_std_m``).
    warp_m : array_like (2,), optional
        The solved warp, metres (applied to the object points).

    Returns
    -------
    ParameterCovariance

    Notes
    -----
    For residuals ``x(b, q_obs)`` with i.i.d. noise of variance ``sigma^2`` on each coordinate
    and ``dx/dq_obs = -I``, the linearised optimum moves by ``db = -(J^T J)^-1 J^T dq``, so
    ``Var(b) = sigma^2 (J^T J)^-1`` (mrcal, uncertainty.html, [1]; Hartley-Zisserman 5.2.4).
    The inverse is taken of the *whole* normal matrix with columns scaled to unit norm (for
    conditioning); the intrinsics' block of it is their marginal covariance. It runs with one BLAS
    thread (:func:`camoptics.core.batch.single_threaded_blas`): the matrices are small
    (a few hundred parameters), and OpenBLAS's threads spinning on a loaded machine made this
    call 10-100x slower (7 ms idle, 80-700 ms at a load of 5-10 in ``python -m benchmarks``).
    """
    with single_threaded_blas():
        return _parameter_covariance(
            model, rvecs, tvecs, object_points, image_points, inlier_masks, sigma_px=sigma_px,
            fixed=fixed, fix_aspect_ratio=fix_aspect_ratio, dof_correction=dof_correction,
            prior=prior, warp_bases=warp_bases, warp_m=warp_m,
        )


def _parameter_covariance(
    model: CameraModel,
    rvecs: ArrayLike,
    tvecs: ArrayLike,
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    inlier_masks: Sequence[ArrayLike] | None,
    *,
    sigma_px: float | None,
    fixed: Sequence[str],
    fix_aspect_ratio: bool,
    dof_correction: bool,
    prior: Any,
    warp_bases: Sequence[ArrayLike] | None,
    warp_m: ArrayLike | None,
) -> ParameterCovariance:
    names_int = list(model.param_names)
    unknown = [f for f in fixed if f not in names_int]
    if unknown:
        raise ValueError(f"fixed parameters must be among {names_int}, got {unknown}")
    N, ssr, n_obs = _normal_matrix(
        model, rvecs, tvecs, object_points, image_points, inlier_masks, warp_bases, warp_m
    )
    m = np.asarray(rvecs).reshape(-1, 3).shape[0]
    names = [*names_int, *(f"view{i}.{c}" for i in range(m) for c in ("rx", "ry", "rz", "tx", "ty", "tz"))]
    if warp_bases is not None:
        names += ["warp.x", "warp.y"]
    # the free parameters as a linear map from a reduced vector: full = E @ reduced
    keep = [i for i, nm in enumerate(names) if nm not in fixed and not (fix_aspect_ratio and nm == "fy")]
    E = np.zeros((len(names), len(keep)))
    E[keep, np.arange(len(keep))] = 1.0
    if fix_aspect_ratio:
        if "fx" in fixed or "fy" in fixed:
            raise ValueError(f"expected fx and fy free with fix_aspect_ratio, got fixed {list(fixed)}")
        E[names.index("fy"), keep.index(names.index("fx"))] = model.fy / model.fx
    Nf = E.T @ N @ E
    n_free = len(keep)
    n_res = 2 * n_obs
    if n_res <= n_free:
        raise ValueError(
            f"expected more residuals than free parameters ({n_free}), got {n_res} ({n_obs} inlier points)"
        )
    # the prior's information L^T L on the intrinsics, in the reduced coordinates
    Pr = np.zeros_like(N)
    if prior is not None and np.asarray(prior.L).size:
        L = np.asarray(prior.L, dtype=np.float64)
        Pr[: len(names_int), : len(names_int)] = L.T @ L
    Prf = E.T @ Pr @ E
    given_sigma = sigma_px is not None
    if sigma_px is None:  # not given_sigma
        denom = n_res - n_free if dof_correction else n_res
        sigma_px = math.sqrt(ssr / denom)
    for _ in range(1 if given_sigma or not np.any(Prf) or not dof_correction else 4):
        A = Nf + sigma_px**2 * Prf
        scale = np.sqrt(np.diag(A))
        if np.any(scale == 0):
            bad = [names[keep[i]] for i in np.flatnonzero(scale == 0)]
            raise ValueError(f"expected every free parameter to affect the residuals, got none for {bad}")
        Ns = A / scale[:, None] / scale[None, :]
        # eigen-decomposition of the column-scaled normal matrix J^T J (block-arrow: built view by
        # view, so a long video never materialises the (2n, P + 6M) Jacobian)
        w, V = np.linalg.eigh(Ns)
        if w[0] <= w[-1] * 1e-14:
            raise ValueError(
                f"expected a Jacobian of full rank {n_free}, got condition number "
                f"{math.sqrt(w[-1] / max(w[0], 1e-300)):.3g} (a parameter the data does not constrain; "
                "fix it, regularise it or add views)"
            )
        inv = (V / w) @ V.T
        inv = inv / scale[:, None] / scale[None, :]
        if given_sigma or not np.any(Prf) or not dof_correction:
            break
        # effective number of parameters (the trace of the hat matrix) for the noise estimate
        edf = float(np.sum(inv * Nf))
        sigma_new = math.sqrt(ssr / max(n_res - edf, 1.0))
        if abs(sigma_new - sigma_px) <= 1e-9 * sigma_px:
            break
        sigma_px = sigma_new
    cov = sigma_px**2 * (E @ inv @ E.T)
    warp_std = None
    if warp_bases is not None:
        warp_std = np.sqrt(np.clip(np.diag(cov)[-2:], 0.0, None))
        cov = cov[:-2, :-2]
        names = names[:-2]
    rms = math.sqrt(ssr / max(n_obs, 1))
    return ParameterCovariance(
        model=model,
        rvecs=np.asarray(rvecs, dtype=np.float64).reshape(-1, 3).copy(),
        tvecs=np.asarray(tvecs, dtype=np.float64).reshape(-1, 3).copy(),
        covariance=cov,
        param_names=tuple(names),
        sigma_px=float(sigma_px),
        n_observations=n_obs,
        n_free=n_free,
        rms_px=rms,
        warp_std_m=warp_std,
    )


# --------------------------------------------------------------------------------------------
# Projection uncertainty


def _points_cam(model: CameraModel, pixels: NDArray[np.float64], distance: float) -> NDArray[np.float64]:
    v = model.unproject(pixels)
    return v if math.isinf(distance) else v * distance


def _dq_db(
    cov: ParameterCovariance, pixels: NDArray[np.float64], distance: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient ``dq/db`` (n, 2, len(b)) of the mean-frames projection of the points seen at
    ``pixels``; rows of invalid pixels are NaN. Returns (dq_db, valid)."""
    model = cov.model
    p_int = cov.n_intrinsics
    m = cov.rvecs.shape[0]
    pc = _points_cam(model, pixels, distance)
    valid = np.all(np.isfinite(pc), axis=-1)
    n = pixels.shape[0]
    out = np.full((n, 2, p_int + 6 * m), np.nan)
    if not np.any(valid):
        return out, valid
    p = pc[valid]
    # intrinsics and dq/dp_cam: project p_cam itself with the identity pose (dq/dtvec = dq/dp)
    _, d_int, _, dq_dp = project_with_jacobians(model, np.zeros(3), np.zeros(3), p)
    A = np.zeros((p.shape[0], 2, p_int + 6 * m))
    A[:, :, :p_int] = d_int
    at_inf = math.isinf(distance)
    for i in range(m):
        Ri, _ = cv2.Rodrigues(cov.rvecs[i])
        # point in board frame i, through the *solved* pose: x_i = R_i^T (p - t_i) (at infinity a
        # direction, rotation only); p_cam(b) = mean_i (R_i(b) x_i + t_i(b))
        x = p @ Ri if at_inf else (p - cov.tvecs[i]) @ Ri
        dp_dr = rotate_jacobian(cov.rvecs[i], x) / m
        A[:, :, p_int + 6 * i : p_int + 6 * i + 3] = np.einsum("nij,njk->nik", dq_dp, dp_dr)
        if not at_inf:
            A[:, :, p_int + 6 * i + 3 : p_int + 6 * i + 6] = dq_dp / m
    out[valid] = A
    return out, valid


def projection_covariance(
    cov: ParameterCovariance, pixels: ArrayLike, *, distance: float = math.inf
) -> NDArray[np.float64]:
    """2x2 covariance (pixels^2) of projecting the points seen at ``pixels``.

    Parameters
    ----------
    cov : ParameterCovariance
        The calibration's state covariance.
    pixels : array_like, shape (..., 2)
        Where the points are seen with the solved model.
    distance : float
        Distance of the points along their rays, metres; ``inf`` (default) for directions.

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``Var(q) = (dq/db) Var(b) (dq/db)^T``; NaN outside the model's valid region.
    """
    px = np.asarray(pixels, dtype=np.float64)
    if px.ndim == 0 or px.shape[-1] != 2:
        raise ValueError(f"pixels must have shape (..., 2), got {px.shape}")
    if not distance > 0:
        raise ValueError(f"distance must be > 0 metres (inf for directions), got {distance}")
    flat = px.reshape(-1, 2)
    A, _ = _dq_db(cov, flat, float(distance))
    n, _, p = A.shape
    B = (A.reshape(2 * n, p) @ cov.covariance).reshape(n, 2, p)  # BLAS for the big product
    V = np.einsum("nip,njp->nij", B, A)
    return V.reshape(*px.shape[:-1], 2, 2)


def projection_uncertainty(
    cov: ParameterCovariance, pixels: ArrayLike, *, distance: float = math.inf
) -> NDArray[np.float64]:
    """Worst-direction 1-sigma projection error in pixels at ``pixels`` (mrcal's
    ``what='worstdirection-stdev'``): ``sqrt`` of the largest eigenvalue of
    :func:`projection_covariance`. Shape ``pixels.shape[:-1]``; NaN outside the valid region.

    Examples
    --------
    See :func:`uncertainty_summary`.
    """
    V = projection_covariance(cov, pixels, distance=distance)
    a, b, c = V[..., 0, 0], V[..., 0, 1], V[..., 1, 1]
    lam = 0.5 * (a + c) + np.sqrt(np.maximum(0.25 * (a - c) ** 2 + b * b, 0.0))
    return np.sqrt(np.maximum(lam, 0.0))


def uncertainty_grid(
    cov: ParameterCovariance, shape: tuple[int, int] = (16, 12), *, distance: float = math.inf
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Projection uncertainty on a regular grid spanning the image's corner pixel centres.

    Parameters
    ----------
    shape : (nx, ny)
        Grid points along x and y (default 16 x 12).

    Returns
    -------
    xs : ndarray, shape (nx,)
    ys : ndarray, shape (ny,)
    sigma : ndarray, shape (ny, nx)
        Worst-direction 1-sigma, pixels.
    """
    nx, ny = shape
    if nx < 2 or ny < 2:
        raise ValueError(f"expected a grid of at least 2x2 points, got {nx}x{ny}")
    w, h = cov.model.image_size
    xs = np.linspace(0.0, w - 1.0, nx)
    ys = np.linspace(0.0, h - 1.0, ny)
    X, Y = np.meshgrid(xs, ys)
    sig = projection_uncertainty(cov, np.stack([X, Y], -1), distance=distance)
    return xs, ys, sig


def _num(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def uncertainty_summary(
    cov: ParameterCovariance, *, distance: float = math.inf, grid: tuple[int, int] = (16, 12)
) -> dict[str, Any]:
    """The ``projection_uncertainty_px`` object of ``camoptics calibrate --json``.

    Returns
    -------
    dict
        ``{"center", "top_left", "top_right", "bottom_left", "bottom_right": float px,
        "grid": [[x, y, sigma], ...] (16 x 12 points, row by row)}``; worst-direction 1-sigma in
        pixels at ``distance`` (default infinity); ``None`` where a pixel is outside the valid
        region.

    Examples
    --------
    >>> # summary["projection_uncertainty_px"] = uncertainty_summary(calibration_covariance(cal, obs))
    """
    named = named_pixels(cov.model.image_size)
    sig = projection_uncertainty(cov, np.stack(list(named.values())), distance=distance)
    out: dict[str, Any] = {k: _num(s) for k, s in zip(named, sig, strict=True)}
    xs, ys, g = uncertainty_grid(cov, grid, distance=distance)
    out["grid"] = [[float(x), float(y), _num(g[j, i])] for j, y in enumerate(ys) for i, x in enumerate(xs)]
    return out


# --------------------------------------------------------------------------------------------
# Ground truth for checks


def true_projection_error(
    model_true: CameraModel,
    rvecs_true: ArrayLike,
    tvecs_true: ArrayLike,
    model_est: CameraModel,
    rvecs_est: ArrayLike,
    tvecs_est: ArrayLike,
    pixels: ArrayLike,
    *,
    distance: float = math.inf,
) -> NDArray[np.float64]:
    """The error the uncertainty predicts, with ground truth: the point seen at ``pixels`` by the
    true camera is mapped through the true poses into every board frame, back through the
    estimated poses (mean over boards) and projected with the estimated intrinsics.

    Returns
    -------
    ndarray, shape (..., 2)
        ``q_est - pixels`` in pixels.
    """
    px = np.asarray(pixels, dtype=np.float64)
    flat = px.reshape(-1, 2)
    p = _points_cam(model_true, flat, float(distance))
    Rt = np.asarray(rvecs_true, dtype=np.float64).reshape(-1, 3)
    Tt = np.asarray(tvecs_true, dtype=np.float64).reshape(-1, 3)
    Re = np.asarray(rvecs_est, dtype=np.float64).reshape(-1, 3)
    Te = np.asarray(tvecs_est, dtype=np.float64).reshape(-1, 3)
    at_inf = math.isinf(distance)
    acc = np.zeros_like(p)
    for i in range(Rt.shape[0]):
        R_t = cv2.Rodrigues(Rt[i])[0]
        R_e = cv2.Rodrigues(Re[i])[0]
        x = p @ R_t if at_inf else (p - Tt[i]) @ R_t
        acc += x @ R_e.T if at_inf else x @ R_e.T + Te[i]
    q = model_est.project(acc / Rt.shape[0])
    return (q - flat).reshape(px.shape)


# --------------------------------------------------------------------------------------------
# Adapter for a solver's Calibration


def calibration_covariance(calibration: Any, observations: Sequence[Any], **options: Any) -> ParameterCovariance:
    """:func:`parameter_covariance` of a ``Calibration`` from :func:`camoptics.calibration.intrinsics.calibrate`.

    Parameters
    ----------
    calibration : Calibration
        Its ``model``, ``T_cam_board`` (4x4, metres), ``view_names``, ``inliers`` and
        ``param_names`` (the estimated intrinsics; the others were held fixed) are used.
    observations : sequence of Detection
        The observations given to ``calibrate``, in the same order (matched to the used views
        by ``name``, in order).
    **options
        Passed to :func:`parameter_covariance` (``sigma_px``, ``dof_correction``).

    Notes
    -----
    A solve with ``fix_aspect_ratio`` (``fy`` absent from ``param_names``) is modelled with
    ``fy`` tied to ``fx``.
    """
    model, rvecs, tvecs, objs, imgs, masks = calibration_primitives(calibration, observations)
    fixed = [n for n in model.param_names if n not in calibration.param_names and n != "fy"]
    options.setdefault("fixed", fixed)
    options.setdefault("fix_aspect_ratio", "fy" not in calibration.param_names)
    prior_spec = getattr(calibration, "prior", None)
    if prior_spec is not None and "prior" not in options:
        from camoptics.calibration.solver import distortion_prior

        options["prior"] = distortion_prior(model, **prior_spec)
    warp = getattr(calibration, "board_warp_m", None)
    if warp is not None and "warp_bases" not in options:
        from camoptics.calibration.solver import warp_basis

        ext = calibration.board_extent_m
        options["warp_bases"] = [warp_basis(o, ext) for o in objs]
        options["warp_m"] = np.asarray(warp, dtype=np.float64)
    return parameter_covariance(model, rvecs, tvecs, objs, imgs, masks, **options)


def calibration_primitives(
    calibration: Any, observations: Sequence[Any]
) -> tuple[CameraModel, NDArray[np.float64], NDArray[np.float64], list[Any], list[Any], list[Any]]:
    """``(model, rvecs, tvecs, object_points, image_points, inlier_masks)`` of a ``Calibration``
    and the observations it was solved from (matched by view name)."""
    # the used views are the observations in order with some skipped: match names in order, so
    # that two files of the same name in different folders still pair up correctly
    obs = list(observations)
    used, k = [], 0
    for name in calibration.view_names:
        while k < len(obs) and obs[k].name != name:
            k += 1
        if k == len(obs):
            raise ValueError(
                f"expected the observations the calibration was solved from, in order; view {name!r} not found"
            )
        used.append(obs[k])
        k += 1
    for o, m in zip(used, calibration.inliers, strict=True):
        if len(o.image_points) != len(m):
            raise ValueError(
                f"view {o.name}: expected {len(m)} points as in the calibration, got {len(o.image_points)}"
            )
    T = np.asarray(calibration.T_cam_board, dtype=np.float64).reshape(-1, 4, 4)
    rvecs: NDArray[np.float64] = np.stack([np.asarray(cv2.Rodrigues(t[:3, :3])[0], np.float64).ravel() for t in T])
    tvecs = T[:, :3, 3].copy()
    objs = [np.asarray(o.object_points, np.float64) for o in used]
    imgs = [np.asarray(o.image_points, np.float64) for o in used]
    masks = [np.asarray(m, bool) for m in calibration.inliers]
    return calibration.model, rvecs, tvecs, objs, imgs, masks


# --------------------------------------------------------------------------------------------
# The reported uncertainty: held terms and the estimate's own prior included


def covariance_with_model_error(
    calibration: Any,
    observations: Sequence[Any],
    *,
    prior_sigma: float | None = None,
    dof_correction: bool = True,
) -> tuple[ParameterCovariance, dict[str, Any]]:
    """The covariance behind the reported projection uncertainty: the spread of the estimate
    *and* the error of what the solve held or shrank.

    A calibration's estimate may hold terms at fixed values (``k3`` of ``opencv4``, terms fixed
    because the distortion folded) or shrink them with a tight prior
    (:data:`camoptics.calibration.solver.DISTORTION_PRIOR_SIGMA`, the default: it predicts best where
    the data end). Its own covariance then treats the held terms as exact and the tight prior
    as the truth about lenses. Here every held term is freed and the calibration is re-solved
    under a weakly informative prior (each coefficient ``~ N(0, prior_sigma^2)``, default
    :data:`camoptics.calibration.solver.UNCERTAINTY_PRIOR_SIGMA`; no prior when the calibration had
    none), from the reported solution and on its inliers. With ``b_u`` and ``C_u`` that solve's
    state and posterior covariance and ``b`` the reported state, the returned covariance is

        C = C_u + (b_u - b) (b_u - b)^T,

    the mean square error of the reported state if the truth is distributed as the weak
    posterior says (Tarantola 2005, 3.2; the second term is the squared bias the held values or
    the tight prior introduce). Projected, ``Var(q) = G C G^T`` is the posterior variance plus
    the squared shift of the projection between the two solutions. When nothing is held and
    the prior is not tighter than ``prior_sigma`` (or there is no prior), or for the splined
    model (whose prior is part of the model), it is the calibration's own covariance.

    Parameters
    ----------
    calibration : Calibration
        From :func:`camoptics.calibration.intrinsics.calibrate`.
    observations : sequence of Detection
        The observations it was solved from.
    prior_sigma : float, optional
        1-sigma of each distortion coefficient in the weak prior.
    dof_correction : bool
        As :func:`parameter_covariance`.

    Returns
    -------
    cov : ParameterCovariance
        Over the calibration's model with every held term present (``opencv4`` becomes ``opencv5``
        with ``k3 = 0``: the same projection), the poses of the reported solution.
    info : dict
        ``method`` (one sentence), ``held_terms`` (names), ``prior_sigma`` (or None),
        ``estimate_prior_sigma`` (the calibration's, or None) and ``shift_px`` (how far the
        projection moves from the reported to the freed solution at the named points,
        mean-frames at infinity).
    """
    from camoptics.calibration.solver import (
        SPLINE_UNCERTAINTY_FACTOR,
        UNCERTAINTY_PRIOR_SIGMA,
        Prior,
        distortion_prior,
        refine,
        warp_basis,
    )

    own = calibration_covariance(calibration, observations, dof_correction=dof_correction)
    spec = getattr(calibration, "prior", None)
    s_e = None if spec is None else spec.get("coefficient_sigma")
    info: dict[str, Any] = {"held_terms": [], "prior_sigma": None, "shift_px": None, "estimate_prior_sigma": s_e}
    model = calibration.model
    splined = model.is_splined and spec is not None
    if model.lens_model == "opencv4":  # opencv5 with k3 held at 0 (the same projection)
        full, held = model.with_dist(np.r_[model.dist, 0.0], "opencv5"), ["k3"]
    else:
        full = model
        held = [] if model.is_splined else [n for n in model.coefficient_names if n not in calibration.param_names]
    s_u = float(UNCERTAINTY_PRIOR_SIGMA if prior_sigma is None else prior_sigma)
    tight = spec is not None and s_e is not None and float(s_e) * float(spec.get("scale", 1.0)) < s_u
    if not held and not tight and not splined:
        info["method"] = ("the posterior covariance (corner noise and the prior)" if spec is not None
                          else "sigma^2 (J^T J)^-1 (corner noise; nothing held, no prior)")  # fmt: skip
        return own, info
    _, rv, tv, objs, imgs, masks = calibration_primitives(calibration, observations)
    fix_aspect = "fy" not in calibration.param_names
    free = [n for n in full.param_names if not (fix_aspect and n == "fy")]
    prior: Prior | None
    if splined:
        assert spec is not None  # splined: the model has a prior spec
        # the spline's smoothness prior loosened SPLINE_UNCERTAINTY_FACTOR times, same centre
        prior = distortion_prior(
            full, spline_sigma=float(spec["spline_sigma"]) * SPLINE_UNCERTAINTY_FACTOR,
            spline_curvature_sigma=float(spec["spline_curvature_sigma"]) * SPLINE_UNCERTAINTY_FACTOR,
            spline_center=spec.get("spline_center"), spline_center_from=spec.get("spline_center_from"),
            center_fraction=float(spec["center_fraction"]), scale=float(spec.get("scale", 1.0)),
        )  # fmt: skip
        if spec.get("spline_center_fit"):
            prior = _with_uncertain_center(prior, full, spec, rv, tv, objs, imgs, masks, s_u)
    else:
        prior = distortion_prior(full, coefficient_sigma=s_u) if spec is not None else None
    warp_m = getattr(calibration, "board_warp_m", None)
    ext: Any = getattr(calibration, "board_extent_m", None)
    o_in = [o[m] for o, m in zip(objs, masks, strict=True)]
    q_in = [q[m] for q, m in zip(imgs, masks, strict=True)]
    resid = np.concatenate([np.asarray(r)[np.asarray(m, bool)].ravel()
                            for r, m in zip(calibration.residuals_px, calibration.inliers, strict=True)])  # fmt: skip
    sigma = max(1.4826 * float(np.median(np.abs(resid))), 1e-3)
    r = refine(full, rv, tv, o_in, q_in, free=free, fix_aspect_ratio=fix_aspect, prior=prior, sigma_px=sigma,
               warp=warp_m is not None, warp_m=warp_m, extent=ext)  # fmt: skip
    cu = parameter_covariance(
        r.model, r.rvecs, r.tvecs, objs, imgs, masks, fix_aspect_ratio=fix_aspect, dof_correction=dof_correction,
        prior=prior, warp_bases=None if warp_m is None else [warp_basis(o, ext) for o in objs],
        warp_m=None if warp_m is None else r.warp_m,
    )  # fmt: skip
    poses = np.concatenate([r.rvecs - rv, r.tvecs - tv], axis=1).ravel()
    delta = np.concatenate([r.model.params - full.params, poses])
    C = cu.covariance + np.outer(delta, delta)
    pts = np.stack(list(named_pixels(full.image_size).values()))
    shift = np.linalg.norm(true_projection_error(full, rv, tv, r.model, r.rvecs, r.tvecs, pts), axis=-1)
    info.update(
        held_terms=list(held),
        prior_sigma=None if splined else s_u if prior is not None else None,
        shift_px={k: _num(v) for k, v in zip(NAMED_POINTS, shift, strict=True)},
        method=(
            f"the spline's smoothness prior loosened {SPLINE_UNCERTAINTY_FACTOR:g}x"
            + (" about an uncertain centre (the initial fit's covariance)"
               if (spec or {}).get("spline_center_fit") else "")
            + ": its posterior plus the squared shift to it" if splined else
            (", ".join(held) + " held at " + ", ".join(f"{full.params[full.param_names.index(n)]:g}" for n in held)
             + " freed" + ("" if prior is None else " and the prior's shrinkage" if tight else "") if held
             else "the prior's shrinkage")
            + (f": the posterior under N(0, {s_u:g}^2) per coefficient" if prior is not None else ": their covariance")
            + " plus the squared shift to it"
        ),
    )
    out = ParameterCovariance(model=full, rvecs=np.asarray(rv, float), tvecs=np.asarray(tv, float), covariance=C,
                              param_names=cu.param_names,
                              sigma_px=cu.sigma_px, n_observations=cu.n_observations, n_free=cu.n_free,
                              rms_px=own.rms_px)  # fmt: skip
    return out, info


def _with_uncertain_center(
    prior: Any,
    model: CameraModel,
    spec: dict[str, Any],
    rvecs: NDArray[np.float64],
    tvecs: NDArray[np.float64],
    objs: Sequence[NDArray[np.float64]],
    imgs: Sequence[NDArray[np.float64]],
    masks: Sequence[NDArray[np.bool_]],
    coefficient_sigma: float,
) -> Any:
    """The splined model's prior with its centre's own error added to the prior covariance.

    The centre ``c0`` of the spline's prior is the control grid that reproduces a parametric fit
    of the same data (``spec["spline_center_fit"]``, :func:`camoptics.calibration.splined.fit_to_model`),
    an estimate, not a known lens: treating it as exact makes the reported uncertainty of a stiff
    prior as small as the prior wherever that fit is wrong. Here ``Var(c0) = J C J^T``, with ``C``
    the parametric fit's intrinsics covariance on the same inliers (weak prior ``N(0, s^2)`` per
    coefficient for the pinhole family, as the reported uncertainty of those models) and ``J`` the
    derivative of the control grid with respect to its parameters (finite differences; the fit is
    linear in the projected pixels), and the spline block's prior covariance becomes
    ``(L^T L)^-1 + Var(c0)`` (the sum of two independent Gaussian errors).
    """
    from camoptics.calibration.solver import Prior, distortion_prior
    from camoptics.calibration.splined import SplineConfig, fit_to_model

    fit = spec["spline_center_fit"]
    th = np.asarray(fit["params"], dtype=np.float64)
    K = np.array([[th[0], 0.0, th[2]], [0.0, th[1], th[3]], [0.0, 0.0, 1.0]])
    base = CameraModel(model.image_size, K, th[4:], str(fit["lens_model"]))
    cfg = SplineConfig.parse(model.lens_model)
    max_angle = None if fit.get("max_angle_rad") is None else float(fit["max_angle_rad"])
    base_prior = None if base.is_fisheye else distortion_prior(base, coefficient_sigma=coefficient_sigma)
    cb = parameter_covariance(base, rvecs, tvecs, objs, imgs, masks, prior=base_prior)
    P = len(base.param_names)
    C = cb.covariance[:P, :P]
    c0 = fit_to_model(base, cfg, max_angle=max_angle).dist
    J = np.zeros((c0.size, P))
    for j in range(P):
        h = 1e-6 * max(1.0, abs(float(base.params[j])))
        p = base.params.copy()
        p[j] += h
        J[:, j] = (fit_to_model(base.with_params(p), cfg, max_angle=max_angle).dist - c0) / h
    L = np.asarray(prior.L, dtype=np.float64)
    spline_rows = np.any(L[:, 4:] != 0, axis=1)
    Ls = L[spline_rows][:, 4:]
    cov_prior = np.linalg.inv(Ls.T @ Ls) + J @ C @ J.T
    cov_prior = 0.5 * (cov_prior + cov_prior.T)
    Lnew = np.linalg.cholesky(np.linalg.inv(cov_prior)).T  # Lnew^T Lnew = cov_prior^-1
    center = np.asarray(spec["spline_center"], dtype=np.float64).ravel()
    rows = np.zeros((Lnew.shape[0], L.shape[1]))
    rows[:, 4:] = Lnew
    return Prior(np.concatenate([L[~spline_rows], rows]),
                 np.concatenate([np.asarray(prior.b)[~spline_rows], Lnew @ center]), dict(prior.spec))
