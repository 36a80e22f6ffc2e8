"""The OpenCV 5 baseline: :func:`compare_calibrate_multiview` runs ``cv2.calibrateMultiview`` on
the same observations as :func:`~camoptics.calibration.rig.solve.calibrate_rig` and compares the baselines
(reference [3] of :mod:`camoptics.calibration.rig`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from camoptics.calibration.rig.model import RigCalibration
from camoptics.calibration.rig.observations import CameraObservations, natural_key
from camoptics.calibration.rig.transforms import rotation_matrices


def compare_calibrate_multiview(
    cameras: Sequence[CameraObservations],
    object_points: ArrayLike,
    result: RigCalibration | None = None,
) -> dict[str, Any]:
    """Run OpenCV 5's ``cv2.calibrateMultiview`` on the same observations and compare.

    ``calibrateMultiview`` needs every camera to see the *whole* board in a view (its
    ``imagePoints`` are one ``(N, 2)`` array per camera and frame, masked per frame by
    ``detectionMask``), so partial views are dropped before the call. The intrinsics are
    initialised by OpenCV itself (``flagsForIntrinsics = 0``; fisheye cameras use
    ``CALIB_MODEL_FISHEYE``).

    Measured with opencv-contrib-python-headless 5.1.0: on pinhole rigs it agrees with
    :func:`~.calibrate_rig` (OpenCV's stereo samples: 83.195 vs 83.156 mm; the rendered sample's
    cam0-cam1: 80.110 vs 80.11 mm, truth 80.106 mm). With a fisheye camera it does not work from
    Python: 4 fisheye coefficients fail the assertion ``'sizes[j]' is 4``, 5 coefficients either
    fail inside ``cv::Mat`` (``m.dims >= 2``) or return rotations ~95 degrees off on the
    synthetic mixed rig (``benchmarks/bench_rig.py``); the failure is returned in ``error``.

    Returns
    -------
    dict
        ``opencv_rms_px``, ``opencv_baselines_m`` (same keys as
        :meth:`RigCalibration.baselines_m`), ``opencv_T_cam_ref`` (list of 4x4), and when
        ``result`` is given, ``ours_baselines_m`` and ``baseline_difference_m``. ``error`` holds
        OpenCV's message if it fails.
    """
    import cv2

    P = np.asarray(object_points, dtype=np.float64)
    N = P.shape[0]
    keys = sorted(set().union(*(set(c.views) for c in cameras)), key=natural_key)
    n_c, n_f = len(cameras), len(keys)
    mask = np.zeros((n_c, n_f), dtype=np.uint8)
    img = [[np.zeros((N, 2), np.float32) for _ in range(n_f)] for _ in range(n_c)]
    for c, cam in enumerate(cameras):
        for f, k in enumerate(keys):
            if k in cam.views:
                ids, px = cam.views[k]
                if ids.size == N and np.array_equal(np.sort(ids), np.arange(N)):
                    order = np.argsort(ids)
                    img[c][f] = px[order].astype(np.float32)
                    mask[c, f] = 1
    keep = mask.sum(axis=0) > 0
    mask = mask[:, keep]
    img = [[v for v, k in zip(row, keep, strict=True) if k] for row in img]
    obj = [P.astype(np.float32) for _ in range(int(keep.sum()))]
    models = np.array(
        [cv2.CALIB_MODEL_FISHEYE if c.lens_model == "fisheye" else cv2.CALIB_MODEL_PINHOLE
         for c in cameras], dtype=np.uint8,
    )  # fmt: skip
    sizes = np.array([c.image_size for c in cameras], dtype=np.int32)
    Ks: Sequence[Any] = [np.eye(3) for _ in cameras]
    Ds: Sequence[Any] = [np.zeros((1, 5)) for c in cameras]  # 5 for every model: OpenCV 5.1 asserts otherwise
    out: dict[str, Any] = {"method": "cv2.calibrateMultiview", "opencv_version": cv2.__version__}
    try:
        # cast: OpenCV's stubs want lists for the sizes and for Rs, Ts it allocates when None
        rms, Ks, Ds, Rs, Ts = cv2.calibrateMultiview(
            obj, img, cast(Any, sizes), mask, models, Ks, Ds, cast(Any, None), cast(Any, None),
            flagsForIntrinsics=np.zeros(n_c, dtype=np.int32),
        )  # fmt: skip
    except cv2.error as exc:
        out["error"] = str(exc).strip().splitlines()[-1]
        return out
    T_list = []
    for R, t in zip(Rs, Ts, strict=True):
        R = np.asarray(R, dtype=np.float64)
        if R.size == 3:
            R = rotation_matrices(np.asarray(R, np.float64).ravel())[0]
        T = np.eye(4)
        T[:3, :3] = R.reshape(3, 3)
        T[:3, 3] = np.asarray(t, dtype=np.float64).ravel()
        T_list.append(T)
    cs = [-T[:3, :3].T @ T[:3, 3] for T in T_list]
    base = {}
    for i in range(n_c):
        for j in range(i + 1, n_c):
            base[f"{cameras[i].name}-{cameras[j].name}"] = float(np.linalg.norm(cs[i] - cs[j]))
    out.update(
        opencv_rms_px=float(rms),
        opencv_baselines_m=base,
        opencv_T_cam_ref=[T.tolist() for T in T_list],
        opencv_K=[np.asarray(K).tolist() for K in Ks],
        n_frames_used=int(mask.shape[1]),
    )
    if result is not None:
        ours = result.baselines_m()
        out["ours_baselines_m"] = ours
        out["baseline_difference_m"] = {k: ours[k] - base[k] for k in base if k in ours}
    return out
