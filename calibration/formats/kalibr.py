"""Kalibr ``camchain.yaml``: cameras ``cam0``, ``cam1``, ... with intrinsics and rig extrinsics.

Per camera (Kalibr ``ConfigReader.py`` [1]_, and the wiki's "Yaml formats" [2]_): ``camera_model``
(we write ``pinhole``), ``intrinsics: [fu, fv, pu, pv]``, ``distortion_model`` (``radtan``: k1, k2,
p1, p2 exactly as OpenCV's 4-term model; ``equidistant``: OpenCV's fisheye k1..k4),
``distortion_coeffs``, ``resolution: [w, h]``, ``rostopic``, and for cameras after the first
``T_cn_cnm1`` (4x4, mapping camera n-1 coordinates to camera n; our ``T_a_b`` convention with a = n,
b = n-1).

Kalibr's radtan has no k3 and no rational terms: a model that needs them is refused, not
truncated. The ``omni``, ``ds``, ``eucm`` and ``fov`` models have no OpenCV equivalent and are
refused on reading.

References
----------
.. [1] ethz-asl/kalibr, ``aslam_offline_calibration/kalibr/python/kalibr_common/ConfigReader.py``.
.. [2] Kalibr wiki, "Supported models" and "Yaml formats".
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from camoptics.calibration.formats._common import CameraFile, load_yaml_text, refuse, refuse_splined
from camoptics.calibration.models import CameraModel
from camoptics.core.io import atomic_write

__all__ = ["kalibr_text", "read_kalibr", "read_kalibr_camchain", "write_kalibr"]


def _flow(values: Any) -> str:
    return (
        "[" + ", ".join(repr(float(v)) for v in np.asarray(values, dtype=np.float64).ravel()) + "]"
    )


def _kalibr_dist(model: CameraModel) -> tuple[str, np.ndarray]:
    refuse_splined("Kalibr", model)
    if model.skew != 0.0:
        raise refuse("Kalibr", model, f"Kalibr's pinhole intrinsics have no skew, got {model.skew}")
    if model.is_fisheye:
        return "equidistant", model.dist
    d = model.dist
    if np.any(d[4:] != 0.0):
        names = [n for n, v in zip(model.coefficient_names[4:], d[4:], strict=True) if v != 0.0]
        raise refuse(
            "Kalibr",
            model,
            f"Kalibr's radtan has only k1, k2, p1, p2 and {', '.join(names)} are non-zero "
            "(re-calibrate with --model opencv4 for Kalibr)",
        )
    return "radtan", d[:4]


def kalibr_text(
    models: CameraModel | Sequence[CameraModel],
    *,
    T_cn_cnm1: Sequence[ArrayLike] | None = None,
    rostopics: Sequence[str] | None = None,
) -> str:
    """The camchain YAML text (see :func:`write_kalibr`)."""
    cams = [models] if isinstance(models, CameraModel) else list(models)
    if not cams:
        raise ValueError("expected at least one camera for a Kalibr camchain, got none")
    if T_cn_cnm1 is not None and len(T_cn_cnm1) != len(cams) - 1:
        raise ValueError(
            f"expected {len(cams) - 1} T_cn_cnm1 transforms for {len(cams)} cameras, "
            f"got {len(T_cn_cnm1)}"
        )
    if rostopics is not None and len(rostopics) != len(cams):
        raise ValueError(f"expected {len(cams)} rostopics, got {len(rostopics)}")
    out = []
    for i, cam in enumerate(cams):
        dm, d = _kalibr_dist(cam)
        topic = rostopics[i] if rostopics is not None else f"/cam{i}/image_raw"
        lines = [
            f"cam{i}:",
            "  camera_model: pinhole",
            f"  intrinsics: {_flow([cam.fx, cam.fy, cam.cx, cam.cy])}",
            f"  distortion_model: {dm}",
            f"  distortion_coeffs: {_flow(d)}",
            f"  resolution: [{cam.width}, {cam.height}]",
            f"  rostopic: {topic}",
        ]
        if i > 0:
            lines.append(f"  cam_overlaps: [{i - 1}]")
        if i > 0 and T_cn_cnm1 is not None:
            T = np.asarray(T_cn_cnm1[i - 1], dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"T_cn_cnm1 for cam{i} must be 4x4, got shape {T.shape}")
            lines.append("  T_cn_cnm1:")
            lines += [f"  - {_flow(row)}" for row in T]
        out.append("\n".join(lines))
    return "\n".join(out) + "\n"


def write_kalibr(
    path: str | os.PathLike[str],
    models: CameraModel | Sequence[CameraModel],
    *,
    T_cn_cnm1: Sequence[ArrayLike] | None = None,
    rostopics: Sequence[str] | None = None,
) -> Path:
    """Write a Kalibr camchain YAML, atomically.

    Parameters
    ----------
    path : path-like
    models : CameraModel or sequence of CameraModel
        ``cam0``, ``cam1``, ...
    T_cn_cnm1 : sequence of (4, 4) array_like, optional
        For cameras 1..n-1: the transform from camera n-1 coordinates to camera n (metres).
    rostopics : sequence of str, optional
        Default ``/camN/image_raw``.
    """
    return atomic_write(path, kalibr_text(models, T_cn_cnm1=T_cn_cnm1, rostopics=rostopics))


def read_kalibr_camchain(path: str | os.PathLike[str]) -> list[CameraFile]:
    """Every camera of a camchain, in ``cam0, cam1, ...`` order; ``extras`` keep ``rostopic``,
    ``T_cn_cnm1`` (4x4 arrays), ``T_cam_imu``, ``cam_overlaps`` and the like."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera file not found: {p}")
    data = load_yaml_text(p.read_text(encoding="utf-8"), str(p))
    if not isinstance(data, dict) or not any(str(k).startswith("cam") for k in data):
        got = sorted(data)[:10] if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{p}: expected a Kalibr camchain with cam0, cam1, ..., got {got}")
    names = sorted((k for k in data if str(k).startswith("cam") and str(k)[3:].isdigit()),
                   key=lambda k: int(str(k)[3:]))  # fmt: skip
    return [_camera(p, str(n), data[n]) for n in names]


