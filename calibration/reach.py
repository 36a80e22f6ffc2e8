"""Where a calibration board can be held: reachable poses, candidates, random draws.

Boards parallel to the image plane leave the focal length unobservable (Zhang [1]_), so
candidates are tilted. A pose is *reachable* when the board's printed pattern and a strip of its
white border lie wholly in the image (a margin inside it), inside the lens model's valid region,
every point of the board within a distance range (the depth of field of :func:`focus_limits`,
Greenleaf's [2]_, when the lens is known, intersected with the room), and the board tilted at most
``max_tilt_deg`` against the line of sight.

Conventions: ``T_cam_board`` is the 4x4 transform from the board frame (as ``camoptics board``
draws it: x along the first count, y along the second, z into the board, metres) to the OpenCV
camera frame (x right, y down, z forward). ``tilt_deg`` is the angle between the board's normal
and the line of sight to its centre (0: the board faces the camera); ``distance_m`` is the
distance from the camera centre to the board centre. A pinhole lens focuses on planes of
constant z, so its distances for focus are z; a fisheye's surface of focus is nearer a sphere,
so its distances are ranges.

References
----------
.. [1] Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11), 2000,
   sec. 3.3 (boards parallel to the image plane leave the focal length unobservable: tilt).
.. [2] A. E. Greenleaf, *Photographic Optics*, 1950, pp. 25-27 (the depth of field of
   :func:`camoptics.optics.focus.depth_of_field`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration.coverage import ZONES
from camoptics.calibration.models import CameraModel
from camoptics.calibration.targets import Board, Charuco, Chessboard, CircleGrid

__all__ = [
    "BoardPose",
    "Reach",
    "board_centre",
    "board_outline",
    "candidate_poses",
    "check_reachable",
    "default_distance_range",
    "focus_limits",
    "neighbour_poses",
    "outline_px",
    "pose_info",
    "poses_on_rays",
    "random_reachable_poses",
    "reachable_mask",
]


# --------------------------------------------------------------------------------------------
# Reachability


@dataclass(frozen=True)
class Reach:
    """Where a board can be held.

    Attributes
    ----------
    distance_m : (float, float)
        Nearest and farthest distance of any point of the board from the camera centre, metres
        (the depth of field, :func:`focus_limits`, intersected with the room).
    max_tilt_deg : float
        Largest angle between the board's normal and the line of sight to its centre, degrees.
    margin_px : float
        Every point of the board's outline must lie this far inside the image, pixels.
    border_units : float
        White border around the printed pattern that must be in view too, in squares (circle
        spacings): detectors need a quiet zone around the pattern.
    """

    distance_m: tuple[float, float]
    max_tilt_deg: float = 45.0
    margin_px: float = 4.0
    border_units: float = 0.5

    def __post_init__(self) -> None:
        near, far = (float(v) for v in self.distance_m)
        if not (near > 0 and far > near):
            raise ValueError(f"distance range must be 0 < near < far metres, got {near} .. {far}")
        if not 0.0 <= self.max_tilt_deg < 90.0:
            raise ValueError(f"max tilt must be in [0, 90) degrees, got {self.max_tilt_deg}")
        object.__setattr__(self, "distance_m", (near, far))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (SI; the tilt in degrees)."""
        return {
            "distance_m": list(self.distance_m),
            "max_tilt_deg": self.max_tilt_deg,
            "margin_px": self.margin_px,
            "border_units": self.border_units,
        }

def focus_limits(focal_length_m: float, f_number: float, focus_m: float, coc_m: float) -> tuple[float, float]:
    """Near and far limits of acceptable sharpness (metres; far may be ``inf``) of a thin lens,
    :func:`camoptics.optics.focus.depth_of_field` (exact forms)."""
    from camoptics.optics.focus import depth_of_field

    d = depth_of_field(focal_length_m, f_number, focus_m, coc_m)
    return float(d.near), float(d.far)

def _unit(board: Board) -> float:
    return board.spacing_m if isinstance(board, CircleGrid) else board.square_m

