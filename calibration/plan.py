"""Capture planning: where to hold the board next, and what a planned capture will give.

- :func:`plan_views`: from a camera (nominal or calibrated), a board and the views already
  captured, the next N board poses that most reduce the worst projection uncertainty over the
  image. Greedy (each step adds the reachable candidate of :func:`~camoptics.calibration.reach.candidate_poses`
  that lowers the worst 1-sigma of a grid over the image most), then every chosen pose is
  revisited with the others fixed, then refined continuously (a pattern search over its position
  and orientation), and the poses are ordered so that each gives the largest reduction left.
- :func:`simulate_capture`: the uncertainty a whole planned capture (a list of poses, or a
  capture recipe of :func:`recipe_poses`: K views at a distance and tilt) would give.

The idea is mrcal's study of a calibration dance [1]_ and the next-pose guidance of Peng and
Sturm's Calibration Wizard [2]_. The predictions are :mod:`camoptics.calibration.prediction`'s; the
reachable set and the pose conventions :mod:`camoptics.calibration.reach`'s (both re-exported here).

References
----------
.. [1] D. Kogan, mrcal documentation, "Tour of mrcal: choreographing a good calibration" (the
   dance study: close, tilted views fill the image corners).
.. [2] S. Peng and P. Sturm, "Calibration Wizard: A Guidance System for Camera Calibration Based
   on Modelling Geometric and Corner Uncertainty", ICCV 2019 (the next best pose minimises the
   predicted uncertainty; a continuous refinement of it).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration.models import CameraModel
from camoptics.calibration.prediction import (
    DEFAULT_NOISE_PX,
    CapturedView,
    CapturePredictor,
    planning_model,
    predicted_covariance,
    predicted_summary,
    search_pixels,
    views_from_calibration,
    views_from_detections,
    worst_corner,
)
from camoptics.calibration.reach import (
    BoardPose,
    Reach,
    board_centre,
    board_outline,
    candidate_poses,
    check_reachable,
    default_distance_range,
    focus_limits,
    neighbour_poses,
    outline_px,
    pose_info,
    poses_on_rays,
    random_reachable_poses,
    reachable_mask,
)
from camoptics.calibration.targets import Board

__all__ = [
    "DEFAULT_NOISE_PX",
    "BoardPose",
    "CapturePlan",
    "CapturePredictor",
    "CapturedView",
    "Reach",
    "board_centre",
    "board_outline",
    "candidate_poses",
    "check_reachable",
    "default_distance_range",
    "focus_limits",
    "outline_px",
    "parse_recipe",
    "plan_views",
    "planning_model",
    "pose_info",
    "poses_on_rays",
    "predicted_covariance",
    "predicted_summary",
    "random_reachable_poses",
    "reachable_mask",
    "recipe_poses",
    "search_pixels",
    "simulate_capture",
    "views_from_calibration",
    "views_from_detections",
    "worst_corner",
]


# --------------------------------------------------------------------------------------------
# Planning


@dataclass(frozen=True, eq=False)
class CapturePlan:
    """The result of :func:`plan_views` (and of :func:`simulate_capture`).

    Attributes
    ----------
    model : CameraModel
        The camera the plan was made for.
    board : str
        Board spec.
    noise_px : float
        Corner noise assumed, pixels per coordinate.
    noise_source : str
        Where it came from.
    reach : Reach
    poses : tuple of BoardPose
        The proposed (or simulated) poses, in order.
    views_captured : int
        Views already captured.
    before, after : dict or None
        Predicted ``projection_uncertainty_px`` (:func:`~camoptics.calibration.uncertainty.uncertainty_summary`)
        of the capture as it stands and after adding the poses; ``None`` when the views leave a
        parameter unconstrained (the reason is in ``notes``).
    fixed : tuple of str
        Intrinsic parameters held fixed in the prediction.
    notes : tuple of str
    planned_with : CameraModel or None
        The camera the poses and the ``after`` figures were computed with
        (:func:`planning_model`; ``model`` unless the estimate folds inside the image).
    views : tuple of CapturedView
        The views already captured.
    fixed_now : tuple of str
        Intrinsic parameters held fixed in the ``before`` figures.
    """

    model: CameraModel
    board: str
    noise_px: float
    noise_source: str
    reach: Reach
    poses: tuple[BoardPose, ...]
    views_captured: int
    before: dict[str, Any] | None
    after: dict[str, Any] | None
    fixed: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default=())
    planned_with: CameraModel | None = None
    views: tuple[CapturedView, ...] = ()
    fixed_now: tuple[str, ...] = ()

    @property
    def all_views(self) -> list[CapturedView]:
        """The captured views followed by the planned ones."""
        board = self._board
        return [*self.views, *(CapturedView.planned(board, p.T_cam_board, f"planned{i + 1}")
                               for i, p in enumerate(self.poses))]

    @property
    def _board(self) -> Board:
        from camoptics.calibration.targets import parse_board

        return parse_board(self.board)

    def to_dict(self) -> dict[str, Any]:
        """The ``camoptics plan --json`` object."""
        return {
            "board": self.board,
            "camera": self.model.to_dict(),
            "noise_px": self.noise_px,
            "noise_source": self.noise_source,
            "reach": self.reach.to_dict(),
            "views_captured": self.views_captured,
            "poses": [p.to_dict() for p in self.poses],
            "projection_uncertainty_px": self.after,
            "projection_uncertainty_px_now": self.before,
            "worst_corner_px": worst_corner(self.after),
            "worst_corner_px_now": worst_corner(self.before),
            "fixed_parameters": list(self.fixed),
            "fixed_parameters_now": list(self.fixed_now),
            "planned_with": None if self.planned_with is None else self.planned_with.to_dict(),
            "notes": list(self.notes),
        }

def _polish(pred: CapturePredictor, model: CameraModel, board: Board, reach: Reach, T: NDArray[np.float64],
            score: float, rounds: int = 8) -> tuple[NDArray[np.float64], float]:
    """Pattern search around one chosen pose (the others in ``pred``): the continuous refinement
    of the lattice's choice, as Calibration Wizard refines its next pose."""
    d = float(np.linalg.norm(T[:3, :3] @ board_centre(board) + T[:3, 3]))
    step_m, step_rad = 0.04 * d, math.radians(6.0)
    for _ in range(rounds):
        nb = neighbour_poses(board, T, step_m, step_rad)
        nb = nb[reachable_mask(model, board, nb, reach)]
        if len(nb):
            sc = pred.trial([CapturedView.planned(board, x) for x in nb])
            k = int(np.nanargmin(sc))
            if sc[k] < score * (1 - 1e-6):
                T, score = nb[k], float(sc[k])
                continue
        step_m, step_rad = step_m / 2, step_rad / 2
    return T, score

