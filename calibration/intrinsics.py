"""Single-camera calibration: board observations in, a :class:`~camoptics.calibration.intrinsics.Calibration` out.

The solve is OpenCV's (``cv2.calibrateCameraExtended``, Zhang's method [1]_, for the pinhole family,
``cv2.fisheye.calibrate`` for Kannala-Brandt [2]_) wrapped in what the usual script lacks:

- **outlier rejection** on by default: points whose residual lies far outside the residual
  distribution (mrcal's rule: beyond 4 sigma per coordinate once one is beyond 5 sigma) are
  dropped and the camera is re-solved, iteratively; each rejected point is reported with its
  residual and the threshold.
  ``outlier_rejection=False`` reproduces plain OpenCV;
- a **robust fisheye initialisation**: the equidistant seed ``f0 = min(w, h) / pi`` with the
  principal point at the image centre, where ``cv2.fisheye.calibrate``'s own initialisation
  fails on a real ~180 degree lens (OpenCV 5.1 on the 1280 x 1024 dyfcalid fisheye set: "Too
  few image points can be undistorted to estimate the initial pose"; with the seed it converges
  to RMS 0.29 px);
- the **valid-region check** of :func:`camoptics.calibration.models.check_valid_region`: a model whose
  distortion folds among the observed corners (OpenCV's RATIONAL model on ordinary data) is
  re-solved with its higher terms fixed at zero and the fact is reported, never returned silently;
- **parameter covariance** from the Jacobian at the solution (Gauss-Newton approximation,
  ``sigma^2 (J^T J)^-1`` with ``sigma^2`` the residual variance [3]_), reported by parameter name;
- clear errors for degenerate input: too few views, all views nearly parallel to the image
  plane (focal length unobservable), mixed image sizes (the odd images are skipped by name).

RMS values are **per point** (the 2-D norm; OpenCV's convention, docs/conventions.md).

References
----------
.. [1] Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11), 2000
   (closed-form initialisation, eq. 9-14, and the refinement, eq. 10).
.. [2] J. Kannala, S. Brandt, "A generic camera model and calibration method for conventional,
   wide-angle, and fish-eye lenses", IEEE TPAMI 28(8), 2006 (the fisheye model, eq. 6).
.. [3] R. Hartley, A. Zisserman, "Multiple View Geometry", 2nd ed., 2004, section 5.2.3
   (covariance of the estimated parameters from the Jacobian, result 5.10).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.detect import Detection
from camoptics.calibration.models import CameraModel, check_valid_region

__all__ = ["MODEL_FLAGS", "Calibration", "Outlier", "calibrate", "held_parameters", "rvec_tvec_to_T"]

#: Lens models and their cv2.calibrateCamera flags (by name, resolved when cv2 is imported).
MODEL_FLAGS: dict[str, tuple[str, ...]] = {
    "opencv4": ("CALIB_FIX_K3",),
    "opencv5": (),
    "opencv8": ("CALIB_RATIONAL_MODEL",),
    "opencv12": ("CALIB_RATIONAL_MODEL", "CALIB_THIN_PRISM_MODEL"),
    "opencv14": ("CALIB_RATIONAL_MODEL", "CALIB_THIN_PRISM_MODEL", "CALIB_TILTED_MODEL"),
    "fisheye": (),
}
_N_DIST = {"opencv4": 4, "opencv5": 5, "opencv8": 8, "opencv12": 12, "opencv14": 14, "fisheye": 4}
_MIN_POINTS = 6
_MIN_TILT_DEG = 8.0
_RATIONAL_LIMIT = 5.0


@dataclass(frozen=True)
class Outlier:
    """One rejected point."""

    view: str
    point_id: int
    residual_px: float
    reason: str

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return {
            "view": self.view,
            "point_id": self.point_id,
            "residual_px": self.residual_px,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class Calibration:
    """The result of :func:`calibrate`.

    Attributes
    ----------
    model : CameraModel
    view_names : tuple of str
        The views used, in order.
    T_cam_board : tuple of ndarray, shape (4, 4)
        Board-to-camera transform of each used view (metres).
    residuals_px : tuple of ndarray, shape (N_i, 2)
        Observed minus projected, px, for every point of each used view (outliers included).
    inliers : tuple of ndarray of bool, shape (N_i,)
        Points used in the final solve.
    point_ids : tuple of ndarray of int
        Board point index of every point of each used view.
    rms_px : float
        RMS per point over the inliers (OpenCV's convention), px.
    per_view_rms_px : ndarray, shape (V,)
        RMS per point of each used view (inliers), px.
    param_names : tuple of str
        The estimated intrinsic parameters (fixed ones are absent).
    covariance : ndarray, shape (P, P)
        Their covariance (units px and coefficient units).
    outliers : tuple of Outlier
    skipped : tuple of (str, str)
        Views left out, with the reason.
    views_total : int
        Views offered.
    warnings : tuple of str
    prior : dict or None
        The regularisation the solve used (the keyword arguments of
        :func:`camoptics.calibration.solver.distortion_prior`), or None for an unregularised solve.
    board_warp_m : tuple of 2 floats or None
        Estimated board deflection at its centre along the board's x and y, metres (mrcal's
        ``calobject_warp``; :mod:`camoptics.calibration.solver`), or None when not estimated.
    board_warp_std_m : tuple of 2 floats or None
        Its 1-sigma, metres.
    board_extent_m : tuple of 4 floats or None
        ``(x_min, x_max, y_min, y_max)`` of the board points the warp is defined over, metres.
    """

    model: CameraModel
    view_names: tuple[str, ...]
    T_cam_board: tuple[NDArray[np.float64], ...]
    residuals_px: tuple[NDArray[np.float64], ...]
    inliers: tuple[NDArray[np.bool_], ...]
    point_ids: tuple[NDArray[np.int64], ...]
    rms_px: float
    per_view_rms_px: NDArray[np.float64]
    param_names: tuple[str, ...]
    covariance: NDArray[np.float64]
    outliers: tuple[Outlier, ...] = ()
    skipped: tuple[tuple[str, str], ...] = ()
    views_total: int = 0
    warnings: tuple[str, ...] = field(default=())
    prior: dict[str, Any] | None = None
    board_warp_m: tuple[float, float] | None = None
    board_warp_std_m: tuple[float, float] | None = None
    board_extent_m: tuple[float, float, float, float] | None = None

    @property
    def stddev(self) -> dict[str, float]:
        """1-sigma standard deviation of each estimated parameter, by name."""
        sd = np.sqrt(np.clip(np.diag(self.covariance), 0, None))
        return {n: float(s) for n, s in zip(self.param_names, sd, strict=True)}

    @property
    def views_used(self) -> int:
        """Number of views in the final solve."""
        return len(self.view_names)

    @property
    def n_points(self) -> int:
        """Number of inlier points in the final solve."""
        return int(sum(int(m.sum()) for m in self.inliers))

    def worst_views(self, n: int = 3) -> list[tuple[str, float]]:
        """The ``n`` views with the largest RMS, px."""
        order = np.argsort(self.per_view_rms_px)[::-1][:n]
        return [(self.view_names[i], float(self.per_view_rms_px[i])) for i in order]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (inverse: :meth:`from_dict`)."""
        return {
            "model": self.model.to_dict(),
            "view_names": list(self.view_names),
            "T_cam_board": [T.tolist() for T in self.T_cam_board],
            "residuals_px": [r.tolist() for r in self.residuals_px],
            "inliers": [m.tolist() for m in self.inliers],
            "point_ids": [p.tolist() for p in self.point_ids],
            "rms_px": self.rms_px,
            "per_view_rms_px": self.per_view_rms_px.tolist(),
            "param_names": list(self.param_names),
            "covariance": self.covariance.tolist(),
            "outliers": [o.to_dict() for o in self.outliers],
            "skipped": [list(s) for s in self.skipped],
            "views_total": self.views_total,
            "warnings": list(self.warnings),
            "prior": self.prior,
            "board_warp_m": None if self.board_warp_m is None else list(self.board_warp_m),
            "board_warp_std_m": None if self.board_warp_std_m is None else list(self.board_warp_std_m),
            "board_extent_m": None if self.board_extent_m is None else list(self.board_extent_m),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Calibration:
        """Inverse of :meth:`to_dict`."""
        return cls(
            model=CameraModel.from_dict(d["model"]),
            view_names=tuple(d["view_names"]),
            T_cam_board=tuple(np.asarray(T, np.float64) for T in d["T_cam_board"]),
            residuals_px=tuple(np.asarray(r, np.float64).reshape(-1, 2) for r in d["residuals_px"]),
            inliers=tuple(np.asarray(m, bool) for m in d["inliers"]),
            point_ids=tuple(np.asarray(p, np.int64) for p in d["point_ids"]),
            rms_px=float(d["rms_px"]),
            per_view_rms_px=np.asarray(d["per_view_rms_px"], np.float64),
            param_names=tuple(d["param_names"]),
            covariance=np.asarray(d["covariance"], np.float64),
            outliers=tuple(Outlier(**o) for o in d["outliers"]),
            skipped=tuple(tuple(s) for s in d["skipped"]),
            views_total=int(d["views_total"]),
            warnings=tuple(d["warnings"]),
            prior=d.get("prior"),
            board_warp_m=_tuple_or_none(d.get("board_warp_m")),
            board_warp_std_m=_tuple_or_none(d.get("board_warp_std_m")),
            board_extent_m=_tuple_or_none(d.get("board_extent_m")),
        )


def _tuple_or_none(v: Any) -> Any:
    return None if v is None else tuple(float(x) for x in v)


def rvec_tvec_to_T(rvec: NDArray[Any], tvec: NDArray[Any]) -> NDArray[np.float64]:
    """4x4 ``T_cam_board`` from OpenCV's Rodrigues vector and translation."""
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return T


# -- checks on the input ----------------------------------------------------------------------


def _split_by_size(
    obs: Sequence[Detection], image_size: tuple[int, int] | None
) -> tuple[list[Detection], list[tuple[str, str]], tuple[int, int]]:
    sizes = Counter(tuple(o.image_size) for o in obs)
    size = tuple(image_size) if image_size is not None else sizes.most_common(1)[0][0]
    keep = [o for o in obs if tuple(o.image_size) == size]
    skipped = [
        (
            o.name,
            f"image size {o.image_size[0]}x{o.image_size[1]} differs from the "
            f"{size[0]}x{size[1]} of the other views",
        )
        for o in obs
        if tuple(o.image_size) != size
    ]
    return keep, skipped, (int(size[0]), int(size[1]))


def _max_tilt_deg(obs: Sequence[Detection], size: tuple[int, int]) -> float:
    """Largest board tilt over the views, from homographies with a nominal camera (degrees).

    A nominal focal length of the image diagonal is used; the tilt is only needed roughly, to
    tell "all views fronto-parallel" (Zhang 2000, section 3.3: the focal length is then
    unobservable) from a usable set.
    """
    import cv2

    w, h = size
    f = math.hypot(w, h)
    Kinv = np.linalg.inv(np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]]))
    best = 0.0
    for o in obs:
        H, _ = cv2.findHomography(o.object_points[:, :2], o.image_points, 0)
        if H is None:
            continue
        M = Kinv @ H
        r1, r2 = M[:, 0], M[:, 1]
        n = np.cross(r1 / np.linalg.norm(r1), r2 / np.linalg.norm(r2))
        n /= np.linalg.norm(n)
        best = max(best, math.degrees(math.acos(min(1.0, abs(n[2])))))
    return best


