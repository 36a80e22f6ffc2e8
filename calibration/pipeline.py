"""One camera calibrated from image and video files: detection, the solve and the trust figures.

:func:`calibrate_camera` is what ``camoptics calibrate`` runs: it finds the board in every file
(:func:`camoptics.calibration.detect.detect_sources`), solves the intrinsics with outlier
rejection (:func:`camoptics.calibration.intrinsics.calibrate`) and adds how far the result can
be trusted (:func:`camoptics.calibration.report.calibration_trust`: the projection uncertainty
at the centre and corners, coverage advice, the lens-model check, the valid region and, when
asked, the cross-validation of two halves and an HTML report). :func:`save_calibration` writes
the camera file with all of it.

Examples
--------
The bundled sample: 14 rendered views of a chessboard, with the true camera beside them.

>>> from camoptics import data
>>> from camoptics.calibration import CameraModel
>>> from camoptics.core.io import read_json
>>> folder = data.path("calib_sample")
>>> truth = read_json(folder / "truth.json")
>>> files = [folder / name for name in truth["images"]]
>>> result = calibrate_camera(files, truth["board"], "opencv5", workers=1, cache=False)
>>> result.calibration.views_used, result.calibration.rms_px < 0.05
(14, True)
>>> true_fx = CameraModel.from_dict(truth["camera"]).fx
>>> abs(result.model.fx / true_fx - 1) < 1e-3   # the focal length within 0.1 %
True
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from camoptics.calibration.detect import DetectionReport, DetectionSettings
from camoptics.calibration.intrinsics import SPLINE_KNOTS, Calibration
from camoptics.calibration.models import CameraModel
from camoptics.calibration.targets import Board

__all__ = ["CameraCalibration", "calibrate_camera", "save_calibration"]


@dataclass(frozen=True)
class CameraCalibration:
    """One camera calibrated from files, and the evidence for trusting it.

    Attributes
    ----------
    calibration : Calibration
        The solve: the :class:`~camoptics.calibration.models.CameraModel`, 1-sigma errors,
        per-view RMS, rejected points, board poses.
    detections : DetectionReport
        Every file read: the board views found, the files without a board, the unreadable ones.
    board : Board
        The target.
    summary : dict
        JSON-ready figures (what ``camoptics calibrate --json`` prints): RMS per point (px, the
        2-D norm), views used of total, the intrinsics and their 1-sigma, the worst views,
        ``projection_uncertainty_px``, ``coverage`` with ``advice``, ``model_check``,
        ``valid_region`` and, when asked, ``cross_validation`` and ``report``.
    """

    calibration: Calibration
    detections: DetectionReport
    board: Board
    summary: dict[str, Any]

    @property
    def model(self) -> CameraModel:
        """The calibrated camera."""
        return self.calibration.model


def calibrate_camera(
    sources: Sequence[str | os.PathLike[str]],
    board: Board | str,
    model: str = "opencv5",
    *,
    detection: DetectionSettings | None = None,
    outlier_rejection: bool = True,
    regularization: bool | float = True,
    board_warp: bool = False,
    spline_knots: tuple[int, int] = SPLINE_KNOTS,
    cross_validate: bool = False,
    dof_correction: bool = True,
    report: str | os.PathLike[str] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    cache: bool = True,
    progress: bool = False,
) -> CameraCalibration:
    """Calibrate one camera from image and video files of a board.

    Parameters
    ----------
    sources : sequence of path
        Image files and videos (``.mp4`` ...; frames sampled evenly). Views of another image
        size, files without a board and unreadable files are skipped by name in the summary.
    board : Board or str
        The target, or its spec (``"chessboard:9x6:25mm"``: inner corners; ChArUco in squares;
        see :func:`camoptics.calibration.targets.parse_board`).
    model : str
        Lens model: ``"opencv4" | "opencv5" | "opencv8" | "opencv12" | "opencv14" |
        "fisheye" | "splined"``.
    detection : DetectionSettings, optional
        Detector, corner refinement, frames per video.
    outlier_rejection, regularization, board_warp, spline_knots
        Passed to :func:`camoptics.calibration.intrinsics.calibrate`.
    cross_validate : bool
        Also calibrate the even and the odd views and report how they differ (px).
    dof_correction : bool
        Estimate the corner noise with the degrees of freedom taken off (``False``: mrcal's
        ``sqrt(sum r^2 / 2n)``).
    report : path, optional
        Write a self-contained HTML report there.
    workers, scheduler, cache, progress
        Detection: processes, a Dask scheduler address, the corner cache beside the images, a
        progress bar (:func:`camoptics.calibration.detect.detect_sources`).

    Returns
    -------
    CameraCalibration

    Raises
    ------
    ValueError
        When no file could be read (the first error is named), or the board is in none of them
        (with a diagnosis: wrong size, squares counted instead of inner corners, inverted print).
    """
    from camoptics.calibration.detect import detect_sources, diagnose_no_board
    from camoptics.calibration.intrinsics import calibrate
    from camoptics.calibration.report import calibration_trust
    from camoptics.calibration.targets import parse_board

    if isinstance(board, str):
        board = parse_board(board)
    settings = detection or DetectionSettings()
    rep = detect_sources(
        sources, board, settings, workers=workers, scheduler=scheduler, progress=progress, cache=cache
    )
    if not rep.sources:
        first = rep.failed[0] if rep.failed else ("", "no input")
        raise ValueError(f"no input could be read: {os.path.basename(first[0])}: {first[1]}")
    if not rep.detections:
        raise ValueError(diagnose_no_board([s.source for s in rep.sources], board, settings))
    solver: dict[str, Any] = {"regularization": regularization, "board_warp": board_warp, "spline_knots": spline_knots}
    try:
        cal = calibrate(rep.detections, board, model=model, outlier_rejection=outlier_rejection, **solver)
    except ValueError as exc:
        if not rep.duplicates:
            raise
        raise ValueError(f"{exc} ({len(rep.duplicates)} duplicate input(s) were dropped: "
                         f"{rep.duplicates[0]})") from None
    no_board = [os.path.basename(s.source) for s in rep.sources if not s.detections]
    summary = _summary(cal, rep, no_board)
    circle = None
    if cal.model.is_fisheye:  # a circular fisheye images a disc: find it in the images
        from camoptics.calibration.imagecircle import image_circle_from_files

        circle = image_circle_from_files([s.source for s in rep.sources if s.detections])
    summary.update(calibration_trust(
        cal, rep.detections, cross_validate=cross_validate, report=report,
        calibrate_options={"board": board, "model": cal.model.lens_model,
                           "outlier_rejection": outlier_rejection, **solver},
        dof_correction=dof_correction, image_circle=circle,
    ))  # fmt: skip
    return CameraCalibration(cal, rep, board, summary)


def save_calibration(path: str | os.PathLike[str], result: CameraCalibration) -> Path:
    """Write the camera file of a :func:`calibrate_camera` result, with its evidence.

    ``camera.yaml`` is OpenCV FileStorage (readable by ``cv2.FileStorage``), ``.json`` our JSON
    (:func:`~camoptics.calibration.formats.opencv.save_camera`); beside the model they hold the RMS, the
    per-view errors, the board, views used and total, outliers, the 1-sigma of every parameter,
    the board warp, the warnings and the projection uncertainty at the centre and corners.
    """
    from camoptics.calibration.formats import save_camera

    cal, s = result.calibration, result.summary
    return save_camera(
        path,
        cal.model,
        avg_reprojection_error=cal.rms_px,
        per_view_reprojection_errors=cal.per_view_rms_px,
        board=result.board.spec,
        views_used=cal.views_used,
        views_total=s["views_total"],
        outliers=len(cal.outliers),
        stddev=s["stddev"],
        view_names=list(cal.view_names),
        **({"board_warp_mm": s["board_warp_mm"]} if s["board_warp_mm"] else {}),
        warnings=list(cal.warnings) or None,
        projection_uncertainty_px={k: v for k, v in s["projection_uncertainty_px"].items() if k != "grid"},
    )


def _summary(cal: Calibration, rep: DetectionReport, no_board: list[str]) -> dict[str, Any]:
    m = cal.model
    return {
        "rms_px": cal.rms_px,
        "rms_convention": "RMS per point (2-D norm), OpenCV's convention",
        "views_used": cal.views_used,
        "views_total": rep.frames_tried,
        "points_used": cal.n_points,
        "outliers": len(cal.outliers),
        "outlier_points": [o.to_dict() for o in cal.outliers],
        "lens_model": m.lens_model,
        "image_size": list(m.image_size),
        "K": m.K.tolist(),
        "dist": m.dist.tolist(),
        "stddev": cal.stddev,
        "worst_views": [{"view": n, "rms_px": r} for n, r in cal.worst_views(3)],
        "skipped": [{"view": n, "reason": r} for n, r in cal.skipped],
        "no_board_found": no_board,
        "unreadable": [{"input": s, "error": e} for s, e in rep.failed],
        "mirrored_inputs": [os.path.basename(s) for s in rep.mirrored_sources],
        "inverted_inputs": [os.path.basename(s) for s in rep.inverted_sources],
        "duplicate_inputs": [d.to_dict() for d in rep.duplicates],
        "timeouts": [{"input": s, "frames": n} for s, n in rep.timeouts],
        "warnings": list(cal.warnings),
        **_solver_summary(cal),
    }


def _solver_summary(cal: Calibration) -> dict[str, Any]:
    """The regularisation and board-warp part of the summary (warp in mm, as mrcal prints it)."""
    prior = cal.prior
    if prior and "spline_center" in prior:  # 2 Nx Ny numbers: the summary names their source
        prior = {**prior, "spline_center": f"the initial {prior.get('spline_center_from')} fit"}
        prior.pop("spline_center_fit", None)
    out: dict[str, Any] = {"regularization": prior}
    if cal.model.is_splined:  # the control values' 1-sigma would swamp the summary
        out["stddev"] = {k: v for k, v in cal.stddev.items() if k in ("fx", "fy", "cx", "cy")}
    w, sd = cal.board_warp_m, cal.board_warp_std_m
    out["board_warp_mm"] = None if w is None else {
        "x": 1e3 * w[0], "y": 1e3 * w[1],
        "x_std": None if sd is None else 1e3 * sd[0], "y_std": None if sd is None else 1e3 * sd[1],
    }  # fmt: skip
    return out
