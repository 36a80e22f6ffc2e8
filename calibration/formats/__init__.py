"""Camera-model files: the native OpenCV FileStorage ``camera.yaml`` and the formats of the
tools around it (ROS ``camera_info``, Kalibr camchain, COLMAP ``cameras.txt``, mrcal
``.cameramodel``, JSON).

Use :func:`load_camera` / :func:`save_camera` for the native file (``load_camera`` reads every
format below, detecting it from the content), and :func:`export_camera` / :func:`import_camera`
to convert. Each format's conventions (COLMAP's half-pixel shift, ROS matrices without ``dt``,
``%YAML:1.0`` headers) are handled in its own module and nowhere else.

Examples
--------
>>> import tempfile, pathlib
>>> from camoptics.calibration.models import CameraModel
>>> cam = CameraModel.pinhole((640, 480), 500.0)
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = save_camera(d / "camera.yaml", cam, avg_reprojection_error=0.2)
>>> load_camera(d / "camera.yaml") == cam
True
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from camoptics.calibration.formats._common import CameraFile
from camoptics.calibration.formats.colmap import read_colmap, write_colmap
from camoptics.calibration.formats.jsonfile import read_json_camera, write_json_camera
from camoptics.calibration.formats.kalibr import read_kalibr, write_kalibr
from camoptics.calibration.formats.mrcal import read_mrcal, write_mrcal
from camoptics.calibration.formats.opencv import read_opencv, save_camera, write_opencv
from camoptics.calibration.formats.ros import read_ros, write_ros
from camoptics.calibration.models import CameraModel

__all__ = [
    "FORMATS",
    "CameraFile",
    "detect_format",
    "export_camera",
    "import_camera",
    "load_camera",
    "read_camera_file",
    "save_camera",
]

#: Format name -> ``(reader(path) -> CameraFile, writer(path, model, **options) -> Path)``.
FORMATS: dict[str, tuple[Callable[..., CameraFile], Callable[..., Path]]] = {
    "opencv": (read_opencv, write_opencv),
    "ros": (read_ros, write_ros),
    "kalibr": (read_kalibr, write_kalibr),
    "colmap": (read_colmap, write_colmap),
    "mrcal": (read_mrcal, write_mrcal),
    "json": (read_json_camera, write_json_camera),
}


def _check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise ValueError(f'camera format "{fmt}" is invalid, it must be one of {sorted(FORMATS)}')
    return fmt


def detect_format(path: str | os.PathLike[str]) -> str:
    """Guess a camera file's format from its name and first lines.

    ``.cameramodel`` or a text starting with ``{`` that names a ``lensmodel`` -> mrcal; ``.json``
    -> ours (or OpenCV FileStorage JSON, which :func:`read_camera_file` also takes); lines
    ``ID MODEL W H ...`` -> COLMAP; YAML with ``cam0:`` -> Kalibr; ``!!opencv-matrix`` or a
    ``%YAML`` directive or XML -> OpenCV; ``distortion_model``/``camera_name``/
    ``projection_matrix`` -> ROS.
    """
    import re

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera file not found: {p}")
    suffix = p.suffix.lower()
    with open(p, "rb") as fh:
        head = fh.read(65536).decode("utf-8", errors="replace")
    body = "\n".join(ln for ln in head.splitlines() if not ln.lstrip().startswith("#"))
    if suffix == ".cameramodel" or (body.lstrip().startswith("{") and "lensmodel" in body):
        return "mrcal"
    if suffix == ".json":
        return "opencv" if '"opencv-matrix"' in head else "json"
    if suffix == ".xml" or "opencv-matrix" in head or head.startswith("%YAML"):
        return "opencv"
    if re.search(r"^\s*\d+\s+[A-Z_]+\s+\d+\s+\d+(\s+[-+0-9.eE]+)+\s*$", body, re.M):
        return "colmap"
    if re.search(r"^cam\d+\s*:", head, re.M):
        return "kalibr"
    if re.search(r"^(distortion_model|camera_name|projection_matrix)\s*:", head, re.M):
        return "ros"
    return "opencv"


def read_camera_file(
    path: str | os.PathLike[str], fmt: str | None = None, **options: Any
) -> CameraFile:
    """Read a camera file of any supported format (detected when ``fmt`` is None).

    ``options`` go to the format's reader (``image_size=`` for OpenCV files without one,
    ``camera=`` for a Kalibr camchain's camera index, ``camera_id=`` for COLMAP).
    """
    from camoptics.core.errors import reading
    from camoptics.core.limits import check_pixels

    fmt = detect_format(path) if fmt is None else _check_format(fmt)
    with reading(path, f"a camera file ({fmt})"):
        cf = FORMATS[fmt][0](path, **options)
        # the size a camera file states sizes every map made from it (undistortion, vignetting)
        check_pixels(*cf.model.image_size, f"{path}: image size")
    return cf


def load_camera(
    path: str | os.PathLike[str], fmt: str | None = None, **options: Any
) -> CameraModel:
    """The camera model of a file (``camera.yaml`` or any format :func:`read_camera_file` reads)."""
    return read_camera_file(path, fmt, **options).model


def export_camera(
    path: str | os.PathLike[str], model: CameraModel | CameraFile, fmt: str, **options: Any
) -> Path:
    """Write ``model`` to ``path`` in format ``fmt`` (``opencv``, ``ros``, ``kalibr``, ``colmap``, ``mrcal``,
    ``json``). A model the format cannot represent raises ``ValueError`` saying why; nothing
    is ever silently dropped. A ``CameraFile``'s extras go along to opencv and json."""
    _check_format(fmt)
    extras: dict[str, Any] = {}
    if isinstance(model, CameraFile):
        extras, model = dict(model.extras), model.model
    if fmt in ("opencv", "json"):
        return FORMATS[fmt][1](path, model, **{**extras, **options})
    return FORMATS[fmt][1](path, model, **options)


def import_camera(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    fmt: str | None = None,
    **options: Any,
) -> CameraFile:
    """Convert a file of any format to the native ``camera.yaml`` at ``out`` (extras kept where
    FileStorage can hold them); returns what was read."""
    cf = read_camera_file(path, fmt, **options)
    save_camera(
        out, cf.model, imported_from=str(path), imported_format=cf.format, **_storable(cf.extras)
    )
    return cf


def _storable(extras: dict[str, Any]) -> dict[str, Any]:
    """Drop the values FileStorage cannot hold (a ``None``, a long base-85 blob)."""
    out = {}
    for k, v in extras.items():
        if v is None or k in ("optimization_inputs", "imported_from", "imported_format"):
            continue
        out[k] = v
    return out
