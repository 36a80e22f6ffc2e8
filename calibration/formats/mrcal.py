"""mrcal ``.cameramodel``: a Python-literal dict (``ast.literal_eval``), read and written.

Keys (``mrcal/cameramodel.py``): ``lensmodel``, ``intrinsics`` (fx, fy, cx, cy, then the
distortion in OpenCV order), ``rt_cam_ref`` (Rodrigues r then t, reference to camera; we write
the older duplicate ``extrinsics`` too, for mrcal < 2.5), ``imagersize`` ``[w, h]``, optional
``valid_intrinsics_region``. Legacy keys are accepted on reading (``distortion_model`` and
``lens_model`` for ``lensmodel``; the ``DISTORTION_`` prefix for ``LENSMODEL_``). mrcal shares our
pixel convention (top-left pixel centre at 0).

mrcal's ``LENSMODEL_OPENCV4/5/8/12`` [1]_ are OpenCV's pinhole models, and our splined model
(:mod:`camoptics.calibration.splined`) is its ``LENSMODEL_SPLINED_STEREOGRAPHIC_order=.._Nx=.._Ny=..
_fov_x_deg=..`` with the same parameters in the same order (both ways). mrcal has **no
Kannala-Brandt (OpenCV fisheye) model** and no tilted-sensor terms: its wide-angle models are
``LENSMODEL_CAHVORE`` (which mrcal cannot solve for) and the splined stereographic model, neither
a conversion of k1..k4. Those exports are refused with a message saying so.

References
----------
.. [1] mrcal ``doc/lensmodels.org`` ("LENSMODEL_OPENCV4, ..._OPENCV12", "LENSMODEL_CAHVORE",
   "LENSMODEL_SPLINED_STEREOGRAPHIC") and ``doc/cameramodels.org``.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from camoptics.calibration.distortion import LENS_MODELS
from camoptics.calibration.formats._common import CameraFile, refuse
from camoptics.calibration.models import CameraModel
from camoptics.core.io import atomic_write

__all__ = ["mrcal_text", "read_mrcal", "write_mrcal"]


def _lensmodel(model: CameraModel) -> tuple[str, np.ndarray]:
    if model.is_splined:
        from camoptics.calibration.splined import SplineConfig

        # our splined model is mrcal's, knot for knot: same projection, same parameter order
        return SplineConfig.parse(model.lens_model).mrcal_name, model.dist
    if model.skew != 0.0:
        raise refuse("mrcal", model, f"mrcal's intrinsics core has no skew, got {model.skew}")
    if model.is_fisheye:
        raise refuse(
            "mrcal",
            model,
            "mrcal has no Kannala-Brandt (OpenCV fisheye) lens model; its OPENCV4/5/8/12 models "
            "are pinhole, CAHVORE cannot be solved for in mrcal and the splined model is no "
            "conversion: re-calibrate with mrcal (LENSMODEL_SPLINED_STEREOGRAPHIC_...)",
        )
    d = model.dist
    if model.lens_model == "opencv14":
        if np.any(d[12:] != 0.0):
            raise refuse(
                "mrcal", model, "mrcal's OPENCV12 has no sensor tilt (tx, ty are non-zero)"
            )
        d = d[:12]
    return f"LENSMODEL_OPENCV{d.size}", d


def mrcal_text(
    model: CameraModel,
    *,
    rt_cam_ref: ArrayLike | None = None,
    valid_intrinsics_region: ArrayLike | None = None,
) -> str:
    """The ``.cameramodel`` text (see :func:`write_mrcal`)."""
    name, d = _lensmodel(model)
    rt = np.zeros(6) if rt_cam_ref is None else np.asarray(rt_cam_ref, dtype=np.float64).ravel()
    if rt.size != 6:
        raise ValueError(
            f"rt_cam_ref must have 6 values (Rodrigues r, then t in metres), got {rt.size}"
        )

    def fl(v: Any) -> str:
        return "[ " + ", ".join(repr(float(x)) for x in np.asarray(v).ravel()) + ",]"

    intr = [model.fx, model.fy, model.cx, model.cy, *d]
    parts = [
        "{",
        f"    'lensmodel':  '{name}',",
        "",
        "    # intrinsics are fx,fy,cx,cy,distortion0,distortion1,....",
        f"    'intrinsics': {fl(intr)},",
        "",
    ]
    if valid_intrinsics_region is not None:
        poly = np.asarray(valid_intrinsics_region, dtype=np.float64).reshape(-1, 2)
        rows = ", ".join(f"[ {x!r}, {y!r} ]" for x, y in poly.tolist())
        parts += [f"    'valid_intrinsics_region': [ {rows} ],", ""]
    parts += [
        "    # extrinsics are rt_cam_ref (Rodrigues r, then t in metres; ref -> cam)",
        f"    'rt_cam_ref': {fl(rt)},",
        "",
        "    # the same, for mrcal < 2.5",
        f"    'extrinsics': {fl(rt)},",
        "",
        f"    'imagersize': [ {model.width}, {model.height} ],",
        "}",
    ]
    return "\n".join(parts) + "\n"


def write_mrcal(
    path: str | os.PathLike[str],
    model: CameraModel,
    *,
    rt_cam_ref: ArrayLike | None = None,
    valid_intrinsics_region: ArrayLike | None = None,
) -> Path:
    """Write a ``.cameramodel`` file, atomically.

    Parameters
    ----------
    path : path-like
    model : CameraModel
        A pinhole model (``opencv4/5/8/12``, or ``opencv14`` with zero tilt).
    rt_cam_ref : array_like of 6, optional
        Pose of the camera: Rodrigues vector (radians) and translation (metres) from the
        reference frame to the camera. Default zero (the camera is the reference).
    valid_intrinsics_region : array_like, shape (N, 2), optional
        A polygon in pixels.
    """
    text = mrcal_text(model, rt_cam_ref=rt_cam_ref, valid_intrinsics_region=valid_intrinsics_region)
    return atomic_write(path, text)


def read_mrcal(path: str | os.PathLike[str]) -> CameraFile:
    """Read a ``.cameramodel`` file (``extras`` hold ``rt_cam_ref`` and the other keys)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera file not found: {p}")
    try:
        data = ast.literal_eval(p.read_text(encoding="utf-8"))
    except (ValueError, SyntaxError) as exc:
        raise ValueError(
            f"{p}: expected a mrcal .cameramodel (a Python-literal dict), "
            f"got {type(exc).__name__}: {exc}"
        ) from None
    if not isinstance(data, dict):
        raise ValueError(f"{p}: expected a mrcal .cameramodel dict, got {type(data).__name__}")
    for old in ("distortion_model", "lens_model"):
        if old in data and "lensmodel" not in data:
            data["lensmodel"] = data.pop(old)
    if "extrinsics" in data and "rt_cam_ref" not in data:
        data["rt_cam_ref"] = data["extrinsics"]
    missing = {"lensmodel", "intrinsics", "imagersize"} - set(data)
    if missing:
        raise ValueError(f"{p}: mrcal .cameramodel is missing {sorted(missing)}")
    name = str(data["lensmodel"]).replace("DISTORTION_", "LENSMODEL_")
    intr = np.asarray(data["intrinsics"], dtype=np.float64).ravel()
    supported = {f"LENSMODEL_OPENCV{n}": f"opencv{n}" for n in (4, 5, 8, 12)}
    cfg = None
    if name == "LENSMODEL_PINHOLE":
        lens, d = "opencv4", np.zeros(4)
    elif name in supported:
        lens, d = supported[name], intr[4:]
    elif name.startswith("LENSMODEL_SPLINED_STEREOGRAPHIC_"):
        from camoptics.calibration.splined import SplineConfig

        try:
            cfg = SplineConfig.parse(name)
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from None
        lens, d = cfg.name, intr[4:]
    else:
        raise ValueError(
            f"{p}: mrcal lens model {name} has no OpenCV equivalent; expected LENSMODEL_PINHOLE, "
            "LENSMODEL_OPENCV4/5/8/12 or LENSMODEL_SPLINED_STEREOGRAPHIC_..."
        )
    want = cfg.n_coefficients if cfg is not None else LENS_MODELS[lens]  # cfg: the splined models
    if d.size != want:
        raise ValueError(f"{p}: {name} needs {4 + want} intrinsics, got {intr.size}")
    fx, fy, cx, cy = intr[:4]
    w, h = (int(v) for v in data["imagersize"])
    model = CameraModel((w, h), np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), d, lens)
    extras = {
        k: v
        for k, v in data.items()
        if k not in ("lensmodel", "intrinsics", "imagersize", "extrinsics")
    }
    if "rt_cam_ref" in extras:
        extras["rt_cam_ref"] = np.asarray(extras["rt_cam_ref"], dtype=np.float64)
    extras["mrcal_lensmodel"] = name
    return CameraFile(model, extras, "mrcal")