def board_outline(board: Board, border_units: float = 0.0, n_per_side: int = 9) -> NDArray[np.float64]:
    """Points along the edge of the printed pattern (plus ``border_units`` of margin), metres,
    in the board frame; ``(4 * n_per_side, 3)`` starting at the pattern's top-left corner.

    Chessboards: the outer squares reach one square beyond the first and last inner corner;
    ChArUco: the board's outer corner is the origin; circle grids: half a spacing beyond the
    outer circle centres."""
    unit = _unit(board)
    if isinstance(board, Chessboard):
        x0 = y0 = -unit
        w, h = board.size_m
    elif isinstance(board, Charuco):
        x0 = y0 = 0.0
        w, h = board.size_m
    else:
        pts = board.object_points()
        x0, y0 = float(pts[:, 0].min()) - unit / 2, float(pts[:, 1].min()) - unit / 2
        w = float(np.ptp(pts[:, 0])) + unit
        h = float(np.ptp(pts[:, 1])) + unit
    m = border_units * unit
    c = np.array([[x0 - m, y0 - m], [x0 + w + m, y0 - m], [x0 + w + m, y0 + h + m], [x0 - m, y0 + h + m]])
    s = np.linspace(0.0, 1.0, n_per_side, endpoint=False)[:, None]
    ring = np.concatenate([c[i] + s * (c[(i + 1) % 4] - c[i]) for i in range(4)])
    return np.c_[ring, np.zeros(len(ring))]

def outline_px(model: CameraModel, board: Board, T_cam_board: ArrayLike,
               n_per_side: int = 24) -> NDArray[np.float64]:
    """Pixels of the printed pattern's edge (:func:`board_outline`) at ``T_cam_board``."""
    T = np.asarray(T_cam_board, np.float64)
    return model.project(board_outline(board, 0.0, n_per_side) @ T[:3, :3].T + T[:3, 3])

def board_centre(board: Board) -> NDArray[np.float64]:
    """Centre of the board's outline, ``(x, y, 0)`` in board coordinates (metres)."""
    ring = board_outline(board, 0.0, 2)
    return np.array([ring[:, 0].min() + np.ptp(ring[:, 0]) / 2, ring[:, 1].min() + np.ptp(ring[:, 1]) / 2, 0.0])

def default_distance_range(model: CameraModel, board: Board) -> tuple[float, float]:
    """A distance range when none is given: from where the board (with a border of one square)
    just fits in the image, facing the camera at the image centre in its better orientation
    (landscape or portrait), to three times that (where it spans a third of the image), metres."""
    ring = board_outline(board, 1.0, 2)
    bw, bh = float(np.ptp(ring[:, 0])), float(np.ptp(ring[:, 1]))
    sx, sy = model.fx / model.width, model.fy / model.height
    near = min(max(bw * sx, bh * sy), max(bh * sx, bw * sy))
    return near, 3.0 * near


def _depths(model: CameraModel, pc: NDArray[np.float64]) -> NDArray[np.float64]:
    # a pinhole lens focuses on planes z = const; a fisheye's surface of focus is nearer a sphere
    return np.linalg.norm(pc, axis=-1) if model.is_fisheye else pc[..., 2]

def _reach_points(board: Board, reach: Reach) -> tuple[NDArray[np.float64], int]:
    ring = board_outline(board, reach.border_units)
    return np.concatenate([ring, board.object_points()]), len(ring)

def reachable_mask(model: CameraModel, board: Board, T_cam_board: ArrayLike, reach: Reach) -> NDArray[np.bool_]:
    """:func:`check_reachable` for many poses ``(K, 4, 4)`` at once: True where reachable."""
    T = np.asarray(T_cam_board, np.float64).reshape(-1, 4, 4)
    pts, n_ring = _reach_points(board, reach)
    pc = np.einsum("kab,nb->kna", T[:, :3, :3], pts) + T[:, None, :3, 3]
    ok = np.all(pc[..., 2] > 0, axis=1)
    q = np.full((*pc.shape[:2], 2), np.nan)
    q[ok] = model.project(pc[ok])
    ring = q[:, :n_ring]
    w, h = model.image_size
    m = reach.margin_px
    with np.errstate(invalid="ignore"):
        ok &= np.all(np.isfinite(ring), axis=(1, 2))
        ok &= np.all((ring >= m - 0.5) & (ring[..., :1] <= w - 0.5 - m) & (ring[..., 1:] <= h - 0.5 - m), axis=(1, 2))
    if np.any(ok):
        valid = model.valid_mask(ring[ok].reshape(-1, 2)).reshape(-1, n_ring)
        ok[ok] = np.all(valid, axis=1)
    d = _depths(model, pc)
    near, far = reach.distance_m
    ok &= (d.min(axis=1) >= near * (1 - 1e-9)) & (d.max(axis=1) <= far * (1 + 1e-9))
    ok &= _tilts_deg(T, board) <= reach.max_tilt_deg + 1e-9
    return ok

