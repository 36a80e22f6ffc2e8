"""Initialisation of the rig solve: each camera on its own (intrinsics and per-view board poses),
and the maximum spanning tree of the camera graph that chains the cameras through shared frames
(steps 1 and 2 of :func:`~camoptics.calibration.rig.solve.calibrate_rig`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel
from camoptics.calibration.rig.observations import CameraObservations
from camoptics.calibration.rig.transforms import transform_from_rvec


@dataclass
class CameraInit:
    """One camera's initialisation: its model, per-frame ``T_cam_board``, which intrinsics the
    joint solve may move, the points the single-camera solve rejected, and its warnings."""

    model: CameraModel
    poses: dict[str, NDArray[np.float64]]
    free: NDArray[np.bool_]  # per intrinsic parameter (model.param_names)
    outliers: dict[str, NDArray[np.int64]]  # frame key -> point ids rejected by the mono solve
    warnings: tuple[str, ...] = ()


def init_camera(obs: CameraObservations, object_points: NDArray[np.float64]) -> CameraInit:
    """Intrinsics and per-view ``T_cam_board`` for one camera, from calib-solve's
    :func:`camoptics.calibration.intrinsics.calibrate` (its outlier rejection, equidistant fisheye seed and
    fold check); the parameters it had to fix stay fixed in the joint solve."""
    from camoptics.calibration.detect import Detection

    keys = list(obs.views)
    if obs.initial is not None:
        model = obs.initial
        poses = {}
        for k in keys:
            ids, px = obs.views[k]
            if ids.size >= 4:
                poses[k] = _solve_pnp(model, object_points[ids], px)
        return CameraInit(model, poses, np.ones(len(model.param_names), bool), {})
    from camoptics.calibration.intrinsics import calibrate

    chosen = _init_views(obs)
    dets = [
        Detection(source=k, frame=None, image_size=obs.image_size, image_points=px,
                  object_points=object_points[ids], ids=ids, detector="given")
        for k, (ids, px) in obs.views.items() if k in chosen
    ]  # fmt: skip
    try:
        cal = calibrate(dets, model=obs.lens_model, image_size=obs.image_size)
    except ValueError as exc:
        raise ValueError(f"camera {obs.name}: {exc}") from None
    model = cal.model
    poses = dict(zip(cal.view_names, cal.T_cam_board, strict=True))
    for k in keys:  # views the mono solve skipped still get a pose when they can
        ids, px = obs.views[k]
        if k not in poses and ids.size >= 4:
            try:
                poses[k] = _solve_pnp(model, object_points[ids], px)
            except ValueError:
                pass
    out = {
        k: ids[~m] for k, ids, m in zip(cal.view_names, cal.point_ids, cal.inliers, strict=True)
        if (~m).any()
    }  # fmt: skip
    free = np.array([n in cal.param_names for n in model.param_names])
    return CameraInit(model, poses, free, out, tuple(cal.warnings))


def _init_views(obs: CameraObservations, max_views: int = 8, min_views: int = 6) -> set[str]:
    """The views the single-camera initialisation solves: all of them up to ``max_views``, else a
    subset that covers every cell of a 10 x 10 grid the whole set covers (greedy, most new cells
    first), topped up to ``min_views`` evenly in frame order.

    The joint solve refines every camera on all its views and rejects outliers itself, so the
    initialisation only needs intrinsics near the optimum; with the same covered cells the
    single-camera solve makes the same small-board decision (terms fixed below 25 % coverage).
    ``cv2.fisheye.calibrate`` costs ~40 ms a view (measured: 1.2 s for 30 views of the benchmark
    rig's fisheye), most of the rig's time before this. With 8 / 6 views the joint solution is the
    same as with every view (to 1e-12 in RMS on the benchmark rig and the rendered sample; the
    same baseline to 1 um on left/right).
    """
    keys = list(obs.views)
    if len(keys) <= max_views:
        return set(keys)
    w, h = obs.image_size

    def cells(k: str) -> set[tuple[int, int]]:
        px = obs.views[k][1]
        ix = np.clip((px[:, 0] / w * 10).astype(int), 0, 9)
        iy = np.clip((px[:, 1] / h * 10).astype(int), 0, 9)
        return set(zip(ix.tolist(), iy.tolist(), strict=True))

    cover = {k: cells(k) for k in keys}
    todo = set().union(*cover.values())
    chosen: list[str] = []
    while todo and len(chosen) < len(keys):
        k = max((k for k in keys if k not in chosen), key=lambda k: (len(cover[k] & todo), obs.views[k][0].size))
        if not cover[k] & todo:
            break
        chosen.append(k)
        todo -= cover[k]
    rest = [k for k in keys if k not in chosen]
    need = max(0, min_views - len(chosen))
    if need and rest:
        chosen += [rest[int(i)] for i in np.linspace(0, len(rest) - 1, min(need, len(rest)))]
    return set(chosen)


def _solve_pnp(
    model: CameraModel, obj: NDArray[np.float64], img: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``T_cam_board`` from a known camera model (undistort to normalised coordinates first)."""
    import cv2

    xy = model.pixels_to_normalised(img)
    ok = np.all(np.isfinite(xy), axis=1)
    good, rv, tv = cv2.solvePnP(obj[ok], xy[ok], np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
    if not good:
        raise ValueError("solvePnP failed on a board view")
    return transform_from_rvec(rv.ravel(), tv.ravel())


def camera_spanning_tree(
    names: Sequence[str], frames: Sequence[set[str]], reference: int
) -> list[tuple[int, int]]:
    """Maximum spanning tree (Prim) of the camera graph rooted at ``reference``; edge weight =
    number of shared frames. Raises naming each camera that shares no frame with the rest."""
    n = len(names)
    W = np.array([[len(frames[i] & frames[j]) if i != j else 0 for j in range(n)] for i in range(n)])
    lonely = [names[i] for i in range(n) if n > 1 and W[i].sum() == 0]
    if lonely:
        raise ValueError(
            f"camera {', '.join(lonely)} never sees the board in the same frame as any other "
            f"camera, so it cannot be placed in the rig; expected at least one shared frame "
            f"(frames seen: " + "; ".join(f"{names[i]}: {len(frames[i])}" for i in range(n)) + ")"
        )
    in_tree = {reference}
    edges: list[tuple[int, int]] = []
    while len(in_tree) < n:
        best = (0, -1, -1)
        for i in in_tree:
            for j in range(n):
                if j not in in_tree and W[i, j] > best[0]:
                    best = (int(W[i, j]), i, j)
        if best[1] < 0:
            apart = [names[j] for j in range(n) if j not in in_tree]
            raise ValueError(
                f"cameras {', '.join(apart)} share frames only among themselves, never with "
                f"{names[reference]}'s group; expected a connected camera graph"
            )
        edges.append((best[1], best[2]))
        in_tree.add(best[2])
    return edges