def plan_views(
    model: CameraModel,
    board: Board,
    n: int,
    *,
    views: Sequence[CapturedView] = (),
    noise_px: float = DEFAULT_NOISE_PX,
    noise_source: str = "assumed",
    reach: Reach | None = None,
    fixed: Sequence[str] = (),
    fixed_now: Sequence[str] | None = None,
    candidates: Sequence[NDArray[np.float64]] | None = None,
    search_grid: tuple[int, int] = (9, 7),
    refine: bool = True,
    polish: bool = True,
    lattice: dict[str, Any] | None = None,
) -> CapturePlan:
    """The next ``n`` board poses that most reduce the worst projection uncertainty.

    Parameters
    ----------
    model : CameraModel
        The camera (a calibration's estimate, or a nominal camera with the lens model the
        calibration will solve, distortion zero).
    board : Board
    n : int
        Poses to propose.
    views : sequence of CapturedView
        Views already captured (their poses in ``model``'s camera frame).
    noise_px : float
        Corner noise, pixels per coordinate (measured on ``views``, or assumed).
    reach : Reach, optional
        Default: :func:`default_distance_range`, 45 deg.
    fixed : sequence of str
        Intrinsics held fixed in the calibration the plan prepares (default none).
    fixed_now : sequence of str, optional
        Those held fixed in the calibration as it stands (default ``fixed``).
    candidates : sequence of 4x4 arrays, optional
        The search space (default :func:`candidate_poses` of the planning model, with
        ``lattice`` as its keyword arguments).
    search_grid : (nx, ny)
        Pixels of the search's objective (the worst sigma over them; corners included).
    refine : bool
        After the greedy pass, revisit each chosen pose with the others fixed (until none
        changes, at most 3 rounds).
    polish : bool
        Then refine each pose continuously (a pattern search over its position and
        orientation, the others fixed, every step reachable).

    Returns
    -------
    CapturePlan
    """
    if n < 0:
        raise ValueError(f"expected a number of views >= 0, got {n}")
    current = model
    data = [v.image_points for v in views if v.image_points is not None]
    model, note = planning_model(model, np.concatenate(data) if data else None, views=views, noise_px=noise_px)
    reach = reach or Reach(default_distance_range(model, board))
    cands = list(candidate_poses(model, board, reach, **(lattice or {})) if candidates is None else candidates)
    if n and not cands:
        raise ValueError(
            f"no reachable board pose: {board.spec} cannot be held wholly in view between "
            f"{reach.distance_m[0]:.3g} and {reach.distance_m[1]:.3g} m with tilt <= {reach.max_tilt_deg:g} deg"
        )
    if n > len(cands):
        raise ValueError(f"expected at most {len(cands)} views (the reachable candidate poses), got {n}")
    cand_views = [CapturedView.planned(board, T) for T in cands]
    pred = CapturePredictor(model, noise_px, search_pixels(model, search_grid), fixed=fixed)
    for v in views:
        pred.add(v)
    cand_blocks = pred.blocks(cand_views) if n else ()
    chosen: list[int] = []

    def best(exclude: Sequence[int]) -> int:
        # each candidate at most once: a repeated pose only averages noise, and a spread of
        # poses hedges against the current estimate being wrong where it has no data
        sc = pred.trial(cand_blocks)
        sc[list(exclude)] = np.inf
        return int(np.nanargmin(sc))

    for _ in range(n):
        k = best(chosen)
        chosen.append(k)
        pred.add(cand_views[k])
    if refine and n > 1:
        base = len(views)
        for _ in range(3):
            changed = False
            for j in range(n):
                pred.remove(base + j)
                k = best(chosen[:j] + chosen[j + 1 :])
                pred.add(cand_views[k], base + j)
                if k != chosen[j]:
                    chosen[j], changed = k, True
            if not changed:
                break
    chosen_T = [cands[k] for k in chosen]
    if polish:
        base = len(views)
        for j in range(n):
            pred.remove(base + j)
            T0 = chosen_T[j]
            s0 = float(pred.trial([CapturedView.planned(board, T0)])[0])
            chosen_T[j], _ = _polish(pred, model, board, reach, T0, s0)
            pred.add(CapturedView.planned(board, chosen_T[j]), base + j)
    # order the chosen poses so that each step gives the largest reduction (the order to capture)
    order: list[int] = []
    rest = list(range(n))
    seq = CapturePredictor(model, noise_px, search_pixels(model, search_grid), fixed=fixed)
    for v in views:
        seq.add(v)
    worst_after = []
    while rest:
        sc = seq.trial([CapturedView.planned(board, chosen_T[j]) for j in rest])
        j = rest.pop(int(np.nanargmin(sc)))
        order.append(j)
        seq.add(CapturedView.planned(board, chosen_T[j]))
        wv = seq.worst()
        worst_after.append(wv if math.isfinite(wv) else None)
    poses = tuple(pose_info(model, board, chosen_T[j], w) for j, w in zip(order, worst_after, strict=True))
    return _finish(current, model, board, views, poses, noise_px, noise_source, reach, fixed,
                   fixed if fixed_now is None else fixed_now, [note] if note else [])