def _coverage(points: NDArray[np.float64], size: tuple[int, int]) -> float:
    """Fraction of a 10 x 10 grid of image cells that contain an observed point."""
    w, h = size
    ix = np.clip((points[:, 0] / w * 10).astype(int), 0, 9)
    iy = np.clip((points[:, 1] / h * 10).astype(int), 0, 9)
    return len(set(zip(ix.tolist(), iy.tolist(), strict=True))) / 100.0


# -- the solve --------------------------------------------------------------------------------


@dataclass
class _Solve:
    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    rvecs: list[NDArray[np.float64]]
    tvecs: list[NDArray[np.float64]]
    warp: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))


def _flags(model: str, extra: Sequence[str] = ()) -> int:
    import cv2

    f = 0
    for name in (*MODEL_FLAGS[model], *extra):
        f |= getattr(cv2, name)
    return f


def _solve_pinhole(
    obj: list[NDArray[Any]],
    img: list[NDArray[Any]],
    size: tuple[int, int],
    model: str,
    fixed: Sequence[str],
    fix_aspect: bool,
) -> _Solve:
    import cv2

    extra = list(fixed)
    K0 = None
    if fix_aspect:
        extra.append("CALIB_FIX_ASPECT_RATIO")
        K0 = np.eye(3)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    # cast: OpenCV's stubs require the camera matrix and coefficients, which it allocates for None
    out = cv2.calibrateCameraExtended(
        [o.astype(np.float32) for o in obj],
        [i.astype(np.float32) for i in img],
        size,
        cast(Any, K0),
        cast(Any, None),
        flags=_flags(model, extra),
        criteria=crit,
    )
    _, K, D, rv, tv = out[:5]
    d = np.asarray(D, np.float64).ravel()
    n = _N_DIST[model]
    d = np.concatenate([d, np.zeros(max(0, n - d.size))])[:n]
    return _Solve(
        np.asarray(K, np.float64),
        d,
        [np.asarray(r, np.float64).reshape(3) for r in rv],
        [np.asarray(t, np.float64).reshape(3) for t in tv],
    )


