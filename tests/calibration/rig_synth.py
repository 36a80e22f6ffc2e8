"""Exact synthetic rig correspondences for the rig tests (no images): known cameras, known rig
extrinsics, random board poses, Gaussian pixel noise. A board view is kept for a camera when every
corner projects inside its image, in front of it and inside the fisheye's 80-degree cone."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from camoptics.calibration.models import CameraModel
from camoptics.calibration.rig import CameraObservations


def three_camera_rig() -> tuple[list[CameraModel], list[np.ndarray], list[str]]:
    """cam0 and cam1 pinhole (opencv5), cam2 fisheye; T_cam_ref with cam0 the reference."""
    cam0 = CameraModel((1280, 960), [[900, 0, 645.3], [0, 902, 478.2], [0, 0, 1]],
                       [-0.21, 0.08, 0.0005, -0.0003, -0.01], "opencv5")  # fmt: skip
    cam1 = CameraModel((1280, 960), [[880, 0, 630.1], [0, 879, 485.7], [0, 0, 1]],
                       [-0.18, 0.05, -0.0004, 0.0002, 0.0], "opencv5")  # fmt: skip
    cam2 = CameraModel((1280, 960), [[380, 0, 641.0], [0, 381, 476.0], [0, 0, 1]],
                       [0.02, -0.01, 0.003, -0.001], "fisheye")  # fmt: skip

    def T(rv_deg, t):
        M = np.eye(4)
        M[:3, :3] = Rotation.from_rotvec(np.radians(rv_deg)).as_matrix()
        M[:3, 3] = t
        return M

    T_cam_ref = [np.eye(4), T([0.5, -12.0, 0.3], [-0.15, 0.002, 0.01]),
                 T([-1.0, -35.0, 1.5], [-0.28, -0.01, 0.06])]  # fmt: skip
    return [cam0, cam1, cam2], T_cam_ref, ["cam0", "cam1", "cam2"]


def board_points(cols: int = 9, rows: int = 6, square: float = 0.04) -> np.ndarray:
    g = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2) * square
    return np.concatenate([g, np.zeros((g.shape[0], 1))], axis=1)


def simulate(
    models, T_cam_ref, names, *, n_frames=40, noise_px=0.2, seed=1, partial=False,
    cols=9, rows=6, square=0.04, warp=(0.0, 0.0),
):
    """CameraObservations for every camera and the true board poses ``T_ref_board``; ``warp``
    bends the observed board (mrcal's two-parameter flex, metres at the centre) while the
    returned object points stay flat."""
    from camoptics.calibration.solver import board_extent, warp_basis

    rng = np.random.default_rng(seed)
    P = board_points(cols, rows, square)
    P_seen = P.copy()
    P_seen[:, 2] += warp_basis(P, board_extent([P])) @ np.asarray(warp, float)
    centre = P.mean(axis=0)
    views = [dict() for _ in models]
    T_ref_board = {}
    f = 0
    tries = 0
    while f < n_frames and tries < 50 * n_frames:
        tries += 1
        # board centre somewhere in front of the rig, sweeping from cam0's view to cam2's
        yaw = rng.uniform(-5, 45)
        dist = rng.uniform(0.6, 1.4)
        dirn = Rotation.from_euler("yx", [yaw, rng.uniform(-15, 15)], degrees=True).apply([0, 0, 1])
        c_ref = dirn * dist + np.array([0.14, 0, 0])
        R = Rotation.from_euler("yxz", [yaw + rng.uniform(-35, 35), rng.uniform(-35, 35),
                                        rng.uniform(-20, 20)], degrees=True).as_matrix()  # fmt: skip
        Tb = np.eye(4)
        Tb[:3, :3] = R
        Tb[:3, 3] = c_ref - R @ centre
        seen = 0
        obs_f = []
        for m, Tc in zip(models, T_cam_ref, strict=True):
            X = (Tc @ Tb)[:3, :3] @ P_seen.T + (Tc @ Tb)[:3, 3:4]
            X = X.T
            ang = np.degrees(np.arctan2(np.hypot(X[:, 0], X[:, 1]), X[:, 2]))
            px = m.project(X)
            w, h = m.image_size
            ok = (X[:, 2] > 0.1) & (ang < 80) & np.all(np.isfinite(px), 1)
            ok &= (px[:, 0] > 2) & (px[:, 0] < w - 3) & (px[:, 1] > 2) & (px[:, 1] < h - 3)
            if partial and ok.sum() >= 20:
                ids = np.flatnonzero(ok)
            elif ok.all():
                ids = np.arange(P.shape[0])
            else:
                obs_f.append(None)
                continue
            seen += 1
            obs_f.append((ids, px[ids] + rng.normal(0, noise_px, (ids.size, 2))))
        if seen == 0:
            continue
        key = str(f)
        T_ref_board[key] = Tb
        for c, o in enumerate(obs_f):
            if o is not None:
                views[c][key] = o
        f += 1
    cams = [CameraObservations(n, m.image_size, v, m.lens_model)
            for n, m, v in zip(names, models, views, strict=True)]  # fmt: skip
    return cams, P, T_ref_board
