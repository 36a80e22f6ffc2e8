"""Cross-validation: the projection difference between two camera models, and two half-calibrations.

Two calibrations of the same camera never share a coordinate frame exactly: each solve places the
mathematical camera slightly differently inside the housing. :func:`projection_diff` therefore
first fits the small transform (a rotation, for points at infinity) that best maps one model's
rays onto the other's over a *focus region*, as mrcal's ``projection_diff`` does [1]_ (the
rotation by Kabsch's method [2]_), and then reports
how far apart the two models project every point of the image.

:func:`cross_validate` calibrates two disjoint halves of the views and compares them: where the
half-models disagree, the data does not constrain the model. The difference should be of the size
the projection uncertainty of the halves predicts (``sqrt(sigma_a^2 + sigma_b^2)``); much larger
means the lens model cannot describe the lens (model error), not sampling noise.

References
----------
.. [1] D. Kogan, mrcal documentation, "Differencing" (differencing.html) and
   ``mrcal.projection_diff``: grid the imager, unproject with one model, fit the implied
   transformation over a focus region (default radius ``min(W, H) / 6`` about the centre), project
   with the other model, report the pixel difference.
.. [2] W. Kabsch, "A solution for the best rotation to relate two sets of vectors", Acta Cryst.
   A32, 1976 (the initial rotation).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from camoptics.calibration.models import CameraModel
from camoptics.calibration.uncertainty import (
    NAMED_POINTS,
    ParameterCovariance,
    named_pixels,
    projection_uncertainty,
)

__all__ = [
    "CrossValidation",
    "ProjectionDiff",
    "cross_validate",
    "cross_validate_calibration",
    "projection_diff",
    "split_views",
]


@dataclass(frozen=True, eq=False)
class ProjectionDiff:
    """Result of :func:`projection_diff`.

    Attributes
    ----------
    xs, ys : ndarray, shapes (nx,), (ny,)
        Grid coordinates, pixels (spanning the corner pixel centres).
    diff_px : ndarray, shape (ny, nx)
        ``|project_b(T_b_a p_a) - q|`` in pixels; NaN where either model is invalid.
    vectors_px : ndarray, shape (ny, nx, 2)
        The difference vectors ``project_b(T_b_a p_a) - q``, pixels.
    R_b_a : ndarray, shape (3, 3)
        The fitted rotation (camera-a frame to camera-b frame).
    t_b_a : ndarray, shape (3,)
        The fitted translation, metres (zero at infinity).
    named_px : dict
        Difference at ``center``, ``top_left``, ``top_right``, ``bottom_left``, ``bottom_right``.
    distance : float
        Distance of the compared points, metres (``inf``: directions).
    focus_radius_px : float
        Radius of the fit region around ``focus_center``, pixels.
    """

    xs: NDArray[np.float64]
    ys: NDArray[np.float64]
    diff_px: NDArray[np.float64]
    vectors_px: NDArray[np.float64]
    R_b_a: NDArray[np.float64]
    t_b_a: NDArray[np.float64]
    named_px: dict[str, float | None]
    distance: float
    focus_radius_px: float
    focus_center: tuple[float, float] = (0.0, 0.0)

    @property
    def rotation_deg(self) -> float:
        """Angle of the fitted rotation, degrees."""
        return float(np.degrees(np.linalg.norm(Rotation.from_matrix(self.R_b_a).as_rotvec())))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (``projection_diff_px``: named points, median, max; the fit)."""
        d = self.diff_px[np.isfinite(self.diff_px)]
        return {
            "projection_diff_px": {
                **self.named_px,
                "median": float(np.median(d)) if d.size else None,
                "max": float(np.max(d)) if d.size else None,
            },
            "implied_rotation_deg": self.rotation_deg,
            "implied_translation_m": self.t_b_a.tolist(),
            "distance_m": None if math.isinf(self.distance) else self.distance,
            "focus_radius_px": self.focus_radius_px,
            "grid": [
                [float(x), float(y), None if not np.isfinite(self.diff_px[j, i]) else float(self.diff_px[j, i])]
                for j, y in enumerate(self.ys)
                for i, x in enumerate(self.xs)
            ],
        }


