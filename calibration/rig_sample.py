"""The bundled rendered rig sample: a known three-camera rig (two pinholes and a fisheye), board
poses sweeping across it, and the views rendered by calib-solve's renderer
(:func:`camoptics.calibration.synthetic.render_view`).

Regenerate the bundled copy with ``python -m camoptics.calibration.rig_sample --write-sample
data/rig_sample`` (deterministic). ``data/README.md`` describes the files.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel

__all__ = ["SAMPLE_BOARD", "sample_board_poses", "sample_rig", "write_sample"]

SAMPLE_BOARD = "chessboard:9x6:25mm"


def sample_rig() -> tuple[list[CameraModel], list[NDArray[np.float64]], list[str]]:
    """The true rig of the bundled sample: two pinhole cameras (opencv5) and a fisheye, all
    640x480; ``T_cam_ref`` with cam0 the reference (cam1 8 cm to the right and toed in 8 deg,
    cam2 a fisheye 15 cm to the right, turned 30 deg)."""
    from scipy.spatial.transform import Rotation

    cam0 = CameraModel((640, 480), [[520.0, 0.0, 321.4], [0.0, 519.2, 238.9], [0.0, 0.0, 1.0]],
                       [-0.24, 0.08, 0.0006, -0.0004, -0.01], "opencv5")  # fmt: skip
    cam1 = CameraModel((640, 480), [[505.0, 0.0, 316.2], [0.0, 505.9, 243.1], [0.0, 0.0, 1.0]],
                       [-0.21, 0.06, -0.0005, 0.0003, 0.0], "opencv5")  # fmt: skip
    cam2 = CameraModel((640, 480), [[230.0, 0.0, 319.0], [0.0, 229.4, 240.6], [0.0, 0.0, 1.0]],
                       [0.03, -0.01, 0.004, -0.001], "fisheye")  # fmt: skip

    def T(rv_deg: list[float], t: list[float]) -> NDArray[np.float64]:
        M = np.eye(4)
        M[:3, :3] = Rotation.from_rotvec(np.radians(rv_deg)).as_matrix()
        M[:3, 3] = t
        return M

    T_cam_ref = [np.eye(4), T([0.4, -8.0, 0.3], [-0.08, 0.001, 0.004]),
                 T([-0.8, -30.0, 1.2], [-0.15, -0.004, 0.04])]  # fmt: skip
    return [cam0, cam1, cam2], T_cam_ref, ["cam0", "cam1", "cam2"]


def sample_board_poses(
    models: Sequence[CameraModel],
    T_cam_ref: Sequence[NDArray[np.float64]],
    board: Any,
    n_frames: int,
    *,
    seed: int = 1,
    margin_px: float = 6.0,
) -> tuple[list[NDArray[np.float64]], list[list[bool]]]:
    """Board poses ``T_ref_board`` sweeping across the rig's field of view, and which cameras
    see the whole board in each (every frame is seen by at least two cameras, so the rig has
    partial overlaps: cam0+cam1, cam1+cam2, sometimes all three)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    P = board.object_points()
    centre = P.mean(axis=0)
    poses: list[NDArray[np.float64]] = []
    seen: list[list[bool]] = []
    tries = 0
    while len(poses) < n_frames and tries < 20000:
        tries += 1
        yaw = rng.uniform(-12.0, 42.0)
        d = rng.uniform(0.28, 0.5)
        dirn = Rotation.from_euler("yx", [yaw, rng.uniform(-14, 14)], degrees=True).apply([0, 0, 1])
        c_ref = dirn * d + np.array([0.07, 0.0, 0.0])
        tilt_axis = rng.uniform(0, 2 * np.pi)
        tilt = np.radians(rng.uniform(15, 45))
        R = (Rotation.from_euler("y", yaw, degrees=True)
             * Rotation.from_rotvec(tilt * np.array([np.cos(tilt_axis), np.sin(tilt_axis), 0]))
             * Rotation.from_euler("z", rng.uniform(-25, 25), degrees=True)).as_matrix()  # fmt: skip
        Tb = np.eye(4)
        Tb[:3, :3] = R
        Tb[:3, 3] = c_ref - R @ centre
        vis = []
        for m, Tc in zip(models, T_cam_ref, strict=True):
            X = P @ (Tc @ Tb)[:3, :3].T + (Tc @ Tb)[:3, 3]
            px = m.project(X)
            w, h = m.image_size
            ang = np.degrees(np.arctan2(np.hypot(X[:, 0], X[:, 1]), X[:, 2]))
            ok = (np.all(np.isfinite(px)) and np.all(X[:, 2] > 0.05) and np.all(ang < 75)
                  and px[:, 0].min() > 3 * margin_px and px[:, 0].max() < w - 3 * margin_px
                  and px[:, 1].min() > 3 * margin_px and px[:, 1].max() < h - 3 * margin_px)  # fmt: skip
            vis.append(bool(ok))
        if sum(vis) >= 2:
            poses.append(Tb)
            seen.append(vis)
    return poses, seen