def _solve_fisheye(
    obj: list[NDArray[Any]],
    img: list[NDArray[Any]],
    size: tuple[int, int],
    seed: _Solve | None,
    fixed: Sequence[str],
) -> _Solve:
    import cv2

    w, h = size
    if seed is None:
        # Equidistant seed (r = f theta): a 180-degree image circle spans min(w, h) at f = min/pi.
        # For a narrower fisheye that seed puts the rays of a board near the image edge past 90
        # degrees: OpenCV's initial pose of that view fails ("the view is degenerate"), or the
        # solve ends at a negative focal length (7 of 12 random 10-view captures by four 640x480
        # fisheyes of fx 200-340 px; all 12 solve with this). Longer seeds are then tried, and
        # the best valid solve is kept.
        err: ValueError | None = None
        best: tuple[float, _Solve] | None = None
        for k in (1.0, 1.5, 2.0, 3.0):
            f0 = k * min(w, h) / math.pi
            K0 = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1.0]])
            try:
                sol = _solve_fisheye(obj, img, size, _Solve(K0, np.zeros(4), [], []), fixed)
            except ValueError as exc:
                err = err or exc
                continue
            if not (np.all(np.isfinite(sol.K)) and sol.K[0, 0] > 0 and sol.K[1, 1] > 0):
                err = err or ValueError(f"fisheye calibration from the equidistant seed f = {f0:.1f} px "
                                        f"ended at fx {sol.K[0, 0]:.4g}, fy {sol.K[1, 1]:.4g} px")
                continue
            if k == 1.0:
                return sol  # the seed that suits 180-degree lenses: as before
            cam = CameraModel(size, sol.K, sol.dist, "fisheye")
            ss = sum(float(np.sum(r**2)) for r in _residuals(cam, sol, obj, img))
            if best is None or ss < best[0]:
                best = (ss, sol)
        if best is None:
            raise err  # type: ignore[misc]
        return best[1]
    K0, D0 = seed.K.copy(), seed.dist.reshape(4, 1).copy()
    flags = (
        cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
        | cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
        | cv2.fisheye.CALIB_FIX_SKEW
    )
    for name in fixed:
        flags |= getattr(cv2.fisheye, name)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    o = [x.reshape(1, -1, 3).astype(np.float64) for x in obj]
    i = [x.reshape(1, -1, 2).astype(np.float64) for x in img]
    try:
        _, K, D, rv, tv = cv2.fisheye.calibrate(o, i, size, K0, D0, flags=flags, criteria=crit)
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "cv2.error"
        raise ValueError(
            f"fisheye calibration did not converge from the equidistant seed "
            f"f = {K0[0, 0]:.1f} px: {msg}"
        ) from None
    return _Solve(
        np.asarray(K, np.float64),
        np.asarray(D, np.float64).ravel(),
        [np.asarray(r, np.float64).reshape(3) for r in rv],
        [np.asarray(t, np.float64).reshape(3) for t in tv],
    )


