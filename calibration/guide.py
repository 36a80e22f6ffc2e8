"""A capture guide on video: every frame annotated with the coverage so far and the next target.

:func:`guide_video` reads a capture video frame by frame, detects the board, keeps each view
that differs from the last one kept, recalibrates as views accumulate (unless a camera is given)
and re-plans the next board pose with :func:`camoptics.calibration.plan.plan_views`. Every
frame of the output shows, in the calibration report's colours:

- a header: views kept, the predicted worst-corner 1-sigma of the capture so far, and where
  the next view should go (image region, distance, tilt);
- the board corners found in this frame (blue);
- the next target: the outline of the board at the planned pose (red, green once the board in
  the frame covers it);
- an inset of the coverage so far: corners per cell of an 8x6 grid, coloured as the report's
  coverage map (``magma_r``).

Showing the coverage live follows ROS ``camera_calibration`` [1]_; showing the user the next
pose follows Peng and Sturm's Calibration Wizard [2]_.

References
----------
.. [1] ROS ``camera_calibration``: a live display of coverage while a board is waved (the idea of
   guiding the capture as it happens).
.. [2] S. Peng and P. Sturm, "Calibration Wizard", ICCV 2019 (the next pose shown to the user).
"""

from __future__ import annotations

import itertools
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel
from camoptics.calibration.targets import Board

__all__ = ["annotate_frame", "guide_video", "video_size"]

# the report's colours (calibration/report.py), as BGR for OpenCV drawing
_ACCENT = (91, 73, 209)  # #d1495b
_BLUE = (166, 126, 61)  # #3d7ea6
_GREEN = (91, 158, 46)  # #2e9e5b
_TEXT = (36, 31, 27)  # #1b1f24
_MUTED = (96, 85, 74)  # #4a5560
_PANEL = (255, 255, 255)
_BORDER = (227, 221, 216)  # #d8dde3