def write_sample(folder: str, *, n_frames: int = 14, seed: int = 1) -> str:
    """Render the bundled three-camera rig sample with calib-solve's renderer
    (:func:`camoptics.calibration.synthetic.render_view`): ``cam<i>/frame<k>.png`` for each camera that
    sees the whole board in frame k, and ``truth.json`` (cameras, ``T_cam_ref``, board poses)."""
    import os

    import cv2

    from camoptics.calibration.synthetic import render_view
    from camoptics.calibration.targets import parse_board
    from camoptics.core.io import atomic_path, write_json

    board = parse_board(SAMPLE_BOARD)
    models, T_cam_ref, names = sample_rig()
    poses, seen = sample_board_poses(models, T_cam_ref, board, n_frames, seed=seed)
    rng = np.random.default_rng(seed)
    files: dict[str, list[str]] = {n: [] for n in names}
    for k, (Tb, vis) in enumerate(zip(poses, seen, strict=True)):
        for c, (m, Tc, name) in enumerate(zip(models, T_cam_ref, names, strict=True)):
            if not vis[c]:
                continue
            v = render_view(m, board, Tc @ Tb, supersample=3, blur_sigma_px=0.7,
                            noise_sigma=0.0, vignetting=0.2, rng=rng)  # fmt: skip
            os.makedirs(os.path.join(folder, name), exist_ok=True)
            rel = f"{name}/frame{k:02d}.png"
            with atomic_path(os.path.join(folder, rel)) as tmp:
                cv2.imwrite(str(tmp), v.image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
            files[name].append(rel)
    write_json(
        os.path.join(folder, "truth.json"),
        {
            "description": "three-camera rig (two pinhole, one fisheye) rendered by "
            "camoptics.calibration.synthetic "
            "(python -m camoptics.calibration.rig_sample --write-sample data/rig_sample)",
            "board": board.spec,
            "cameras": [{"name": n, "model": m.to_dict(), "T_cam_ref": T.tolist()}
                        for n, m, T in zip(names, models, T_cam_ref, strict=True)],
            "T_ref_board": [T.tolist() for T in poses],
            "files": files,
            "render": {"supersample": 3, "blur_sigma_px": 0.7, "noise_sigma": 0.0,
                       "vignetting": 0.2, "seed": seed, "n_frames": n_frames},
        },
    )
    return folder


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m camoptics.calibration.rig_sample --write-sample DIR [--frames N] [--seed S]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m camoptics.calibration.rig_sample", description="Write the rig sample.")
    ap.add_argument("--write-sample", metavar="DIR", required=True)
    ap.add_argument("--frames", type=int, default=14)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    print(write_sample(a.write_sample, n_frames=a.frames, seed=a.seed))


if __name__ == "__main__":  # pragma: no cover
    main()