def _residuals(
    model: CameraModel,
    s: _Solve,
    obj: list[NDArray[Any]],
    img: list[NDArray[Any]],
    extent: Sequence[float] | None = None,
) -> list[NDArray[np.float64]]:
    from camoptics.calibration.solver import warp_basis, warped

    out = []
    for o, i, r, t in zip(obj, img, s.rvecs, s.tvecs, strict=True):
        if extent is not None and np.any(s.warp):
            o = warped(o, warp_basis(o, extent), s.warp)
        T = rvec_tvec_to_T(r, t)
        p_cam = o @ T[:3, :3].T + T[:3, 3]
        out.append(np.asarray(i, np.float64) - model.project(p_cam))
    return out


def _fixed_for(model: str, level: int) -> list[str]:
    """Flags that switch off higher terms, strongest at ``level`` (0: none)."""
    if level == 0:
        return []
    if model == "fisheye":
        return [["CALIB_FIX_K4"], ["CALIB_FIX_K3", "CALIB_FIX_K4"]][min(level, 2) - 1]
    if model == "opencv5":
        return ["CALIB_FIX_K3"]
    if model in ("opencv8", "opencv12", "opencv14"):
        base = ["CALIB_FIX_K4", "CALIB_FIX_K5", "CALIB_FIX_K6"]
        if model != "opencv8":
            base += ["CALIB_FIX_S1_S2_S3_S4"]
        if model == "opencv14":
            base += ["CALIB_FIX_TAUX_TAUY"]
        return base if level == 1 else [*base, "CALIB_FIX_K3"]
    return []


_FIXED_NAMES = {
    "CALIB_FIX_K3": ("k3",),
    "CALIB_FIX_K4": ("k4",),
    "CALIB_FIX_K5": ("k5",),
    "CALIB_FIX_K6": ("k6",),
    "CALIB_FIX_S1_S2_S3_S4": ("s1", "s2", "s3", "s4"),
    "CALIB_FIX_TAUX_TAUY": ("tx", "ty"),
}


def _degenerate(cam: CameraModel) -> str | None:
    """A message when rational terms blow up (numerator and denominator cancelling).

    OpenCV's CALIB_RATIONAL_MODEL returns k1 = -24, k2 = 147, k5 = 141 on its own left*.jpg
    samples for an RMS gain of 0.009 px (0.3994 against 0.4087 px with 5 terms; the complaint of
    opencv/opencv#15577 and #15992): the
    map may stay monotone, but the coefficients are meaningless and extrapolate wildly.
    """
    if cam.lens_model not in ("opencv8", "opencv12", "opencv14"):
        return None
    k = np.abs(cam.dist[[0, 1, 4, 5, 6, 7]])
    if float(k.max()) <= _RATIONAL_LIMIT:
        return None
    return (
        f"rational distortion terms are degenerate (|k| up to {k.max():.1f} > "
        f"{_RATIONAL_LIMIT:g}: numerator and denominator cancel)"
    )


def _free_params(model: CameraModel, fixed: Sequence[str], fix_aspect: bool) -> list[str]:
    gone: set[str] = set()
    for f in fixed:
        gone.update(_FIXED_NAMES.get(f, ()))
    if model.is_fisheye:
        gone = {{"k3": "k3", "k4": "k4"}.get(n, n) for n in gone}
    if model.lens_model == "opencv4":
        gone.add("k3")
    names = [n for n in model.param_names if n not in gone]
    if fix_aspect:
        names.remove("fy")
    return names


#: Smallest noise (px per coordinate) the splined model's smoothness prior is weighed against
#: (mrcal 2.5's ``nominal_pixel_error``; see ``_refine``).
PRIOR_NOISE_FLOOR_PX = 0.1


#: Default control points (Nx, Ny) of the splined model (see ``calibrate``).
SPLINE_KNOTS = (12, 9)


def _robust_sigma(res: Sequence[NDArray[np.float64]]) -> float:
    """Robust observation noise per coordinate (1.4826 x median absolute residual), px."""
    allr = np.abs(np.concatenate([np.asarray(r).ravel() for r in res]))
    return max(1.4826 * float(np.median(allr)), 1e-3)


def _refine(
    cam: CameraModel,
    s: _Solve,
    obj: list[NDArray[Any]],
    img: list[NDArray[Any]],
    fixed: Sequence[str],
    fix_aspect: bool,
    prior_spec: dict[str, Any] | None,
    warp: bool,
    extent: Sequence[float],
) -> tuple[_Solve, CameraModel, dict[str, Any] | None]:
    """The regularised / board-warp solve (:func:`camoptics.calibration.solver.refine`) from OpenCV's;
    also returns the prior's settings as used (with the noise-floor ``scale``)."""
    from camoptics.calibration.solver import distortion_prior, refine

    sigma = _robust_sigma(_residuals(cam, s, obj, img, extent))
    spec = None
    if prior_spec is not None and cam.is_splined:
        # the spline's smoothness prior is weighed against the data as if the noise were at least
        # mrcal's nominal 0.1 px (a penalty, as mrcal's: clean corners would otherwise let the
        # control grid follow the detector's systematic errors)
        spec = {**prior_spec, "scale": sigma / max(sigma, PRIOR_NOISE_FLOOR_PX)}
    elif prior_spec is not None:
        # a prior on the lens, whatever the corner noise: each coefficient ~ N(0, sigma_k^2)
        spec = {**prior_spec, "scale": 1.0}
    prior = None if spec is None else distortion_prior(cam, **spec)
    r = refine(
        cam, np.array(s.rvecs), np.array(s.tvecs), obj, img,
        free=_free_params(cam, fixed, fix_aspect), fix_aspect_ratio=fix_aspect,
        prior=prior, sigma_px=sigma, warp=warp, warp_m=s.warp, extent=extent,
    )  # fmt: skip
    out = _Solve(r.model.K.copy(), r.model.dist.copy(), list(r.rvecs), list(r.tvecs), r.warp_m)
    return out, r.model, None if prior is None else dict(prior.spec)


