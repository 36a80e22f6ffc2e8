"""Is the lens model right for the lens? Model-error detection for a single-camera calibration.

The projection uncertainty (:mod:`camoptics.calibration.uncertainty`) is honest only if the lens model can
describe the lens: it propagates corner *noise*, never *model error*. :func:`check_model`
collects the evidence that the model is too simple (or too rich) and gives a verdict,
``"adequate"``, ``"too_simple"`` or ``"overfit"``:

1. **Held terms** (:func:`held_terms`). Terms the solve kept fixed (``k3`` of ``opencv4``, the
   higher terms fixed automatically for a small board or a degenerate fit) get zero variance in
   the uncertainty. Here each is freed at the solution: one Gauss-Newton step over the whole
   state gives the value the data asks for and its 1-sigma, and the step's effect on the
   projection at the image centre and corners (the model error the held value hides) is
   compared with the projection uncertainty. The variance is the larger of the usual
   ``sigma^2 (J^T J)^-1`` and the cluster-robust sandwich over views (Liang and Zeger 1986 [2]_):
   corner errors of one view are correlated, and the sandwich lets them be.
2. **Cross-validated gain of a richer model** (:func:`heldout_errors`). K-fold over views: each
   fold is calibrated without its views, the held-out views' poses are fitted with the fold's
   intrinsics, and their reprojection error is scored. A richer model that predicts unseen views
   better (paired over views) means the current one is too simple; a simpler one that predicts
   them better means the current one overfits. RMS on the calibration data itself always drops
   with more terms and says nothing.
3. **Half-vs-half cross-validation against the predicted uncertainty**
   (:func:`camoptics.calibration.crossval.cross_validate_calibration`): where the data is, two disjoint
   halves of the views should differ by about their predicted 1-sigma; much more means model
   error.
4. **Structured residuals** (:func:`residual_structure`): the mean radial and tangential
   residual in rings of image radius and in sectors of direction around the principal point,
   with cluster-robust standard errors. A lens model that cannot follow the lens leaves a
   pattern that depends on the radius.

The verdict: ``too_simple`` when a held term lies more than 3 sigma from its held value *and*
freeing it moves the projection by more than its uncertainty somewhere, when the richer model
predicts held-out views better by more than 5 % in mean square at more than 3 standard errors,
or when the halves differ more than 3x their predicted 1-sigma where the data is; ``overfit``
when the simpler model predicts held-out views better at more than 3 standard errors; otherwise
``adequate``. A held term the data cannot pin down, and a significant residual pattern (p <
1e-6), are reported as *risks*. The approach is mrcal's (cross-validation, not RMS, judges a lens
model [1]_); the K-fold scoring follows Hastie et al. [3]_ and the Gauss-Newton step of a freed
term Hartley and Zisserman [4]_. Measured (``z`` of the held k3, half-vs-half ratio; measured
before the solve was regularised by default: the ChArUco row is ``--no-regularize``, which fixes
k3 for their small boards; with the default prior k3 is free there and nothing is held):

=========================================  ==========  ================  ===================
set                                        model       evidence          verdict
=========================================  ==========  ================  ===================
renders of a k3 = 0.25 lens, 5 seeds       opencv4     z 5.5-25          too_simple
the same renders                           opencv5     ratio 0.2-0.5     adequate
left*.jpg, right*.jpg (default corners)    opencv5     ratio 0.17, 1.9   adequate
left*.jpg, tutorial corners                opencv4     z 1.2             adequate, k3 risk
dyfcalid fisheye set                       fisheye     ratio 1.4         adequate
the same set                               opencv5     ratio 9.6         too_simple
ChArUco videos cam_0..cam_3 (k3 held)      opencv5     z 0.2-2.3         adequate, k3 risk
=========================================  ==========  ================  ===================

References
----------
.. [1] D. Kogan, mrcal documentation, "Tour of mrcal: choosing a lens model", "Cross-validation"
   and ``mrcal-show-residuals --radial``: residual patterns and cross-validation differences as
   the evidence of model error.
.. [2] K.-Y. Liang and S. L. Zeger, "Longitudinal data analysis using generalized linear
   models", Biometrika 73(1), 1986 (the cluster-robust "sandwich" covariance), with the
   small-sample factor of A. C. Cameron and D. L. Miller, "A practitioner's guide to
   cluster-robust inference", J. Human Resources 50(2), 2015, section IV.
.. [3] T. Hastie, R. Tibshirani, J. Friedman, *The Elements of Statistical Learning*, 2nd ed.,
   2009, section 7.10 (K-fold cross-validation; the folds must be independent units, here
   views).
.. [4] R. Hartley and A. Zisserman, *Multiple View Geometry*, 2nd ed., 2004, A6.2 (the
   Gauss-Newton step) and 5.2.4 (covariance of the estimate).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from itertools import pairwise
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.distortion import LENS_MODELS
from camoptics.calibration.models import CameraModel
from camoptics.calibration.uncertainty import (
    NAMED_POINTS,
    ParameterCovariance,
    calibration_primitives,
    named_pixels,
    projection_uncertainty,
    reprojection_jacobian,
    true_projection_error,
)

__all__ = [
    "RICHER",
    "SIMPLER",
    "FoldSolver",
    "HeldTerm",
    "ModelCheck",
    "check_model",
    "fit_view_pose",
    "held_terms",
    "heldout_errors",
    "residual_structure",
]

#: The next richer lens model of each (its cross-validated gain is part of the check).
RICHER: dict[str, str | None] = {
    "opencv4": "opencv5", "opencv5": "opencv8", "opencv8": "opencv12", "opencv12": "opencv14",
    "opencv14": None, "fisheye": None,
}  # fmt: skip
#: The next simpler lens model of each (a better cross-validated score means overfitting).
SIMPLER: dict[str, str | None] = {
    "opencv4": None, "opencv5": "opencv4", "opencv8": "opencv5", "opencv12": "opencv8",
    "opencv14": "opencv12", "fisheye": None,
}  # fmt: skip


def _num(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


# --------------------------------------------------------------------------------------------
# 1. Held terms


@dataclass(frozen=True)
class HeldTerm:
    """A term the solve kept fixed, freed at the solution.

    Attributes
    ----------
    name : str
        Coefficient name (``k3``, ...).
    held_at : float
        The value it was kept at.
    estimate : float
        The value the data asks for (one Gauss-Newton step from the solution, every other
        parameter and pose free as well).
    sigma : float
        Its 1-sigma with every held term free (the larger of the i.i.d. and the cluster-robust
        estimate).
    """

    name: str
    held_at: float
    estimate: float
    sigma: float

    @property
    def z(self) -> float:
        """``|estimate - held_at| / sigma``: how many sigmas the data puts it from the held value."""
        return abs(self.estimate - self.held_at) / self.sigma if self.sigma > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        """The fields and ``z`` as a JSON-able dict."""
        return {"name": self.name, "held_at": self.held_at, "estimate": self.estimate,
                "sigma": self.sigma, "z": _num(self.z)}  # fmt: skip


@dataclass(frozen=True)
class HeldTermsReport:
    """Result of :func:`held_terms`.

    Attributes
    ----------
    terms : tuple of HeldTerm
    shift_px : dict
        How far the projection at the named points moves when the held terms take the values the
        data asks for (mean-frames, at infinity), pixels; the model error the held values hide.
    uncertainty_free_px : dict
        The projection uncertainty at the named points with the held terms free (1-sigma, worst
        direction, pixels): the uncertainty that gives the held terms the variance of the data.
    grid : list of [x, y, shift_px, uncertainty_free_px]
        The same on a grid over the image (None where a model has no ray).
    """

    terms: tuple[HeldTerm, ...]
    shift_px: dict[str, float | None]
    uncertainty_free_px: dict[str, float | None]
    grid: list[list[float | None]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"terms": [t.to_dict() for t in self.terms], "shift_px": self.shift_px,
                "uncertainty_free_px": self.uncertainty_free_px, "grid": self.grid}  # fmt: skip


def _held_names(calibration: Any) -> tuple[CameraModel, list[str]]:
    """The model with every held term present, and the names of the held terms."""
    model = calibration.model
    if model.lens_model == "opencv4":  # opencv5 with k3 held at 0
        return model.with_dist(np.r_[model.dist, 0.0], "opencv5"), ["k3"]
    held = [n for n in model.coefficient_names if n not in calibration.param_names]
    return model, held


def held_terms(
    calibration: Any, observations: Sequence[Any], *, grid: tuple[int, int] = (16, 12)
) -> HeldTermsReport | None:
    """Free the terms a calibration held fixed and see what the data says about them.

    Parameters
    ----------
    calibration : Calibration
        From :func:`camoptics.calibration.intrinsics.calibrate`.
    observations : sequence of Detection
        The observations it was solved from.
    grid : (nx, ny)
        The grid of ``HeldTermsReport.grid`` (that of
        :func:`camoptics.calibration.uncertainty.uncertainty_summary` by default).

    Returns
    -------
    HeldTermsReport or None
        None when no term was held.

    Notes
    -----
    The calibration is re-solved with the held terms free, from its own solution and on its own
    inliers (:class:`FoldSolver`); when that solve fails, one Gauss-Newton step
    ``db = -(J^T J)^-1 J^T r`` from the solution (Hartley-Zisserman A6.2) stands in for it (on
    12 views of a k3 = 0.25 lens the step reaches k3 = 0.225 where the solve reaches 0.246). The
    covariance at the new optimum is ``sigma^2 (J^T J)^-1`` for independent corner noise and
    ``(J^T J)^-1 (sum_v s_v s_v^T) (J^T J)^-1``, ``s_v = J_v^T r_v`` the score of view ``v``, for
    noise correlated within a view (cluster-robust; scaled by ``G / (G - 1) (2n - 1) / (2n - p)``,
    Cameron and Miller 2015); each variance is the larger of the two.
    """
    import cv2

    full, held = _held_names(calibration)
    if not held:
        return None
    _, rvecs, tvecs, objs, imgs, masks = calibration_primitives(calibration, observations)
    m = rvecs.shape[0]
    tied = _tied_fy(calibration)
    _, E = _free_state(full, tied, m)
    try:
        moved, rv1, tv1 = FoldSolver(full, (), tied).solve(_inlier_views(calibration, observations))
        r, J_all = reprojection_jacobian(moved, rv1, tv1, objs, imgs, masks)
        Js, scale, Ninv = _scaled_inverse(J_all @ E)
    except (ValueError, cv2.error, np.linalg.LinAlgError):  # one Gauss-Newton step instead
        r, J_all = reprojection_jacobian(full, rvecs, tvecs, objs, imgs, masks)
        Js, scale, Ninv = _scaled_inverse(J_all @ E)
        step_s = -(Ninv @ (Js.T @ r))
        r = r + Js @ step_s
        step = E @ (step_s / scale)  # in the full state (fy follows fx when tied)
        n_int = len(full.param_names)
        moved = full.with_params(full.params + step[:n_int])
        pose = step[n_int:].reshape(m, 6)
        rv1, tv1 = rvecs + pose[:, :3], tvecs + pose[:, 3:]
    n_res, p = Js.shape
    sigma2 = float(r @ r) / max(1, n_res - p)
    cov_iid = sigma2 * Ninv
    # cluster-robust: one score per view (rows of the view's inlier points, x and y interleaved)
    counts = [2 * int(np.asarray(mk, bool).sum()) for mk in masks]
    starts = np.concatenate([[0], np.cumsum(counts)])
    S = np.stack([Js[a:b].T @ r[a:b] for a, b in pairwise(starts)])
    G = S.shape[0]
    meat = S.T @ S * (G / max(1, G - 1)) * ((n_res - 1) / max(1, n_res - p))
    cov_cl = Ninv @ meat @ Ninv
    # the larger of the two per parameter, with the correlations of the i.i.d. one
    ratio = np.sqrt(np.maximum(1.0, np.diag(cov_cl) / np.maximum(np.diag(cov_iid), 1e-300)))
    C = E @ (cov_iid * ratio[:, None] * ratio[None, :] / scale[:, None] / scale[None, :]) @ E.T
    sd = np.sqrt(np.diag(C))
    terms = tuple(
        HeldTerm(n, float(full.params[i]), float(moved.params[i]), float(sd[i]))
        for i, n in enumerate(full.param_names) if n in held
    )  # fmt: skip
    # how far the projection moves (nonlinear, mean-frames, at infinity)
    w, h = full.image_size
    gx, gy = np.meshgrid(np.linspace(0.0, w - 1.0, grid[0]), np.linspace(0.0, h - 1.0, grid[1]))
    pts = np.concatenate([np.stack(list(named_pixels(full.image_size).values())),
                          np.stack([gx.ravel(), gy.ravel()], -1)])  # fmt: skip
    e = np.linalg.norm(true_projection_error(full, rvecs, tvecs, moved, rv1, tv1, pts), axis=-1)
    # the data's variance of every term, propagated through the reported model (whose rays are
    # valid wherever the model is used; the freed one may fold inside the image)
    pc = ParameterCovariance(model=full, rvecs=rvecs, tvecs=tvecs, covariance=C,
                             param_names=tuple(_state_names(full, m)), sigma_px=math.sqrt(sigma2),
                             n_observations=n_res // 2, n_free=p,
                             rms_px=math.sqrt(float(r @ r) / max(1, n_res // 2)))  # fmt: skip
    u = projection_uncertainty(pc, pts)
    k = len(NAMED_POINTS)
    return HeldTermsReport(
        terms,
        {n: _num(float(v)) for n, v in zip(NAMED_POINTS, e[:k], strict=True)},
        {n: _num(float(v)) for n, v in zip(NAMED_POINTS, u[:k], strict=True)},
        [[float(q[0]), float(q[1]), _num(float(a)), _num(float(b))]
         for q, a, b in zip(pts[k:], e[k:], u[k:], strict=True)],
    )


def _scaled_inverse(J: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``J`` with unit-norm columns, the column norms, and the (pseudo-)inverse of its normal
    matrix (eigenvalues floored at 1e-14 of the largest: a direction the data does not constrain
    gets a huge, finite variance)."""
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    Js = J / scale
    w, V = np.linalg.eigh(Js.T @ Js)
    w = np.maximum(w, w[-1] * 1e-14)
    return Js, scale, (V / w) @ V.T