def _held(model: CameraModel, views: Sequence[CapturedView], fixed: Sequence[str]) -> tuple[str, ...]:
    """``fixed`` and the terms :func:`camoptics.calibration.intrinsics.held_parameters` says the
    calibration of ``views`` will hold (too little of the image covered), in parameter order."""
    from camoptics.calibration.intrinsics import held_parameters

    pts = []
    for v in views:
        if v.image_points is not None:
            pts.append(np.asarray(v.image_points, np.float64))
        else:
            T = v.T_cam_board
            pts.append(model.project(np.asarray(v.object_points) @ T[:3, :3].T + T[:3, 3]))
    held = set(held_parameters(model.lens_model, np.concatenate(pts) if pts else np.zeros((0, 2)),
                               model.image_size)) if views else set()
    return tuple(n for n in model.param_names if n in held or n in fixed)

def _finish(current: CameraModel, model: CameraModel, board: Board, views: Sequence[CapturedView],
            poses: Sequence[BoardPose], noise_px: float, noise_source: str, reach: Reach, fixed: Sequence[str],
            fixed_now: Sequence[str], notes: list[str]) -> CapturePlan:
    """The plan's figures: the capture as it stands through the current estimate, the planned
    capture through the planning model (:func:`planning_model`)."""
    before, why = predicted_summary(current, views, noise_px, fixed_now)
    if before is None and views:
        notes.append(f"the capture as it stands does not constrain the model: {why}")
    all_views = [*views, *(CapturedView.planned(board, p.T_cam_board) for p in poses)]
    fixed = _held(model, all_views, fixed)
    after, why = predicted_summary(model, all_views, noise_px, fixed)
    if after is None and all_views:
        notes.append(f"the planned capture does not constrain the model: {why}; add views")
    freed = [n for n in fixed_now if n not in fixed]
    if freed and views:
        notes.append(f"the calibration as it stands holds {', '.join(freed)} at 0 (its boards cover too little of "
                     "the image), which hides the uncertainty of those terms; the planned capture frees them, so "
                     "its figures are the honest ones and may exceed today's")
    if len(all_views) < 3:
        notes.append(f"calibration needs at least 3 views; the planned capture has {len(all_views)}")
    return CapturePlan(current, board.spec, float(noise_px), noise_source, reach, tuple(poses), len(views),
                       before, after, tuple(fixed), tuple(notes), model, tuple(views), tuple(fixed_now))


