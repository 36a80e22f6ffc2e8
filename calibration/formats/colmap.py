"""COLMAP ``cameras.txt``: one ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`` line per camera.

COLMAP puts the centre of the top-left pixel at (0.5, 0.5), camoptics (OpenCV, ROS, mrcal) at
(0, 0): **cx and cy are 0.5 px larger in COLMAP** (``docs/conventions.md``). This module is the
only place that shift happens. The line format and the models are COLMAP's [1]_.

Models written: ``OPENCV`` (fx, fy, cx, cy, k1, k2, p1, p2) for ``opencv4`` and for ``opencv5``
with k3 = 0; ``FULL_OPENCV`` (+ k3, k4, k5, k6) for ``opencv5`` and ``opencv8`` (zero k4..k6 make
the rational denominator 1, the same model); ``OPENCV_FISHEYE`` (fx, fy, cx, cy, k1..k4) for the
fisheye. ``opencv12``/``opencv14`` with non-zero prism or tilt terms have no COLMAP equivalent
(``THIN_PRISM_FISHEYE`` is a fisheye model) and are refused. Also read: ``SIMPLE_PINHOLE``,
``PINHOLE``, ``SIMPLE_RADIAL``, ``RADIAL`` (all special cases of OpenCV's model).

References
----------
.. [1] COLMAP ``doc/format.rst`` ("cameras.txt") and ``src/colmap/sensor/models.h``
   (``InitializeParamsInfo``; "the upper left pixel center has coordinate (0.5, 0.5)").
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from camoptics.calibration.formats._common import CameraFile, refuse, refuse_splined
from camoptics.calibration.models import CameraModel
from camoptics.core.io import atomic_write

__all__ = ["colmap_line", "read_colmap", "read_colmap_cameras", "write_colmap"]

#: COLMAP's pixel-centre offset relative to ours, pixels.
HALF_PIXEL = 0.5


def colmap_line(model: CameraModel, camera_id: int = 1) -> str:
    """The ``cameras.txt`` line for ``model`` (principal point shifted by +0.5 px)."""
    refuse_splined("COLMAP", model)
    if model.skew != 0.0:
        raise refuse("COLMAP", model, f"COLMAP's camera models have no skew, got {model.skew}")
    d = model.dist
    if model.is_fisheye:
        name, dist = "OPENCV_FISHEYE", d
    elif model.lens_model in ("opencv4", "opencv5") and (d.size == 4 or d[4] == 0.0):
        name, dist = "OPENCV", d[:4]
    elif model.lens_model in ("opencv5", "opencv8") or not np.any(d[8:]):
        name, dist = "FULL_OPENCV", np.concatenate([d[:8], np.zeros(8 - min(8, d.size))])
    else:
        raise refuse(
            "COLMAP",
            model,
            "COLMAP has no thin-prism or tilted-sensor pinhole model (s1..s4, tx, ty are non-zero)",
        )
    core = [model.fx, model.fy, model.cx + HALF_PIXEL, model.cy + HALF_PIXEL]
    params = " ".join(repr(float(v)) for v in [*core, *dist])
    return f"{int(camera_id)} {name} {model.width} {model.height} {params}"


def write_colmap(
    path: str | os.PathLike[str], models: CameraModel | Sequence[CameraModel], *, first_id: int = 1
) -> Path:
    """Write ``cameras.txt`` with one line per model (ids from ``first_id``), atomically."""
    cams = [models] if isinstance(models, CameraModel) else list(models)
    lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(cams)}",
        *(colmap_line(m, first_id + i) for i, m in enumerate(cams)),
    ]
    return atomic_write(path, "\n".join(lines) + "\n")


def _from_params(name: str, w: int, h: int, v: np.ndarray, where: str) -> CameraModel:
    counts = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8,
              "FULL_OPENCV": 12, "OPENCV_FISHEYE": 8}  # fmt: skip
    if name not in counts:
        raise ValueError(
            f"{where}: COLMAP model {name} has no OpenCV equivalent here; expected one of "
            f"{', '.join(counts)}"
        )
    if v.size != counts[name]:
        raise ValueError(f"{where}: COLMAP {name} needs {counts[name]} parameters, got {v.size}")
    if name.startswith("SIMPLE") or name == "RADIAL":
        f, cx, cy = v[:3]
        fx = fy = f
        k = np.zeros(4)
        k[: v.size - 3] = v[3:]
        dist, lens = k, "opencv4"
        if name == "SIMPLE_PINHOLE":
            dist = np.zeros(4)
    else:
        fx, fy, cx, cy = v[:4]
        dist = v[4:] if v.size > 4 else np.zeros(4)
        lens = {"PINHOLE": "opencv4", "OPENCV": "opencv4", "FULL_OPENCV": "opencv8",
                "OPENCV_FISHEYE": "fisheye"}[name]  # fmt: skip
    K = np.array([[fx, 0, cx - HALF_PIXEL], [0, fy, cy - HALF_PIXEL], [0, 0, 1]])
    return CameraModel((w, h), K, dist, lens)


def read_colmap_cameras(path: str | os.PathLike[str]) -> list[CameraFile]:
    """Every camera of a ``cameras.txt`` (``extras['colmap_camera_id']``, ``['colmap_model']``)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera file not found: {p}")
    out = []
    for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        where = f"{p}:{n}"
        if len(parts) < 5:
            raise ValueError(
                f"{where}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS..., got {s!r:.80}"
            )
        try:
            cid, w, h = int(parts[0]), int(parts[2]), int(parts[3])
            v = np.asarray([float(x) for x in parts[4:]])
        except ValueError:
            raise ValueError(
                f"{where}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS..., got {s!r:.80}"
            ) from None
        model = _from_params(parts[1], w, h, v, where)
        out.append(CameraFile(model, {"colmap_camera_id": cid, "colmap_model": parts[1]}, "colmap"))
    if not out:
        raise ValueError(f"{p}: expected at least one camera line in cameras.txt, got none")
    return out


def read_colmap(path: str | os.PathLike[str], camera_id: int | None = None) -> CameraFile:
    """One camera of a ``cameras.txt`` (the first, or the one with ``camera_id``)."""
    cams = read_colmap_cameras(path)
    if camera_id is None:
        return cams[0]
    for c in cams:
        if c.extras["colmap_camera_id"] == camera_id:
            return c
    ids = [c.extras["colmap_camera_id"] for c in cams]
    raise ValueError(f"{path}: expected a camera id among {ids}, got {camera_id}")
