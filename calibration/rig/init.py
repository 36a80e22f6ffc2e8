"""Initialisation of the rig solve: each camera on its own (intrinsics and per-view board poses),
and the maximum spanning tree of the camera graph that chains the cameras through shared frames
(steps 1 and 2 of :func:`~camoptics.calibration.rig.solve.calibrate_rig`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration import distortion as _dist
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


#: Lens models initialised by ``_quick_init`` (the rational models, whose single-camera
#: solve also guards against degenerate numerator / denominator terms, and the splined model take
#: the full single-camera solve).
QUICK_MODELS = ("opencv4", "opencv5", "fisheye")

#: Smallest board tilt (degrees) over the views the quick initialisation accepts; below it the
#: full single-camera solve runs and reports the unobservable focal length (its own threshold).
_QUICK_MIN_TILT_DEG = 8.0

#: Fewest corners of a usable view (as in the single-camera solve).
_MIN_POINTS = 6


def init_camera(obs: CameraObservations, object_points: NDArray[np.float64]) -> CameraInit:
    """Intrinsics and per-view ``T_cam_board`` for one camera.

    For the lens models of :data:`QUICK_MODELS`, ``_quick_init``: OpenCV's plain solve on the
    views of ``_init_views`` (pinhole) or an equidistant seed refined by the rig's own
    Levenberg-Marquardt (fisheye), checked for a fold among the observations; the joint solve
    then refines every camera on all its views and rejects outliers itself. Otherwise, and when
    the quick initialisation fails or folds, calib-solve's
    :func:`camoptics.calibration.intrinsics.calibrate` (its outlier rejection, equidistant fisheye seed and
    fold check); the parameters it had to fix stay fixed in the joint solve.
    """
    keys = list(obs.views)
    if obs.initial is not None:
        model = obs.initial
        poses = {}
        for k in keys:
            ids, px = obs.views[k]
            if ids.size >= 4:
                poses[k] = _solve_pnp(model, object_points[ids], px)
        return CameraInit(model, poses, np.ones(len(model.param_names), bool), {})
    if obs.lens_model in QUICK_MODELS:
        quick = _quick_init(obs, object_points)
        if quick is not None:
            return quick
    return full_init(obs, object_points)


def full_init(obs: CameraObservations, object_points: NDArray[np.float64]) -> CameraInit:
    """:func:`init_camera` through calib-solve's :func:`camoptics.calibration.intrinsics.calibrate` on
    the views of ``_init_views`` (regularised, outlier rejection, fold check)."""
    from camoptics.calibration.detect import Detection
    from camoptics.calibration.intrinsics import calibrate

    keys = list(obs.views)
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


def _quick_init(obs: CameraObservations, object_points: NDArray[np.float64]) -> CameraInit | None:
    """The quick initialisation of :func:`init_camera`, or None when it does not apply (fewer
    than 3 usable views, a failed or non-finite solve, all views nearly fronto-parallel, or a
    distortion that folds among the observations): the full single-camera solve then runs and
    reports the problem in its own words.

    Pinhole models: ``cv2.calibrateCamera`` on the views of ``_init_views`` (Zhang's closed
    form and OpenCV's Levenberg-Marquardt). Fisheye: :func:`_fisheye_init`. Nothing is held
    that the default (regularised) single-camera solve would not hold: for the pinhole models
    nothing, for the fisheye the terms :func:`camoptics.calibration.intrinsics.held_parameters` names
    (k4 below 25 % image coverage). The regularised single-camera refinement, its outlier
    rejection and its parameter covariance are left out: the joint solve is unregularised, rejects
    outliers itself and starts as well from OpenCV's plain solution (measured against the full
    single-camera solve as the start, :func:`full_init`: the same joint solution, ``T_cam_ref``
    to 1e-9 (6e-8 with 1 px noise: the solver's stopping tolerance), the same RMS and the same
    outliers, on the rendered rig sample, OpenCV's left/right samples and seven synthetic
    three-camera rigs of the tests' generator: full and partial views, 0.1-1 px noise, five
    blunders in a fisheye view).
    """
    import dataclasses

    import cv2

    from camoptics.calibration.intrinsics import MODEL_FLAGS, held_parameters

    usable = {k: v for k, v in obs.views.items() if v[0].size >= _MIN_POINTS}
    if len(usable) < 3:
        return None
    subset = _init_views(dataclasses.replace(obs, views=usable))
    chosen = [k for k in usable if k in subset]
    obj = [object_points[usable[k][0]] for k in chosen]
    img = [usable[k][1] for k in chosen]
    pts = np.concatenate(img)
    held = set(held_parameters("fisheye", pts, obs.image_size)) if obs.lens_model == "fisheye" else set()
    try:
        if obs.lens_model == "fisheye":
            solved = _fisheye_init(obj, img, obs.image_size, held)
            if solved is None:
                return None
            model, rv, tv = solved
        else:
            # LU instead of SVD in OpenCV's LM steps and a loose stop (a start for the joint
            # solve): 9 ms instead of 15 for 6 views, the same focal length to 3e-9 px
            flags = cv2.CALIB_USE_LU
            for name in MODEL_FLAGS[obs.lens_model]:
                flags |= getattr(cv2, name)
            crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-6)
            _, K, D, rvs, tvs = cv2.calibrateCamera(
                [o.astype(np.float32) for o in obj], [i.astype(np.float32) for i in img], obs.image_size,
                np.eye(3), np.zeros(5), flags=flags, criteria=crit,
            )  # fmt: skip
            n = len(_dist.coefficient_names(obs.lens_model))
            model = CameraModel(obs.image_size, np.asarray(K, np.float64), np.asarray(D, np.float64).ravel()[:n],
                                obs.lens_model)  # fmt: skip
            rv = [np.asarray(r, np.float64).ravel() for r in rvs]
            tv = [np.asarray(t, np.float64).ravel() for t in tvs]
    except (cv2.error, ValueError, np.linalg.LinAlgError):
        return None
    if not (np.all(np.isfinite(model.params)) and model.fx > 0 and model.fy > 0):
        return None
    poses = {k: transform_from_rvec(r, t) for k, r, t in zip(chosen, rv, tv, strict=True)}
    tilt = max(math.degrees(math.acos(min(1.0, abs(float(T[2, 2]))))) for T in poses.values())
    if tilt < _QUICK_MIN_TILT_DEG:
        return None
    X = np.concatenate([o @ poses[k][:3, :3].T + poses[k][:3, 3] for k, o in zip(chosen, obj, strict=True)])
    if np.any(X[:, 2] <= 0) and not model.is_fisheye:
        return None
    if _folds_among(model, pts, float(np.max(np.arctan2(np.hypot(X[:, 0], X[:, 1]), X[:, 2])))):
        return None
    for k, (ids, px) in obs.views.items():  # the other views: a pose from the model
        if k not in poses and ids.size >= 4:
            try:
                poses[k] = _solve_pnp(model, object_points[ids], px)
            except (ValueError, cv2.error):
                pass
    free = np.array([n not in held for n in model.param_names])
    return CameraInit(model, poses, free, {})


def _folds_among(model: CameraModel, pixels: NDArray[np.float64], max_angle: float) -> bool:
    """True when ``model``'s distortion folds among ``pixels`` (their rays reach ``max_angle``,
    radians): :func:`camoptics.calibration.distortion.valid_field_angles` searched only a little
    beyond the observed field (5 %), 100 samples along each azimuth and bisection, and the pixels
    tested against its boundary; the test of ``check_valid_region(model, pixels).covers_points``
    without the search out to 89.4 degrees on 2000 samples (20 ms a tangential model)."""
    limit = math.pi if model.is_fisheye else math.atan(100.0)
    va = _dist.valid_field_angles(model.dist, model.lens_model, n_samples=100,
                                  search_limit=min(limit, 1.05 * max_angle + 0.02))  # fmt: skip
    return not bool(np.all(va.contains(model.pixels_to_distorted_normalised(pixels))))


def _fisheye_init(
    obj: Sequence[NDArray[np.float64]], img: Sequence[NDArray[np.float64]], size: tuple[int, int], held: set[str]
) -> tuple[CameraModel, list[NDArray[np.float64]], list[NDArray[np.float64]]] | None:
    """A Kannala-Brandt fisheye from board views: the equidistant focal length (``r = f theta``,
    principal point at the image centre) that best explains the views, each posed by
    ``cv2.solvePnP``'s IPPE on the rays mapped to the pinhole plane (a search over ``f``:
    13 values from 0.4 to 4 times ``min(w, h) / pi``, then the vertex of the parabola through the
    best three in ``log f``), refined with every
    intrinsic but ``held`` by the rig's Levenberg-Marquardt on these views
    (:func:`camoptics.calibration.rig.solve.solve_single`); the search poses the first 4 views at
    each ``f``, the last every view. ``cv2.fisheye.calibrate`` took
    60-150 ms for the 6 views of the rendered rig sample (its per-iteration extrinsic re-estimation);
    this takes ~10 ms. None when no focal length poses every view (rays past 80 degrees)."""
    import cv2

    from camoptics.calibration.rig.solve import solve_single

    w, h = size
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])

    def posed(f: float, n: int = 4) -> tuple[float, list[NDArray[np.float64]], list[NDArray[np.float64]]]:
        """Sum of squared pixel residuals of the first ``n`` views posed at focal length ``f``."""
        ss, rvs, tvs = 0.0, [], []
        for o, px in list(zip(obj, img, strict=True))[:n]:
            xn = (px - c) / f
            th = np.hypot(xn[:, 0], xn[:, 1])
            if th.max() > 1.4:
                return math.inf, [], []
            u = xn * (np.tan(th) / np.where(th > 0, th, 1.0))[:, None]
            ok, rv, tv = cv2.solvePnP(o, u, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
            if not ok:
                return math.inf, [], []
            rv, tv = np.asarray(rv, np.float64).ravel(), np.asarray(tv, np.float64).ravel()
            X = o @ transform_from_rvec(rv, tv)[:3, :3].T + tv
            rho = np.hypot(X[:, 0], X[:, 1])
            q = c + f * (np.arctan2(rho, X[:, 2]) / np.where(rho > 0, rho, 1.0))[:, None] * X[:, :2]
            ss += float(np.sum((q - px) ** 2))
            rvs.append(rv)
            tvs.append(tv)
        return ss, rvs, tvs

    f0 = min(w, h) / math.pi
    grid = f0 * np.geomspace(0.4, 4.0, 13)
    costs = np.array([posed(float(f))[0] for f in grid])
    j = int(np.argmin(costs))
    if not math.isfinite(costs[j]):
        return None
    f = float(grid[j])
    if 0 < j < grid.size - 1 and np.all(np.isfinite(costs[j - 1 : j + 2])):
        # the vertex of the parabola through the three best in log f (within the bracket)
        y0, y1, y2 = costs[j - 1 : j + 2]
        den = y0 - 2.0 * y1 + y2
        step = 0.5 * (y0 - y2) / den if den > 0 else 0.0
        f = float(grid[j] * (grid[1] / grid[0]) ** float(np.clip(step, -1.0, 1.0)))
    ss, rvs, tvs = posed(f, len(obj))
    if not math.isfinite(ss):
        return None
    seed = CameraModel(size, np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]]), np.zeros(4), "fisheye")
    return solve_single(seed, obj, img, rvs, tvs, held)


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
    """``T_cam_board`` from a known camera model: OpenCV's ``solvePnP`` with the model's own
    coefficients for the pinhole family and the fisheye (OpenCV's models), else undistorted to
    normalised coordinates first (the splined model). Undistorting through the model's exact
    inverse first computed its valid region (``CameraModel.valid_field_angles``, 10-50 ms a
    model), most of the quick initialisation's time."""
    import cv2

    if model.is_fisheye:
        good, rv, tv = cv2.fisheye.solvePnP(obj.reshape(-1, 1, 3), img.reshape(-1, 1, 2), model.K, model.dist)
    elif not model.is_splined:
        good, rv, tv = cv2.solvePnP(obj, img, model.K, model.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    else:
        xy = model.pixels_to_normalised(img)
        ok = np.all(np.isfinite(xy), axis=1)
        good, rv, tv = cv2.solvePnP(obj[ok], xy[ok], np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
    if not good or not (np.all(np.isfinite(rv)) and np.all(np.isfinite(tv))):
        raise ValueError("solvePnP failed on a board view")
    return transform_from_rvec(np.ravel(rv), np.ravel(tv))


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
