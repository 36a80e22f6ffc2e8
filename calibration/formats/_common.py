"""Shared pieces of the camera-file formats: the file record, YAML that PyYAML cannot read."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from camoptics.calibration.models import CameraModel
from camoptics.core.io import load_yaml

__all__ = ["CameraFile", "load_yaml_text", "matrix", "refuse"]


@dataclass(frozen=True)
class CameraFile:
    """A camera model read from a file, with everything else the file carried.

    Attributes
    ----------
    model : CameraModel
    extras : dict
        The other keys (``avg_reprojection_error``, ``per_view_reprojection_errors``,
        ``covariance``, ``board``, ``rt_cam_ref``, ``T_cn_cnm1``, ...), numpy arrays for matrices.
    format : str
        The format it was read from (``opencv``, ``ros``, ``kalibr``, ``colmap``, ``mrcal``,
        ``json``).
    """

    model: CameraModel
    extras: dict[str, Any] = field(default_factory=dict)
    format: str = "opencv"

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form: the model's keys, then the extras."""
        from camoptics.core.io import to_jsonable

        return {**self.model.to_dict(), **to_jsonable(self.extras), "format": self.format}


def refuse(fmt: str, model: CameraModel, why: str) -> ValueError:
    """The one-line error for a model a format cannot represent."""
    return ValueError(f"cannot export this {model.lens_model} camera to {fmt}: {why}")


def refuse_splined(fmt: str, model: CameraModel) -> None:
    """Raise :func:`refuse`'s error for a splined model, which ``fmt`` cannot hold."""
    if model.is_splined:
        raise refuse(
            fmt,
            model,
            f"{fmt} has no non-parametric lens model, and a B-spline correction field of "
            f"{model.dist.size} control values is no conversion of any of its models; export it "
            "to mrcal (.cameramodel, LENSMODEL_SPLINED_STEREOGRAPHIC) or keep camera.yaml/JSON, "
            "or re-calibrate with a parametric --model for this format",
        )


def load_yaml_text(text: str, source: str = "YAML camera file") -> Any:
    """Parse YAML that OpenCV or ROS wrote, which PyYAML refuses as-is.

    Strips the ``%YAML:1.0`` directive (PyYAML: "while scanning a directive") and turns
    ``!!opencv-matrix`` maps (``rows``, ``cols``, ``dt``, ``data``) into numpy arrays
    (PyYAML: "could not determine a constructor for the tag"). ROS's matrices (no ``dt``) stay
    plain maps; :func:`matrix` converts either.
    """
    import yaml

    text = re.sub(r"^%YAML[: ]\d\.\d+[^\n]*\n", "", text.lstrip("\ufeff"), count=1)

    class Loader(yaml.SafeLoader):
        pass

    def construct(loader: yaml.SafeLoader, node: yaml.Node) -> Any:
        m = loader.construct_mapping(node, deep=True)
        return matrix(m)

    Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", construct)
    Loader.add_constructor("tag:yaml.org,2002:opencv-nd-matrix", construct)
    # aliases bounded (camoptics.core.io.load_yaml): a 439-byte alias bomb is refused at once
    return load_yaml(text, source=source, loader=Loader)


def matrix(node: Any, what: str = "matrix") -> np.ndarray:
    """A ``{rows, cols, data}`` map (OpenCV or ROS) or a nested list, as a float64 array."""
    if isinstance(node, np.ndarray):
        return node.astype(np.float64)
    if isinstance(node, dict):
        try:
            data = np.asarray(node["data"], dtype=np.float64)
            rows, cols = int(node["rows"]), int(node["cols"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(
                f"{what}: expected a map with rows, cols and data, got keys {sorted(node)}"
            ) from None
        if data.size != rows * cols:
            raise ValueError(
                f"{what}: expected rows x cols = {rows * cols} values, got {data.size}"
            )
        return data.reshape(rows, cols)
    try:
        return np.asarray(node, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected numbers, got {node!r:.60}") from None