def read_kalibr(path: str | os.PathLike[str], camera: int = 0) -> CameraFile:
    """One camera (``cam{camera}``) of a Kalibr camchain."""
    cams = read_kalibr_camchain(path)
    if not 0 <= camera < len(cams):
        raise ValueError(f"{path}: expected camera index 0..{len(cams) - 1}, got {camera}")
    return cams[camera]


def _camera(p: Path, name: str, c: Any) -> CameraFile:
    if not isinstance(c, dict):
        raise ValueError(f"{p}: {name} must be a map, got {type(c).__name__}")
    try:
        cm = str(c.get("camera_model", "pinhole"))
        intr = np.asarray(c["intrinsics"], dtype=np.float64).ravel()
        dm = str(c.get("distortion_model", "none"))
        d = np.asarray(c.get("distortion_coeffs", []), dtype=np.float64).ravel()
        w, h = (int(v) for v in c["resolution"])
    except KeyError as exc:
        raise ValueError(f"{p}: {name} is missing {exc}") from None
    if cm != "pinhole":
        raise ValueError(
            f"{p}: {name} camera_model {cm!r} has no OpenCV equivalent; expected pinhole "
            "(with radtan, equidistant or none)"
        )
    if intr.size != 4:
        raise ValueError(
            f"{p}: {name} pinhole intrinsics must be [fu, fv, pu, pv], got {intr.size} values"
        )
    K = np.array([[intr[0], 0, intr[2]], [0, intr[1], intr[3]], [0, 0, 1]])
    if dm == "radtan":
        lens = "opencv4"
    elif dm == "equidistant":
        lens = "fisheye"
    elif dm == "none":
        lens, d = "opencv4", np.zeros(4)
    else:
        raise ValueError(
            f"{p}: {name} distortion_model {dm!r} is not supported; "
            "expected radtan, equidistant or none"
        )
    if d.size != 4:
        raise ValueError(f"{p}: {name} {dm} needs 4 distortion_coeffs, got {d.size}")
    core = ("camera_model", "intrinsics", "distortion_model", "distortion_coeffs", "resolution")
    extras = {k: v for k, v in c.items() if k not in core}
    for key in ("T_cn_cnm1", "T_cam_imu"):
        if key in extras:
            extras[key] = np.asarray(extras[key], dtype=np.float64).reshape(4, 4)
    extras["kalibr_camera"] = name
    return CameraFile(CameraModel((w, h), K, d, lens), extras, "kalibr")
