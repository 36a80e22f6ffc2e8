"""The projection uncertainty a calibration from given board views will have, before capturing them.

The uncertainty of a calibration (:mod:`camoptics.calibration.uncertainty`) depends on the corner
noise and on *where the boards were*: the Jacobian of the reprojection residuals over the
intrinsics and every board pose, evaluated at the solution. Nothing in it needs the images, so
it can be evaluated for boards not yet captured: project the board corners through the camera at
the planned poses, build the same Jacobian, assume a corner noise (pixels per coordinate,
measured on the views already captured or assumed) and propagate. That is mrcal's "dance" study [1]_
and the prediction step of Calibration Wizard [2]_.

:func:`predicted_covariance` does it through :func:`~camoptics.calibration.uncertainty.parameter_covariance`
itself. :class:`CapturePredictor` is the same number in block form, fast enough to score
thousands of candidate poses: with the normal matrix ``[[U, W], [W^T, V]]`` (``U`` intrinsics,
``V`` block-diagonal over views) and ``S = U - W V^-1 W^T`` (the Schur complement of bundle
adjustment [3]_), the
covariance of a projection whose gradient is ``[a_0, a_1 .. a_M]`` is
``sigma^2 (g S^-1 g^T + sum_i a_i V_i^-1 a_i^T)`` with ``g = a_0 - sum_i a_i V_i^-1 W_i^T``; adding a
view adds one term to each sum. :func:`planning_model` chooses the camera to evaluate it with
when the current estimate cannot be trusted beyond its data (its radial trend extrapolated
through the lowest-order undistortion term, as Fitzgibbon models distortion [4]_).

References
----------
.. [1] D. Kogan, mrcal documentation, "Projection uncertainty" (uncertainty.html,
   uncertainty-mean-frames.html) and "Tour of mrcal: choreographing a good calibration" (the
   dance study).
.. [2] S. Peng and P. Sturm, "Calibration Wizard: A Guidance System for Camera Calibration Based
   on Modelling Geometric and Corner Uncertainty", ICCV 2019.
.. [3] B. Triggs, P. McLauchlan, R. Hartley, A. Fitzgibbon, "Bundle Adjustment: A Modern
   Synthesis", 2000, sec. 6.1 (the Schur complement of the block-arrow normal matrix).
.. [4] A. W. Fitzgibbon, "Simultaneous linear estimation of multiple view geometry and lens
   distortion", CVPR 2001 (radial distortion modelled in the undistortion direction).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration.models import CameraModel
from camoptics.calibration.targets import Board
from camoptics.calibration.uncertainty import (
    ParameterCovariance,
    named_pixels,
    parameter_covariance,
    project_with_jacobians,
)

__all__ = [
    "DEFAULT_NOISE_PX",
    "CapturePredictor",
    "CapturedView",
    "planning_model",
    "predicted_covariance",
    "predicted_summary",
    "search_pixels",
    "views_from_calibration",
    "views_from_detections",
    "worst_corner",
]

#: Corner noise (pixels per coordinate) assumed when none is measured: the median of what our
#: detector and solver leave on seven real public sets (dof-corrected RMS per coordinate of
#: ``camoptics calibrate``): OpenCV's samples/data left*.jpg 0.129, right*.jpg 0.132, the
#: dyfcalid/CameraCalibration fisheye images 0.189, mprib/caliscope's ChArUco test videos 0.127,
#: 0.135, 0.149, 0.145. It scales the predicted
#: figures only: the poses a plan chooses do not depend on it.
DEFAULT_NOISE_PX = 0.135

_CORNERS = ("top_left", "top_right", "bottom_left", "bottom_right")



# --------------------------------------------------------------------------------------------
# Views and the fast prediction


@dataclass(frozen=True, eq=False)
class CapturedView:
    """A board view as the prediction needs it: its pose and the board points seen.

    Attributes
    ----------
    rvec, tvec : ndarray, shape (3,)
        ``T_cam_board`` (Rodrigues radians, metres).
    object_points : ndarray, shape (N, 3)
        The points used (inliers), metres, board frame.
    image_points : ndarray, shape (N, 2) or None
        Where they were observed, pixels (``None`` for a planned view).
    name : str
    """

    rvec: NDArray[np.float64]
    tvec: NDArray[np.float64]
    object_points: NDArray[np.float64]
    image_points: NDArray[np.float64] | None = None
    name: str = ""

    @classmethod
    def planned(cls, board: Board, T_cam_board: ArrayLike, name: str = "") -> CapturedView:
        """A view of every board point at ``T_cam_board``."""
        T = np.asarray(T_cam_board, np.float64)
        rvec = np.asarray(cv2.Rodrigues(T[:3, :3])[0], np.float64).ravel()
        return cls(rvec, T[:3, 3].copy(), board.object_points(), None, name)

    @property
    def T_cam_board(self) -> NDArray[np.float64]:
        """4x4 pose, metres."""
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(self.rvec)[0]
        T[:3, 3] = self.tvec
        return T

def views_from_calibration(calibration: Any, observations: Sequence[Any],
                           ) -> tuple[CameraModel, list[CapturedView], list[str]]:
    """The model, the inlier views and the fixed parameter names of a ``Calibration``
    (:func:`camoptics.calibration.intrinsics.calibrate`) and its observations."""
    from camoptics.calibration.intrinsics import MODEL_FLAGS, held_parameters
    from camoptics.calibration.uncertainty import calibration_primitives

    model, rv, tv, objs, imgs, masks = calibration_primitives(calibration, observations)
    views = [CapturedView(r, t, o[m], q[m], n)
             for r, t, o, q, m, n in zip(rv, tv, objs, imgs, masks, calibration.view_names, strict=True)]
    fixed = [n for n in model.param_names if n not in calibration.param_names and n != "fy"]
    spec = getattr(calibration, "prior", None)
    if spec and spec.get("coefficient_sigma") is not None and model.lens_model in MODEL_FLAGS:
        # regularised (calibrate's default): the prediction has no prior, so it holds what the
        # unregularised solve would (k3 for boards covering under 25 % of the image), as for
        # planned views (held_parameters)
        held = held_parameters(model.lens_model, np.concatenate([v.image_points for v in views]), model.image_size)
        fixed = [n for n in model.param_names if n in fixed or n in held]
    return model, views, fixed

def views_from_detections(model: CameraModel, observations: Sequence[Any]) -> list[CapturedView]:
    """Views of detections whose poses are estimated through a known (or nominal) camera
    (``cv2.solvePnP`` on the undistorted rays); views the camera cannot place are left out."""
    out = []
    for o in observations:
        obj = np.asarray(o.object_points, np.float64)
        nrm = model.pixels_to_normalised(np.asarray(o.image_points, np.float64))
        ok = np.all(np.isfinite(nrm), axis=1)
        if ok.sum() < 4:
            continue
        good, r, t = cv2.solvePnP(obj[ok], nrm[ok], np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
        if not good or float(t.ravel()[2]) <= 0:
            continue
        out.append(CapturedView(np.asarray(r, np.float64).ravel(), np.asarray(t, np.float64).ravel(), obj[ok],
                                np.asarray(o.image_points, np.float64)[ok], o.name))
    return out

def search_pixels(model: CameraModel, shape: tuple[int, int] = (9, 7)) -> NDArray[np.float64]:
    """A grid of ``shape`` pixels spanning the corner pixel centres (the corners included)."""
    w, h = model.image_size
    X, Y = np.meshgrid(np.linspace(0, w - 1, shape[0]), np.linspace(0, h - 1, shape[1]))
    return np.stack([X.ravel(), Y.ravel()], -1)

class CapturePredictor:
    """Predicted projection uncertainty of a calibration from a set of views, view by view.

    Parameters
    ----------
    model : CameraModel
        The camera the Jacobians are evaluated at (the current estimate).
    noise_px : float
        Corner noise, pixels per coordinate.
    pixels : array_like, shape (G, 2)
        Where the uncertainty is evaluated (points at infinity seen there).
    fixed : sequence of str
        Intrinsic parameters the solve holds fixed.
    prior : bool
        Add a weak prior on the intrinsics (1-sigma: fx, fy of 100 %, the principal point half
        the image, 1 on each distortion coefficient) to the scores of :meth:`trial` and
        :meth:`worst`, so that the search is defined before the views constrain every parameter.
        :meth:`sigma` without the prior is what the views alone give.

    Notes
    -----
    Equal to :func:`~camoptics.calibration.uncertainty.parameter_covariance` +
    :func:`~camoptics.calibration.uncertainty.projection_uncertainty` (the tests check it to
    1e-6), through the Schur complement of the module notes.
    """

    def __init__(self, model: CameraModel, noise_px: float, pixels: ArrayLike, *, fixed: Sequence[str] = (),
                 prior: bool = True) -> None:
        if not noise_px > 0:
            raise ValueError(f"corner noise must be > 0 px, got {noise_px}")
        names = list(model.param_names)
        bad = [f for f in fixed if f not in names]
        if bad:
            raise ValueError(f"fixed parameters must be among {names}, got {bad}")
        self.model = model
        self.noise_px = float(noise_px)
        self.free = np.array([i for i, n in enumerate(names) if n not in fixed])
        self.pixels = np.asarray(pixels, np.float64).reshape(-1, 2)
        rays = model.unproject(self.pixels)
        self.valid = np.all(np.isfinite(rays), axis=1)
        self._p = rays[self.valid]
        _, d_int, _, dq_dp = project_with_jacobians(model, np.zeros(3), np.zeros(3), self._p)
        self._a0 = d_int[:, :, self.free]
        self._dq_dp = dq_dp
        P = len(self.free)
        sd = np.concatenate([[model.fx, model.fy, model.width / 2, model.height / 2], np.ones(len(names) - 4)])
        self._prior = np.diag(1.0 / sd[self.free] ** 2) if prior else np.zeros((P, P))
        self._blocks: list[tuple[NDArray[np.float64], ...]] = []
        self._S = np.zeros((P, P))
        G = self._p.shape[0]
        self._BC = np.zeros((G, 2, P))
        self._BDB = np.zeros((G, 2, 2))

    # -- building blocks ------------------------------------------------------------------

    def blocks(self, views: Sequence[CapturedView]) -> tuple[NDArray[np.float64], ...]:
        """The terms each view adds to the sums (stacked over views): its Schur term ``S_i``
        (K, P, P), ``B_i V_i^-1 W_i^T`` (K, G, 2, P) and ``B_i V_i^-1 B_i^T`` (K, G, 2, 2),
        with ``B_i`` the gradient of the mean-frames point w.r.t. the view's pose times M."""
        k = len(views)
        P = len(self.free)
        S = np.empty((k, P, P))
        C = np.empty((k, 6, P))
        D = np.empty((k, 6, 6))
        R = np.empty((k, 3, 3))
        dR = np.empty((k, 3, 3, 3))
        for i, v in enumerate(views):
            obj = np.asarray(v.object_points, np.float64)
            _, d_int, d_r, d_t = project_with_jacobians(self.model, v.rvec, v.tvec, obj)
            n = obj.shape[0]
            Ji = d_int[:, :, self.free].reshape(2 * n, P)
            Jp = np.concatenate([d_r, d_t], axis=2).reshape(2 * n, 6)
            W, V = Ji.T @ Jp, Jp.T @ Jp
            D[i] = np.linalg.inv(V)
            C[i] = D[i] @ W.T  # V^-1 W^T
            S[i] = Ji.T @ Ji - W @ C[i]
            rot, jac = cv2.Rodrigues(np.asarray(v.rvec, np.float64).reshape(3))
            R[i] = rot
            dR[i] = jac.reshape(3, 3, 3)  # [k, a, b] = dR_ab / d r_k
        # at infinity only the rotations act: x = R^T p is the direction in the board frame and
        # d(R x)/dr_k = dR/dr_k x; the translation columns of B are zero
        x = np.einsum("gb,kba->kga", self._p, R)
        dp_dr = np.einsum("kjab,kgb->kgaj", dR, x)
        B = np.einsum("gij,kgjl->kgil", self._dq_dp, dp_dr)  # (K, G, 2, 3) rotation part
        BC = B @ C[:, None, :3, :]
        BDB = np.einsum("kgil,klm,kgjm->kgij", B, D[:, :3, :3], B)
        return S, BC, BDB

    def add(self, view: CapturedView, index: int | None = None) -> None:
        """Add a captured or planned view (at position ``index`` of the view list; default last)."""
        S, BC, BDB = (a[0] for a in self.blocks([view]))
        self._blocks.insert(len(self._blocks) if index is None else index, (S, BC, BDB))
        self._S += S
        self._BC += BC
        self._BDB += BDB

    def remove(self, index: int) -> None:
        """Remove the view added ``index``-th."""
        S, BC, BDB = self._blocks.pop(index)
        self._S -= S
        self._BC -= BC
        self._BDB -= BDB

    @property
    def n_views(self) -> int:
        """Views added."""
        return len(self._blocks)

    def _variance(self, S: NDArray[np.float64], BC: NDArray[np.float64], BDB: NDArray[np.float64], m: int,
                  ) -> NDArray[np.float64]:
        """Worst-direction sigma for stacked states: S (..., P, P), BC (..., G, 2, P), BDB (..., G, 2, 2)."""
        sc = np.sqrt(np.clip(np.einsum("...ii->...i", S), 1e-300, None))
        Sinv = np.linalg.inv(S / sc[..., :, None] / sc[..., None, :])  # column-scaled for conditioning
        g = (self._a0 - BC / m) / sc[..., None, None, :]
        V = np.einsum("...gip,...pq,...gjq->...gij", g, Sinv, g, optimize=True) + BDB / m**2
        a, b, c = V[..., 0, 0], V[..., 0, 1], V[..., 1, 1]
        lam = 0.5 * (a + c) + np.sqrt(np.maximum(0.25 * (a - c) ** 2 + b * b, 0.0))
        return self.noise_px * np.sqrt(np.maximum(lam, 0.0))

    def _full(self, sig: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.full((*sig.shape[:-1], self.pixels.shape[0]), np.nan)
        out[..., self.valid] = sig
        return out

    def sigma(self, *, prior: bool = False) -> NDArray[np.float64]:
        """Worst-direction 1-sigma (pixels) at every pixel: ``inf`` everywhere when the views
        leave a parameter unconstrained (without the prior), NaN outside the valid region."""
        m = self.n_views
        if m == 0:
            return np.full(self.pixels.shape[0], np.inf)
        S = self._S + (self._prior if prior else 0.0)
        d = np.sqrt(np.clip(np.diag(S), 1e-300, None))
        w = np.linalg.eigvalsh(S / d[:, None] / d[None, :])
        if w[0] <= w[-1] * 1e-12:
            return np.full(self.pixels.shape[0], np.inf)
        return self._full(self._variance(S, self._BC, self._BDB, m))

    def worst(self, *, prior: bool = False) -> float:
        """The largest sigma over the valid pixels (``inf`` when unconstrained), pixels."""
        s = self.sigma(prior=prior)[self.valid]
        return float(np.max(s)) if s.size else math.nan

    def trial(self, views: Sequence[CapturedView] | tuple[NDArray[np.float64], ...], *,
              chunk: int = 128) -> NDArray[np.float64]:
        """Worst sigma over the pixels (with the prior) if each of ``views`` alone were added;
        ``views`` may be the stacked :meth:`blocks` of the candidates (computed once)."""
        S_c, BC_c, BDB_c = views if isinstance(views, tuple) else self.blocks(views)
        m = self.n_views + 1
        out = np.empty(len(S_c))
        for s in range(0, len(S_c), chunk):
            sl = slice(s, s + chunk)
            sig = self._variance(self._S + self._prior + S_c[sl], self._BC + BC_c[sl], self._BDB + BDB_c[sl], m)
            out[sl] = np.max(sig, axis=-1) if sig.shape[-1] else np.nan
        return out

def predicted_covariance(model: CameraModel, views: Sequence[CapturedView], noise_px: float, *,
                         fixed: Sequence[str] = ()) -> ParameterCovariance:
    """The state covariance a calibration from ``views`` would have with corner noise
    ``noise_px`` (pixels per coordinate): :func:`camoptics.calibration.uncertainty.parameter_covariance`
    at the views' poses, with the board points projected exactly through ``model``."""
    rv = np.array([v.rvec for v in views]).reshape(-1, 3)
    tv = np.array([v.tvec for v in views]).reshape(-1, 3)
    objs = [np.asarray(v.object_points, np.float64) for v in views]
    imgs = [model.project(o @ cv2.Rodrigues(r)[0].T + t) for o, r, t in zip(objs, rv, tv, strict=True)]
    return parameter_covariance(model, rv, tv, objs, imgs, sigma_px=noise_px, fixed=fixed)

def predicted_summary(model: CameraModel, views: Sequence[CapturedView], noise_px: float,
                      fixed: Sequence[str] = ()) -> tuple[dict[str, Any] | None, str | None]:
    """The ``projection_uncertainty_px`` object (:func:`~camoptics.calibration.uncertainty.uncertainty_summary`:
    centre, corners, 16 x 12 grid; None where invalid) a calibration from ``views`` would have,
    and ``None`` with the reason when the views leave a parameter unconstrained.

    Computed with :class:`CapturePredictor` (the same numbers as ``uncertainty_summary`` of
    :func:`predicted_covariance`, checked to 1e-6 in the tests, without inverting the whole state)."""
    if not views:
        return None, "no views"
    named = named_pixels(model.image_size)
    grid = search_pixels(model, (16, 12))
    pred = CapturePredictor(model, noise_px, np.concatenate([np.stack(list(named.values())), grid]), fixed=fixed,
                            prior=False)
    for v in views:
        pred.add(v)
    sig = pred.sigma()
    if np.isinf(sig).all():
        return None, (f"expected views that constrain all {len(pred.free)} free intrinsics, got {len(views)} "
                      "whose Jacobian is rank-deficient (add views, tilted and in other places)")

    def num(v: float) -> float | None:
        return float(v) if np.isfinite(v) else None

    out: dict[str, Any] = {k: num(v) for k, v in zip(named, sig[: len(named)], strict=True)}
    out["grid"] = [[float(x), float(y), num(v)] for (x, y), v in zip(grid, sig[len(named):], strict=True)]
    return out, None


def worst_corner(summary: dict[str, Any] | None) -> float | None:
    """The largest of the four image-corner figures of a ``projection_uncertainty_px`` summary
    (``inf`` when a corner is invalid, ``None`` without a summary)."""
    if summary is None:
        return None
    vals = [summary[k] for k in _CORNERS]
    return math.inf if any(v is None for v in vals) else float(max(vals))


# --------------------------------------------------------------------------------------------
# The camera to plan with


#: The distortion terms dropped, in order, from an estimate that folds inside the image.
_DROP_ORDER = {
    "opencv4": ("k2", "k1"),
    "opencv5": ("k3", "k2", "k1"),
    "opencv8": ("k6", "k5", "k4", "k3", "k2", "k1"),
    "opencv12": ("s4", "s3", "s2", "s1", "k6", "k5", "k4", "k3", "k2", "k1"),
    "opencv14": ("tx", "ty", "s4", "s3", "s2", "s1", "k6", "k5", "k4", "k3", "k2", "k1"),
    "fisheye": ("k4", "k3", "k2", "k1"),
}

def _distorted_normalised(model: CameraModel, px: NDArray[np.float64]) -> NDArray[np.float64]:
    """``K^-1 (u, v, 1)``: the distorted normalised coordinates of pixels."""
    y = (px[:, 1] - model.cy) / model.fy
    return np.stack([(px[:, 0] - model.cx - model.skew * y) / model.fx, y], -1)

def _trend_model(model: CameraModel, px: NDArray[np.float64], rays: NDArray[np.float64]) -> CameraModel | None:
    """``model`` with its radial terms refitted, over the whole image, to the radial trend it
    shows where it has data, extrapolated through the undistortion ``r_u = r_d (1 + c r_d^2)``
    (``theta = r_d (1 + c r_d^2)`` for the fisheye); tangential terms and K kept."""
    from scipy.optimize import least_squares

    if len(px) < 4:
        return None
    rd = np.linalg.norm(_distorted_normalised(model, px), axis=1)
    if model.is_fisheye:
        ru = np.arccos(np.clip(rays[:, 2], -1.0, 1.0))
    else:
        ru = np.linalg.norm(rays[:, :2] / rays[:, 2:3], axis=1)
    c = float(np.linalg.lstsq((rd**3)[:, None], ru - rd, rcond=None)[0][0])
    w, h = model.image_size
    X, Y = np.meshgrid(np.linspace(-0.5, w - 0.5, 33), np.linspace(-0.5, h - 0.5, 25))
    grid = np.stack([X.ravel(), Y.ravel()], -1)
    q = _distorted_normalised(model, grid)
    r = np.linalg.norm(q, axis=1)
    r_u = r * (1.0 + c * r * r)
    if np.any(np.diff(np.sort(r_u)) < 0) or np.any(r_u < 0):
        return None  # the extrapolated undistortion folds too (strong pincushion)
    u = q / np.maximum(r, 1e-12)[:, None]
    if model.is_fisheye:
        target = np.c_[np.sin(r_u)[:, None] * u, np.cos(r_u)]
    else:
        target = np.c_[u * r_u[:, None], np.ones(len(r))]
    names = list(model.coefficient_names)
    radial = [i for i, nm in enumerate(names) if nm.startswith("k")]

    def resid(x: NDArray[np.float64]) -> NDArray[np.float64]:
        d = model.dist.copy()
        d[radial] = x
        return (model.with_dist(d, model.lens_model).project(target) - grid).ravel()

    d = model.dist.copy()
    d[radial] = least_squares(resid, np.zeros(len(radial)), method="lm").x
    return model.with_dist(d, model.lens_model)

def planning_model(model: CameraModel, data_px: ArrayLike | None = None, *,
                   views: Sequence[CapturedView] = (), noise_px: float | None = None,
                   ) -> tuple[CameraModel, str | None]:
    """The camera to plan with, and a note when it is not ``model`` itself.

    Beyond the boards seen so far an estimate extrapolates: its higher-order terms are fitted
    to noise there, and it may even fold (stop being invertible) before the image corners. It
    then can say neither where a board near a corner will appear nor how a view there
    constrains the lens. The planner uses instead the radial trend the estimate shows where it
    has data (``data_px``, the observed corners; default the image inside a fold), extrapolated
    through the lowest-order *undistortion* term, ``r_u = r_d (1 + c r_d^2)`` (monotone for a
    barrel lens where the forward polynomial folds), with the lens model's radial terms refitted
    to it over the whole image, when

    - the estimate folds inside the image (a fisheye: before 90 degrees; beyond, it is the black
      outside a circular fisheye's image circle, where no board can be), or
    - ``views`` are given and the data do not rule the trend out: at every image corner the two
      differ by less than 3 sigma of the estimate's projection uncertainty with every term free
      (:func:`predicted_covariance` with ``noise_px``). Occam's choice: the lower-order model
      unless the data contradict it.

    Measured on a 640x480 lens with k1 -0.265, k3 0.25 seen by six centre-only boards: the
    trend model is 4-16 px from the true lens at the image corners, the folding estimate 23-41 px
    (a k3-held estimate of another draw, 143 px). If the trend model does not cover the image, the
    highest-order terms are dropped one at a time (the others refitted where there is data)
    until the model covers it. The plan's poses are physical (metres), so a capture made from
    them does not depend on this choice; the predicted figures after the plan do, and from a
    centre-only start they are rough: re-plan once the first planned views are captured.
    """
    from scipy.optimize import least_squares

    from camoptics.calibration.models import check_valid_region

    folds = not check_valid_region(model).covers_image
    if folds and model.is_fisheye and model.valid_angle >= math.pi / 2:
        # a circular fisheye's polynomial may fold in its black corners, beyond 90 degrees, where
        # no board can be: the image there is no image, and the estimate is kept (those corners
        # stay invalid; the worst over the image is over its valid region)
        return model, None
    if not folds and not views:
        return model, None
    names = list(model.coefficient_names)
    if data_px is None:
        w, h = model.image_size
        X, Y = np.meshgrid(np.linspace(0, w - 1, 33), np.linspace(0, h - 1, 25))
        px = np.stack([X.ravel(), Y.ravel()], -1)
        r = min(model.valid_radius(), math.hypot(w, h))
        px = px[np.hypot(px[:, 0] - model.cx, px[:, 1] - model.cy) < 0.9 * r]
    else:
        px = np.asarray(data_px, np.float64).reshape(-1, 2)
    rays = model.unproject(px)
    good = np.all(np.isfinite(rays), axis=1)
    px, rays = px[good], rays[good]
    trend = _trend_model(model, px, rays)
    trend_ok = trend is not None and check_valid_region(trend).covers_image
    if not folds:
        if not trend_ok or noise_px is None:
            return model, None
        assert trend is not None  # trend_ok
        corners = np.stack([v for k, v in named_pixels(model.image_size).items() if k != "center"])
        pred = CapturePredictor(model, noise_px, corners, prior=False)
        for v in views:
            pred.add(v)
        sig = pred.sigma()  # inf when the views do not constrain every term: nothing rules the trend out
        gap = np.linalg.norm(trend.project(model.unproject(corners)) - corners, axis=1)
        if np.any(gap >= 3.0 * sig):  # a NaN sigma (outside the valid region) rules nothing out
            return model, None
        return trend, ("the estimate is not determined at the image corners (the trend of its distortion where "
                       f"the boards were is within 3 sigma there: {', '.join(f'{g:.2g}' for g in gap)} px); planned "
                       "with that trend extrapolated (rough: re-plan after the first planned views)")
    if trend_ok:
        assert trend is not None  # trend_ok
        return trend, (f"the {model.lens_model} estimate folds inside the image; planned with its radial trend "
                       "where the boards were, extrapolated to the corners (rough: re-plan after the first "
                       "planned views)")
    dropped: list[str] = []
    for name in _DROP_ORDER.get(model.lens_model, ()):
        if name not in names:
            continue
        dropped.append(name)
        keep = [i for i, nm in enumerate(names) if nm not in dropped]
        d0 = model.dist.copy()
        d0[[names.index(nm) for nm in dropped]] = 0.0

        def resid(x: NDArray[np.float64], d0: NDArray[np.float64] = d0, keep: list[int] = keep) -> NDArray[np.float64]:
            d = d0.copy()
            d[keep] = x
            return (model.with_dist(d, model.lens_model).project(rays) - px).ravel()

        d = d0.copy()
        if keep and len(px) >= len(keep):
            d[keep] = least_squares(resid, d0[keep], method="lm").x
        simpler = model.with_dist(d, model.lens_model)
        if check_valid_region(simpler).covers_image:
            return simpler, (f"the {model.lens_model} estimate folds inside the image; planned with "
                             f"{', '.join(dropped)} = 0 and the other terms refitted to it where it has data "
                             "(rough: re-plan after the first planned views)")
    return model, None
