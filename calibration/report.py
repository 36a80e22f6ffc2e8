"""One self-contained HTML calibration report (plots embedded as base64 PNG).

:func:`write_report` draws, with matplotlib's Agg backend: per-view RMS bars, the residual vector
field, the residual histogram, the coverage map, the distortion field, the projection-uncertainty
map and, when given, the cross-validation difference map, under a header with the lens model, the
RMS, the views used, the outliers and the uncertainty at the centre and the corners. The page has
no external resources and a responsive layout (images scale to the viewport width). The plots
follow mrcal's residual and uncertainty views [1]_.

References
----------
.. [1] D. Kogan, mrcal documentation, "mrcal-show-residuals", "mrcal-show-projection-uncertainty",
   "mrcal-show-distortion-off-pinhole", "mrcal-show-projection-diff" (the plots reproduced here).
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel
from camoptics.core.io import atomic_write

__all__ = ["calibration_trust", "render_report", "report_for_calibration", "write_report"]

_CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;padding:1rem;
 color:#1b1f24;background:#f6f7f9;max-width:100%;overflow-wrap:anywhere}
h1{font-size:1.4rem;margin:.2rem 0 .8rem}h2{font-size:1.05rem;margin:.2rem 0 .5rem}
header,section.advice{background:#fff;border:1px solid #d8dde3;border-radius:8px;padding:.8rem 1rem;
 margin-bottom:1rem}
table{border-collapse:collapse;width:100%;max-width:100%;table-layout:fixed}
td,th{border-bottom:1px solid #e4e7eb;padding:.25rem .4rem;text-align:left;font-size:.9rem;
 word-break:break-word}
.grid{display:grid;grid-template-columns:repeat(auto-fit,minmax(min(100%,420px),1fr));gap:1rem}
figure{margin:0;background:#fff;border:1px solid #d8dde3;border-radius:8px;padding:.6rem;min-width:0}
figure img{display:block;width:100%;max-width:100%;height:auto}
figcaption{font-size:.85rem;color:#4a5560;margin-top:.4rem}
ul{padding-left:1.2rem;margin:.3rem 0}li{margin:.2rem 0}
"""


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _fig(w: float = 6.4, h: float = 4.2) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=(w, h))


def image_axes(ax: Any, size: tuple[int, int]) -> None:
    """Set ``ax`` to the image's pixel frame: pixel centres at integers, y down, in px."""
    w, h = size
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")