# --------------------------------------------------------------------------------------------
# Simulation of a whole capture


_RECIPE = re.compile(r"^\s*(\d+)\s*@\s*([^:]+?)\s*(?::\s*(.+?))?\s*$")

def parse_recipe(text: str) -> list[tuple[int, float, float]]:
    """``"4@0.5m:30deg,1@0.8m"`` -> ``[(4, 0.5, 30.0), (1, 0.8, 0.0)]``: groups of K views at a
    distance (a length with a unit) and a tilt (an angle with a unit; default 0), degrees out."""
    from camoptics.optics.units import parse_angle, parse_length

    out = []
    for part in (p for p in text.split(",") if p.strip()):
        m = _RECIPE.match(part)
        if not m:
            raise ValueError(f"expected a recipe like 4@0.5m:30deg,1@0.8m (K views @ distance : tilt), got {part!r}")
        k = int(m[1])
        if k < 1:
            raise ValueError(f"expected at least 1 view in each recipe group, got {part!r}")
        d = parse_length(m[2])
        if not d > 0:
            raise ValueError(f"expected a positive distance in the recipe, got {part!r}")
        t = round(math.degrees(parse_angle(m[3])), 9) if m[3] else 0.0
        if not 0 <= t < 90:
            raise ValueError(f"expected a tilt in [0, 90) deg in the recipe, got {part!r}")
        out.append((k, d, t))
    if not out:
        raise ValueError(f"expected a recipe like 4@0.5m:30deg, got {text!r}")
    return out