def check_reachable(model: CameraModel, board: Board, T_cam_board: ArrayLike, reach: Reach) -> str | None:
    """``None`` when the pose is reachable, else why not (one phrase)."""
    T = np.asarray(T_cam_board, np.float64).reshape(4, 4)
    pts, n_ring = _reach_points(board, reach)
    pc = pts @ T[:3, :3].T + T[:3, 3]
    if np.any(pc[:, 2] <= 0):
        return "the board is behind the camera"
    q = model.project(pc[:n_ring])
    w, h = model.image_size
    m = reach.margin_px
    if not np.all(np.isfinite(q)) or not np.all(model.valid_mask(q)):
        return "the board leaves the lens model's valid region"
    if np.any(q < m - 0.5) or np.any(q[:, 0] > w - 0.5 - m) or np.any(q[:, 1] > h - 0.5 - m):
        return "the board is not wholly in view"
    d = _depths(model, pc)
    near, far = reach.distance_m
    if d.min() < near * (1 - 1e-9) or d.max() > far * (1 + 1e-9):
        return f"the board spans {d.min():.3g}-{d.max():.3g} m, outside the range {near:.3g}-{far:.3g} m"
    tilt = _tilt_deg(T, board)
    if tilt > reach.max_tilt_deg + 1e-9:
        return f"the board is tilted {tilt:.1f} deg, more than {reach.max_tilt_deg:g} deg"
    return None

def _tilts_deg(T: NDArray[np.float64], board: Board) -> NDArray[np.float64]:
    c = T[:, :3, :3] @ board_centre(board) + T[:, :3, 3]
    cos = np.abs(np.einsum("ka,ka->k", T[:, :3, 2], c)) / np.linalg.norm(c, axis=1)
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))

def _tilt_deg(T: NDArray[np.float64], board: Board) -> float:
    return float(_tilts_deg(T.reshape(1, 4, 4), board)[0])


# --------------------------------------------------------------------------------------------
# Poses