def _kabsch(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation R minimising sum |b - R a|^2 (Kabsch 1976)."""
    H = a.T @ b
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    return Vt.T @ D @ U.T


def projection_diff(
    model_a: CameraModel,
    model_b: CameraModel,
    *,
    grid: tuple[int, int] = (40, 30),
    distance: float = math.inf,
    focus_center: ArrayLike | None = None,
    focus_radius: float | None = None,
) -> ProjectionDiff:
    """Projection difference between two models after fitting the implied transform.

    Parameters
    ----------
    model_a, model_b : CameraModel
        Two models of the same camera (same image size).
    grid : (nx, ny)
        Evaluation grid over the image, default 40 x 30 points.
    distance : float
        Distance of the compared points along model a's rays, metres; ``inf`` (default) fits
        a rotation only, a finite distance fits a rotation and a translation.
    focus_center : array_like (2,), optional
        Centre of the fit region, pixels; default the image centre.
    focus_radius : float, optional
        Radius of the fit region, pixels; default ``min(W, H) / 6`` (mrcal's default). ``0`` fits
        no transform (compares the models in their own frames); ``inf`` uses the whole image.

    Returns
    -------
    ProjectionDiff

    Notes
    -----
    The rotation (and translation) start from the Kabsch alignment of the two models' unit rays
    over the focus region and are refined by least squares on the pixel differences there.
    """
    if tuple(model_a.image_size) != tuple(model_b.image_size):
        raise ValueError(
            f"expected two models of the same image size, got {model_a.image_size} and {model_b.image_size}"
        )
    if not distance > 0:
        raise ValueError(f"distance must be > 0 metres (inf for directions), got {distance}")
    nx, ny = grid
    if nx < 2 or ny < 2:
        raise ValueError(f"expected a grid of at least 2x2 points, got {nx}x{ny}")
    w, h = model_a.image_size
    xs = np.linspace(0.0, w - 1.0, nx)
    ys = np.linspace(0.0, h - 1.0, ny)
    X, Y = np.meshgrid(xs, ys)
    named = named_pixels(model_a.image_size)
    q = np.concatenate([np.stack([X, Y], -1).reshape(-1, 2), np.stack(list(named.values()))])
    fc = np.array([(w - 1) / 2.0, (h - 1) / 2.0]) if focus_center is None else np.asarray(focus_center, float)
    radius = min(w, h) / 6.0 if focus_radius is None else float(focus_radius)
    if radius < 0:
        raise ValueError(f"focus_radius must be >= 0 pixels (inf for the whole image), got {radius}")
    at_inf = math.isinf(distance)
    va = model_a.unproject(q)
    pa = va if at_inf else va * distance
    R = np.eye(3)
    t = np.zeros(3)
    if radius > 0:
        vb = model_b.unproject(q)
        inside = np.hypot(q[:, 0] - fc[0], q[:, 1] - fc[1]) <= radius
        fit = inside & np.all(np.isfinite(va), -1) & np.all(np.isfinite(vb), -1)
        if fit.sum() < 3:
            # a small radius on a coarse grid: fit over a dense grid of the focus disc instead
            g = np.linspace(-radius, radius, 15)
            G = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
            G = G[np.hypot(G[:, 0], G[:, 1]) <= radius] + fc
            q_fit, va_fit = G, model_a.unproject(G)
        else:
            q_fit, va_fit = q[fit], va[fit]
        ok = np.all(np.isfinite(va_fit), -1)
        q_fit, va_fit = q_fit[ok], va_fit[ok]
        if q_fit.shape[0] < 3:
            raise ValueError(f"expected valid pixels in the focus region, got {q_fit.shape[0]}")
        R = _kabsch(va_fit, model_b.unproject(q_fit))
        pa_fit = va_fit if at_inf else va_fit * distance

        def resid(x: NDArray[np.float64]) -> NDArray[np.float64]:
            Rx = Rotation.from_rotvec(x[:3]).as_matrix() @ R
            tx = np.zeros(3) if at_inf else x[3:]
            r = model_b.project(pa_fit @ Rx.T + tx) - q_fit
            return np.nan_to_num(r, nan=1e6).ravel()

        x0 = np.zeros(3 if at_inf else 6)
        sol = least_squares(resid, x0, method="lm" if q_fit.size >= x0.size else "trf", xtol=1e-14, ftol=1e-14)
        R = Rotation.from_rotvec(sol.x[:3]).as_matrix() @ R
        if not at_inf:
            t = sol.x[3:].copy()
    qb = model_b.project(pa @ R.T + t)
    vec = qb - q
    d = np.linalg.norm(vec, axis=-1)
    n = nx * ny
    named_vals = {k: (float(v) if np.isfinite(v) else None) for k, v in zip(NAMED_POINTS, d[n:], strict=True)}
    return ProjectionDiff(
        xs=xs,
        ys=ys,
        diff_px=d[:n].reshape(ny, nx),
        vectors_px=vec[:n].reshape(ny, nx, 2),
        R_b_a=R,
        t_b_a=t,
        named_px=named_vals,
        distance=float(distance),
        focus_radius_px=radius,
        focus_center=(float(fc[0]), float(fc[1])),
    )


# --------------------------------------------------------------------------------------------
# Two half-calibrations


def split_views(n_views: int, method: str = "alternate") -> tuple[list[int], list[int]]:
    """Two disjoint halves of ``range(n_views)``: ``alternate`` (even / odd, as mrcal's
    cross-validation example; neighbouring captures in time go to different halves) or ``halves``
    (first / second half)."""
    if n_views < 2:
        raise ValueError(f"expected at least 2 views to split, got {n_views}")
    idx = list(range(n_views))
    if method == "alternate":
        return idx[0::2], idx[1::2]
    if method == "halves":
        return idx[: (n_views + 1) // 2], idx[(n_views + 1) // 2 :]
    raise ValueError(f'split method "{method}" is invalid, it must be one of [\'alternate\', \'halves\']')


@dataclass(frozen=True, eq=False)
class CrossValidation:
    """Result of :func:`cross_validate`.

    Attributes
    ----------
    diff : ProjectionDiff
        Between the two half-models.
    views_a, views_b : list of int
        Indices of the views in each half.
    model_a, model_b : CameraModel
    predicted_px : dict
        ``sqrt(sigma_a^2 + sigma_b^2)`` at the named points (pixels) when the halves'
        covariances are known, the 1-sigma size the difference should have.
    predicted_map_px : ndarray (ny, nx) or None
        The same on the grid of ``diff``.
    in_data : ndarray (ny, nx) of bool or None
        Grid points inside the observed region (cells of an 8 x 6 grid holding >= 3 corners),
        when the observed points were given.
    """

    diff: ProjectionDiff
    views_a: list[int]
    views_b: list[int]
    model_a: CameraModel
    model_b: CameraModel
    predicted_px: dict[str, float | None] = field(default_factory=dict)
    predicted_map_px: NDArray[np.float64] | None = None
    in_data: NDArray[np.bool_] | None = None

    @property
    def in_data_median_px(self) -> float | None:
        """Median difference over the grid points inside the observed region, pixels."""
        if self.in_data is None:
            return None
        v = self.diff.diff_px[self.in_data & np.isfinite(self.diff.diff_px)]
        return float(np.median(v)) if v.size else None

    @property
    def in_data_ratio(self) -> float | None:
        """Median of difference / predicted 1-sigma inside the observed region (~1 when the
        halves differ only by sampling noise; >> 1 means model error)."""
        if self.in_data is None or self.predicted_map_px is None:
            return None
        with np.errstate(invalid="ignore", divide="ignore"):
            r = self.diff.diff_px / self.predicted_map_px
        v = r[self.in_data & np.isfinite(r)]
        return float(np.median(v)) if v.size else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary: ``cross_validation`` with the diff (named points, median, max and
        the ``grid`` map of ``[x, y, diff_px]`` rows), the halves and the prediction."""
        d = self.diff.to_dict()
        return {
            **d,
            "views_a": self.views_a,
            "views_b": self.views_b,
            "predicted_px": self.predicted_px,
            "in_data_median_px": self.in_data_median_px,
            "in_data_ratio_to_predicted": self.in_data_ratio,
        }


def cross_validate(
    views: Sequence[Any],
    solve: Callable[[Sequence[Any]], Any],
    *,
    split: str = "alternate",
    distance: float = math.inf,
    grid: tuple[int, int] = (40, 30),
    focus_radius: float | None = None,
    observed_points: Sequence[ArrayLike] | None = None,
) -> CrossValidation:
    """Calibrate two disjoint halves of the views and compare the models.

    Parameters
    ----------
    views : sequence
        Per-view observations in whatever form ``solve`` takes (detections, or view indices).
    solve : callable
        ``solve(subset) -> result`` where ``result`` is a
        :class:`~camoptics.calibration.uncertainty.ParameterCovariance`, a ``(CameraModel,
        ParameterCovariance)`` pair, or a bare :class:`CameraModel` (no prediction then). For a
        ``Calibration``, use :func:`cross_validate_calibration`.
    split : str
        ``alternate`` (even/odd views, default) or ``halves``; see :func:`split_views`.
    distance, grid, focus_radius
        As :func:`projection_diff`.
    observed_points : sequence of (N_i, 2) arrays, optional
        All observed corners (pixels): defines the observed region for
        :attr:`CrossValidation.in_data_median_px`.

    Returns
    -------
    CrossValidation
    """
    ia, ib = split_views(len(views), split)
    res_a = solve([views[i] for i in ia])
    res_b = solve([views[i] for i in ib])
    (ma, ca), (mb, cb) = _model_and_cov(res_a), _model_and_cov(res_b)
    diff = projection_diff(ma, mb, grid=grid, distance=distance, focus_radius=focus_radius)
    predicted: dict[str, float | None] = {}
    if ca is not None and cb is not None:
        pts = np.stack(list(named_pixels(ma.image_size).values()))
        sa = projection_uncertainty(ca, pts, distance=distance)
        sb = projection_uncertainty(cb, pts, distance=distance)
        for k, a, b in zip(NAMED_POINTS, sa, sb, strict=True):
            v = math.hypot(a, b)
            predicted[k] = float(v) if np.isfinite(v) else None
    pmap = None
    if ca is not None and cb is not None:
        X, Y = np.meshgrid(diff.xs, diff.ys)
        g = np.stack([X, Y], -1)
        pmap = np.hypot(projection_uncertainty(ca, g, distance=distance),
                        projection_uncertainty(cb, g, distance=distance))
    in_data = None
    if observed_points is not None:
        from camoptics.calibration.coverage import coverage_map

        cells = (8, 6)
        counts = coverage_map(ma.image_size, observed_points, cells=cells)
        w, h = ma.image_size
        ix = np.clip(((diff.xs + 0.5) / w * cells[0]).astype(int), 0, cells[0] - 1)
        iy = np.clip(((diff.ys + 0.5) / h * cells[1]).astype(int), 0, cells[1] - 1)
        in_data = counts[np.ix_(iy, ix)] >= 3
    return CrossValidation(diff, ia, ib, ma, mb, predicted, pmap, in_data)


def _model_and_cov(result: Any) -> tuple[CameraModel, ParameterCovariance | None]:
    if isinstance(result, CameraModel):
        return result, None
    if isinstance(result, ParameterCovariance):
        return result.model, result
    if isinstance(result, tuple) and len(result) == 2 and isinstance(result[0], CameraModel):
        return result[0], result[1]
    raise ValueError(
        "expected solve() to return a ParameterCovariance, (CameraModel, ParameterCovariance) or "
        f"CameraModel, got {type(result).__name__} (for a Calibration use cross_validate_calibration)"
    )


def cross_validate_calibration(
    observations: Sequence[Any],
    *,
    split: str = "alternate",
    distance: float = math.inf,
    grid: tuple[int, int] = (40, 30),
    focus_radius: float | None = None,
    **calibrate_options: Any,
) -> CrossValidation:
    """:func:`cross_validate` with :func:`camoptics.calibration.intrinsics.calibrate` as the solver.

    Parameters
    ----------
    observations : sequence of Detection
        All views (as given to ``calibrate``); split into two disjoint halves.
    split, distance, grid, focus_radius
        As :func:`cross_validate`.
    **calibrate_options
        Passed to ``calibrate`` for both halves (``model=``, ``outlier_rejection=``,
        ``fix_aspect_ratio=``, ``image_size=``, ``min_views=``); use the full calibration's.
    """
    from camoptics.calibration.intrinsics import calibrate
    from camoptics.calibration.uncertainty import calibration_covariance

    def solve(subset: Sequence[Any]) -> tuple[CameraModel, ParameterCovariance]:
        cal = calibrate(subset, **calibrate_options)
        return cal.model, calibration_covariance(cal, subset)

    obs = list(observations)
    return cross_validate(obs, solve, split=split, distance=distance, grid=grid, focus_radius=focus_radius,
                          observed_points=[o.image_points for o in obs])