#: Where the views of a recipe group go, in order: the four corners, the four edges, the centre.
_RECIPE_SPOTS = ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.0), (1.0, 0.5), (0.5, 1.0),
                 (0.0, 0.5), (0.5, 0.5))

def recipe_poses(model: CameraModel, board: Board, recipe: str | Sequence[tuple[int, float, float]],
                 *, margin_px: float = 4.0, border_units: float = 0.5) -> tuple[list[NDArray[np.float64]], list[str]]:
    """Poses of a capture recipe and the warnings it raises.

    Each group ``(K, distance_m, tilt_deg)`` places K boards at that distance, their centres
    pushed towards the image corners, then the edges, then the centre (in that order, cycling;
    a group of one view goes to the centre),
    each as far out as the board stays wholly in view. A tilted board is tilted about the axis
    perpendicular to the direction from the image centre, its near side outwards (the mrcal
    dance's views), alternating the sign from one cycle to the next; a board that cannot be
    placed at its distance is reported in the warnings and left out.
    """
    groups = parse_recipe(recipe) if isinstance(recipe, str) else list(recipe)
    w, h = model.image_size
    c = np.array([model.cx, model.cy])
    reach = Reach((1e-6, 1e9), 89.9, margin_px, border_units)
    out, warnings = [], []
    for k, d, tilt in groups:
        for i in range(k):
            sx, sy = (0.5, 0.5) if k == 1 else _RECIPE_SPOTS[i % len(_RECIPE_SPOTS)]
            spot = np.array([sx * (w - 1), sy * (h - 1)])
            off = spot - c
            sign = 1.0 if (i // len(_RECIPE_SPOTS)) % 2 == 0 else -1.0
            az = math.atan2(off[1], off[0]) + math.pi / 2 if np.linalg.norm(off) > 1 else math.pi / 2 * (i % 2)
            found = None
            for f in np.linspace(1.0, 0.0, 41):  # slide the target from the spot to the centre
                ray = model.unproject(c + f * off)
                if not np.all(np.isfinite(ray)):
                    continue
                T = poses_on_rays(board, ray, d, math.radians(tilt) * sign, az, 0.0)[0]
                if check_reachable(model, board, T, reach) is None:
                    found = T
                    break
            if found is None:
                warnings.append(f"{k}@{d:g}m:{tilt:g}deg: view {i + 1} does not fit in the image at {d:g} m")
                continue
            out.append(found)
    return out, warnings

def simulate_capture(
    model: CameraModel,
    board: Board,
    poses: Sequence[ArrayLike],
    *,
    noise_px: float = DEFAULT_NOISE_PX,
    noise_source: str = "assumed",
    views: Sequence[CapturedView] = (),
    fixed: Sequence[str] = (),
    fixed_now: Sequence[str] | None = None,
    reach: Reach | None = None,
) -> CapturePlan:
    """Predict the projection uncertainty of a whole planned capture.

    ``poses`` are the planned ``T_cam_board`` (4x4, metres), added to ``views`` (already
    captured, optional). Poses that are not reachable (:func:`check_reachable` against
    ``reach``, default: any distance, tilt < 90 deg) are kept and named in ``notes``.
    """
    reach = reach or Reach((1e-6, 1e9), 89.9)
    infos = []
    notes = []
    for i, T in enumerate(poses):
        T = np.asarray(T, np.float64).reshape(4, 4)
        why = check_reachable(model, board, T, reach)
        if why is not None:
            notes.append(f"pose {i + 1}: {why}")
        infos.append(pose_info(model, board, T))
    data = [v.image_points for v in views if v.image_points is not None]
    planned_with = planning_model(
        model, np.concatenate(data) if data else None, views=views, noise_px=noise_px)[0]
    plan = _finish(model, planned_with, board, views, infos, noise_px, noise_source, reach, fixed,
                   fixed if fixed_now is None else fixed_now, [])
    return dataclasses.replace(plan, notes=(*notes, *plan.notes))
