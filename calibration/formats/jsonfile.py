"""camoptics' JSON camera file: the same content as ``camera.yaml``, for programs that speak JSON.

``{"format": "camoptics.camera", "schema_version": 1, "image_size": [w, h], "K": 3x3,
"dist": [...], "lens_model": "...", ...extras}``; SI units, infinities as ``null``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from camoptics.calibration.formats._common import CameraFile
from camoptics.calibration.models import CameraModel
from camoptics.core.io import read_json, write_json

__all__ = ["FORMAT_ID", "SCHEMA_VERSION", "read_json_camera", "write_json_camera"]

FORMAT_ID = "camoptics.camera"
SCHEMA_VERSION = 1
_CORE = ("image_size", "K", "dist", "lens_model", "format", "schema_version")


def write_json_camera(path: str | os.PathLike[str], model: CameraModel, **extras: Any) -> Path:
    """Write the JSON camera file, atomically (extras after the model's keys)."""
    clash = set(extras) & set(_CORE)
    if clash:
        raise ValueError(f"extras must not redefine the model keys, got {sorted(clash)}")
    from camoptics.calibration.formats.opencv import camoptics_version

    extras.setdefault("camoptics_version", camoptics_version())
    doc = {"format": FORMAT_ID, "schema_version": SCHEMA_VERSION, **model.to_dict(), **extras}
    return write_json(path, doc)


def read_json_camera(path: str | os.PathLike[str]) -> CameraFile:
    """Read our JSON camera file (or any JSON object with ``image_size``, ``K`` and ``dist``)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera file not found: {p}")
    doc = read_json(p)
    if not isinstance(doc, dict) or "K" not in doc or "image_size" not in doc:
        got = sorted(doc)[:10] if isinstance(doc, dict) else type(doc).__name__
        raise ValueError(
            f"{p}: expected a camoptics JSON camera with image_size, K and dist, got {got}"
        )
    version = doc.get("schema_version", SCHEMA_VERSION)
    if version != SCHEMA_VERSION:
        raise ValueError(f"{p}: expected schema_version {SCHEMA_VERSION}, got {version}")
    try:
        model = CameraModel.from_dict(doc)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
    extras = {k: v for k, v in doc.items() if k not in _CORE}
    return CameraFile(model, extras, "json")