def _parameter_covariance(
    cam: CameraModel,
    s: _Solve,
    obj: list[NDArray[Any]],
    img: list[NDArray[Any]],
    masks: list[NDArray[np.bool_]],
    free: Sequence[str],
    fix_aspect: bool,
    prior_spec: dict[str, Any] | None,
    warp: bool,
    extent: Sequence[float],
) -> Any:
    """:func:`camoptics.calibration.uncertainty.parameter_covariance` of the final solve (posterior with
    the prior; the warp in the state when it was estimated)."""
    from camoptics.calibration.solver import distortion_prior, warp_basis
    from camoptics.calibration.uncertainty import parameter_covariance

    fixed = [n for n in cam.param_names if n not in free and not (fix_aspect and n == "fy")]
    return parameter_covariance(
        cam, np.array(s.rvecs), np.array(s.tvecs), obj, img, masks,
        fixed=fixed, fix_aspect_ratio=fix_aspect,
        prior=None if prior_spec is None else distortion_prior(cam, **prior_spec),
        warp_bases=[warp_basis(o, extent) for o in obj] if warp else None,
        warp_m=s.warp if warp else None,
    )  # fmt: skip


def _spline_start(
    obj: list[NDArray[Any]],
    img: list[NDArray[Any]],
    size: tuple[int, int],
    state: dict[str, Any],
    knots: tuple[int, int],
    fov_deg: int | None,
) -> tuple[_Solve, CameraModel]:
    """A splined model that reproduces the better of an opencv5 and a fisheye fit, with that
    fit's poses (:func:`camoptics.calibration.splined.fit_to_model`); its control values become
    the centre of the spline's prior (``state["spline_center"]``).

    The opencv5 fit is the default one, regularised (:func:`camoptics.calibration.solver.distortion_prior`):
    OpenCV's unregularised fit extrapolates wildly to the image corners (left*.jpg: its halves
    differ by 7.9 px there, the regularised fit's by 4.2 px), and the spline's prior carries that
    extrapolation into the corners wherever no board reached them (centred on OpenCV's fit the
    splined halves differ by 5.4 px at a corner of left*.jpg, on the regularised fit by 3.5 px).
    """
    import cv2

    from camoptics.calibration.solver import DISTORTION_PRIOR_SIGMA, board_extent
    from camoptics.calibration.splined import config_for, field_angle, fit_to_model

    best: tuple[float, _Solve, CameraModel] | None = None
    errors = []
    for lens in ("opencv5", "fisheye"):
        try:
            if lens == "fisheye":
                s0 = _solve_fisheye(obj, img, size, None, [])
            else:
                s0 = _solve_pinhole(obj, img, size, lens, [], False)
        except (ValueError, cv2.error) as exc:
            errors.append(f"{lens}: {exc}")
            continue
        cam0 = CameraModel(size, s0.K, s0.dist, lens)
        if lens == "opencv5":  # the default opencv5 fit: regularised, as calibrate(model="opencv5")
            s0, cam0, _ = _refine(cam0, s0, obj, img, [], False, {"coefficient_sigma": DISTORTION_PRIOR_SIGMA},
                                  False, board_extent(obj))  # fmt: skip
        rep = check_valid_region(cam0, np.concatenate(img))
        if not rep.covers_points:
            errors.append(f"{lens}: {rep.message}")
            continue
        res = _residuals(cam0, s0, obj, img)
        rms = float(np.sqrt(np.mean(np.concatenate([np.sum(r**2, axis=1) for r in res]))))
        if best is None or rms < best[0]:
            best = (rms, s0, cam0)
    if best is None:
        raise ValueError("no initial fit for the splined model: " + "; ".join(errors))
    _, s0, base = best
    cfg = state.get("cfg")
    if cfg is None:
        cfg = config_for(base, np.concatenate(img), knots, fov_deg)
        state["cfg"] = cfg
    max_angle = field_angle(base, np.concatenate(img))
    cam = fit_to_model(base, cfg, max_angle=max_angle)
    if "spline_center" not in state:
        # the smoothness prior's centre: this parametric fit (within the observed field), so that
        # the prior pulls towards the lens the data show, not towards the plain stereographic
        # projection (a 180-degree fisheye is 0.4 normalised units away from it at its edge); the
        # fit itself is recorded so that the uncertainty can count the centre's own error
        state["spline_center"] = (cam.dist.copy(), base.lens_model,
                                  {"lens_model": base.lens_model, "params": base.params.tolist(),
                                   "max_angle_rad": max_angle})  # fmt: skip
    return _Solve(cam.K.copy(), cam.dist.copy(), s0.rvecs, s0.tvecs), cam


