"""Where the calibration data is, how well the model fits there, and what to do about it.

- :func:`view_residuals`: per-point residual vectors of every view (pixels).
- :func:`coverage_map`: how many observed corners fall in each cell of a grid over the image.
- :func:`region_statistics`: per-cell count, RMS and worst residual.
- :func:`view_statistics`: per-view RMS and worst point, flagging suspect views.
- :func:`assess`: all of the above plus plain-language advice (regions needing board views,
  suspect views, corners far off the model, whether the uncertainty at the corners is usable) in
  a :class:`CoverageReport`.
- :func:`compare_lens_models`: whether a richer lens model is justified, judged by
  cross-validation (does the half-vs-half difference shrink towards what noise predicts?), not
  by RMS, which always drops with more parameters.

The cross-validation and the choice of a lens model follow mrcal [1]_; telling the user where
the data is missing follows the coverage bars of ROS ``camera_calibration`` [2]_.

References
----------
.. [1] D. Kogan, mrcal documentation, "Tour of mrcal: choosing a lens model" and "Differencing":
   judging models by the cross-validation difference relative to the projection uncertainty.
.. [2] ROS ``camera_calibration``: the X / Y / size / skew coverage bars (the idea of telling a
   user where boards are missing while they calibrate).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration.models import CameraModel

__all__ = [
    "ZONES",
    "CoverageReport",
    "assess",
    "compare_lens_models",
    "coverage_map",
    "region_statistics",
    "view_residuals",
    "view_statistics",
]

#: The four named image corners (keys of the uncertainty and difference summaries).
NAMED_CORNERS = ("top_left", "top_right", "bottom_left", "bottom_right")

#: The 3x3 zones of the image named in the advice, row by row.
ZONES = (
    ("top-left corner", "top edge", "top-right corner"),
    ("left edge", "centre", "right edge"),
    ("bottom-left corner", "bottom edge", "bottom-right corner"),
)


def view_residuals(
    model: CameraModel,
    rvecs: ArrayLike,
    tvecs: ArrayLike,
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
) -> list[NDArray[np.float64]]:
    """Residuals ``projected - observed`` (pixels), one (N_i, 2) array per view.

    ``rvecs``/``tvecs`` are ``T_cam_board`` (Rodrigues radians, metres), object points metres.
    """
    R = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(tvecs, dtype=np.float64).reshape(-1, 3)
    if not (R.shape[0] == T.shape[0] == len(object_points) == len(image_points)):
        raise ValueError(
            f"expected one pose and point set per view, got {R.shape[0]} rvecs, {T.shape[0]} tvecs, "
            f"{len(object_points)} object and {len(image_points)} image point sets"
        )
    out = []
    for r, t, o, q in zip(R, T, object_points, image_points, strict=True):
        o = np.asarray(o, dtype=np.float64).reshape(-1, 3)
        p = o @ cv2.Rodrigues(r)[0].T + t
        out.append(model.project(p) - np.asarray(q, dtype=np.float64).reshape(-1, 2))
    return out


def _cell_index(
    image_size: tuple[int, int], pts: NDArray[np.float64], cells: tuple[int, int]
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    w, h = image_size
    nx, ny = cells
    ix = np.clip(np.floor((pts[:, 0] + 0.5) / w * nx).astype(np.intp), 0, nx - 1)
    iy = np.clip(np.floor((pts[:, 1] + 0.5) / h * ny).astype(np.intp), 0, ny - 1)
    return ix, iy


def coverage_map(
    image_size: tuple[int, int],
    image_points: Sequence[ArrayLike],
    *,
    cells: tuple[int, int] = (8, 6),
    masks: Sequence[ArrayLike] | None = None,
) -> NDArray[np.int64]:
    """Number of observed corners in each cell of an ``nx x ny`` grid over the image.

    Parameters
    ----------
    image_size : (width, height)
        Pixels.
    image_points : sequence of (N_i, 2) arrays
        Observed corners of every view, pixels.
    cells : (nx, ny)
        Grid size (default 8 x 6).
    masks : sequence of (N_i,) bool arrays, optional
        Only count these points (e.g. the inliers).

    Returns
    -------
    ndarray, shape (ny, nx), int
    """
    pts = _stack(image_points, masks)
    nx, ny = cells
    counts = np.zeros((ny, nx), np.int64)
    if pts.shape[0]:
        ix, iy = _cell_index(image_size, pts, cells)
        np.add.at(counts, (iy, ix), 1)
    return counts


def _stack(arrs: Sequence[ArrayLike], masks: Sequence[ArrayLike] | None = None) -> NDArray[np.float64]:
    parts = []
    for i, a in enumerate(arrs):
        a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
        if masks is not None:
            a = a[np.asarray(masks[i], bool)]
        parts.append(a)
    return np.concatenate(parts) if parts else np.zeros((0, 2))


def region_statistics(
    image_size: tuple[int, int],
    image_points: Sequence[ArrayLike],
    residuals: Sequence[ArrayLike],
    *,
    cells: tuple[int, int] = (8, 6),
    masks: Sequence[ArrayLike] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Per-cell residual statistics.

    Returns
    -------
    dict of (ny, nx) arrays
        ``count``; ``rms_px`` (RMS per point, 2-D norm; NaN in empty cells); ``max_px``;
        ``mean_dx_px``, ``mean_dy_px`` (a systematic bias in a region points at model error).
    """
    pts = _stack(image_points, masks)
    res = _stack(residuals, masks)
    nx, ny = cells
    count = np.zeros((ny, nx))
    ss = np.zeros((ny, nx))
    mx = np.zeros((ny, nx))
    sx = np.zeros((ny, nx))
    sy = np.zeros((ny, nx))
    if pts.shape[0]:
        ix, iy = _cell_index(image_size, pts, cells)
        n2 = np.sum(res**2, axis=1)
        np.add.at(count, (iy, ix), 1)
        np.add.at(ss, (iy, ix), n2)
        np.maximum.at(mx, (iy, ix), np.sqrt(n2))
        np.add.at(sx, (iy, ix), res[:, 0])
        np.add.at(sy, (iy, ix), res[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        empty = count == 0
        return {
            "count": count,
            "rms_px": np.where(empty, np.nan, np.sqrt(ss / count)),
            "max_px": np.where(empty, np.nan, mx),
            "mean_dx_px": np.where(empty, np.nan, sx / count),
            "mean_dy_px": np.where(empty, np.nan, sy / count),
        }


def view_statistics(
    residuals: Sequence[ArrayLike], masks: Sequence[ArrayLike] | None = None
) -> dict[str, NDArray[np.float64]]:
    """Per-view ``rms_px`` (RMS per point over the view's inliers), ``max_px`` and ``n_points``."""
    rms, mx, n = [], [], []
    for i, r in enumerate(residuals):
        r = np.asarray(r, dtype=np.float64).reshape(-1, 2)
        if masks is not None:
            r = r[np.asarray(masks[i], bool)]
        e = np.linalg.norm(r, axis=1)
        rms.append(math.sqrt(float(np.mean(e**2))) if e.size else math.nan)
        mx.append(float(np.max(e)) if e.size else math.nan)
        n.append(e.size)
    return {"rms_px": np.array(rms), "max_px": np.array(mx), "n_points": np.array(n)}


@dataclass(frozen=True, eq=False)
class CoverageReport:
    """Coverage, residual statistics and advice for one calibration.

    Attributes
    ----------
    image_size : (width, height)
    cells : (nx, ny)
    counts : ndarray (ny, nx)
        Observed corners per cell.
    regions : dict of (ny, nx) arrays
        :func:`region_statistics`.
    views : dict of (M,) arrays
        :func:`view_statistics`.
    zone_coverage : ndarray (3, 3)
        Fraction of the cells of each of the 3x3 :data:`ZONES` holding at least 3 corners.
    suspect_views : list of int
        Views whose RMS exceeds ``suspect_factor`` x the median view RMS.
    far_points : list of (view, point, error_px)
        Inlier points whose residual exceeds ``far_sigma`` x the per-coordinate noise.
    advice : list of str
        Plain-language recommendations, most important first.
    view_names : list of str
    """

    image_size: tuple[int, int]
    cells: tuple[int, int]
    counts: NDArray[np.int64]
    regions: dict[str, NDArray[np.float64]]
    views: dict[str, NDArray[np.float64]]
    zone_coverage: NDArray[np.float64]
    suspect_views: list[int]
    far_points: list[tuple[int, int, float]]
    advice: list[str]
    view_names: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (``coverage``)."""

        def nan_none(a: NDArray[np.float64]) -> list[Any]:
            return [[None if not np.isfinite(v) else float(v) for v in row] for row in np.atleast_2d(a)]

        return {
            "cells": list(self.cells),
            "corner_counts": self.counts.tolist(),
            "region_rms_px": nan_none(self.regions["rms_px"]),
            "zone_coverage": {
                ZONES[j][i]: _finite(self.zone_coverage[j, i]) for j in range(3) for i in range(3)
            },
            "view_rms_px": [None if not np.isfinite(v) else float(v) for v in self.views["rms_px"]],
            "suspect_views": [self._name(i) for i in self.suspect_views],
            "far_points": [
                {"view": self._name(v), "point": p, "error_px": e} for v, p, e in self.far_points[:20]
            ],
            "advice": list(self.advice),
        }

    def _name(self, i: int) -> str | int:
        return self.view_names[i] if i < len(self.view_names) else i


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _zone_coverage(
    counts: NDArray[np.int64], min_count: int = 3, imageable: NDArray[np.bool_] | None = None
) -> NDArray[np.float64]:
    """Per 3x3 zone, the fraction of its cells holding ``min_count`` corners, among the cells the
    lens images (``imageable``; NaN for a zone with none, e.g. a circular fisheye's corner)."""
    ny, nx = counts.shape
    out = np.zeros((3, 3))
    xb = np.array_split(np.arange(nx), 3)
    yb = np.array_split(np.arange(ny), 3)
    ok = np.ones(counts.shape, bool) if imageable is None else imageable
    for j in range(3):
        for i in range(3):
            blk = counts[np.ix_(yb[j], xb[i])]
            use = ok[np.ix_(yb[j], xb[i])]
            out[j, i] = float(np.mean(blk[use] >= min_count)) if use.any() else math.nan
    return out


def assess(
    model: CameraModel,
    rvecs: ArrayLike,
    tvecs: ArrayLike,
    object_points: Sequence[ArrayLike],
    image_points: Sequence[ArrayLike],
    inlier_masks: Sequence[ArrayLike] | None = None,
    *,
    cells: tuple[int, int] = (8, 6),
    view_names: Sequence[str] | None = None,
    uncertainty_px: Mapping[str, float | None] | None = None,
    uncertainty_threshold_px: float = 1.0,
    suspect_factor: float = 2.5,
    far_sigma: float = 5.0,
    image_circle: Any = None,
) -> CoverageReport:
    """Coverage map, per-region and per-view residuals and plain-language advice.

    Parameters
    ----------
    model, rvecs, tvecs, object_points, image_points, inlier_masks
        The solution and its observations (``T_cam_board`` per view; metres; pixels).
    cells : (nx, ny)
        Coverage grid (default 8 x 6).
    view_names : sequence of str, optional
        Names used in the advice (file names); default the view indices.
    uncertainty_px : mapping, optional
        ``projection_uncertainty_px`` (:func:`camoptics.calibration.uncertainty.uncertainty_summary`):
        named points above ``uncertainty_threshold_px`` are reported as unreliable.
    suspect_factor : float
        A view is suspect when its RMS exceeds this multiple of the median view RMS.
    far_sigma : float
        A point is "far off" when its residual exceeds this many times the per-coordinate noise
        (RMS per coordinate of the inliers).
    image_circle : ImageCircle, optional
        A circular fisheye's image circle (:func:`camoptics.calibration.imagecircle.estimate_image_circle`):
        cells whose centre lies outside it are never asked for, and named points outside it are
        said to be outside, not "invalid".
    """
    res = view_residuals(model, rvecs, tvecs, object_points, image_points)
    masks = None if inlier_masks is None else [np.asarray(m, bool) for m in inlier_masks]
    counts = coverage_map(model.image_size, image_points, cells=cells, masks=masks)
    regions = region_statistics(model.image_size, image_points, res, cells=cells, masks=masks)
    views = view_statistics(res, masks)
    names = list(view_names) if view_names is not None else [str(i) for i in range(len(res))]
    imageable = None
    if image_circle is not None:
        w, h = model.image_size
        nx, ny = cells
        cx = (np.arange(nx) + 0.5) * w / nx - 0.5
        cy = (np.arange(ny) + 0.5) * h / ny - 0.5
        X, Y = np.meshgrid(cx, cy)
        imageable = image_circle.contains(np.stack([X, Y], -1))
    zc = _zone_coverage(counts, imageable=imageable)

    med = float(np.nanmedian(views["rms_px"])) if len(res) else math.nan
    suspect = [int(i) for i in np.argsort(-views["rms_px"]) if views["rms_px"][i] > suspect_factor * med]
    allr = _stack(res, masks)
    sigma = math.sqrt(float(np.mean(allr**2))) if allr.size else math.nan  # per coordinate
    far: list[tuple[int, int, float]] = []
    for v, r in enumerate(res):
        e = np.linalg.norm(r, axis=1)
        if masks is not None:
            e = np.where(masks[v], e, 0.0)  # rejected outliers are already out of the solve
        for p in np.flatnonzero(e > far_sigma * sigma):
            far.append((v, int(p), float(e[p])))
    far.sort(key=lambda t: -t[2])

    advice: list[str] = []
    empty = [ZONES[j][i] for j in range(3) for i in range(3) if zc[j, i] < 0.5]
    if empty:
        advice.append(
            "Add board views covering the " + _join(empty) + ": fewer than half of the image cells "
            "there hold 3 corners, so the lens model there is extrapolated."
        )
    if uncertainty_px:
        from camoptics.calibration.uncertainty import named_pixels

        where = named_pixels(model.image_size)
        outside = [k for k in where if image_circle is not None and not bool(image_circle.contains(where[k]))]
        bad = {k: v for k, v in uncertainty_px.items()
               if k != "grid" and k not in outside and (v is None or v > uncertainty_threshold_px)}  # fmt: skip
        if outside:
            advice.append(
                f"The image's {_join([k.replace('_', '-') for k in outside])} "
                f"{'corner lies' if len(outside) == 1 else 'corners lie'} outside the lens's image circle "
                f"(centre ({image_circle.center_px[0]:.0f}, {image_circle.center_px[1]:.0f}) px, radius "
                f"{image_circle.radius_px:.0f} px): nothing is imaged there, so no views are needed there."
            )
        if bad:
            no_ray = "no ray (beyond the model's valid field)"
            parts = [f"{k.replace('_', '-')} {no_ray if v is None else f'{v:.2g} px'}" for k, v in bad.items()]
            advice.append(
                f"Projection uncertainty (1-sigma, worst direction) exceeds {uncertainty_threshold_px:g} px at "
                + ", ".join(parts)
                + "; do not trust the model there until more views fill those regions."
            )
    for i in suspect[:5]:
        advice.append(
            f"View {names[i]} is suspect: RMS {views['rms_px'][i]:.3g} px vs a median of {med:.3g} px "
            f"over views (worst corner {views['max_px'][i]:.3g} px). Check its corners (blur, a "
            "misplaced corner) and drop it or re-detect."
        )
    if far:
        worst = ", ".join(f"{names[v]}#{p} ({e:.2g} px)" for v, p, e in far[:5])
        advice.append(
            f"{len(far)} corner(s) lie more than {far_sigma:g} sigma ({far_sigma * sigma:.2g} px) off the "
            f"model, worst {worst}: likely detector blunders; consider outlier rejection."
        )
    rmsmap = regions["rms_px"]
    if np.isfinite(rmsmap).any():
        hot = np.nanmax(rmsmap)
        if hot > 3.0 * med and np.isfinite(med):
            j, i = (int(v) for v in np.unravel_index(np.nanargmax(rmsmap), rmsmap.shape))
            zone = ZONES[min(2, j * 3 // rmsmap.shape[0])][min(2, i * 3 // rmsmap.shape[1])]
            advice.append(
                f"Residuals in the {zone} reach an RMS of {hot:.2g} px (median view {med:.2g} px): "
                "either a few bad corners or a lens model too simple for that region; compare "
                "lens models by cross-validation."
            )
    if not advice:
        advice.append("Coverage and residuals look healthy; no action needed.")
    return CoverageReport(
        image_size=model.image_size,
        cells=cells,
        counts=counts,
        regions=regions,
        views=views,
        zone_coverage=zc,
        suspect_views=suspect,
        far_points=far,
        advice=advice,
        view_names=names,
    )


def _join(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def compare_lens_models(
    results: Mapping[str, Any], rms_px: Mapping[str, float] | None = None
) -> dict[str, Any]:
    """Judge lens models by cross-validation, not RMS.

    Parameters
    ----------
    results : mapping lens model -> :class:`camoptics.calibration.crossval.CrossValidation`
        In order of increasing richness (e.g. ``opencv5``, ``opencv8``).
    rms_px : mapping lens model -> float, optional
        RMS per point of each model's full calibration (only quoted in the advice).

    Returns
    -------
    dict
        ``recommended`` (lens model name), ``scores`` (per model: median cross-validation
        difference over the image and its ratio to the predicted 1-sigma at the corners), and
        ``advice`` (a sentence).

    Notes
    -----
    A model's half-vs-half difference has two sources: sampling noise (predicted by the
    uncertainty) and model error (the model cannot represent the lens). A richer model is
    justified when it reduces the difference; if its difference grows (it only fits the noise of
    each half differently), it overfits, whatever its RMS.
    """
    names = list(results)
    if not names:
        raise ValueError("expected at least one lens model's cross-validation, got none")
    scores: dict[str, dict[str, float | None]] = {}
    for name in names:
        cv = results[name]
        d = cv.diff.diff_px[np.isfinite(cv.diff.diff_px)]
        ratios = [
            cv.diff.named_px[k] / cv.predicted_px[k]
            for k in NAMED_CORNERS
            if cv.predicted_px.get(k) and cv.diff.named_px.get(k) is not None
        ]
        in_data = getattr(cv, "in_data_median_px", None)
        scores[name] = {
            "median_diff_px": float(np.median(d)) if d.size else None,
            "in_data_median_px": in_data,
            "in_data_ratio_to_predicted": getattr(cv, "in_data_ratio", None),
            "corner_ratio_to_predicted": float(np.median(ratios)) if ratios else None,
        }

    def metric(name: str) -> float | None:
        s = scores[name]
        return s["in_data_median_px"] if s["in_data_median_px"] is not None else s["median_diff_px"]

    def folds(name: str) -> bool:  # a half-model invalid at an image corner: degenerate
        return any(results[name].diff.named_px.get(k) is None for k in NAMED_CORNERS)

    best = names[0]
    rejected = []
    for name in names[1:]:
        a, b = metric(best), metric(name)
        if folds(name) and not folds(best):
            rejected.append(name)
            continue
        if a is not None and b is not None and b < 0.8 * a:
            best = name
    simple = names[0]
    rms_txt = ""
    if rms_px and simple in rms_px and best in rms_px and best != simple:
        rms_txt = f" (RMS {rms_px[simple]:.3g} -> {rms_px[best]:.3g} px)"
    where = "where the data is" if scores[simple]["in_data_median_px"] is not None else "over the image"
    if best == simple:
        if len(names) > 1:
            richer = ", ".join(n for n in names[1:] if n not in rejected)
            rms_note = ""
            if rms_px and all(n in rms_px for n in names):
                rms_note = " (RMS " + " / ".join(f"{rms_px[n]:.4g}" for n in names) + " px)"
            parts = []
            if richer:
                parts.append(
                    f"Keep {simple}: the richer {richer} do not reduce the cross-validation difference "
                    f"{where} (median {metric(simple):.3g} px){rms_note}, so their lower RMS is overfitting."
                )
            else:
                parts.append(f"Keep {simple}{rms_note}.")
            if rejected:
                parts.append(
                    f"{', '.join(rejected)}: the half-calibrations fold (are not invertible) at the image "
                    "corners, a degenerate fit."
                )
            advice = " ".join(parts)
        else:
            advice = f"Cross-validation median difference {where}: {metric(simple):.3g} px."
    else:
        advice = (
            f"Use {best}: it reduces the median cross-validation difference {where} from "
            f"{metric(simple):.3g} to {metric(best):.3g} px{rms_txt}."
        )
    return {"recommended": best, "scores": scores, "advice": advice}
