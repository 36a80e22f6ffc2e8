"""Pictures of a capture plan, in the calibration report's style.

- :func:`pose_preview_png`: the board rendered through the camera at a planned pose, its outline
  and first corner drawn over it, so that a person holding the board can match the live image to
  it by eye;
- :func:`coverage_pngs`: the coverage (observed corners per cell) and the predicted projection
  uncertainty map of the capture as it stands and after the plan, on one colour scale;
- :func:`write_previews`: both into a folder.

The figures use the report's palette, axes, colour maps (``magma_r`` for counts, log ``viridis``
with white contours for the uncertainty, as mrcal's uncertainty map [1]_) and resolution
(:mod:`camoptics.calibration.report`).

References
----------
.. [1] D. Kogan, mrcal documentation, "mrcal-show-projection-uncertainty" (the uncertainty map
   drawn here, as in the calibration report).
"""

from __future__ import annotations

import base64
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel
from camoptics.calibration.plan import BoardPose, CapturedView, CapturePlan, outline_px, predicted_covariance
from camoptics.calibration.report import image_axes, new_figure, png_base64
from camoptics.calibration.targets import Board, parse_board

__all__ = ["ACCENT", "BLUE", "coverage_pngs", "pose_preview_png", "write_previews"]

#: The report's colours: outliers / suspect views, and the bars.
ACCENT = "#d1495b"
BLUE = "#3d7ea6"


def _png_bytes(fig: Any) -> bytes:
    """The figure as a PNG with an adaptive 256-colour palette (a third of the size of the
    RGBA file matplotlib writes, for pictures of a few flat colours and one grey image)."""
    import io

    from PIL import Image

    im = Image.open(io.BytesIO(base64.b64decode(png_base64(fig)))).convert("RGB")
    buf = io.BytesIO()
    im.quantize(256, method=Image.Quantize.MEDIANCUT).save(buf, "PNG", optimize=True)
    return buf.getvalue()


def _zone_lines(ax: Any, size: tuple[int, int]) -> None:
    w, h = size
    for f in (1 / 3, 2 / 3):
        ax.axvline(f * w - 0.5, color="#8a939c", lw=0.6, ls=":")
        ax.axhline(f * h - 0.5, color="#8a939c", lw=0.6, ls=":")


def pose_preview_png(
    model: CameraModel,
    board: Board,
    pose: BoardPose,
    index: int,
    total: int,
    *,
    image: NDArray[np.uint8] | None = None,
    width_in: float = 6.4,
) -> bytes:
    """PNG of where the board must appear for one planned pose.

    Parameters
    ----------
    model : CameraModel
        The camera (the board is rendered through it, :func:`camoptics.calibration.synthetic.render_view`).
    board : Board
    pose : BoardPose
    index, total : int
        1-based position in the plan and the plan's length (for the title).
    image : ndarray, optional
        The picture to draw on (default: the board rendered at the pose).
    width_in : float
        Figure width, inches (the report's 6.4 by default).
    """
    from matplotlib.patches import Polygon

    from camoptics.calibration.synthetic import render_view

    T = pose.T_cam_board
    if image is None:
        image = render_view(model, board, T, supersample=1, background=150.0).image
    w, h = model.image_size
    fig, ax = new_figure(width_in, width_in * h / w * 0.95 + 0.6)
    ax.imshow(image, cmap="gray", vmin=0, vmax=255, extent=(-0.5, w - 0.5, h - 0.5, -0.5),
              interpolation="bilinear")
    q = outline_px(model, board, T)
    ax.add_patch(Polygon(q, closed=True, facecolor=ACCENT, alpha=0.22, edgecolor="none"))
    ax.add_patch(Polygon(q, closed=True, fill=False, edgecolor=ACCENT, lw=2.0))
    # the first corner and the board's x and y axes, so the board is held the right way round
    obj = board.object_points()
    p0 = obj[0]
    unit = float(np.linalg.norm(obj[1] - obj[0])) if len(obj) > 1 else 0.02
    axes = np.array([p0, p0 + np.array([2 * unit, 0, 0]), p0 + np.array([0, 2 * unit, 0])])
    a = model.project(axes @ T[:3, :3].T + T[:3, 3])
    for end, lab in ((a[1], "x"), (a[2], "y")):
        ax.annotate("", xy=end, xytext=a[0], arrowprops={"arrowstyle": "->", "color": BLUE, "lw": 2})
        ax.text(end[0], end[1], lab, color=BLUE, fontsize=11, fontweight="bold", ha="center", va="center",
                bbox={"boxstyle": "circle,pad=0.15", "facecolor": "white", "edgecolor": BLUE, "lw": 0.8})
    ax.plot([a[0, 0]], [a[0, 1]], "o", color=BLUE, ms=6)
    _zone_lines(ax, model.image_size)
    image_axes(ax, model.image_size)
    reg = pose.image_region
    ax.set_title(f"pose {index} of {total}: {reg['zone']}, {pose.distance_m:.2f} m, tilt {pose.tilt_deg:.0f} deg",
                 fontsize=9)
    cx, cy = reg["center_px"]
    worst = "" if pose.predicted_worst_px is None else f"; worst 1-sigma after it {pose.predicted_worst_px:.3g} px"
    ax.text(0.01, -0.16, f"board centre at ({cx:.0f}, {cy:.0f}) px; blue dot: first corner{worst}",
            transform=ax.transAxes, fontsize=8, color="#4a5560", va="top")
    return _png_bytes(fig)


def _uncertainty_map(model: CameraModel, views: Sequence[CapturedView], noise_px: float, fixed: Sequence[str],
                     shape: tuple[int, int] = (48, 36)) -> tuple[Any, Any, Any] | None:
    from camoptics.calibration.uncertainty import uncertainty_grid

    if not views:
        return None
    try:
        cov = predicted_covariance(model, views, noise_px, fixed=fixed)
    except ValueError:
        return None
    return uncertainty_grid(cov, shape)