def _tied_fy(calibration: Any) -> bool:
    return "fy" not in calibration.param_names


def _state_names(full: CameraModel, m: int) -> list[str]:
    return [*full.param_names, *(f"view{i}.{c}" for i in range(m) for c in ("rx", "ry", "rz", "tx", "ty", "tz"))]


def _free_state(full: CameraModel, tied_fy: bool, m: int) -> tuple[list[str], NDArray[np.float64]]:
    """Names of the free parameters and ``E`` with ``full state = E @ free`` (``fy`` follows ``fx``
    when the solve fixed the aspect ratio)."""
    all_names = _state_names(full, m)
    keep = [n for n in all_names if not (tied_fy and n == "fy")]
    E = np.zeros((len(all_names), len(keep)))
    E[[all_names.index(n) for n in keep], np.arange(len(keep))] = 1.0
    if tied_fy:
        E[all_names.index("fy"), keep.index("fx")] = full.fy / full.fx
    return keep, E


# --------------------------------------------------------------------------------------------
# 2. Cross-validated error on held-out views


def fit_view_pose(
    model: CameraModel, object_points: NDArray[np.float64], image_points: NDArray[np.float64],
    *, iterations: int = 8, start_model: CameraModel | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """The board pose that best reprojects one view with fixed intrinsics.

    ``solvePnP`` on the undistorted (normalised) points, then Gauss-Newton on the pixel
    residuals with the analytic pose Jacobian (:func:`camoptics.calibration.uncertainty.project_with_jacobians`),
    so any lens model works, fisheye included. ``start_model`` (default ``model``) undistorts
    for the starting pose: a nearby model whose inverse is already set up saves its cost.

    Returns
    -------
    (rvec, tvec, residuals) or None
        Rodrigues vector (rad), translation (m) and observed - projected (N, 2) px; None when
        fewer than 4 points unproject or PnP fails.
    """
    import cv2

    from camoptics.calibration.uncertainty import project_with_jacobians

    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    img = np.asarray(image_points, np.float64).reshape(-1, 2)
    xy = (start_model or model).pixels_to_normalised(img)
    ok = np.all(np.isfinite(xy), axis=1)
    if ok.sum() < 4:
        return None
    good, rv, tv = cv2.solvePnP(obj[ok], xy[ok], np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
    if not good:
        return None
    x = np.r_[rv.ravel(), tv.ravel()]
    for _ in range(iterations):
        q, _, d_r, d_t = project_with_jacobians(model, x[:3], x[3:], obj)
        r = (img - q).ravel()
        J = np.concatenate([d_r, d_t], axis=2).reshape(-1, 6)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
            return None
        dx = np.linalg.lstsq(J, r, rcond=None)[0]
        x = x + dx
        if np.max(np.abs(dx)) < 1e-12:
            break
    q = project_with_jacobians(model, x[:3], x[3:], obj)[0]
    return x[:3], x[3:], img - q


_PINHOLE_FIX = {"k1": "CALIB_FIX_K1", "k2": "CALIB_FIX_K2", "k3": "CALIB_FIX_K3", "k4": "CALIB_FIX_K4",
                "k5": "CALIB_FIX_K5", "k6": "CALIB_FIX_K6", "p1": "CALIB_ZERO_TANGENT_DIST",
                "p2": "CALIB_ZERO_TANGENT_DIST", "s1": "CALIB_FIX_S1_S2_S3_S4", "s2": "CALIB_FIX_S1_S2_S3_S4",
                "s3": "CALIB_FIX_S1_S2_S3_S4", "s4": "CALIB_FIX_S1_S2_S3_S4", "tx": "CALIB_FIX_TAUX_TAUY",
                "ty": "CALIB_FIX_TAUX_TAUY"}  # fmt: skip


@dataclass(frozen=True)
class FoldSolver:
    """Re-solves a calibration on a subset of its views, warm-started from its solution.

    The subsets keep the full solve's parametrisation (the same held terms, the same aspect-ratio
    tie, no outlier rejection: the full solve's inliers are given), so that the folds differ
    only in their data. OpenCV solves them, without a regularising prior or a board warp the
    full solve may have had (a fold compares lens models, and the prior moves nothing where the
    data are, :mod:`camoptics.calibration.solver`); a lens model OpenCV cannot solve (splined)
    is delegated to :func:`camoptics.calibration.intrinsics.calibrate`, prior included.

    Attributes
    ----------
    model : CameraModel
        The full solution (the starting point).
    held : tuple of str
        Coefficients kept at their values (``model``'s).
    fix_aspect_ratio : bool
    """

    model: CameraModel
    held: tuple[str, ...] = ()
    fix_aspect_ratio: bool = False

    @classmethod
    def for_calibration(cls, calibration: Any) -> FoldSolver:
        """The solver of a ``Calibration`` (its model, held terms and aspect-ratio tie)."""
        full, held = _held_names(calibration)
        return cls(full, tuple(held), _tied_fy(calibration))

    def richer(self) -> FoldSolver | None:
        """The held terms freed, or (none held) the next richer lens model (:data:`RICHER`)."""
        if self.held:
            return replace(self, held=())
        name = RICHER.get(self.model.lens_model)
        if not name:
            return None
        d = np.zeros(LENS_MODELS[name])
        d[: self.model.dist.size] = self.model.dist
        return replace(self, model=self.model.with_dist(d, name))

    def simpler(self) -> FoldSolver | None:
        """The next simpler lens model (:data:`SIMPLER`), when no term is held."""
        name = SIMPLER.get(self.model.lens_model)
        if self.held or not name:
            return None
        return replace(self, model=self.model.with_dist(self.model.dist[: LENS_MODELS[name]], name))

    @property
    def name(self) -> str:
        """Lens model and held terms, e.g. ``opencv5 (k3 held)``."""
        return self.model.lens_model + (f" ({', '.join(self.held)} held)" if self.held else "")

    def solve(self, views: Sequence[Any]) -> tuple[CameraModel, NDArray[np.float64], NDArray[np.float64]]:
        """``(model, rvecs, tvecs)`` fitted to ``views`` (Detections, inliers only)."""
        import cv2

        m = self.model
        obj = [np.asarray(v.object_points, np.float64) for v in views]
        img = [np.asarray(v.image_points, np.float64) for v in views]
        if m.lens_model == "fisheye":
            flags = (cv2.fisheye.CALIB_USE_INTRINSIC_GUESS | cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
                     | cv2.fisheye.CALIB_FIX_SKEW)  # fmt: skip
            for h in self.held:
                flags |= getattr(cv2.fisheye, f"CALIB_FIX_{h.upper()}")
            crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
            _, K, D, rv, tv = cv2.fisheye.calibrate(
                [o.reshape(1, -1, 3) for o in obj], [q.reshape(1, -1, 2) for q in img], m.image_size,
                m.K.copy(), m.dist.reshape(4, 1).copy(), flags=flags, criteria=crit)  # fmt: skip
            dist = np.asarray(D, np.float64).ravel()
        elif m.lens_model in ("opencv4", "opencv5", "opencv8", "opencv12", "opencv14"):
            from camoptics.calibration.intrinsics import MODEL_FLAGS

            flags = cv2.CALIB_USE_INTRINSIC_GUESS
            for f in {*MODEL_FLAGS[m.lens_model], *(_PINHOLE_FIX[h] for h in self.held)}:
                flags |= getattr(cv2, f)
            if self.fix_aspect_ratio:
                flags |= cv2.CALIB_FIX_ASPECT_RATIO
            d0 = np.r_[m.dist, 0.0] if m.lens_model == "opencv4" else m.dist.copy()
            # from the full solution 30 iterations reach it (1e-9: identical fx to 1e-13 on cam_1.mp4
            # and left*.jpg, at 60 % of the time of 100 iterations)
            crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-9)
            _, K, D, rv, tv = cv2.calibrateCamera(
                [o.astype(np.float32) for o in obj], [q.astype(np.float32) for q in img], m.image_size,
                m.K.copy(), d0, flags=flags, criteria=crit)  # fmt: skip
            dist = np.asarray(D, np.float64).ravel()[: m.dist.size]
        else:  # a model OpenCV does not solve (splined): the library's own solver
            cal = self._library_solve(views)
            R = np.asarray(cal.T_cam_board)
            return (cal.model, np.stack([cv2.Rodrigues(T[:3, :3])[0].ravel() for T in R]), R[:, :3, 3].copy())
        model = CameraModel(m.image_size, np.asarray(K, np.float64), dist, m.lens_model)
        return model, np.asarray(rv, np.float64).reshape(-1, 3), np.asarray(tv, np.float64).reshape(-1, 3)

    @property
    def opencv(self) -> bool:
        """True when OpenCV solves this lens model (else :func:`~camoptics.calibration.intrinsics.calibrate`)."""
        return self.model.lens_model in LENS_MODELS

    def _library_solve(self, views: Sequence[Any]) -> Any:
        from camoptics.calibration.intrinsics import calibrate

        return calibrate(views, model=self.model.lens_model, outlier_rejection=False, image_size=self.model.image_size)

    def covariance(self, views: Sequence[Any]) -> tuple[CameraModel, ParameterCovariance]:
        """:meth:`solve` and the state covariance of the solution
        (:func:`camoptics.calibration.uncertainty.parameter_covariance`; with the model's prior
        for a model the library solves), for :func:`camoptics.calibration.crossval.cross_validate`."""
        from camoptics.calibration.uncertainty import calibration_covariance, parameter_covariance

        if not self.opencv:
            cal = self._library_solve(views)
            return cal.model, calibration_covariance(cal, views)
        model, rv, tv = self.solve(views)
        held = [h for h in self.held if h in model.param_names]
        cov = parameter_covariance(model, rv, tv, [v.object_points for v in views],
                                   [v.image_points for v in views], fixed=held,
                                   fix_aspect_ratio=self.fix_aspect_ratio)  # fmt: skip
        return model, cov


def _inlier_views(calibration: Any, observations: Sequence[Any]) -> list[Any]:
    """The used views with their rejected points removed (as Detections)."""
    _, _, _, objs, imgs, masks = calibration_primitives(calibration, observations)
    by_name = {o.name: o for o in observations}
    out = []
    for name, o, q, m in zip(calibration.view_names, objs, imgs, masks, strict=True):
        src = by_name[name]
        out.append(replace(src, image_points=q[m], object_points=o[m], ids=np.asarray(src.ids)[m]))
    return out


def heldout_errors(
    views: Sequence[Any], solvers: Sequence[FoldSolver], *, folds: int = 10
) -> list[NDArray[np.float64]]:
    """Squared reprojection error of every view when it is left out of the calibration.

    Parameters
    ----------
    views : sequence of Detection
        The views, outliers already removed.
    solvers : sequence of FoldSolver
        The parametrisations to score.
    folds : int
        K of the K-fold split (views ``i, i + K, ...`` form fold ``i``: neighbouring video frames
        go to different folds); at most the number of views (leave-one-out).

    Returns
    -------
    list of ndarray
        Per solver, an array (V,) of the mean squared error per point of each held-out view
        (px^2; NaN where a fold could not be solved or a pose not fitted).
    """
    import cv2

    V = len(views)
    K = max(2, min(folds, V))
    out = []
    for solver in solvers:
        mse = np.full(V, np.nan)
        for k in range(K):
            test = list(range(k, V, K))
            train = [views[i] for i in range(V) if i % K != k]
            try:
                cam = solver.solve(train)[0]
            except (ValueError, cv2.error):
                continue
            for i in test:
                fit = fit_view_pose(cam, views[i].object_points, views[i].image_points, start_model=solver.model)
                if fit is not None:
                    mse[i] = float(np.mean(np.sum(fit[2] ** 2, axis=1)))
        out.append(mse)
    return out


def _paired(a: NDArray[np.float64], b: NDArray[np.float64], n: NDArray[np.float64]) -> dict[str, Any]:
    """Compare per-view held-out MSEs ``a`` (current) and ``b`` (other), weighted by points."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return {"gain": None, "z": None, "views": int(ok.sum())}
    w = n[ok] / n[ok].sum()
    ea, eb = float(w @ a[ok]), float(w @ b[ok])
    d = a[ok] - b[ok]
    mean = float(w @ d)
    # weighted standard error of the mean difference over views (views are the independent units)
    se = math.sqrt(float(np.sum(w**2 * (d - mean) ** 2)) * ok.sum() / max(1, ok.sum() - 1))
    return {"rms_current_px": math.sqrt(ea), "rms_other_px": math.sqrt(eb),
            "gain": 1.0 - eb / ea if ea > 0 else None, "z": mean / se if se > 0 else None,
            "views": int(ok.sum())}  # fmt: skip


# --------------------------------------------------------------------------------------------
# 4. Residual structure


def residual_structure(
    model: CameraModel,
    image_points: Sequence[Any],
    residuals: Sequence[Any],
    masks: Sequence[Any] | None = None,
    *,
    rings: int = 5,
    sectors: int = 8,
) -> dict[str, Any]:
    """Mean radial and tangential residual by image radius, and mean residual by direction.

    Parameters
    ----------
    model : CameraModel
        Its principal point is the centre of the rings and sectors.
    image_points, residuals : sequence of (N_i, 2) arrays
        Observed corners and their residuals (observed - projected), pixels, per view.
    masks : sequence of (N_i,) bool arrays, optional
        Inliers.
    rings : int
        Rings of equal width out to the farthest observed corner.
    sectors : int
        Sectors of direction around the principal point.

    Returns
    -------
    dict
        ``by_radius``: per ring ``[r_min_px, r_max_px, count, mean_radial_px, se_radial_px,
        mean_tangential_px, se_tangential_px]``; ``by_direction``: per sector ``[angle_deg
        (centre, image x right, y down), count, mean_dx_px, mean_dy_px, se_px]``; ``chi2``,
        ``dof`` and ``p_value`` of the hypothesis that every mean is zero; ``max_abs_mean_px``
        and ``max_abs_z`` over the ring means. Standard errors are cluster-robust over views
        (the spread of the per-view means), so a view whose corners are all off together does
        not pass for a pattern.
    """
    from scipy.special import gammaincc

    cx, cy = model.cx, model.cy
    P, R, Vw = [], [], []
    for v, (q, e) in enumerate(zip(image_points, residuals, strict=True)):
        q = np.asarray(q, float).reshape(-1, 2)
        e = np.asarray(e, float).reshape(-1, 2)
        if masks is not None:
            m = np.asarray(masks[v], bool)
            q, e = q[m], e[m]
        P.append(q)
        R.append(e)
        Vw.append(np.full(len(q), v))
    q = np.concatenate(P)
    e = np.concatenate(R)
    view = np.concatenate(Vw)
    d = q - [cx, cy]
    rad = np.hypot(d[:, 0], d[:, 1])
    u = d / np.maximum(rad, 1e-9)[:, None]
    er = np.sum(e * u, axis=1)  # outwards
    et = u[:, 0] * e[:, 1] - u[:, 1] * e[:, 0]  # clockwise on the screen (x right, y down)
    edges = np.linspace(0.0, float(rad.max()) * (1 + 1e-9), rings + 1)
    ring = np.clip(np.searchsorted(edges, rad, side="right") - 1, 0, rings - 1)
    ang = np.arctan2(d[:, 1], d[:, 0])
    sector = ((ang + math.pi) / (2 * math.pi) * sectors).astype(int) % sectors

    def cluster_mean(vals: NDArray[np.float64], sel: NDArray[np.bool_]) -> tuple[float, float]:
        x, g = vals[sel], view[sel]
        if x.size < 6:
            return math.nan, math.nan
        mean = float(x.mean())
        ids = np.unique(g)
        if ids.size < 3:
            return mean, math.nan
        # sum over views of the view's summed deviations (the sandwich for a mean)
        s = np.array([np.sum(x[g == i] - mean) for i in ids])
        se = math.sqrt(float(s @ s) * ids.size / (ids.size - 1)) / x.size
        return mean, se

    chi2, dof = 0.0, 0
    by_radius, zs, means = [], [], []
    for k in range(rings):
        sel = ring == k
        mr, sr = cluster_mean(er, sel)
        mt, st = cluster_mean(et, sel)
        by_radius.append([float(edges[k]), float(edges[k + 1]), int(sel.sum()), _num(mr), _num(sr), _num(mt), _num(st)])
        for mv, sv in ((mr, sr), (mt, st)):
            if np.isfinite(mv) and np.isfinite(sv) and sv > 0:
                chi2 += (mv / sv) ** 2
                dof += 1
                zs.append(abs(mv / sv))
                means.append(abs(mv))
    by_direction = []
    for k in range(sectors):
        sel = sector == k
        mx, sx = cluster_mean(e[:, 0], sel)
        my, sy = cluster_mean(e[:, 1], sel)
        by_direction.append([float(math.degrees(-math.pi + (k + 0.5) * 2 * math.pi / sectors)), int(sel.sum()),
                             _num(mx), _num(my), _num(math.hypot(sx, sy)) if np.isfinite(sx) else None])
    return {
        "by_radius": by_radius,
        "by_radius_columns": ["r_min_px", "r_max_px", "count", "mean_radial_px", "se_radial_px",
                              "mean_tangential_px", "se_tangential_px"],
        "by_direction": by_direction,
        "by_direction_columns": ["angle_deg", "count", "mean_dx_px", "mean_dy_px", "se_px"],
        "chi2": chi2,
        "dof": dof,
        "p_value": float(gammaincc(dof / 2.0, chi2 / 2.0)) if dof else None,  # chi-square survival
        "max_abs_mean_px": max(means) if means else None,
        "max_abs_z": max(zs) if zs else None,
    }  # fmt: skip


# --------------------------------------------------------------------------------------------
# The verdict


@dataclass(frozen=True)
class ModelCheck:
    """Result of :func:`check_model` (``model_check`` in ``camoptics calibrate --json``).

    Attributes
    ----------
    verdict : str
        ``"adequate"``, ``"too_simple"`` or ``"overfit"``.
    reasons : list of str
        Why, one sentence each (empty for a clean ``adequate``).
    risks : list of str
        Model-error risks that do not change the verdict (a held term the data cannot pin down).
    evidence : dict
        ``held_terms``, ``richer``, ``simpler``, ``cross_validation``, ``residual_structure``.
    """

    verdict: str
    reasons: list[str] = field(default_factory=list)
    risks: list[str] = field(default_factory=list)
    evidence: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"verdict": self.verdict, "reasons": list(self.reasons), "risks": list(self.risks),
                **self.evidence}  # fmt: skip


def check_model(
    calibration: Any,
    observations: Sequence[Any],
    *,
    uncertainty_px: Mapping[str, Any] | None = None,
    cross_validation: Any = None,
    folds: int = 10,
    z_threshold: float = 3.0,
    gain_threshold: float = 0.05,
    ratio_threshold: float = 3.0,
    structure_p: float = 1e-6,
    risk_factor: float = 2.0,
) -> ModelCheck:
    """Collect the evidence of model error and give a verdict (see the module docstring).

    Parameters
    ----------
    calibration : Calibration
        From :func:`camoptics.calibration.intrinsics.calibrate`.
    observations : sequence of Detection
        The observations it was solved from.
    uncertainty_px : mapping, optional
        The calibration's ``projection_uncertainty_px`` (named points), to compare the held
        terms' projection shift with; computed when omitted.
    cross_validation : CrossValidation, optional
        An existing half-vs-half cross-validation; computed when omitted.
    folds : int
        K of the K-fold cross-validation over views.
    z_threshold : float
        A held term whose value the data puts more than this many sigmas from the held value,
        or a cross-validated gain more than this many standard errors from zero, counts.
    gain_threshold : float
        Smallest relative reduction of the held-out mean squared error that counts.
    ratio_threshold : float
        Half-vs-half difference over its predicted 1-sigma (median where the data is) above
        which the model is suspected too simple.
    structure_p : float
        A residual pattern by radius (:func:`residual_structure`) with a p-value below this is
        reported as a risk.
    risk_factor : float
        A held term that the data does not pin down (``z <= z_threshold``) is reported as a
        model-error risk when freeing it multiplies the projection uncertainty at a named point by
        more than this.

    Returns
    -------
    ModelCheck
    """
    from camoptics.core.batch import single_threaded_blas

    # many small matrix products and decompositions: threads only contend (10x slower under load)
    with single_threaded_blas():
        return _check_model(calibration, observations, uncertainty_px=uncertainty_px,
                            cross_validation=cross_validation, folds=folds, z_threshold=z_threshold,
                            gain_threshold=gain_threshold, ratio_threshold=ratio_threshold,
                            structure_p=structure_p, risk_factor=risk_factor)  # fmt: skip


def _check_model(
    calibration: Any, observations: Sequence[Any], *, uncertainty_px: Mapping[str, Any] | None,
    cross_validation: Any, folds: int, z_threshold: float, gain_threshold: float, ratio_threshold: float,
    structure_p: float, risk_factor: float,
) -> ModelCheck:
    from camoptics.calibration.uncertainty import calibration_covariance, uncertainty_summary

    lens = calibration.model.lens_model
    import cv2

    reasons: list[str] = []  # evidence that the model is too simple
    overfit: list[str] = []  # evidence that it is too rich
    risks: list[str] = []
    evidence: dict[str, Any] = {"lens_model": lens}
    if uncertainty_px is None:
        uncertainty_px = uncertainty_summary(calibration_covariance(calibration, observations))

    # 1. held terms
    held = held_terms(calibration, observations)
    evidence["held_terms"] = held.to_dict() if held is not None else None
    if held is not None:
        # the reported sigma, the shift and the freed sigma at the named points and on the grid
        sig = {k: uncertainty_px.get(k) for k in NAMED_POINTS}
        shift = dict(held.shift_px)
        free = dict(held.uncertainty_free_px)
        if len(uncertainty_px.get("grid", ())) == len(held.grid):
            for (x, y, s0), (_, _, sh, fr) in zip(uncertainty_px["grid"], held.grid, strict=True):
                key = f"pixel ({x:.0f}, {y:.0f})"
                sig[key], shift[key], free[key] = s0, sh, fr

        def worst(values: Mapping[str, float | None]) -> tuple[str | None, float]:
            ratios = {k: v / s for k, v in values.items() if v is not None and (s := sig.get(k))}
            k = max(ratios, key=ratios.__getitem__, default=None)
            return k, (ratios[k] if k is not None else 0.0)

        def where(k: str) -> str:
            return k if k.startswith("pixel") else k.replace("_", "-")

        big = [t for t in held.terms if t.z > z_threshold]
        names = ", ".join(f"{t.name} = {t.estimate:.3g} +- {t.sigma:.2g}" for t in held.terms)
        one = len(held.terms) == 1
        ks, move = worst(shift)
        kf, grow = worst(free)
        if big and move > 1.0 and ks is not None:
            reasons.append(
                f"held terms: the data puts {', '.join(t.name for t in big)} {max(t.z for t in big):.1f} sigma "
                f"from the held value ({names}); freeing {'it' if one else 'them'} moves the projection by "
                f"{shift[ks]:.3g} px at the {where(ks)}, {move:.1f}x its uncertainty there"
            )
        elif max(move, grow) > risk_factor:
            it = "it" if one else "them"
            parts = []
            if kf is not None and grow > risk_factor:
                parts.append(f"with {it} free the projection uncertainty at the {where(kf)} would be "
                             f"{free[kf]:.3g} px instead of {sig[kf]:.3g} px")  # fmt: skip
            if ks is not None and move > risk_factor:
                parts.append(f"at the data's value{'' if one else 's'} the {where(ks)} moves by {shift[ks]:.3g} px")
            risks.append(
                f"{', '.join(t.name for t in held.terms)} {'is' if one else 'are'} held at "
                f"{', '.join(f'{t.held_at:g}' for t in held.terms)}, but the data cannot pin {it} down "
                f"({names}): " + "; ".join(parts) + f"; the calibration's own covariance assumes the held "
                f"value{'' if one else 's'} exact (camoptics calibrate's projection uncertainty frees "
                f"{it}: uncertainty_includes)"
            )

    # 2. cross-validated gain of a richer model, loss to a simpler one
    views = _inlier_views(calibration, observations)
    counts = np.array([len(v.ids) for v in views], float)
    base = FoldSolver.for_calibration(calibration)
    others = {"richer": base.richer(), "simpler": base.simpler()}
    todo = [o for o in others.values() if o is not None]
    if todo and len(views) >= 4:
        errs = heldout_errors(views, [base, *todo], folds=folds)
        by = dict(zip([id(o) for o in todo], errs[1:], strict=True))
        for key, other in others.items():
            if other is None:
                evidence[key] = None
                continue
            cmp = {"model": other.name, **_paired(errs[0], by[id(other)], counts)}
            evidence[key] = cmp
            g, z = cmp.get("gain"), cmp.get("z")
            if g is None or z is None:
                continue
            if key == "richer" and g > gain_threshold and z > z_threshold:
                reasons.append(
                    f"{other.name} predicts held-out views better: cross-validated RMS "
                    f"{cmp['rms_other_px']:.3g} px against {cmp['rms_current_px']:.3g} px "
                    f"({100 * g:.0f}% lower mean square, {z:.1f} sigma)"
                )
            if key == "simpler" and g > 0 and z > z_threshold:
                overfit.append(
                    f"the simpler {other.name} predicts held-out views better: cross-validated RMS "
                    f"{cmp['rms_other_px']:.3g} px against {cmp['rms_current_px']:.3g} px ({z:.1f} sigma)"
                )
    else:
        evidence["richer"] = evidence["simpler"] = None

    # 3. half-vs-half cross-validation against the predicted uncertainty
    cv = cross_validation
    if cv is None and len(views) >= 6:
        from camoptics.calibration.crossval import cross_validate

        try:
            cv = cross_validate(views, base.covariance, observed_points=[v.image_points for v in views])
        except (ValueError, cv2.error) as exc:
            evidence["cross_validation"] = {"error": str(exc).strip().splitlines()[-1]}
    if cv is not None:
        ratio = cv.in_data_ratio
        evidence["cross_validation"] = {
            "in_data_median_px": cv.in_data_median_px,
            "in_data_ratio_to_predicted": ratio,
            "projection_diff_px": {k: cv.diff.named_px.get(k) for k in NAMED_POINTS},
            "predicted_px": dict(cv.predicted_px),
        }
        if ratio is not None and ratio > ratio_threshold:
            reasons.append(
                f"two halves of the views differ {ratio:.1f}x more than their uncertainty predicts where "
                f"the data is (median {cv.in_data_median_px:.3g} px)"
            )

    # 4. residual structure
    _, _, _, _, imgs, masks = calibration_primitives(calibration, observations)
    rs = residual_structure(calibration.model, imgs, calibration.residuals_px, masks)
    evidence["residual_structure"] = rs
    if rs["p_value"] is not None and rs["p_value"] < structure_p:
        # a risk, not a verdict: a pattern of a fraction of the noise (0.06 px on cam_2.mp4, whose
        # RMS is 0.18 px) can come from the lens, a rolling shutter or a warped board alike
        risks.append(
            f"the residuals follow a pattern in image radius (chi-square {rs['chi2']:.0f} on {rs['dof']} "
            f"ring means, p = {rs['p_value']:.1g}; up to {rs['max_abs_mean_px']:.2g} px): an effect the "
            "model lacks (lens, rolling shutter or a warped board)"
        )

    verdict = "too_simple" if reasons else "overfit" if overfit else "adequate"
    return ModelCheck(verdict, reasons or overfit, risks, evidence)
