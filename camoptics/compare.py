"""``camoptics compare A.yaml B.yaml``: how differently two camera models project.

CLI only: the work is :func:`camoptics.calibration.crossval.projection_diff` (mrcal's projection_diff
method: the implied rotation between the two models is fitted over a focus region first).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import click

from camoptics.cli import JSON_OPTION, DemoStep, Number, emit, guard_outputs, print_table

__all__ = ["COMMANDS", "DEMO_STEPS", "compare"]


def _distance(text: str) -> float:
    if text.strip().lower() in ("inf", "infinity"):
        return math.inf
    from camoptics.optics.units import parse_quantity

    try:
        d = parse_quantity(text, "length")
    except ValueError as exc:
        raise ValueError(f"--distance: {exc} (or 'inf')") from None
    if not d > 0:
        raise ValueError(f"--distance must be a positive length or 'inf', got {text!r}")
    return d


def _plot(path: Path, diff: Any, size: tuple[int, int], names: tuple[str, str]) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np

    from camoptics.calibration.report import image_axes
    from camoptics.core.io import atomic_path

    fig, ax = plt.subplots(figsize=(7, 5))
    v = diff.diff_px
    finite = v[np.isfinite(v)]
    from matplotlib.colors import LogNorm

    pos = finite[finite > 0]
    norm = LogNorm(vmin=max(float(pos.min()), 1e-3), vmax=float(pos.max())) if pos.size > 1 else None
    im = ax.pcolormesh(diff.xs, diff.ys, v, shading="gouraud", cmap="viridis", norm=norm)
    levels = [c for c in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200)
              if pos.size and pos.min() < c < pos.max()]
    if levels:
        cs = ax.contour(diff.xs, diff.ys, v, levels=levels, colors="w", linewidths=0.6)
        ax.clabel(cs, fontsize=7, fmt="%.3g")
    circ = plt.Circle(diff.focus_center, diff.focus_radius_px, fill=False, color="r", ls="--", lw=1)
    ax.add_patch(circ)
    fig.colorbar(im, ax=ax, label="projection difference (px)")
    image_axes(ax, size)
    ax.set_title(f"{names[0]} vs {names[1]} (red: fit region)", fontsize=9)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path


@click.command("compare")
@click.argument("model_a", type=click.Path(path_type=Path))
@click.argument("model_b", type=click.Path(path_type=Path))
@click.option("--distance", default="inf", show_default=True,
              help="Distance of the compared points, a length (3m, 500mm) or 'inf' (directions).")
@click.option("--radius", "focus_radius", default=None, type=Number(),
              help="Fit region radius around the image centre, px (default min(W,H)/6; 0: no fit; "
                   "-1: whole image).")
@click.option("--grid", "grid_nx", default=40, show_default=True, type=click.IntRange(2, 400),
              help="Grid points across the width (rows follow the aspect ratio).")
@click.option("--plot", "plot_path", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="Write the difference map as an image (PNG).")
@JSON_OPTION
@guard_outputs({"plot_path": "--plot"}, ["model_a", "model_b"])
def compare(model_a: Path, model_b: Path, distance: str, focus_radius: float | None, grid_nx: int,
            plot_path: Path | None, as_json: bool) -> None:
    """Projection difference between two camera models (any format load_camera reads).

    Fits the small rotation that best aligns the two models over a region around the image
    centre (as mrcal's projection_diff), then reports in pixels how far apart they project a
    point at DISTANCE at the centre, the four corners, the median and the maximum (--json adds
    the map: "grid" rows of [x, y, diff_px]).
    """
    from camoptics.calibration.crossval import projection_diff
    from camoptics.calibration.formats import load_camera

    a = load_camera(model_a)
    b = load_camera(model_b)
    d = _distance(distance)
    w, h = a.image_size
    grid = (grid_nx, max(2, round(grid_nx * h / w)))
    radius = math.inf if focus_radius is not None and focus_radius < 0 else focus_radius
    diff = projection_diff(a, b, grid=grid, distance=d, focus_radius=radius)
    summary = diff.to_dict()
    summary = {"model_a": str(model_a), "model_b": str(model_b), **summary}
    if plot_path is not None:
        summary["plot"] = str(_plot(plot_path, diff, a.image_size, (model_a.name, model_b.name)))

    def human() -> None:
        pd = summary["projection_diff_px"]
        rows = [(k.replace("_", " "), "invalid" if v is None else f"{v:.4g} px") for k, v in pd.items()]
        rows.append(("implied rotation", f"{summary['implied_rotation_deg']:.4g} deg"))
        rows.append(("fit radius", f"{summary['focus_radius_px']:.4g} px"))
        if "plot" in summary:
            rows.append(("plot", summary["plot"]))
        print_table(rows, title=f"projection difference {model_a.name} vs {model_b.name} "
                                f"({'at infinity' if math.isinf(d) else f'at {d:g} m'})")

    emit(summary, as_json=as_json, human=human)


def _demo(workdir: Path, echo: Any) -> dict[str, Any]:
    """Uncertainty on the bundled renders: predicted 1-sigma vs the true error at the corners."""
    import json

    from camoptics import data as camoptics_data
    from camoptics.calibration import detect, intrinsics, report, targets
    from camoptics.calibration.crossval import projection_diff
    from camoptics.calibration.models import CameraModel

    folder = camoptics_data.path("calib_sample")
    truth = json.loads((folder / "truth.json").read_text())
    board = targets.parse_board(truth["board"])
    obs = detect.detect_sources([folder / n for n in truth["images"]], board, progress=False, cache=False,
                                workers=1).detections
    cal = intrinsics.calibrate(obs, model="opencv5", outlier_rejection=False)
    out = report.calibration_trust(cal, obs, cross_validate=True, report=workdir / "calibration-report.html",
                                   calibrate_options={"model": "opencv5", "outlier_rejection": False})
    true_diff = projection_diff(CameraModel.from_dict(truth["camera"]), cal.model).named_px
    unc = out["projection_uncertainty_px"]
    cvd = out["cross_validation"]["projection_diff_px"]
    echo(f"{len(obs)} rendered views, RMS {cal.rms_px:.4f} px per point")
    echo(f"{'':14s}{'1-sigma':>10s}{'true error':>12s}{'halves differ':>15s}")
    for k in ("center", "top_left", "top_right", "bottom_left", "bottom_right"):
        echo(f"{k:14s}{unc[k]:9.3f}px{true_diff[k]:10.3f}px{cvd[k]:13.3f}px")
    echo(f"advice: {out['coverage']['advice'][0]}")
    echo(f"report: {out['report']}")
    return {
        "projection_uncertainty_px": {k: v for k, v in unc.items() if k != "grid"},
        "true_projection_error_px": true_diff,
        "cross_validation_px": cvd,
        "report": out["report"],
    }


COMMANDS = [compare]
DEMO_STEPS = [DemoStep(22, "uncertainty", "Calibration uncertainty: predicted 1-sigma vs the truth", _demo)]