def _counts(model: CameraModel, views: Sequence[CapturedView], cells: tuple[int, int]) -> NDArray[np.int64]:
    from camoptics.calibration.coverage import coverage_map

    pts = []
    for v in views:
        if v.image_points is not None:
            pts.append(v.image_points)
        else:
            T = v.T_cam_board
            pts.append(model.project(np.asarray(v.object_points) @ T[:3, :3].T + T[:3, 3]))
    return coverage_map(model.image_size, pts, cells=cells)


def _levels(lo: float, hi: float) -> list[float]:
    cand = [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500]
    return [c for c in cand if lo < c < hi] or [math.sqrt(lo * hi)]


def coverage_pngs(plan: CapturePlan, *, cells: tuple[int, int] = (8, 6)) -> tuple[bytes, bytes]:
    """PNGs of the capture as it stands and after the plan: corners per cell (planned boards
    outlined) beside the predicted projection uncertainty at infinity (1-sigma, worst
    direction, px), both uncertainty maps on one logarithmic colour scale."""
    from matplotlib.colors import LogNorm

    board = parse_board(plan.board)
    now_model = plan.model
    after_model = plan.planned_with or plan.model
    views_now = list(plan.views)
    views_after = plan.all_views
    maps = [
        _uncertainty_map(now_model, views_now, plan.noise_px, plan.fixed_now),
        _uncertainty_map(after_model, views_after, plan.noise_px, plan.fixed),
    ]
    finite = np.concatenate([m[2][np.isfinite(m[2]) & (m[2] > 0)].ravel() for m in maps if m is not None]
                            + [np.zeros(0)])
    norm = None
    if finite.size:
        norm = LogNorm(vmin=max(float(finite.min()), 1e-3), vmax=max(float(finite.max()), float(finite.min()) * 1.01))
    counts = [_counts(now_model, views_now, cells), _counts(after_model, views_after, cells)]
    top = max(1, int(max(c.max() for c in counts)))
    out = []
    for k, (model, views, m, cnt) in enumerate(zip((now_model, after_model), (views_now, views_after), maps, counts,
                                                    strict=True)):
        fig, ax0 = new_figure(12.0, 4.2)
        ax0.remove()
        a1, a2 = fig.subplots(1, 2)
        w, h = model.image_size
        im = a1.imshow(cnt.astype(float), extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="magma_r", vmin=0, vmax=top,
                       interpolation="nearest")
        ny, nx = cnt.shape
        for j in range(ny):
            for i in range(nx):
                a1.text((i + 0.5) * w / nx - 0.5, (j + 0.5) * h / ny - 0.5, f"{cnt[j, i]:.0f}", ha="center",
                        va="center", fontsize=7, color="white" if cnt[j, i] > 0.5 * top else "black")
        if k == 1:
            for n, p in enumerate(plan.poses, start=1):
                q = outline_px(model, board, p.T_cam_board)
                a1.plot(np.r_[q[:, 0], q[:1, 0]], np.r_[q[:, 1], q[:1, 1]], "--", color=ACCENT, lw=1.2)
                c = p.image_region["center_px"]
                a1.text(c[0], c[1], str(n), color=ACCENT, fontsize=10, fontweight="bold", ha="center", va="center")
        fig.colorbar(im, ax=a1, label="corners", shrink=0.85)
        image_axes(a1, model.image_size)
        a1.set_title(("as it stands: " if k == 0 else f"after the {len(plan.poses)} planned views: ")
                     + f"{len(views)} views, corners per cell", fontsize=9)
        if m is None:
            a2.text(0.5, 0.5, "not constrained by these views", ha="center", va="center", transform=a2.transAxes,
                    fontsize=9, color="#4a5560")
            image_axes(a2, model.image_size)
            a2.set_title("projection uncertainty: none (too few views)", fontsize=9)
        else:
            xs, ys, g = m
            im2 = a2.pcolormesh(xs, ys, g, cmap="viridis", norm=norm, shading="gouraud")
            ok = g[np.isfinite(g) & (g > 0)]
            if ok.size > 4:
                try:
                    cs = a2.contour(xs, ys, g, levels=_levels(float(ok.min()), float(ok.max())), colors="w",
                                    linewidths=0.6)
                    a2.clabel(cs, fontsize=7, fmt="%.3g")
                except (ValueError, TypeError):
                    pass
            fig.colorbar(im2, ax=a2, label="px", shrink=0.85)
            image_axes(a2, model.image_size)
            worst = float(np.nanmax(g)) if np.isfinite(g).any() else math.nan
            a2.set_title(f"projection uncertainty at infinity, 1-sigma: worst {worst:.3g} px", fontsize=9)
        fig.tight_layout()
        out.append(_png_bytes(fig))
    return out[0], out[1]


def write_previews(folder: str | os.PathLike[str], plan: CapturePlan, *, width_in: float = 6.4) -> list[Path]:
    """Write ``pose_01.png`` ... (one per planned pose), ``coverage_before.png`` and
    ``coverage_after.png`` into ``folder`` (atomically); returns the paths."""
    from camoptics.core.io import atomic_write

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    board = parse_board(plan.board)
    model = plan.planned_with or plan.model
    paths = []
    for i, p in enumerate(plan.poses, start=1):
        paths.append(atomic_write(out / f"pose_{i:02d}.png",
                                  pose_preview_png(model, board, p, i, len(plan.poses), width_in=width_in)))
    before, after = coverage_pngs(plan)
    paths.append(atomic_write(out / "coverage_before.png", before))
    paths.append(atomic_write(out / "coverage_after.png", after))
    return paths
