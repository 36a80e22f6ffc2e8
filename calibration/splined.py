"""The splined stereographic lens model: a B-spline correction field over the stereographic
projection, after mrcal's ``LENSMODEL_SPLINED_STEREOGRAPHIC``.

The model is mrcal's [1]_. A camera-frame point ``p`` is first projected stereographically [3]_
(normalised, focal length 1)::

    theta = atan2(|p_xy|, p_z),    u = p_xy / |p_xy| * 2 tan(theta / 2) = 2 p_xy / (|p| + p_z),

then corrected by two uniform B-spline [2]_ surfaces ``du = (du_x(u), du_y(u))`` whose control
points lie on a regular ``Nx x Ny`` grid in ``u``, and finally ``q = f (u + du) + c``. With every
control point at 0 the model is the plain stereographic projection. The grid spacing is set by
``fov_x_deg``: the in-bounds region (where each spline patch is centred on its knots) spans
``|u_x| <= 2 tan(fov_x / 4)`` and the same knot spacing vertically; outside it the nearest edge
patch is extrapolated, which keeps the projection continuous.

This module evaluates the model with its analytic derivatives. The control points are stored as
the distortion vector of :class:`camoptics.calibration.models.CameraModel` in mrcal's order (for knot row
``iy`` and column ``ix``, ``du_x`` at ``2 (iy Nx + ix)`` and ``du_y`` after it), and the lens-model
name carries the configuration (``splined_order=3_Nx=16_Ny=12_fov_x_deg=100``), so a model exports
to a mrcal ``.cameramodel`` by renaming it.

References
----------
.. [1] D. Kogan, mrcal documentation, "Lens models" (lensmodels.org,
   ``LENSMODEL_SPLINED_STEREOGRAPHIC``) and "Splined models" (splined-models.org): the projection,
   the knot layout and the configuration (order, Nx, Ny, fov_x_deg).
.. [2] C. de Boor, *A Practical Guide to Splines*, Springer, 1978, chapter IX (uniform
   B-splines; the cubic basis ``(1 - t)^3 / 6, (3 t^3 - 6 t^2 + 4) / 6, ...``).
.. [3] J. P. Snyder, *Map Projections: A Working Manual*, USGS Professional Paper 1395, 1987,
   chapter 21 (the stereographic projection, ``rho = 2 R tan(theta / 2)``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from camoptics.calibration.models import CameraModel

__all__ = [
    "SplineConfig",
    "config_for",
    "field_angle",
    "fit_to_model",
    "is_splined",
    "rays_to_u",
    "spline_correction",
    "splined_project",
    "splined_unproject",
    "u_to_rays",
]

_NAME = re.compile(r"^splined_order=(\d+)_Nx=(\d+)_Ny=(\d+)_fov_x_deg=(\d+)$")


def is_splined(lens_model: str) -> bool:
    """True for a splined lens-model name (``splined_order=..._Nx=..._Ny=..._fov_x_deg=...``)."""
    return str(lens_model).startswith("splined")


@dataclass(frozen=True)
class SplineConfig:
    """Configuration of a splined model (not optimised).

    Attributes
    ----------
    nx, ny : int
        Control points along x and y (at least ``order + 1`` each).
    fov_x_deg : int
        Horizontal field of view of the in-bounds region, whole degrees (mrcal stores an integer).
    order : int
        2 (quadratic, C1) or 3 (cubic, C2; mrcal's recommendation).
    """

    nx: int
    ny: int
    fov_x_deg: int
    order: int = 3

    def __post_init__(self) -> None:
        if self.order not in (2, 3):
            raise ValueError(f"spline order must be 2 or 3, got {self.order}")
        low = self.order + 1 if self.order == 3 else 3
        if self.nx < low or self.ny < low:
            raise ValueError(
                f"expected at least {low}x{low} knots for order {self.order}, got {self.nx}x{self.ny}"
            )
        if not 0 < self.fov_x_deg < 360:
            raise ValueError(f"fov_x_deg must be in (0, 360) degrees, got {self.fov_x_deg}")

    @property
    def name(self) -> str:
        """The lens-model name, e.g. ``splined_order=3_Nx=16_Ny=12_fov_x_deg=100``."""
        return f"splined_order={self.order}_Nx={self.nx}_Ny={self.ny}_fov_x_deg={self.fov_x_deg}"

    @property
    def mrcal_name(self) -> str:
        """mrcal's name of the same model (``LENSMODEL_SPLINED_STEREOGRAPHIC_order=...``)."""
        return "LENSMODEL_SPLINED_STEREOGRAPHIC_" + self.name[len("splined_") :]

    @property
    def n_coefficients(self) -> int:
        """``2 Nx Ny`` control values."""
        return 2 * self.nx * self.ny

    @property
    def u_edge(self) -> float:
        """Half-width of the in-bounds region in normalised stereographic ``u_x``."""
        return 2.0 * math.tan(math.radians(self.fov_x_deg) / 4.0)

    @property
    def segments_per_u(self) -> float:
        """Knot intervals per unit of ``u`` (mrcal's ``segments_per_u``)."""
        margin = 2 if self.order == 3 else 1
        return (self.nx - 1 - margin) / (2.0 * self.u_edge)

    def knots(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The knot positions ``(u_x of each column, u_y of each row)``."""
        s = self.segments_per_u
        return (
            (np.arange(self.nx, dtype=np.float64) - (self.nx - 1) / 2.0) / s,
            (np.arange(self.ny, dtype=np.float64) - (self.ny - 1) / 2.0) / s,
        )

    def coefficient_names(self) -> tuple[str, ...]:
        """``s{iy}_{ix}x``, ``s{iy}_{ix}y`` in storage order."""
        return tuple(f"s{iy}_{ix}{k}" for iy in range(self.ny) for ix in range(self.nx) for k in "xy")

    @classmethod
    def parse(cls, lens_model: str) -> SplineConfig:
        """Parse a lens-model name (ours or mrcal's ``LENSMODEL_SPLINED_STEREOGRAPHIC_...``)."""
        s = str(lens_model)
        if s.startswith("LENSMODEL_SPLINED_STEREOGRAPHIC_"):
            s = "splined_" + s[len("LENSMODEL_SPLINED_STEREOGRAPHIC_") :]
        m = _NAME.match(s)
        if m is None:
            raise ValueError(
                f'expected a splined lens model "splined_order=3_Nx=NX_Ny=NY_fov_x_deg=DEG", '
                f'got "{lens_model}"'
            )
        order, nx, ny, fov = (int(g) for g in m.groups())
        return cls(nx, ny, fov, order)


# --------------------------------------------------------------------------------------------
# Stereographic projection [3]


def rays_to_u(p: ArrayLike, jac: bool = False) -> tuple[NDArray[np.float64], ...]:
    """Normalised stereographic ``u = 2 p_xy / (|p| + p_z)`` of points ``(..., 3)``; with
    ``jac``, also ``du/dp`` ``(..., 2, 3)``. Defined everywhere but straight behind the camera."""
    p = np.asarray(p, dtype=np.float64)
    mag = np.linalg.norm(p, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = 2.0 / (mag + p[..., 2])
    u = p[..., :2] * scale[..., None]
    if not jac:
        return (u,)
    # d scale/dp = -scale^2 / 2 ([0, 0, 1] + p / |p|)
    A = -0.5 * scale * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        B = A / mag
    ds = B[..., None] * p
    ds[..., 2] += A
    du = p[..., :2, None] * ds[..., None, :]
    du[..., 0, 0] += scale
    du[..., 1, 1] += scale
    return u, du


def u_to_rays(u: ArrayLike) -> NDArray[np.float64]:
    """Unit rays ``(..., 3)`` for normalised stereographic ``u`` (inverse of :func:`rays_to_u`)."""
    u = np.asarray(u, dtype=np.float64)
    r2 = np.sum(u * u, axis=-1)
    # |u| = 2 tan(theta/2): sin(theta) = 4|u| / (4 + |u|^2), cos(theta) = (4 - |u|^2) / (4 + |u|^2)
    d = 4.0 + r2
    return np.concatenate([u * (4.0 / d)[..., None], ((4.0 - r2) / d)[..., None]], axis=-1)


# --------------------------------------------------------------------------------------------
# The B-spline correction field [2]


def _basis(t: NDArray[np.float64], order: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Uniform B-spline weights (n, order + 1) and their derivatives in the local coordinate."""
    if order == 3:
        t2, t3 = t * t, t * t * t
        w = np.stack(
            [(1 - t) ** 3 / 6, (3 * t3 - 6 * t2 + 4) / 6, (-3 * t3 + 3 * t2 + 3 * t + 1) / 6, t3 / 6],
            axis=-1,
        )
        g = np.stack([-((1 - t) ** 2) / 2, 1.5 * t2 - 2 * t, -1.5 * t2 + t + 0.5, t2 / 2], axis=-1)
        return w, g
    t2 = t * t
    w = np.stack([(4 * t2 - 4 * t + 1) / 8, (3 - 4 * t2) / 4, (4 * t2 + 4 * t + 1) / 8], axis=-1)
    g = np.stack([t - 0.5, -2 * t, t + 0.5], axis=-1)
    return w, g


def _locate(i: NDArray[np.float64], n: int, order: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """First control index of each sample's patch and the local coordinate (mrcal's clamping:
    beyond the grid the edge patch is extrapolated)."""
    if order == 3:
        i0 = np.clip(np.floor(np.nan_to_num(i, nan=0.0)), 1, n - 3).astype(np.int64)
        return i0 - 1, i - i0
    i0 = np.clip(np.floor(np.nan_to_num(i, nan=0.0) + 0.5), 1, n - 2).astype(np.int64)
    return i0 - 1, i - i0


def spline_correction(
    u: ArrayLike, coefficients: ArrayLike, cfg: SplineConfig, *, jac: bool = False
) -> tuple[NDArray[Any], ...]:  # float64, and intp for the control indices
    """The correction ``du(u)`` ``(..., 2)``.

    With ``jac``, also ``d du / du`` ``(..., 2, 2)``, the flat control-point indices ``(..., S)``
    (cell ``iy Nx + ix``; the coefficient of ``du_x`` is ``2 cell``, of ``du_y`` ``2 cell + 1``) and
    their weights ``(..., S)``, ``S = (order + 1)^2``: ``du_k = sum_s w_s c[2 idx_s + k]``.
    """
    u = np.asarray(u, dtype=np.float64)
    c = np.asarray(coefficients, dtype=np.float64).reshape(cfg.ny, cfg.nx, 2)
    shape = u.shape[:-1]
    uf = u.reshape(-1, 2)
    s = cfg.segments_per_u
    ix = uf[:, 0] * s + (cfg.nx - 1) / 2.0
    iy = uf[:, 1] * s + (cfg.ny - 1) / 2.0
    x0, tx = _locate(ix, cfg.nx, cfg.order)
    y0, ty = _locate(iy, cfg.ny, cfg.order)
    wx, gx = _basis(tx, cfg.order)
    wy, gy = _basis(ty, cfg.order)
    k = cfg.order + 1
    off = np.arange(k)
    rows = y0[:, None] + off[None, :]  # (n, k)
    cols = x0[:, None] + off[None, :]
    patch = c[rows[:, :, None], cols[:, None, :]]  # (n, k, k, 2)
    du = np.einsum("na,nb,nabk->nk", wy, wx, patch)
    if not jac:
        return (du.reshape(*shape, 2),)
    ddx = np.einsum("na,nb,nabk->nk", wy, gx, patch) * s
    ddy = np.einsum("na,nb,nabk->nk", gy, wx, patch) * s
    J = np.stack([ddx, ddy], axis=-1)  # [n, k(component), j(du_j)]
    idx = (rows[:, :, None] * cfg.nx + cols[:, None, :]).reshape(-1, k * k)
    w = (wy[:, :, None] * wx[:, None, :]).reshape(-1, k * k)
    return (
        du.reshape(*shape, 2),
        J.reshape(*shape, 2, 2),
        idx.reshape(*shape, k * k),
        w.reshape(*shape, k * k),
    )


# --------------------------------------------------------------------------------------------
# Normalised projection and its inverse


def splined_project(
    p: ArrayLike, coefficients: ArrayLike, cfg: SplineConfig, *, jac: bool = False
) -> tuple[NDArray[Any], ...]:  # float64, and intp for the control indices
    """``u + du(u)`` (normalised, before the camera matrix) of camera-frame points ``(..., 3)``.

    With ``jac``, also ``d(u + du)/dp`` ``(..., 2, 3)`` and the control indices and weights of
    :func:`spline_correction`.
    """
    if not jac:
        (u,) = rays_to_u(p)
        (du,) = spline_correction(u, coefficients, cfg)
        return (u + du,)
    u, du_dp = rays_to_u(p, jac=True)
    du, J, idx, w = spline_correction(u, coefficients, cfg, jac=True)
    M = J.copy()
    M[..., 0, 0] += 1.0
    M[..., 1, 1] += 1.0
    return u + du, M @ du_dp, idx, w


def splined_unproject(
    q: ArrayLike, coefficients: ArrayLike, cfg: SplineConfig, *, max_iter: int = 60
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Unit rays for normalised coordinates ``q = u + du(u)`` by Newton's method on ``u``.

    Returns the rays ``(..., 3)`` and a mask of points that converged (residual below 1e-13 in
    normalised units, i.e. ~1e-10 px) with a positive Jacobian determinant; other rays are NaN.
    """
    q = np.asarray(q, dtype=np.float64)
    shape = q.shape[:-1]
    t = q.reshape(-1, 2)
    finite = np.all(np.isfinite(t), axis=-1)
    u = np.where(finite[:, None], t, 0.0)
    idx = np.flatnonzero(finite)
    for _ in range(max_iter):
        if idx.size == 0:
            break
        du, J, _, _ = spline_correction(u[idx], coefficients, cfg, jac=True)
        e = u[idx] + du - t[idx]
        err = np.hypot(e[:, 0], e[:, 1])
        act = err > 1e-14 * np.maximum(1.0, np.hypot(t[idx, 0], t[idx, 1]))
        idx, e, J, err = idx[act], e[act], J[act], err[act]
        if idx.size == 0:
            break
        a, b = 1.0 + J[:, 0, 0], J[:, 0, 1]
        c, d = J[:, 1, 0], 1.0 + J[:, 1, 1]
        det = a * d - b * c
        det = np.where(np.abs(det) > 1e-300, det, 1e-300)
        step = np.stack([(d * e[:, 0] - b * e[:, 1]) / det, (-c * e[:, 0] + a * e[:, 1]) / det], -1)
        # halve steps that do not reduce the residual (stay on the near branch of a fold)
        lam = np.ones(idx.size)
        for _h in range(10):
            cand = u[idx] - lam[:, None] * step
            (dn,) = spline_correction(cand, coefficients, cfg)
            en = cand + dn - t[idx]
            worse = np.hypot(en[:, 0], en[:, 1]) >= err
            if not np.any(worse):
                break
            lam = np.where(worse, 0.5 * lam, lam)
        u[idx] = u[idx] - lam[:, None] * step
    du, J, _, _ = spline_correction(u, coefficients, cfg, jac=True)
    res = np.hypot(*(u + du - t).T)
    det = (1.0 + J[:, 0, 0]) * (1.0 + J[:, 1, 1]) - J[:, 0, 1] * J[:, 1, 0]
    ok = finite & (res <= 1e-13 * np.maximum(1.0, np.hypot(t[:, 0], t[:, 1]))) & (det > 0)
    rays = u_to_rays(u)
    rays[~ok] = np.nan
    return rays.reshape(*shape, 3), ok.reshape(shape)


# --------------------------------------------------------------------------------------------
# Starting a splined model from a parametric one


def _in_bounds_half(cfg: SplineConfig) -> tuple[float, float]:
    """Half-extents ``(u_x, u_y)`` of the in-bounds region."""
    h = 1.0 / cfg.segments_per_u
    if cfg.order == 3:
        return cfg.u_edge, (cfg.ny - 3) * h / 2
    return cfg.u_edge, (cfg.ny - 2) * h / 2


def _field_rays(model: CameraModel, points_px: ArrayLike, margin_deg: float) -> NDArray[np.float64]:
    """Rays of the observed points and of the image border up to ``margin_deg`` beyond the
    largest observed field angle."""
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    ro = model.unproject(pts)
    ro = ro[np.all(np.isfinite(ro), axis=1)]
    if ro.size == 0:
        raise ValueError("expected observed points the initial model can unproject, got none")
    th_obs = float(np.max(np.arccos(np.clip(ro[:, 2], -1, 1))))
    rb = model.unproject(model.image_border(64))
    rb = rb[np.all(np.isfinite(rb), axis=1)]
    rb = rb[np.arccos(np.clip(rb[:, 2], -1, 1)) <= th_obs + math.radians(margin_deg)]
    return np.concatenate([ro, rb])


def field_angle(model: CameraModel, points_px: ArrayLike, margin_deg: float = 10.0) -> float:
    """Largest field angle (radians) of the rays :func:`config_for` makes the knots hold."""
    r = _field_rays(model, points_px, margin_deg)
    return float(np.max(np.arccos(np.clip(r[:, 2], -1.0, 1.0))))


def config_for(
    model: CameraModel,
    points_px: ArrayLike,
    knots: tuple[int, int],
    fov_deg: int | None = None,
    *,
    order: int = 3,
    margin_deg: float = 10.0,
) -> SplineConfig:
    """A knot grid wide enough for the image of ``model``.

    The in-bounds region is made to hold the rays of the observed points and of the image
    border, the border only up to ``margin_deg`` beyond the largest observed field angle (a
    circular fisheye's black corners hold no rays worth knots), with 2 % to spare.

    Parameters
    ----------
    model : CameraModel
        A parametric fit of the camera.
    points_px : array_like, shape (..., 2)
        The observed corners, pixels.
    knots : (int, int)
        ``(Nx, Ny)``.
    fov_deg : int, optional
        Use this horizontal field of view (degrees) instead.
    """
    nx, ny = int(knots[0]), int(knots[1])
    if fov_deg is not None:
        return SplineConfig(nx, ny, int(fov_deg), order)
    (u,) = rays_to_u(_field_rays(model, points_px, margin_deg))
    ux, uy = float(np.max(np.abs(u[:, 0]))), float(np.max(np.abs(u[:, 1])))
    probe = SplineConfig(nx, ny, 90, order)
    hx, hy = _in_bounds_half(probe)
    u_edge = 1.02 * max(ux, uy * hx / hy)
    fov = math.ceil(math.degrees(4.0 * math.atan(u_edge / 2.0)))
    return SplineConfig(nx, ny, min(fov, 359), order)


def fit_to_model(
    model: CameraModel,
    cfg: SplineConfig,
    *,
    max_angle: float | None = None,
    smoothing: float = 1e-3,
) -> CameraModel:
    """The splined model (same fx, fy, cx, cy) closest to ``model`` over its valid rays.

    Linear least squares for the control values on a grid of 8 samples per knot interval over
    the knot grid, plus a small second-difference penalty (weight ``smoothing``) that fills in
    knots no valid ray reaches. ``max_angle`` (radians) limits the rays used to the field the
    parametric model was fitted on: beyond it a polynomial model extrapolates wildly.
    """
    from camoptics.calibration.models import CameraModel

    kx, ky = cfg.knots()
    gx = np.linspace(kx[0], kx[-1], 8 * (cfg.nx - 1) + 1)
    gy = np.linspace(ky[0], ky[-1], 8 * (cfg.ny - 1) + 1)
    U = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    rays = u_to_rays(U)
    q = model.project(rays)
    ok = np.all(np.isfinite(q), axis=1) & model.valid_mask(q)
    if max_angle is not None:
        ok &= np.arccos(np.clip(rays[:, 2], -1.0, 1.0)) <= max_angle
    back = model.unproject(q[ok])
    good = np.zeros(len(U), bool)
    good[np.flatnonzero(ok)] = np.sum(back * rays[ok], axis=1) > 1 - 1e-9
    f = np.array([model.fx, model.fy])
    c = np.array([model.cx, model.cy])
    target = (q[good] - c) / f - U[good]
    zero = np.zeros(cfg.n_coefficients)
    _, _, idx, w = spline_correction(U[good], zero, cfg, jac=True)
    ncell = cfg.nx * cfg.ny
    A = np.zeros((int(good.sum()), ncell))
    np.add.at(A, (np.arange(A.shape[0])[:, None], idx), w)
    rows = []
    for iy in range(cfg.ny):
        for ix in range(1, cfg.nx - 1):
            r = np.zeros(ncell)
            r[iy * cfg.nx + ix - 1 : iy * cfg.nx + ix + 2] = (1.0, -2.0, 1.0)
            rows.append(r)
    for ix in range(cfg.nx):
        for iy in range(1, cfg.ny - 1):
            r = np.zeros(ncell)
            r[(iy - 1) * cfg.nx + ix], r[iy * cfg.nx + ix], r[(iy + 1) * cfg.nx + ix] = 1.0, -2.0, 1.0
            rows.append(r)
    S = np.array(rows) * smoothing * math.sqrt(max(A.shape[0], 1))
    M = np.concatenate([A, S])
    coef = np.zeros((ncell, 2))
    for k in (0, 1):
        rhs = np.concatenate([target[:, k], np.zeros(S.shape[0])])
        coef[:, k] = np.linalg.lstsq(M, rhs, rcond=None)[0]
    K = np.array([[model.fx, 0.0, model.cx], [0.0, model.fy, model.cy], [0.0, 0.0, 1.0]])
    return CameraModel(model.image_size, K, coef.ravel(), cfg.name)