def calibrate(
    observations: Sequence[Detection],
    board: Any = None,
    model: str = "opencv5",
    *,
    image_size: tuple[int, int] | None = None,
    outlier_rejection: bool = True,
    outlier_sigma: float = 4.0,
    outlier_floor_px: float = 0.1,
    max_iterations: int = 20,
    fix_aspect_ratio: bool = False,
    min_views: int = 3,
    regularization: bool | float = True,
    board_warp: bool = False,
    spline_knots: tuple[int, int] = SPLINE_KNOTS,
    spline_fov_deg: int | None = None,
) -> Calibration:
    """Calibrate one camera from board observations.

    Parameters
    ----------
    observations : sequence of Detection
        Views of the board (:func:`camoptics.calibration.detect.detect_sources`); their ``object_points``
        (metres) and ``image_points`` (px) are used.
    board : Board, optional
        The target (only recorded; the observations carry the geometry).
    model : str
        ``"opencv4" | "opencv5" | "opencv8" | "opencv12" | "opencv14" | "fisheye"``, or
        ``"splined"`` (the splined stereographic model of :mod:`camoptics.calibration.splined`, with
        ``spline_knots`` and ``spline_fov_deg``; a full name ``"splined_order=3_Nx=.._Ny=.._
        fov_x_deg=.."`` fixes the configuration).
    image_size : (int, int), optional
        ``(width, height)`` px; default the most common size among the views (views of another
        size are skipped by name).
    outlier_rejection : bool
        mrcal's rule: ``sigma`` is the RMS per coordinate of the inlier residuals; while a
        coordinate lies beyond ``max((outlier_sigma + 1) sigma, outlier_floor_px)``, drop every
        point with a coordinate beyond ``max(outlier_sigma sigma, outlier_floor_px)`` and re-solve.
        On the tutorial corners of left*.jpg it drops mrcal 2.2's 18 points (the old rule, a
        robust per-point sigma, dropped 13); the K-fold cross-validated RMS of every real set
        moved by under 0.2 %. ``False``: plain OpenCV.
    fix_aspect_ratio : bool
        Keep fx = fy (OpenCV's CALIB_FIX_ASPECT_RATIO).
    min_views : int
        Fewest views accepted.
    regularization : bool or float
        Solve with a Gaussian prior on the distortion terms (each coefficient ~ N(0, s^2), s =
        :data:`camoptics.calibration.solver.DISTORTION_PRIOR_SIGMA` = 0.1, or the float given; the
        rational denominator terms five times tighter) and on the principal point (image centre
        +- 10 % of the width): the posterior mode. On by default: it keeps the extrapolation beyond
        the data sane (boards only in the image centre: 1.9-3.6 px median worst-point error over
        six renders instead of 19-24 px, and no 300 px failures), moves the focal length of
        well-spread data by under 0.01 % and the cross-validated error of the real sets by under
        1 % (:mod:`camoptics.calibration.solver` has the measurements). The shrinkage it brings is in
        the reported projection uncertainty
        (:func:`camoptics.calibration.uncertainty.covariance_with_model_error`). ``False``: no prior
        (without ``board_warp`` and with ``outlier_rejection=False`` the solve is plain OpenCV's);
        the splined model is always regularised (its smoothness prior is part of the model); the
        fisheye model only with a float (``True`` leaves it unregularised: the default was
        measured on the pinhole family only).
    board_warp : bool
        Also estimate the board's flex (mrcal's two-parameter ``calobject_warp``, metres at the
        board centre; ``Calibration.board_warp_m``).
    spline_knots : (int, int)
        Control points ``(Nx, Ny)`` of the splined model.
    spline_fov_deg : int, optional
        Horizontal field of view of the splined model's knot grid, degrees; default from an
        initial parametric fit, wide enough for the image (within 10 degrees of the observed
        field angles).

    Returns
    -------
    Calibration

    Raises
    ------
    ValueError
        Too few views; views all nearly parallel to the image plane; a fisheye solve that does
        not converge; an unknown model.
    """
    from camoptics.calibration.splined import SplineConfig, is_splined

    splined = is_splined(model)
    spline_cfg = None
    if splined and model != "splined":
        spline_cfg = SplineConfig.parse(model)
    elif splined:
        SplineConfig(int(spline_knots[0]), int(spline_knots[1]), 90)  # checks the knot count
    if model not in MODEL_FLAGS and not splined:
        raise ValueError(
            f"model must be one of {', '.join(MODEL_FLAGS)} or splined, got {model!r}"
        )
    # the splined model is always regularised: its smoothness prior is part of the model
    prior_spec: dict[str, Any] | None = {} if splined else None
    # True: the default prior, measured on the pinhole family only (the solver's docstring); the
    # Kannala-Brandt fisheye is solved without one unless a 1-sigma is given (no fisheye
    # measurement backs a default, and issue 20's planner predicts its unregularised sigma)
    default_off = regularization is True and model == "fisheye"
    if not splined and not default_off and regularization is not False and regularization is not None:
        from camoptics.calibration.solver import DISTORTION_PRIOR_SIGMA

        sig = DISTORTION_PRIOR_SIGMA if regularization is True else float(regularization)
        if not sig > 0:
            raise ValueError(f"regularization must be True, False or a 1-sigma > 0, got {regularization}")
        prior_spec = {"coefficient_sigma": sig}
    obs_all = list(observations)
    if not obs_all:
        raise ValueError("expected board observations, got none (no board was detected)")
    obs, skipped, size = _split_by_size(obs_all, image_size)
    few = [
        (o.name, f"only {len(o.ids)} points (at least {_MIN_POINTS} needed)")
        for o in obs
        if len(o.ids) < _MIN_POINTS
    ]
    skipped += few
    obs = [o for o in obs if len(o.ids) >= _MIN_POINTS]
    if len(obs) < min_views:
        raise ValueError(
            f"calibration needs at least {min_views} views of the board, got "
            f"{len(obs)} usable of {len(obs_all)}; add views with the board tilted "
            "and moved into the image corners"
        )
    warnings: list[str] = []
    tilt = _max_tilt_deg(obs, size)
    if tilt < 2.0:
        raise ValueError(
            f"all {len(obs)} views are nearly parallel to the image plane (largest "
            f"tilt {tilt:.1f} deg): the focal length is unobservable; tilt the board "
            "by 20-45 deg in several views"
        )
    allpts = np.concatenate([o.image_points for o in obs])
    cov_frac = _coverage(allpts, size)
    level = 0
    if cov_frac < 0.25:
        if prior_spec is None:
            warnings.append(
                f"the board covers only {100 * cov_frac:.0f}% of the image (10x10 cells): "
                "distortion is extrapolated outside it; higher-order terms fixed at 0; "
                "move the board into the image corners"
            )
            level = 1
        else:
            # the prior holds the unconstrained terms near 0 and says how uncertain they are
            warnings.append(
                f"the board covers only {100 * cov_frac:.0f}% of the image (10x10 cells): "
                "distortion is extrapolated outside it (regularised; see the uncertainty at the "
                "corners); move the board into the image corners"
            )

    obj = [o.object_points for o in obs]
    img = [o.image_points for o in obs]
    ids = [o.ids for o in obs]
    masks = [np.ones(len(o.ids), bool) for o in obs]
    outliers: list[Outlier] = []
    dropped_views: set[int] = set()

    from camoptics.calibration.solver import board_extent

    extent = board_extent(obj)
    refining = splined or prior_spec is not None or board_warp
    nonlocal_state: dict[str, Any] = {"cfg": spline_cfg}

    def solve(level: int, seed: _Solve | None) -> tuple[_Solve, CameraModel, list[str]]:
        use = [k for k in range(len(obs)) if k not in dropped_views]
        o_ = [obj[k][masks[k]] for k in use]
        i_ = [img[k][masks[k]] for k in use]
        fixed = _fixed_for(model, level) if not splined else []
        if splined:
            if seed is None:
                s, cam0 = _spline_start(o_, i_, size, nonlocal_state, spline_knots, spline_fov_deg)
            else:  # the previous solution, on the views still in use
                poses = nonlocal_state["poses"]
                s = _Solve(seed.K, seed.dist, [poses[k][0] for k in use], [poses[k][1] for k in use], seed.warp)
                cam0 = CameraModel(size, seed.K, seed.dist, nonlocal_state["cfg"].name)
        elif model == "fisheye":
            s = _solve_fisheye(o_, i_, size, seed, fixed)
            cam0 = CameraModel(size, s.K, s.dist, model)
        else:
            s = _solve_pinhole(o_, i_, size, model, fixed, fix_aspect_ratio)
            cam0 = CameraModel(size, s.K, s.dist, model)
        if refining:
            spec = prior_spec
            if splined and prior_spec is not None and "spline_center" in nonlocal_state:
                c0, lens0, fit0 = nonlocal_state["spline_center"]
                spec = {**prior_spec, "spline_center": c0, "spline_center_from": lens0, "spline_center_fit": fit0}
            s, cam0, nonlocal_state["prior"] = _refine(
                cam0, s, o_, i_, fixed, fix_aspect_ratio, spec, board_warp, extent
            )
        nonlocal_state["poses"] = {k: (r, t) for k, r, t in zip(use, s.rvecs, s.tvecs, strict=True)}
        return s, cam0, fixed

    s, cam, fixed = solve(level, None)
    # Zhang 2000, 3.3: with every board parallel to the image plane, focal length and distance
    # trade off; distortion then "fixes" the focal length wrongly (9 % off in the tests)
    tilts = [
        math.degrees(math.acos(min(1.0, abs(rvec_tvec_to_T(r, t)[2, 2]))))
        for r, t in zip(s.rvecs, s.tvecs, strict=True)
    ]
    if max(tilts) < _MIN_TILT_DEG:
        raise ValueError(
            f"all {len(obs)} views are nearly parallel to the image plane (largest tilt "
            f"{max(tilts):.1f} deg): the focal length is unobservable; tilt the board by "
            "20-45 deg in several views"
        )
    def fold_check(s: _Solve, cam: CameraModel, fixed: list[str], level: int, when: str) -> tuple[
            _Solve, CameraModel, list[str], int]:
        """Refuse a model that folds among its own observations: fix higher terms and re-solve."""
        while True:
            rep = check_valid_region(
                cam,
                np.concatenate([img[k][masks[k]] for k in range(len(obs)) if k not in dropped_views]),
            )
            why = rep.message if not rep.covers_points else _degenerate(cam)
            if why is None or level >= 2 or not _fixed_for(model, level + 1):
                break
            warnings.append(f"{when}{why}; re-solved with {', '.join(_fixed_for(model, level + 1))}")
            level += 1
            s, cam, fixed = solve(level, None)
        if not rep.covers_points:
            from camoptics.calibration.models import InvalidDistortionError

            raise InvalidDistortionError(rep.message)
        return s, cam, fixed, level

    s, cam, fixed, level = fold_check(s, cam, fixed, level, "")

    if outlier_rejection:
        for it in range(1, max_iterations + 1):
            use = [k for k in range(len(obs)) if k not in dropped_views]
            res = _residuals(
                cam, s, [obj[k][masks[k]] for k in use], [img[k][masks[k]] for k in use], extent
            )
            allr = np.concatenate(res)
            # mrcal's rule (markOutliers): sigma is the RMS per coordinate of the inliers; when a
            # coordinate lies beyond (outlier_sigma + 1) sigma, every point with a coordinate
            # beyond outlier_sigma sigma goes, and the camera is re-solved
            sig_c = float(np.sqrt(np.mean(allr**2)))
            if not np.any(np.abs(allr) > max((outlier_sigma + 1) * sig_c, outlier_floor_px)):
                break
            thr = max(outlier_sigma * sig_c, outlier_floor_px)
            n_new = 0
            for k, r in zip(use, res, strict=True):
                norm = np.linalg.norm(r, axis=1)
                bad = np.flatnonzero(np.max(np.abs(r), axis=1) > thr)
                if bad.size == 0:
                    continue
                where = np.flatnonzero(masks[k])[bad]
                for j, nb in zip(where, norm[bad], strict=True):
                    outliers.append(
                        Outlier(
                            obs[k].name,
                            int(ids[k][j]),
                            float(nb),
                            f"residual {nb:.3f} px: a coordinate beyond {thr:.3f} px "
                            f"({outlier_sigma:g} x the RMS {sig_c:.3f} px per coordinate), "
                            f"iteration {it}",
                        )
                    )
                masks[k][where] = False
                n_new += where.size
                if masks[k].sum() < _MIN_POINTS:
                    dropped_views.add(k)
                    skipped.append(
                        (
                            obs[k].name,
                            f"fewer than {_MIN_POINTS} points left after outlier rejection",
                        )
                    )
            if n_new == 0:
                break
            if len(obs) - len(dropped_views) < min_views:
                raise ValueError(
                    f"outlier rejection left fewer than {min_views} views; the "
                    "observations disagree (wrong board size or square size?)"
                )
            s, cam, fixed = solve(level, s if model == "fisheye" or splined else None)

    if outliers:
        # again on the final model: a re-solve after rejection can fold where the first solve did
        # not (cam_1.mp4 of the ChArUco videos folded 741 px from the principal point, unreported)
        s, cam, fixed, level = fold_check(s, cam, fixed, level, "after outlier rejection: ")
    if not cam.is_fisheye and not cam.is_splined:
        final = check_valid_region(cam)
        if not final.covers_image:
            # monotone where the board was seen, folding beyond: undistorting there is wrong (a
            # fisheye's polynomial may fold in the black corners outside its image circle)
            warnings.append(
                f"the {cam.lens_model} distortion folds {final.valid_radius_px:.0f} px from the "
                f"principal point (field angle {math.degrees(final.valid_angle_rad):.1f} deg), inside the "
                f"image: {100 * (1 - final.valid_fraction):.0f}% of the image border lies beyond it, where "
                "the model projects and undistorts wrongly; add views there or use fewer terms"
            )
    use = [k for k in range(len(obs)) if k not in dropped_views]
    # residuals of all points of the used views (outliers included) for reporting
    res_all = _residuals(cam, s, [obj[k] for k in use], [img[k] for k in use], extent)
    in_res = [r[masks[k]] for k, r in zip(use, res_all, strict=True)]
    sq = np.concatenate([np.sum(r**2, axis=1) for r in in_res])
    rms = float(np.sqrt(np.mean(sq)))
    per_view = np.array([float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) for r in in_res])
    free = _free_params(cam, fixed, fix_aspect_ratio)
    prior_used = nonlocal_state.get("prior")
    pc = _parameter_covariance(
        cam, s, [obj[k] for k in use], [img[k] for k in use], [masks[k] for k in use],
        free, fix_aspect_ratio, prior_used, board_warp, extent,
    )  # fmt: skip
    fi = [cam.param_names.index(n) for n in free]
    cov = pc.covariance[np.ix_(fi, fi)]
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    fx_rel = sd[free.index("fx")] / cam.fx
    if fx_rel > 0.05:
        warnings.append(
            f"the focal length is poorly determined (fx {cam.fx:.1f} +- "
            f"{sd[free.index('fx')]:.1f} px): add views with more tilt"
        )
    return Calibration(
        model=cam,
        view_names=tuple(obs[k].name for k in use),
        T_cam_board=tuple(rvec_tvec_to_T(r, t) for r, t in zip(s.rvecs, s.tvecs, strict=True)),
        residuals_px=tuple(res_all),
        inliers=tuple(masks[k].copy() for k in use),
        point_ids=tuple(ids[k] for k in use),
        rms_px=rms,
        per_view_rms_px=per_view,
        param_names=tuple(free),
        covariance=cov,
        outliers=tuple(outliers),
        skipped=tuple(skipped),
        views_total=len(obs_all),
        warnings=tuple(warnings),
        prior=prior_used,
        board_warp_m=(float(s.warp[0]), float(s.warp[1])) if board_warp else None,
        board_warp_std_m=(
            (float(pc.warp_std_m[0]), float(pc.warp_std_m[1]))
            if board_warp and pc.warp_std_m is not None
            else None
        ),
        board_extent_m=extent if board_warp else None,
    )


def held_parameters(model: str, image_points: NDArray[np.float64], image_size: tuple[int, int]) -> tuple[str, ...]:
    """The intrinsic parameters :func:`calibrate` holds at zero from the start for views whose
    corners are ``image_points`` (px): the higher-order terms when the corners cover less than
    25 % of the image's 10 x 10 cells (a fold found later may hold more), in the default solve
    (no ``regularization``, which holds nothing). For predictions of what a planned capture will
    give (:mod:`camoptics.calibration.plan`)."""
    if model not in MODEL_FLAGS:
        raise ValueError(f"model must be one of {', '.join(MODEL_FLAGS)}, got {model!r}")
    pts = np.asarray(image_points, np.float64).reshape(-1, 2)
    level = 1 if pts.size == 0 or _coverage(pts, cast("tuple[int, int]", tuple(image_size))) < 0.25 else 0
    names: set[str] = set()
    for f in _fixed_for(model, level):
        names.update(_FIXED_NAMES.get(f, ()))
    return tuple(n for n in ("k1", "k2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tx", "ty") if n in names)