def _plot_view_bars(names: Sequence[str], rms: NDArray[np.float64], overall: float) -> str:
    fig, ax = _fig(6.4, 3.6)
    x = np.arange(len(rms))
    ax.bar(x, rms, color=["#d1495b" if r > 2.5 * np.nanmedian(rms) else "#3d7ea6" for r in rms])
    ax.axhline(overall, color="k", lw=1, ls="--", label=f"overall RMS {overall:.3g} px")
    ax.set_xticks(x, [str(n) for n in names], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("RMS per point (px)")
    ax.legend(fontsize=8)
    return _png(fig)


def _plot_residual_field(size: tuple[int, int], pts: NDArray[np.float64], res: NDArray[np.float64],
                         outl: NDArray[np.float64]) -> str:
    fig, ax = _fig()
    mag = np.linalg.norm(res, axis=1)
    scale = 0.05 * max(size) / max(float(np.percentile(mag, 95)) if mag.size else 1.0, 1e-9)
    ax.quiver(pts[:, 0], pts[:, 1], res[:, 0] * scale, res[:, 1] * scale, mag, angles="xy",
              scale_units="xy", scale=1, cmap="viridis", width=0.003)
    if outl.size:
        ax.plot(outl[:, 0], outl[:, 1], "rx", ms=5, label="outliers")
        ax.legend(fontsize=8, loc="lower right")
    image_axes(ax, size)
    ax.set_title(f"residuals x{scale:.3g} (projected - observed)", fontsize=9)
    return _png(fig)


def _plot_histogram(res: NDArray[np.float64], sigma: float) -> str:
    fig, ax = _fig(6.4, 3.6)
    comps = res.ravel()
    lim = max(4 * sigma, float(np.percentile(np.abs(comps), 99.5)) if comps.size else 1.0)
    bins = np.linspace(-lim, lim, 61)
    ax.hist(comps, bins=bins, density=True, color="#3d7ea6", alpha=0.8, label="x and y residuals")
    g = np.linspace(-lim, lim, 400)
    ax.plot(g, np.exp(-0.5 * (g / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi)), "k-", lw=1,
            label=f"N(0, {sigma:.3g} px)")
    ax.set_xlabel("residual per coordinate (px)")
    ax.legend(fontsize=8)
    return _png(fig)


def _plot_grid_map(size: tuple[int, int], values: NDArray[np.float64], title: str, label: str,
                   *, log: bool = False, annotate: bool = False, extent_cells: bool = True,
                   xs: NDArray[np.float64] | None = None, ys: NDArray[np.float64] | None = None) -> str:
    from matplotlib.colors import LogNorm

    fig, ax = _fig()
    w, h = size
    v = np.asarray(values, dtype=np.float64)
    norm = None
    if log:
        finite = v[np.isfinite(v) & (v > 0)]
        if finite.size:
            norm = LogNorm(vmin=max(finite.min(), 1e-3), vmax=max(finite.max(), finite.min() * 1.01))
    if extent_cells:
        im = ax.imshow(v, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="magma_r" if not log else "viridis",
                       norm=norm, interpolation="nearest")
    else:
        im = ax.pcolormesh(xs, ys, v, cmap="viridis", norm=norm, shading="gouraud")
        if np.isfinite(v).sum() > 4:
            try:
                cs = ax.contour(xs, ys, v, levels=_levels(v), colors="w", linewidths=0.6)
                ax.clabel(cs, fontsize=7, fmt="%.3g")
            except (ValueError, TypeError):
                pass
    if annotate:
        ny, nx = v.shape
        top = float(np.nanmax(v)) if np.isfinite(v).any() else 1.0
        for j in range(ny):
            for i in range(nx):
                if np.isfinite(v[j, i]):
                    ax.text((i + 0.5) * w / nx - 0.5, (j + 0.5) * h / ny - 0.5, f"{v[j, i]:.0f}",
                            ha="center", va="center", fontsize=7,
                            color="white" if v[j, i] > 0.5 * top else "black")
    fig.colorbar(im, ax=ax, label=label, shrink=0.85)
    image_axes(ax, size)
    ax.set_title(title, fontsize=9)
    return _png(fig)


def _levels(v: NDArray[np.float64]) -> list[float]:
    f = v[np.isfinite(v) & (v > 0)]
    lo, hi = float(f.min()), float(f.max())
    cand = [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500]
    lv = [c for c in cand if lo < c < hi]
    return lv or [float(np.median(f))]


def _plot_distortion(model: CameraModel) -> str:
    fig, ax = _fig()
    w, h = model.image_size
    xs = np.linspace(0, w - 1, 24)
    ys = np.linspace(0, h - 1, 18)
    X, Y = np.meshgrid(xs, ys)
    q = np.stack([X, Y], -1)
    pin = model.without_distortion()
    rays = model.unproject(q)
    q0 = pin.project(rays)
    d = q0 - q  # where an ideal pinhole would see the same ray, minus where we see it
    mag = np.linalg.norm(d, axis=-1)
    im = ax.pcolormesh(xs, ys, mag, cmap="viridis", shading="gouraud")
    ax.quiver(X[::2, ::2], Y[::2, ::2], d[::2, ::2, 0], d[::2, ::2, 1], color="w", angles="xy",
              scale_units="xy", scale=1, width=0.003)
    fig.colorbar(im, ax=ax, label="distortion off pinhole (px)", shrink=0.85)
    image_axes(ax, model.image_size)
    ax.set_title(f"{model.lens_model}: pinhole pixel - distorted pixel (to scale)", fontsize=9)
    return _png(fig)


def render_report(
    *,
    model: CameraModel,
    view_names: Sequence[str],
    image_points: Sequence[NDArray[np.float64]],
    residuals_px: Sequence[NDArray[np.float64]],
    inlier_masks: Sequence[NDArray[np.bool_]] | None = None,
    covariance: Any = None,
    coverage: Any = None,
    cross_validation: Any = None,
    title: str = "Camera calibration report",
    extra: Mapping[str, Any] | None = None,
) -> str:
    """The report as an HTML string; see :func:`write_report` for the parameters."""
    from camoptics.calibration.coverage import view_statistics
    from camoptics.calibration.uncertainty import uncertainty_grid, uncertainty_summary

    masks = [np.ones(len(r), bool) for r in residuals_px] if inlier_masks is None else [
        np.asarray(m, bool) for m in inlier_masks]
    pts_in = np.concatenate([np.asarray(p).reshape(-1, 2)[m] for p, m in zip(image_points, masks, strict=True)])
    res_in = np.concatenate([np.asarray(r).reshape(-1, 2)[m] for r, m in zip(residuals_px, masks, strict=True)])
    outl = np.concatenate(
        [np.asarray(p).reshape(-1, 2)[~m] for p, m in zip(image_points, masks, strict=True)] + [np.zeros((0, 2))]
    )
    n_out = int(sum((~m).sum() for m in masks))
    vs = view_statistics(residuals_px, masks)
    rms = math.sqrt(float(np.mean(np.sum(res_in**2, axis=1)))) if res_in.size else math.nan
    sigma = math.sqrt(float(np.mean(res_in**2))) if res_in.size else 1.0

    figures: list[tuple[str, str]] = []
    figures.append((_plot_view_bars(view_names, vs["rms_px"], rms),
                    "RMS per point of each view (red: more than 2.5x the median)."))
    figures.append((_plot_residual_field(model.image_size, pts_in, res_in, outl),
                    "Residual vectors, scaled for visibility; colour is the magnitude in px."))
    figures.append((_plot_histogram(res_in, max(sigma, 1e-6)),
                    "Histogram of the residual coordinates against a normal of the same RMS."))
    if coverage is not None:
        counts = coverage.counts
    else:
        from camoptics.calibration.coverage import coverage_map

        counts = coverage_map(model.image_size, image_points, masks=masks)
    figures.append((_plot_grid_map(model.image_size, counts.astype(float), "observed corners per cell",
                                   "corners", annotate=True), "Coverage: where the board corners were seen."))
    figures.append((_plot_distortion(model), "Distortion field of the lens model, relative to a pinhole."))
    unc = None
    if covariance is not None:
        unc = uncertainty_summary(covariance)
        xs, ys, g = uncertainty_grid(covariance, (48, 36))
        figures.append((_plot_grid_map(model.image_size, g, "projection uncertainty at infinity, 1-sigma worst "
                                       "direction", "px", log=True, extent_cells=False, xs=xs, ys=ys),
                        "Projection uncertainty (mrcal's mean-frames method): how far a point at infinity may "
                        "project from where the model puts it, 1-sigma."))
    if cross_validation is not None:
        d = getattr(cross_validation, "diff", cross_validation)
        figures.append((_plot_grid_map(model.image_size, d.diff_px, "cross-validation difference after the "
                                       "implied rotation", "px", log=True, extent_cells=False, xs=d.xs, ys=d.ys),
                        "Projection difference between two calibrations (e.g. two halves of the views)."))

    rows = [
        ("Lens model", html.escape(model.lens_model)),
        ("Image size", f"{model.width} x {model.height} px"),
        ("fx, fy, cx, cy", ", ".join(f"{v:.2f}" for v in (model.fx, model.fy, model.cx, model.cy)) + " px"),
        ("Distortion", html.escape(", ".join(f"{n}={v:.4g}" for n, v in zip(model.coefficient_names, model.dist,
                                                                             strict=True)))),
        ("RMS per point", f"{rms:.4f} px ({rms / math.sqrt(2):.4f} px per coordinate)"),
        ("Views used", f"{len(view_names)}"),
        ("Points (inliers / outliers)", f"{len(res_in)} / {n_out}"),
    ]
    if unc is not None:
        rows.append(("Projection uncertainty (1-sigma, inf)", ", ".join(
            f"{k.replace('_', '-')} {'invalid' if unc[k] is None else f'{unc[k]:.3g}'}"
            for k in ("center", "top_left", "top_right", "bottom_left", "bottom_right")) + " px"))
    if cross_validation is not None:
        d = getattr(cross_validation, "diff", cross_validation)
        rows.append(("Cross-validation difference", ", ".join(
            f"{k.replace('_', '-')} {'invalid' if v is None else f'{v:.3g}'}" for k, v in d.named_px.items()) + " px"))
    for k, v in (extra or {}).items():
        rows.append((html.escape(str(k)), html.escape(str(v))))
    advice = list(getattr(coverage, "advice", None) or []) if coverage is not None else []
    return html_page(title, rows, [(b64, cap) for b64, cap in figures], advice, escape_values=False)


def write_report(path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """Write the self-contained HTML report atomically.

    Parameters
    ----------
    path : path
        Output ``.html`` file.
    model : CameraModel
        The calibrated camera.
    view_names : sequence of str
        Names of the views used.
    image_points : sequence of (N_i, 2) arrays
        Observed corners, pixels.
    residuals_px : sequence of (N_i, 2) arrays
        Residuals of the same points, pixels (either sign convention; the field is drawn as given).
    inlier_masks : sequence of (N_i,) bool arrays, optional
        False for outliers (drawn as red crosses, excluded from the statistics).
    covariance : ParameterCovariance, optional
        Adds the projection-uncertainty map and the corner figures in the header.
    coverage : CoverageReport, optional
        Its coverage map and advice.
    cross_validation : CrossValidation or ProjectionDiff, optional
        Adds the difference map.
    title : str
    extra : mapping, optional
        More header rows.

    Returns
    -------
    Path
    """
    text = render_report(**kwargs)
    return atomic_write(path, text.encode("utf-8"))


def report_for_calibration(path: str | os.PathLike[str], calibration: Any, observations: Sequence[Any],
                           **kwargs: Any) -> Path:
    """:func:`write_report` for a ``Calibration`` from :func:`camoptics.calibration.intrinsics.calibrate` and its
    observations; computes the covariance and the coverage advice unless given in ``kwargs``."""
    from camoptics.calibration.coverage import assess
    from camoptics.calibration.uncertainty import (
        calibration_primitives,
        covariance_with_model_error,
        uncertainty_summary,
    )

    model, rv, tv, objs, imgs, masks = calibration_primitives(calibration, observations)
    cov = kwargs.pop("covariance", None) or covariance_with_model_error(calibration, observations)[0]
    coverage = kwargs.pop("coverage", None) or assess(
        model, rv, tv, objs, imgs, masks, view_names=list(calibration.view_names),
        uncertainty_px=uncertainty_summary(cov))
    extra = dict(kwargs.pop("extra", None) or {})
    total = getattr(calibration, "views_total", 0)
    if total:
        extra.setdefault("Views offered", total)
    skipped = getattr(calibration, "skipped", ())
    if skipped:
        extra.setdefault("Views skipped", "; ".join(f"{n}: {why}" for n, why in skipped))
    warp, warp_sd = getattr(calibration, "board_warp_m", None), getattr(calibration, "board_warp_std_m", None)
    if warp is not None:
        sd = warp_sd if warp_sd is not None else (math.nan, math.nan)
        extra.setdefault("Board warp (deflection at the centre)",
                         f"x {1e3 * warp[0]:.3f} ± {1e3 * sd[0]:.3f} mm, y {1e3 * warp[1]:.3f} ± {1e3 * sd[1]:.3f} mm")
    if getattr(calibration, "prior", None) is not None:
        extra.setdefault("Regularisation", ", ".join(f"{k} {v:.3g}" for k, v in calibration.prior.items()))
    for w in getattr(calibration, "warnings", ()):
        extra.setdefault(f"Warning {len([k for k in extra if k.startswith('Warning')]) + 1}", w)
    return write_report(path, model=model, view_names=list(calibration.view_names), image_points=imgs,
                        residuals_px=list(calibration.residuals_px), inlier_masks=masks, covariance=cov,
                        coverage=coverage, extra=extra, **kwargs)


def calibration_trust(
    calibration: Any,
    observations: Sequence[Any],
    *,
    cross_validate: bool = False,
    report: str | os.PathLike[str] | None = None,
    distance: float = math.inf,
    calibrate_options: Mapping[str, Any] | None = None,
    compare_models: Sequence[str] | None = None,
    dof_correction: bool = True,
    model_check: bool = True,
    image_circle: Any = None,
    valid_threshold_px: float = 1.0,
) -> dict[str, Any]:
    """Everything ``camoptics calibrate`` adds to its summary about how far to trust the result.

    Parameters
    ----------
    calibration : Calibration
        From :func:`camoptics.calibration.intrinsics.calibrate`.
    observations : sequence of Detection
        The observations it was solved from.
    cross_validate : bool
        Also calibrate two disjoint halves of the views (even / odd) and compare them
        (:func:`camoptics.calibration.crossval.cross_validate_calibration`); costs two more solves.
    report : path, optional
        Write the HTML report there.
    distance : float
        Distance of the points whose projection uncertainty is reported, metres (inf default).
    calibrate_options : mapping, optional
        The options the full calibration used (``model``, ``outlier_rejection``, ...), reused
        for the halves.
    compare_models : sequence of str, optional
        Lens models to judge by cross-validation, simplest first (e.g. ``("opencv4", "opencv5",
        "opencv8")``; :func:`camoptics.calibration.coverage.compare_lens_models`); two solves each. The
        verdict is added to the advice and as ``lens_model_choice``.
    dof_correction : bool
        Estimate the corner noise with the degrees-of-freedom correction (default) or as mrcal
        does (:func:`camoptics.calibration.uncertainty.parameter_covariance`).
    model_check : bool
        Add ``model_check`` (:func:`camoptics.calibration.modelcheck.check_model`: is the lens model too
        simple, adequate or overfitting, with the evidence); ~20 re-solves of subsets of the
        views, warm-started.
    image_circle : ImageCircle, optional
        A circular fisheye's image circle (:func:`camoptics.calibration.imagecircle.estimate_image_circle`):
        the advice asks for no views outside it and the points there are said to be outside.
    valid_threshold_px : float
        Threshold of the valid region (:func:`camoptics.calibration.imagecircle.valid_region`, mrcal's
        valid-intrinsics region), pixels.

    Returns
    -------
    dict
        ``projection_uncertainty_px`` (:func:`camoptics.calibration.uncertainty.uncertainty_summary`),
        ``intrinsics_std`` (1-sigma per parameter, marginal), ``observation_sigma_px``
        (per coordinate), ``coverage`` (:meth:`~.CoverageReport.to_dict`, with ``advice``),
        ``cross_validation`` (when asked), ``lens_model_choice`` (when asked), ``model_check``,
        ``valid_region`` (with ``status`` of each named point: valid, uncertain, outside the
        image circle or without a ray, and why), ``image_circle`` (when given) and ``report``
        (the path, when written).
    """
    from camoptics.calibration.coverage import assess, compare_lens_models
    from camoptics.calibration.crossval import cross_validate_calibration
    from camoptics.calibration.uncertainty import (
        calibration_covariance,
        calibration_primitives,
        covariance_with_model_error,
        uncertainty_summary,
    )

    model, rv, tv, objs, imgs, masks = calibration_primitives(calibration, observations)
    # the reported uncertainty frees what the solve held or shrank (covariance_with_model_error);
    # the model check compares the held terms' shift with the calibration's own covariance
    cov, unc_info = covariance_with_model_error(calibration, observations, dof_correction=dof_correction)
    unc = uncertainty_summary(cov, distance=distance)
    changed = unc_info["shift_px"] is not None
    own_cov = calibration_covariance(calibration, observations, dof_correction=dof_correction) if changed else cov
    own_unc = uncertainty_summary(own_cov, distance=distance) if changed else unc
    from camoptics.calibration.imagecircle import describe_valid_region, point_status, valid_region
    from camoptics.calibration.uncertainty import named_pixels

    assessment = assess(model, rv, tv, objs, imgs, masks, view_names=list(calibration.view_names),
                        uncertainty_px=unc, uncertainty_threshold_px=valid_threshold_px, image_circle=image_circle)
    region = valid_region(cov, threshold_px=valid_threshold_px, circle=image_circle, distance=distance)
    region["status"] = point_status(model, named_pixels(model.image_size), unc, threshold_px=valid_threshold_px,
                                    circle=image_circle)  # fmt: skip
    out: dict[str, Any] = {
        "projection_uncertainty_px": unc,
        "uncertainty_includes": {**unc_info, "held_exact_px": {k: own_unc[k] for k in own_unc if k != "grid"}},
        "intrinsics_std": own_cov.intrinsics_std,
        "observation_sigma_px": cov.sigma_px,
        "coverage": assessment.to_dict(),
        "valid_region": region,
    }
    if image_circle is not None:
        out["image_circle"] = image_circle.to_dict()
    cv = None
    if cross_validate:
        opts = dict(calibrate_options or {})
        opts.setdefault("model", model.lens_model)
        cv = cross_validate_calibration(observations, distance=distance, **opts)
        out["cross_validation"] = cv.to_dict()
    if compare_models:
        from camoptics.calibration.intrinsics import calibrate

        opts = {k: v for k, v in (calibrate_options or {}).items() if k != "model"}
        cvs, rms = {}, {}
        for name in compare_models:
            cvs[name] = (cv if cv is not None and name == model.lens_model
                         else cross_validate_calibration(observations, distance=distance, model=name, **opts))
            rms[name] = (calibration.rms_px if name == model.lens_model
                         else calibrate(observations, model=name, **opts).rms_px)
        choice = compare_lens_models(cvs, rms)
        out["lens_model_choice"] = choice
        out["coverage"]["advice"].append(choice["advice"])
        assessment = dataclasses.replace(assessment, advice=[*assessment.advice, choice["advice"]])
    extra: dict[str, Any] = {"Valid region": describe_valid_region(region)}
    if image_circle is not None:
        extra["Image circle"] = (f"centre ({image_circle.center_px[0]:.0f}, {image_circle.center_px[1]:.0f}) px, "
                                 f"radius {image_circle.radius_px:.0f} px")  # fmt: skip
    for k, why in region["status"].items():
        if why != "valid":
            extra[f"Uncertainty at the {k.replace('_', '-')}"] = why
    if model_check:
        from camoptics.calibration.modelcheck import check_model

        mc = check_model(calibration, observations, uncertainty_px=own_unc, cross_validation=cv)
        out["model_check"] = mc.to_dict()
        extra["Model check"] = mc.verdict + "".join(f"; {r}" for r in mc.reasons)
        for i, r in enumerate(mc.risks):
            extra[f"Model-error risk {i + 1}"] = r
    if report is not None:
        out["report"] = str(report_for_calibration(report, calibration, observations, covariance=cov,
                                                   coverage=assessment, cross_validation=cv, extra=extra))
    return out


# --- building blocks for other reports (the end-to-end report of camoptics.radiometry.endtoend) ---------


def new_figure(w: float = 6.4, h: float = 4.2) -> tuple[Any, Any]:
    """A matplotlib (figure, axes) pair on the Agg backend, sized in inches."""
    return _fig(w, h)


def png_base64(fig: Any) -> str:
    """Render a figure to PNG, close it, and return the base64 text for a ``data:`` URI."""
    return _png(fig)


def html_page(title: str, rows: Sequence[tuple[str, str]], figures: Sequence[tuple[str, str]],
              advice: Sequence[str] = (), *, escape_values: bool = True) -> str:
    """A self-contained report page: a header table, optional advice, and a grid of figures.

    Parameters
    ----------
    title : str
        Page and header title.
    rows : sequence of (str, str)
        Header table rows (label, value); values are escaped.
    figures : sequence of (str, str)
        ``(base64 PNG, caption)`` pairs, e.g. from :func:`png_base64`.
    advice : sequence of str
        Bullet points shown under the header.
    escape_values : bool
        Escape the header cells; ``False`` for callers that already escaped them.
    """
    esc = html.escape if escape_values else (lambda t: t)
    table = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in rows)
    adv = ""
    if advice:
        adv = ('<section class="advice"><h2>Advice</h2><ul>'
               + "".join(f"<li>{html.escape(a)}</li>" for a in advice) + "</ul></section>")
    figs = "".join(
        f'<figure><img alt="{html.escape(cap)}" src="data:image/png;base64,{b64}"><figcaption>'
        f"{html.escape(cap)}</figcaption></figure>" for b64, cap in figures
    )
    return (
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<header><h1>{html.escape(title)}</h1><table>{table}</table></header>{adv}"
        f"<main class=\"grid\">{figs}</main></body></html>"
    )
