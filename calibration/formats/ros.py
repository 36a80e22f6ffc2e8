"""ROS ``camera_info`` YAML (``camera_calibration_parsers``), read and written.

Keys (``parse_yml.cpp`` [1]_): ``image_width``, ``image_height``, ``camera_name``, ``camera_matrix``
(3x3), ``distortion_model``, ``distortion_coefficients`` (1xN), ``rectification_matrix`` (3x3),
``projection_matrix`` (3x4); matrices are ``{rows, cols, data}`` maps, row-major, without
OpenCV's ``dt`` (so ``cv2.FileStorage`` opens the file but ``node.mat()`` fails, and our reader
uses PyYAML). Distortion models [2]_: ``plumb_bob`` (k1, k2, t1, t2, k3), ``rational_polynomial``
(8, or OpenCV's 12/14), ``equidistant`` (the fisheye k1..k4). A missing model is ``plumb_bob``,
as in the ROS reader and calibrator [3]_. ROS uses OpenCV's pixel convention (top-left pixel centre
at 0).

For a single camera the projection matrix is the undistorted image's camera matrix, as the ROS
calibrator computes it (``alpha = 0``: only valid pixels), with zero translation.

References
----------
.. [1] ros-perception/image_common, ``camera_calibration_parsers/src/parse_yml.cpp``.
.. [2] ``sensor_msgs/CameraInfo.msg`` and ``sensor_msgs/distortion_models.hpp``.
.. [3] ros-perception/image_pipeline, ``camera_calibration/calibrator.py`` (``_get_dist_model``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from camoptics.calibration.distortion import lens_model_for_count
from camoptics.calibration.formats._common import CameraFile, load_yaml_text, matrix, refuse_splined
from camoptics.calibration.models import CameraModel
from camoptics.core.io import atomic_write

__all__ = ["read_ros", "ros_text", "write_ros"]

_MODEL_NAMES = {"fisheye": "equidistant", "opencv4": "plumb_bob", "opencv5": "plumb_bob"}


def _flow(values: np.ndarray) -> str:
    return (
        "[" + ", ".join(repr(float(v)) for v in np.asarray(values, dtype=np.float64).ravel()) + "]"
    )


def _mat(name: str, a: np.ndarray) -> str:
    a = np.atleast_2d(a)
    return f"{name}:\n  rows: {a.shape[0]}\n  cols: {a.shape[1]}\n  data: {_flow(a)}\n"


def ros_text(
    model: CameraModel,
    *,
    camera_name: str = "camera",
    projection: CameraModel | None = None,
    alpha: float = 0.0,
) -> str:
    """The ``camera_info`` YAML text for ``model`` (see :func:`write_ros`)."""
    from camoptics.calibration.undistort import new_camera_matrix

    refuse_splined("ROS camera_info", model)
    if model.skew != 0.0 and not model.is_fisheye:
        raise ValueError(
            f"ROS camera_info K has no skew term for pinhole models, got skew {model.skew}"
        )
    if not camera_name or any(c in camera_name for c in ":#\n"):
        raise ValueError(
            f"camera_name must be a plain name without ':', '#' or newlines, got {camera_name!r}"
        )
    dist = model.dist
    dmodel = _MODEL_NAMES.get(model.lens_model, "rational_polynomial")
    if model.lens_model == "opencv4":
        dist = np.append(dist, 0.0)  # plumb_bob has 5 terms; k3 = 0 is the same model
    P_cam = (
        projection if projection is not None else new_camera_matrix(model, alpha, keep_aspect=False)
    )
    P = np.hstack([P_cam.K, np.zeros((3, 1))])
    return (
        f"image_width: {model.width}\n"
        f"image_height: {model.height}\n"
        f"camera_name: {camera_name}\n"
        + _mat("camera_matrix", model.K)
        + f"distortion_model: {dmodel}\n"
        + _mat("distortion_coefficients", dist.reshape(1, -1))
        + _mat("rectification_matrix", np.eye(3))
        + _mat("projection_matrix", P)
    )


def write_ros(
    path: str | os.PathLike[str],
    model: CameraModel,
    *,
    camera_name: str = "camera",
    projection: CameraModel | None = None,
    alpha: float = 0.0,
) -> Path:
    """Write a ROS ``camera_info`` YAML file, atomically.

    Parameters
    ----------
    path : path-like
    model : CameraModel
    camera_name : str
        The ``camera_name`` field.
    projection : CameraModel, optional
        The rectified camera for ``projection_matrix``; default
        :func:`camoptics.calibration.undistort.new_camera_matrix` with ``alpha`` and
        ``keep_aspect=False``, i.e. ``cv2.getOptimalNewCameraMatrix`` as the ROS calibrator uses.
    alpha : float
        0 (valid pixels only, the ROS calibrator's default) to 1 (keep all).
    """
    return atomic_write(
        path, ros_text(model, camera_name=camera_name, projection=projection, alpha=alpha)
    )


def read_ros(path: str | os.PathLike[str]) -> CameraFile:
    """Read a ROS ``camera_info`` YAML file.

    Returns
    -------
    CameraFile
        ``extras`` holds ``camera_name``, ``distortion_model``, ``rectification_matrix``,
        ``projection_matrix`` and any other keys (binning, roi).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera file not found: {p}")
    data = load_yaml_text(p.read_text(encoding="utf-8"), str(p))
    if not isinstance(data, dict) or "camera_matrix" not in data:
        got = sorted(data)[:10] if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{p}: expected a ROS camera_info YAML with camera_matrix, got {got}")
    try:
        size = (int(data["image_width"]), int(data["image_height"]))
    except KeyError as exc:
        raise ValueError(f"{p}: ROS camera_info is missing {exc}") from None
    K = matrix(data["camera_matrix"], f"{p}: camera_matrix").reshape(3, 3)
    dm = str(data.get("distortion_model", "plumb_bob"))
    D = matrix(data.get("distortion_coefficients", []), f"{p}: distortion_coefficients").ravel()
    if dm == "equidistant" or dm == "fisheye":
        if D.size != 4:
            raise ValueError(f"{p}: equidistant distortion needs 4 coefficients, got {D.size}")
        lens = "fisheye"
    elif dm in ("plumb_bob", "rational_polynomial"):
        if D.size == 0:
            D = np.zeros(5)
        if D.size not in (4, 5, 8, 12, 14):
            D = np.concatenate([D, np.zeros(max(0, 5 - D.size))])  # some writers trim k3
        lens = lens_model_for_count(D.size)
    else:
        raise ValueError(
            f"{p}: distortion_model {dm!r} is not supported; expected plumb_bob, "
            "rational_polynomial or equidistant"
        )
    extras: dict[str, Any] = {k: v for k, v in data.items()
                              if k not in ("image_width", "image_height", "camera_matrix",
                                           "distortion_coefficients")}  # fmt: skip
    for key, shape in (("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4))):
        if key in extras:
            extras[key] = matrix(extras[key], f"{p}: {key}").reshape(shape)
    try:
        model = CameraModel(size, K, D, lens)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
    return CameraFile(model, extras, "ros")