def video_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """``(width, height)`` of a video, pixels."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise ValueError(f"{path}: expected a readable video, OpenCV cannot open it")
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        cap.release()
    if w <= 0 or h <= 0:
        raise ValueError(f"{path}: expected a video with frames, got size {w}x{h}")
    return w, h


def _magma_lut() -> NDArray[np.uint8]:
    import matplotlib

    rgb = matplotlib.colormaps["magma_r"](np.linspace(0.0, 1.0, 256))[:, :3]
    return np.round(rgb[:, ::-1] * 255).astype(np.uint8)  # BGR


def _text(img: NDArray[np.uint8], s: str, org: tuple[int, int], scale: float, color: tuple[int, int, int],
          thick: int = 1) -> None:
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, thick, cv2.LINE_AA)


def _dashed(img: NDArray[np.uint8], pts: NDArray[np.float64], color: tuple[int, int, int], thick: int,
            dash: float) -> None:
    closed = np.vstack([pts, pts[:1]])
    for a, b in itertools.pairwise(closed):
        n = max(1, int(np.linalg.norm(b - a) / dash))
        for k in range(0, n, 2):
            p = a + (b - a) * k / n
            q = a + (b - a) * min(k + 1, n) / n
            cv2.line(img, (round(p[0]), round(p[1])), (round(q[0]), round(q[1])), color, thick, cv2.LINE_AA)


def annotate_frame(
    frame: NDArray[np.uint8],
    *,
    counts: NDArray[np.int64],
    corners_px: NDArray[np.float64] | None,
    target_px: NDArray[np.float64] | None,
    matched: bool,
    header: str,
    subheader: str,
    lut: NDArray[np.uint8] | None = None,
) -> NDArray[np.uint8]:
    """Draw the guide on a BGR frame (a copy is returned).

    Parameters
    ----------
    frame : ndarray (H, W, 3) uint8, BGR
    counts : ndarray (ny, nx)
        Corners per cell so far.
    corners_px : ndarray (N, 2), optional
        Corners found in this frame.
    target_px : ndarray (M, 2), optional
        Outline of the board at the next target pose.
    matched : bool
        The board in this frame covers the target (outline drawn green).
    header, subheader : str
        The two lines of the header.
    """
    img = frame.copy()
    h, w = img.shape[:2]
    s = max(0.4, min(w, h) / 720.0)
    lut = _magma_lut() if lut is None else lut
    if target_px is not None and np.all(np.isfinite(target_px)):
        col = _GREEN if matched else _ACCENT
        overlay = img.copy()
        cv2.fillPoly(overlay, [np.round(target_px).astype(np.int32)], col, cv2.LINE_AA)
        img = np.asarray(cv2.addWeighted(overlay, 0.18, img, 0.82, 0), np.uint8)
        _dashed(img, target_px, col, max(2, round(3 * s)), 14 * s)
        c = np.nanmean(target_px, axis=0)
        _text(img, "here" if matched else "next", (round(c[0] - 30 * s), round(c[1])), 0.9 * s, col,
              max(1, round(2 * s)))
    if corners_px is not None:
        for p in np.asarray(corners_px):
            cv2.circle(img, (round(p[0]), round(p[1])), max(2, round(3 * s)), _BLUE, -1, cv2.LINE_AA)
    # coverage inset, top right
    ny, nx = counts.shape
    iw = round(0.26 * w)
    ih = round(iw * h / w)
    top = max(1, int(counts.max()))
    cells = lut[np.clip((counts / top * 255).astype(int), 0, 255)]
    inset = cv2.resize(cells, (iw, ih), interpolation=cv2.INTER_NEAREST)
    for j in range(ny):
        for i in range(nx):
            v = int(counts[j, i])
            _text(inset, str(v), (round((i + 0.3) * iw / nx), round((j + 0.65) * ih / ny)), 0.38 * s,
                  (255, 255, 255) if v > 0.5 * top else _TEXT)
    x0, y0 = w - iw - round(10 * s), round(54 * s) + round(30 * s)
    cv2.rectangle(img, (x0 - 3, y0 - round(20 * s)), (x0 + iw + 3, y0 + ih + 3), _PANEL, -1)
    cv2.rectangle(img, (x0 - 3, y0 - round(20 * s)), (x0 + iw + 3, y0 + ih + 3), _BORDER, 1)
    img[y0 : y0 + ih, x0 : x0 + iw] = inset
    _text(img, "coverage: corners per cell", (x0, y0 - round(6 * s)), 0.42 * s, _MUTED)
    # header
    hh = round(54 * s)
    cv2.rectangle(img, (0, 0), (w - 1, hh), _PANEL, -1)
    cv2.line(img, (0, hh), (w - 1, hh), _BORDER, 1)
    _text(img, header, (round(10 * s), round(22 * s)), 0.62 * s, _TEXT, max(1, round(1.4 * s)))
    _text(img, subheader, (round(10 * s), round(44 * s)), 0.5 * s, _MUTED)
    return img


def _distinct(prev: Any, det: Any, diag: float, min_move: float) -> bool:
    """The view differs from the last one kept: other points, or corners moved by at least
    ``min_move`` of the image diagonal (median)."""
    if prev is None:
        return True
    common, ia, ib = np.intersect1d(prev.ids, det.ids, return_indices=True)
    if len(common) < 4:
        return True
    d = np.linalg.norm(prev.image_points[ia] - det.image_points[ib], axis=1)
    return float(np.median(d)) >= min_move * diag


def _iou_bbox(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    ax0, ay0 = np.min(a, axis=0)
    ax1, ay1 = np.max(a, axis=0)
    bx0, by0 = np.min(b, axis=0)
    bx1, by1 = np.max(b, axis=0)
    iw = max(0.0, min(ax1, bx1) - max(ax0, bx0))
    ih = max(0.0, min(ay1, by1) - max(ay0, by0))
    inter = iw * ih
    union = (ax1 - ax0) * (ay1 - ay0) + (bx1 - bx0) * (by1 - by0) - inter
    return inter / union if union > 0 else 0.0


def guide_video(
    video: str | os.PathLike[str],
    out: str | os.PathLike[str],
    board: Board,
    *,
    camera: CameraModel | None = None,
    lens_model: str = "opencv5",
    noise_px: float | None = None,
    max_tilt_deg: float = 45.0,
    margin_px: float = 4.0,
    distance_m: Sequence[float | None] = (None, None),
    min_move: float = 0.005,
    replan_every: int = 3,
    max_views: int = 60,
    settings: Any = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Write ``out``: ``video`` with every frame annotated by the capture guide.

    Parameters
    ----------
    video, out : path
        The capture and the annotated copy (same size and frame rate; ``.mp4`` is written with
        the ``mp4v`` codec, ``.avi`` with MJPG).
    board : Board
    camera : CameraModel, optional
        A calibrated camera. Without one the guide starts from a nominal camera (fx = the image
        width, a 53-degree horizontal field) and recalibrates from the views it keeps (from 4
        views on, every ``replan_every`` new views).
    lens_model : str
        The model the calibration solves.
    noise_px : float, optional
        Corner noise, px per coordinate (default: measured by the calibration, else
        :data:`~camoptics.calibration.prediction.DEFAULT_NOISE_PX`).
    max_tilt_deg, margin_px, distance_m
        The reachable poses (:class:`~camoptics.calibration.reach.Reach`; a ``None`` distance
        takes :func:`~camoptics.calibration.reach.default_distance_range`).
    min_move : float
        A frame's view is kept when its corners moved by this fraction of the image diagonal
        (median) from the last view kept: a board held still repeats one view.
    replan_every : int
        Re-plan the next target after this many new views.
    max_views : int
        Calibrate from at most this many of the views kept, spread evenly over them (as
        ``camoptics calibrate`` samples at most 60 frames of a video).
    settings : DetectionSettings, optional

    Returns
    -------
    dict
        ``frames``, ``views``, ``calibrated``, ``worst_corner_px`` (the predicted worst-corner
        1-sigma at the end, px), ``next_target`` (a pose of :class:`~camoptics.calibration.reach.BoardPose`
        form), ``timeline`` (per kept view: frame, views, worst_corner_px), ``out``.
    """
    from camoptics.calibration import plan as planning
    from camoptics.calibration.coverage import coverage_map
    from camoptics.calibration.detect import DetectionSettings, detect
    from camoptics.core.io import atomic_path

    st = settings or DetectionSettings()
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise ValueError(f"{video}: expected a readable video, OpenCV cannot open it")
    fps = cap.get(cv2.CAP_PROP_FPS) or 10.0
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    n_frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or 0
    if w <= 0 or h <= 0:
        cap.release()
        raise ValueError(f"{video}: expected a video with frames, got size {w}x{h}")
    if camera is not None and tuple(camera.image_size) != (w, h):
        cap.release()
        raise ValueError(f"the camera is {camera.width}x{camera.height} px, the video {w}x{h} px")
    model = camera or CameraModel.pinhole((w, h), float(w), lens_model=lens_model)
    source = "given" if camera is not None else f"nominal (fx = image width, {w} px) until 4 views calibrate"
    calibrated = camera is not None
    lut = _magma_lut()
    diag = math.hypot(w, h)
    kept: list[Any] = []
    last = None
    state: dict[str, Any] = {"views": [], "noise": noise_px or planning.DEFAULT_NOISE_PX, "fixed": (),
                             "target": None, "worst": None, "planned_at": -10**9}
    timeline: list[dict[str, Any]] = []
    prefer: tuple[bool, bool] | None = None
    ext = Path(out).suffix.lower()
    fourcc = cv2.VideoWriter.fourcc(*("MJPG" if ext == ".avi" else "mp4v"))

    def replan() -> None:
        nonlocal model, calibrated, source
        if camera is None and len(kept) >= 4:
            from camoptics.calibration.intrinsics import calibrate
            from camoptics.calibration.uncertainty import calibration_covariance

            use = [kept[i] for i in np.unique(np.linspace(0, len(kept) - 1, min(len(kept), max_views)).round()
                                                .astype(int))]
            try:
                cal = calibrate(use, board, model=lens_model)
                model, state["views"], state["fixed"] = planning.views_from_calibration(cal, use)
                if noise_px is None:
                    state["noise"] = calibration_covariance(cal, use).sigma_px
                calibrated = True
                source = f"calibrated from the video's views ({lens_model})"
            except ValueError:
                state["views"] = planning.views_from_detections(model, kept)
        else:
            state["views"] = planning.views_from_detections(model, kept)
        near0, far0 = planning.default_distance_range(model, board)
        near = distance_m[0] if distance_m[0] is not None else near0
        far = distance_m[1] if distance_m[1] is not None else far0
        reach = planning.Reach((near, far), max_tilt_deg, margin_px)
        try:
            plan = planning.plan_views(model, board, 1, views=state["views"], noise_px=state["noise"], reach=reach,
                                       fixed_now=state["fixed"], search_grid=(7, 5),
                                       lattice={"targets": (5, 4), "distances": 3, "tilt_steps": 1, "azimuths": 4,
                                                "rolls": (0.0,)})
        except ValueError:  # no reachable pose in this range
            state["target"] = None
            return
        state["target"] = plan.poses[0] if plan.poses else None
        state["planned_with"] = plan.planned_with or model
        state["worst"] = planning.worst_corner(plan.before)
        state["planned_at"] = len(kept)

    frames = 0
    try:
        with atomic_path(out) as tmp:
            writer = cv2.VideoWriter(str(tmp), fourcc, fps, (w, h))
            if not writer.isOpened():
                raise ValueError(f"{out}: OpenCV cannot write this video format (use .mp4 or .avi)")
            try:
                replan()
                while True:
                    ok, frame = cap.read()
                    if not ok:
                        break
                    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                    det = detect(grey, board, st, source=os.path.basename(str(video)), frame=frames, prefer=prefer)
                    corners = None
                    if det is not None and len(det.ids) >= st.min_corners:
                        prefer = (det.mirrored, det.inverted)
                        corners = det.image_points
                        if _distinct(last, det, diag, min_move):
                            kept.append(det)
                            last = det
                            if len(kept) - state["planned_at"] >= replan_every or len(kept) == 4:
                                replan()
                            timeline.append({"frame": frames, "views": len(kept), "worst_corner_px": state["worst"]})
                    counts = coverage_map((w, h), [d.image_points for d in kept])
                    target_px = None
                    matched = False
                    t = state["target"]
                    if t is not None:
                        target_px = planning.outline_px(state["planned_with"], board, t.T_cam_board)
                        matched = corners is not None and _iou_bbox(corners, target_px) > 0.5
                    wc = state["worst"]
                    header = (f"views {len(kept)}   worst-corner 1-sigma "
                              + ("n/a" if wc is None else "invalid (model folds)" if not math.isfinite(wc)
                                 else f"{wc:.3g} px"))
                    sub = ("next: " + (f"{t.image_region['zone']}, {t.distance_m:.2f} m, tilt {t.tilt_deg:.0f} deg"
                                       if t is not None else "no reachable pose")
                           + ("   (camera: calibrated)" if calibrated else "   (camera: nominal)"))
                    writer.write(annotate_frame(np.asarray(frame, np.uint8), counts=counts, corners_px=corners,
                                                target_px=target_px, matched=matched, header=header,
                                                subheader=sub, lut=lut))
                    frames += 1
                    if progress and n_frames and frames % 25 == 0:
                        print(f"guide: {frames}/{n_frames} frames, {len(kept)} views", flush=True,
                              file=sys.stderr)
            finally:
                writer.release()
            if frames == 0:
                raise ValueError(f"{video}: no frame could be read")
    finally:
        cap.release()
    if state["planned_at"] != len(kept):
        replan()
    t = state["target"]
    return {
        "frames": frames,
        "views": len(kept),
        "calibrated": calibrated,
        "camera_source": source,
        "camera": model.to_dict(),
        "noise_px": state["noise"],
        "worst_corner_px": state["worst"],
        "next_target": None if t is None else t.to_dict(),
        "timeline": timeline,
        "out": str(out),
    }
