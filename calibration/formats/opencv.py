"""The native camera file: OpenCV FileStorage YAML (``camera.yaml``) with camoptics' extra keys.

The file is what ``samples/cpp/calibration.cpp``'s ``saveCameraParams`` writes (``image_width``,
``image_height``, ``camera_matrix``, ``distortion_coefficients``, ``avg_reprojection_error``,
``per_view_reprojection_errors``, ...), so ``cv2.FileStorage`` [2]_ and OpenCV's own samples [1]_
read it, plus ``lens_model`` and whatever else the caller passes (covariance, board, tool version).

The reader also takes the minimal files OpenCV's samples and tutorials write (image size, camera
matrix and distortion only; ``%YAML:1.0`` headers; the tutorial's ``fisheye_model: 1``; the
``cameraMatrix`` / ``distCoeffs`` spellings; ``image_size: [w, h]``; XML and JSON FileStorage).

References
----------
.. [1] OpenCV ``samples/cpp/calibration.cpp``, ``saveCameraParams()``; the tutorial
   ``samples/cpp/tutorial_code/calib3d/camera_calibration/camera_calibration.cpp``.
.. [2] OpenCV, "XML/YAML/JSON file storages" (``cv::FileStorage``).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from camoptics.calibration.distortion import lens_model_for_count
from camoptics.calibration.formats._common import CameraFile
from camoptics.calibration.models import CameraModel
from camoptics.core.io import atomic_path

__all__ = ["read_opencv", "save_camera", "write_opencv"]

_K_KEYS = ("camera_matrix", "cameraMatrix", "K", "intrinsic_matrix", "M1")
_D_KEYS = ("distortion_coefficients", "distCoeffs", "dist_coeffs", "D", "distortion", "D1")
_CORE = {"image_width", "image_height", "image_size", "imageSize", "lens_model", "fisheye_model",
         *_K_KEYS, *_D_KEYS}  # fmt: skip


def write_opencv(path: str | os.PathLike[str], model: CameraModel, **extras: Any) -> Path:
    """Write ``model`` (and ``extras``) as an OpenCV FileStorage file, atomically.

    Parameters
    ----------
    path : path-like
        ``.yaml``/``.yml`` (YAML), ``.xml`` or ``.json``: ``cv2.FileStorage`` chooses from the
        suffix.
    model : CameraModel
    **extras
        More keys: numbers, strings, booleans (written as 0/1), arrays (written as
        ``!!opencv-matrix``), lists and dicts of these. ``avg_reprojection_error`` and
        ``per_view_reprojection_errors`` follow ``calibration.cpp``'s names; ``calibration_time``
        and ``camoptics_version`` are added unless given. ``None`` values are skipped
        (FileStorage has no null).

    Returns
    -------
    pathlib.Path
    """
    import cv2

    p = Path(path)
    if p.suffix.lower() not in (".yaml", ".yml", ".xml", ".json"):
        raise ValueError(f"expected a .yaml, .yml, .xml or .json camera file name, got {p.name}")
    with atomic_path(p) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise OSError(f"cannot open {tmp} for writing")
        try:
            extras = dict(extras)
            fs.write("calibration_time", str(extras.pop("calibration_time", time.strftime("%c"))))
            fs.write("camoptics_version", str(extras.pop("camoptics_version", camoptics_version())))
            fs.write("image_width", int(model.width))
            fs.write("image_height", int(model.height))
            fs.write("lens_model", model.lens_model)
            if model.is_fisheye:
                fs.write("fisheye_model", 1)  # the OpenCV tutorial's flag for cv::fisheye
            fs.write("camera_matrix", np.ascontiguousarray(model.K))
            fs.write("distortion_coefficients", model.dist.reshape(-1, 1).copy())
            for key, value in extras.items():
                write_node(fs, str(key), value)
        finally:
            fs.release()
    return p


def camoptics_version() -> str:
    """The installed camoptics version (``importlib.metadata``; our packages stay import-free)."""
    from importlib import metadata

    try:
        return metadata.version("camoptics")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def save_camera(path: str | os.PathLike[str], model: CameraModel, **extras: Any) -> Path:
    """Save the native ``camera.yaml`` (see :func:`write_opencv`; ``.json`` writes our JSON)."""
    if Path(path).suffix.lower() == ".json":
        from camoptics.calibration.formats.jsonfile import write_json_camera

        return write_json_camera(path, model, **extras)
    return write_opencv(path, model, **extras)


def write_node(fs: Any, key: str, value: Any) -> None:
    """Write ``value`` under ``key`` into an open ``cv2.FileStorage``: numbers, strings, arrays
    (as matrices), dicts (maps) and lists (sequences), recursively; ``None`` is skipped."""
    import cv2

    if value is None:
        return
    if hasattr(value, "to_dict") and not isinstance(value, np.ndarray):
        value = value.to_dict()
    if isinstance(value, (bool, np.bool_)):
        fs.write(key, int(value))
    elif isinstance(value, (int, np.integer)):
        fs.write(key, int(value))
    elif isinstance(value, (float, np.floating)):
        fs.write(key, float(value))
    elif isinstance(value, (str, os.PathLike)):
        fs.write(key, os.fspath(value))
    elif isinstance(value, dict):
        fs.startWriteStruct(key, cv2.FileNode_MAP)
        for k, v in value.items():
            write_node(fs, str(k), v)
        fs.endWriteStruct()
    elif isinstance(value, (list, tuple, np.ndarray)):
        arr = None
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            pass
        if arr is not None and arr.ndim in (1, 2) and arr.size > 0:
            fs.write(key, arr.reshape(-1, 1).copy() if arr.ndim == 1 else np.ascontiguousarray(arr))
        else:
            fs.startWriteStruct(key, cv2.FileNode_SEQ)
            for v in value:
                write_node(fs, "", v)
            fs.endWriteStruct()
    else:
        raise ValueError(
            f"cannot store {key!r} in a camera file: expected a number, string, array, "
            f"list or dict, got {type(value).__name__}"
        )


def read_opencv(
    path: str | os.PathLike[str], *, image_size: tuple[int, int] | None = None
) -> CameraFile:
    """Read a camera from an OpenCV FileStorage file (ours, or one OpenCV's samples wrote).

    Parameters
    ----------
    path : path-like
    image_size : tuple of int, optional
        ``(width, height)`` for files that carry none (``stereo_calib.cpp``'s ``M1``/``D1``).

    Returns
    -------
    CameraFile
        With every other key in ``extras`` (matrices as arrays, ``per_view_reprojection_errors``
        flattened to 1-D).
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera file not found: {p}")
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # cv2 5.1 raises SystemError on YAML parse errors
        msg = str(exc.__cause__ or exc).strip().splitlines()[-1]
        raise ValueError(
            f"{p}: expected an OpenCV FileStorage file, got a parse error: {msg}"
        ) from None
    if not fs.isOpened():
        raise ValueError(
            f"{p}: expected an OpenCV FileStorage (YAML/XML/JSON) file, cannot open it"
        )
    try:
        root = fs.root()
        data = {k: read_node(root.getNode(k)) for k in root.keys()}
    finally:
        fs.release()
    return _from_mapping(data, p, image_size)


def read_node(node: Any) -> Any:
    """The Python value of a ``cv2.FileNode`` (the inverse of :func:`write_node`)."""
    if node.isMap():
        keys = node.keys()
        if {"rows", "cols", "dt", "data"} <= set(keys):
            return np.asarray(node.mat(), dtype=np.float64)
        return {k: read_node(node.getNode(k)) for k in keys}
    if node.isSeq():
        return [read_node(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    return None


def _from_mapping(data: dict[str, Any], p: Path, image_size: tuple[int, int] | None) -> CameraFile:
    from camoptics.calibration.formats._common import matrix

    K_key = next((k for k in _K_KEYS if k in data), None)
    if K_key is None:
        raise ValueError(
            f"{p}: expected a camera file with camera_matrix (or cameraMatrix, K, M1), got keys "
            f"{sorted(data)[:12]}"
        )
    K = matrix(data[K_key], f"{p}: {K_key}")
    if K.size != 9:
        raise ValueError(f"{p}: {K_key} must be 3x3, got {K.size} values")
    D_key = next((k for k in _D_KEYS if k in data), None)
    dist = np.zeros(0) if D_key is None else matrix(data[D_key], f"{p}: {D_key}").ravel()
    size = _image_size(data, image_size, p)
    lens = data.get("lens_model")
    fisheye = lens == "fisheye" or bool(data.get("fisheye_model", 0))
    if lens is None or lens == "":
        if dist.size == 0:
            dist = np.zeros(4 if fisheye else 5)
        try:
            lens = lens_model_for_count(dist.size, fisheye=fisheye)
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from None
    try:
        model = CameraModel(size, K.reshape(3, 3), dist, str(lens))
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
    extras = {k: v for k, v in data.items() if k not in _CORE}
    if isinstance(extras.get("per_view_reprojection_errors"), np.ndarray):
        extras["per_view_reprojection_errors"] = extras["per_view_reprojection_errors"].ravel()
    return CameraFile(model, extras, "opencv")


def _image_size(data: dict[str, Any], given: tuple[int, int] | None, p: Path) -> tuple[int, int]:
    if "image_width" in data and "image_height" in data:
        return int(data["image_width"]), int(data["image_height"])
    for key in ("image_size", "imageSize"):
        if key in data:
            v = np.asarray(data[key]).ravel()
            if v.size == 2:
                return int(v[0]), int(v[1])
    if given is not None:
        return int(given[0]), int(given[1])
    raise ValueError(
        f"{p}: expected image_width and image_height in the camera file, got none "
        "(pass the image size for files like stereo_calib.cpp's intrinsics.yml)"
    )