@dataclass(frozen=True, eq=False)
class BoardPose:
    """One board pose of a plan.

    Attributes
    ----------
    T_cam_board : ndarray, shape (4, 4)
        Board frame to camera frame, metres.
    distance_m : float
        Camera centre to board centre, metres.
    tilt_deg : float
        Angle between the board normal and the line of sight to its centre, degrees.
    image_region : dict
        Where the board appears: ``zone`` (one of :data:`camoptics.calibration.coverage.ZONES`,
        of the board centre), ``center_px`` and ``bbox_px`` (``[x0, y0, x1, y1]`` of the
        printed pattern), pixels.
    predicted_worst_px : float or None
        The predicted worst 1-sigma over the image once this pose and the ones before it in
        the plan are added, pixels.
    """

    T_cam_board: NDArray[np.float64]
    distance_m: float
    tilt_deg: float
    image_region: dict[str, Any]
    predicted_worst_px: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (the ``poses`` entries of ``camoptics plan --json``)."""
        return {
            "T_cam_board": self.T_cam_board.tolist(),
            "distance_m": self.distance_m,
            "tilt_deg": self.tilt_deg,
            "image_region": self.image_region,
            "predicted_worst_px": self.predicted_worst_px,
        }

def _zone(model: CameraModel, px: NDArray[np.float64]) -> str:
    w, h = model.image_size
    i = int(np.clip((px[0] + 0.5) * 3 // w, 0, 2))
    j = int(np.clip((px[1] + 0.5) * 3 // h, 0, 2))
    return ZONES[j][i]

def pose_info(model: CameraModel, board: Board, T_cam_board: ArrayLike,
              predicted_worst_px: float | None = None) -> BoardPose:
    """The :class:`BoardPose` of ``T_cam_board``: distance, tilt and image region."""
    T = np.asarray(T_cam_board, np.float64).reshape(4, 4).copy()
    c = T[:3, :3] @ board_centre(board) + T[:3, 3]
    q = model.project(board_outline(board, 0.0) @ T[:3, :3].T + T[:3, 3])
    qc = model.project(c)
    region = {
        "zone": _zone(model, qc),
        "center_px": [float(qc[0]), float(qc[1])],
        "bbox_px": [float(np.min(q[:, 0])), float(np.min(q[:, 1])), float(np.max(q[:, 0])), float(np.max(q[:, 1]))],
    }
    return BoardPose(T, float(np.linalg.norm(c)), _tilt_deg(T, board), region, predicted_worst_px)

def _axis_angle(axis: NDArray[np.float64], angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices (K, 3, 3) about unit ``axis`` (K, 3) by ``angle`` (K,) radians
    (Rodrigues' formula ``I + sin a [k]x + (1 - cos a) [k]x^2``)."""
    k = np.asarray(axis, np.float64).reshape(-1, 3)
    a = np.broadcast_to(np.asarray(angle, np.float64), (k.shape[0],))
    Kx = np.zeros((k.shape[0], 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    return np.eye(3) + np.sin(a)[:, None, None] * Kx + (1 - np.cos(a))[:, None, None] * (Kx @ Kx)

def poses_on_rays(board: Board, rays: ArrayLike, distance: ArrayLike, tilt: ArrayLike, azimuth: ArrayLike,
           roll: ArrayLike) -> NDArray[np.float64]:
    """``T_cam_board`` (K, 4, 4) with the board centre on each ray at ``distance`` (metres),
    facing the camera (its x and y along the image's, rotated the least from the camera's axes),
    then tilted by ``tilt`` (radians) about the in-plane axis at ``azimuth`` and rolled by
    ``roll`` about its own normal. Arguments broadcast over K."""
    ray = np.asarray(rays, np.float64).reshape(-1, 3)
    ray = ray / np.linalg.norm(ray, axis=1, keepdims=True)
    k = ray.shape[0]
    d, t, az, rl = (np.broadcast_to(np.asarray(v, np.float64), (k,)) for v in (distance, tilt, azimuth, roll))
    z = np.array([0.0, 0.0, 1.0])
    ax = np.cross(z, ray)
    sn = np.linalg.norm(ax, axis=1)
    ax = np.where(sn[:, None] > 1e-12, ax / np.maximum(sn, 1e-300)[:, None], [1.0, 0.0, 0.0])
    R0 = _axis_angle(ax, np.arctan2(sn, ray[:, 2]))  # the smallest rotation taking z onto the ray
    tilt_axis = np.cos(az)[:, None] * R0[:, :, 0] + np.sin(az)[:, None] * R0[:, :, 1]
    R = _axis_angle(tilt_axis, t) @ R0 @ _axis_angle(np.tile(z, (k, 1)), rl)
    T = np.zeros((k, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = ray * d[:, None] - R @ board_centre(board)
    T[:, 3, 3] = 1.0
    return T

def candidate_poses(
    model: CameraModel,
    board: Board,
    reach: Reach,
    *,
    targets: tuple[int, int] = (7, 5),
    distances: int = 5,
    tilt_steps: int = 2,
    azimuths: int = 8,
    rolls: Sequence[float] = (0.0, 90.0),
) -> list[NDArray[np.float64]]:
    """Reachable poses on a regular lattice (the planner's search space).

    Board centres aim at a ``targets`` grid of image points (from 8 % to 92 % of the width and
    height), at ``distances`` distances spaced geometrically over ``reach.distance_m``, facing
    the camera and tilted by ``max_tilt * k / tilt_steps`` (k = 1 .. tilt_steps) about
    ``azimuths`` in-plane axes, with the board's x axis rolled by each of ``rolls`` (degrees).
    Only the poses :func:`check_reachable` accepts are returned.
    """
    w, h = model.image_size
    near, far = reach.distance_m
    xs = np.linspace(0.08, 0.92, targets[0]) * (w - 1)
    ys = np.linspace(0.08, 0.92, targets[1]) * (h - 1)
    ds = np.geomspace(near, far, distances) if distances > 1 else np.array([math.sqrt(near * far)])
    tilt_max = math.radians(reach.max_tilt_deg)
    orient = [(0.0, 0.0)] + [
        (tilt_max * k / tilt_steps, 2 * math.pi * a / azimuths)
        for k in range(1, tilt_steps + 1)
        for a in range(azimuths)
    ]
    X, Y = np.meshgrid(xs, ys)
    rays = model.unproject(np.stack([X.ravel(), Y.ravel()], -1))
    rays = rays[np.all(np.isfinite(rays), axis=1)]
    if not len(rays):
        return []
    o = np.array(orient)
    r_i, d_i, o_i, l_i = (g.ravel() for g in np.meshgrid(
        np.arange(len(rays)), np.arange(len(ds)), np.arange(len(o)), np.arange(len(rolls)), indexing="ij"))
    T = poses_on_rays(board, rays[r_i], ds[d_i], o[o_i, 0], o[o_i, 1], np.radians(np.asarray(rolls, np.float64))[l_i])
    return list(T[reachable_mask(model, board, T, reach)])

def random_reachable_poses(
    model: CameraModel,
    board: Board,
    n: int,
    reach: Reach,
    *,
    rng: np.random.Generator | None = None,
    max_tries: int = 200000,
) -> list[NDArray[np.float64]]:
    """``n`` poses drawn at random from the reachable set (the baseline a plan must beat).

    The board centre aims at a uniform random pixel, its distance is uniform over the range,
    its normal uniform over the cone of half-angle ``max_tilt_deg`` around the line of sight,
    its roll uniform; draws :func:`check_reachable` refuses are redrawn.
    """
    rng = rng or np.random.default_rng(0)
    w, h = model.image_size
    near, far = reach.distance_m
    cos_max = math.cos(math.radians(reach.max_tilt_deg))
    out: list[NDArray[np.float64]] = []
    tries = 0
    batch = 256
    while len(out) < n and tries < max_tries:
        tries += batch
        px = rng.uniform([0.0, 0.0], [w - 1.0, h - 1.0], (batch, 2))
        rays = model.unproject(px)
        tilt = np.arccos(rng.uniform(cos_max, 1.0, batch))  # uniform over the spherical cap
        dist = rng.uniform(near, far, batch)
        az, roll = rng.uniform(0, 2 * math.pi, (2, batch))
        good = np.all(np.isfinite(rays), axis=1)
        if not good.any():
            continue
        T = poses_on_rays(board, rays[good], dist[good], tilt[good], az[good], roll[good])
        out.extend(T[reachable_mask(model, board, T, reach)][: n - len(out)])
    if len(out) < n:
        raise ValueError(f"expected {n} reachable random poses, found {len(out)} in {max_tries} draws; "
                         "widen the distance range or the tilt limit")
    return out

def neighbour_poses(board: Board, T: NDArray[np.float64], step_m: float, step_rad: float) -> NDArray[np.float64]:
    """Twelve poses around ``T``: its board centre moved by ``step_m`` along the camera's x, y and
    the line of sight, and the board turned by ``step_rad`` about the camera's x, y, z axes
    through its centre."""
    centre = board_centre(board)
    R = T[:3, :3]
    c = R @ centre + T[:3, 3]
    los = c / np.linalg.norm(c)
    out = []
    for sign in (1.0, -1.0):
        for move in (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), los):
            Tn = T.copy()
            Tn[:3, 3] += sign * step_m * move
            out.append(Tn)
        for k in range(3):
            Rn = _axis_angle(np.eye(3)[k][None], np.array([sign * step_rad]))[0] @ R
            Tn = np.eye(4)
            Tn[:3, :3] = Rn
            Tn[:3, 3] = c - Rn @ centre
            out.append(Tn)
    return np.stack(out)
