"""Rig calibration results: :class:`RigCamera` (one calibrated camera with its pose and 1-sigma
uncertainties) and :class:`RigCalibration` (the whole rig), with their plain-JSON forms.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from camoptics.calibration.models import CameraModel
from camoptics.calibration.rig.transforms import relative_transform


@dataclass(frozen=True)
class RigCamera:
    """One calibrated camera of a rig.

    Attributes
    ----------
    name : str
    model : CameraModel
    T_cam_ref : ndarray, shape (4, 4)
        Maps reference-camera coordinates (metres) to this camera's.
    rotation_std_deg : ndarray, shape (3,)
        1-sigma of the small rotation ``dtheta`` with ``R_cam_ref = exp([dtheta]x) R_est``,
        degrees, about the camera's x, y, z axes (zeros for the reference).
    translation_std_m : ndarray, shape (3,)
        1-sigma of ``t_cam_ref``, metres.
    intrinsics_std : ndarray
        1-sigma of ``model.params`` (pixels for fx, fy, cx, cy; coefficients unitless).
    rms_px : float
        Reprojection RMS per point of this camera's inliers, pixels.
    n_views, n_points, n_outliers : int
    per_view_rms_px : dict
        Frame key -> RMS per point, pixels.
    outliers : tuple of (str, int, float)
        Rejected points: ``(frame key, board point id, residual px)``, largest first.
    """

    name: str
    model: CameraModel
    T_cam_ref: NDArray[np.float64]
    rotation_std_deg: NDArray[np.float64]
    translation_std_m: NDArray[np.float64]
    intrinsics_std: NDArray[np.float64]
    rms_px: float
    n_views: int
    n_points: int
    n_outliers: int
    per_view_rms_px: dict[str, float] = field(default_factory=dict)
    outliers: tuple[tuple[str, int, float], ...] = ()

    @property
    def centre_ref(self) -> NDArray[np.float64]:
        """Camera centre in the reference frame, metres: ``-R^T t``."""
        return -self.T_cam_ref[:3, :3].T @ self.T_cam_ref[:3, 3]

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (SI units, unit in the key)."""
        return {
            "name": self.name,
            "model": self.model.to_dict(),
            "K": self.model.K.tolist(),
            "dist": self.model.dist.tolist(),
            "lens_model": self.model.lens_model,
            "rms_px": self.rms_px,
            "T_cam_ref": np.asarray(self.T_cam_ref).tolist(),
            "stddev": {
                "rotation_deg": np.asarray(self.rotation_std_deg).tolist(),
                "translation_m": np.asarray(self.translation_std_m).tolist(),
                "translation_mm": (1e3 * np.asarray(self.translation_std_m)).tolist(),
                "intrinsics": dict(
                    zip(self.model.param_names, np.asarray(self.intrinsics_std).tolist(), strict=True)
                ),
            },
            "n_views": self.n_views,
            "n_points": self.n_points,
            "n_outliers": self.n_outliers,
            "per_view_rms_px": dict(self.per_view_rms_px),
            "outliers": [
                {"frame": k, "point_id": i, "residual_px": r} for k, i, r in self.outliers
            ],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RigCamera:
        """Inverse of :meth:`to_dict`."""
        model = CameraModel.from_dict(d["model"])
        sd = d.get("stddev", {})
        intr = sd.get("intrinsics", {})
        return cls(
            name=str(d["name"]),
            model=model,
            T_cam_ref=np.asarray(d["T_cam_ref"], dtype=np.float64).reshape(4, 4),
            rotation_std_deg=np.asarray(sd.get("rotation_deg", [np.nan] * 3), dtype=np.float64),
            translation_std_m=np.asarray(sd.get("translation_m", [np.nan] * 3), dtype=np.float64),
            intrinsics_std=np.asarray(
                [intr.get(n, np.nan) for n in model.param_names], dtype=np.float64
            ),
            rms_px=float(d.get("rms_px", np.nan)),
            n_views=int(d.get("n_views", 0)),
            n_points=int(d.get("n_points", 0)),
            n_outliers=int(d.get("n_outliers", 0)),
            per_view_rms_px={str(k): float(v) for k, v in d.get("per_view_rms_px", {}).items()},
            outliers=tuple(
                (str(o["frame"]), int(o["point_id"]), float(o["residual_px"]))
                for o in d.get("outliers", [])
            ),
        )


@dataclass(frozen=True)
class RigCalibration:
    """A calibrated rig.

    Attributes
    ----------
    cameras : tuple of RigCamera
        In the order given.
    reference : int
        Index of the reference camera (``T_cam_ref`` = identity).
    rms_px : float
        RMS per point over every inlier of every camera, pixels.
    sigma_px : float
        Observation noise per coordinate estimated from the residuals,
        ``sqrt(sum r^2 / (m - n))``, pixels (used to scale the covariance).
    pair_rms_px : dict
        ``"camA-camB"`` -> RMS per point of both cameras' inliers in the frames they share.
    baseline_std_m : dict
        ``"camA-camB"`` -> 1-sigma of the distance between the two camera centres, metres.
    T_ref_board : dict
        Frame key -> (4, 4) board pose in the reference frame, metres.
    board : str
        The board spec.
    spanning_tree : tuple of (int, int)
        ``(parent, child)`` edges used for the initialisation.
    n_iterations : int
        Outlier-rejection rounds run.
    uncertainty_method : str
        How the 1-sigma figures were computed (``calibrate_rig(uncertainty=...)``).
    baseline_std_iid_m : dict
        The baselines' 1-sigma for independent corner errors, metres.
    baseline_std_robust_m : dict
        The baselines' 1-sigma that allows for errors correlated within a frame (cluster-robust
        sandwich or jackknife, as ``uncertainty_method`` says), metres; ``baseline_std_m`` is the
        larger of this and ``baseline_std_iid_m``. Empty for ``uncertainty="iid"``.
    board_warp_m : tuple of 2 floats or None
        The board's deflection at its centre along its x and y, metres (mrcal's
        ``calobject_warp``), when the solve estimated it (``calibrate_rig(board_warp=True)``).
    board_warp_std_m : tuple of 2 floats or None
        Its 1-sigma, metres (by ``uncertainty_method``).
    """

    cameras: tuple[RigCamera, ...]
    reference: int
    rms_px: float
    sigma_px: float
    pair_rms_px: dict[str, float]
    baseline_std_m: dict[str, float]
    T_ref_board: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    board: str = ""
    spanning_tree: tuple[tuple[int, int], ...] = ()
    n_iterations: int = 1
    uncertainty_method: str = ""
    baseline_std_iid_m: dict[str, float] = field(default_factory=dict)
    baseline_std_robust_m: dict[str, float] = field(default_factory=dict)
    board_warp_m: tuple[float, float] | None = None
    board_warp_std_m: tuple[float, float] | None = None

    @property
    def names(self) -> list[str]:
        """Camera names in order."""
        return [c.name for c in self.cameras]

    def camera(self, name_or_index: str | int) -> RigCamera:
        """A camera by name or index."""
        return self.cameras[self.index(name_or_index)]

    def index(self, name_or_index: str | int) -> int:
        """Index of a camera given by name or index (``ValueError`` naming the choices)."""
        if isinstance(name_or_index, (int, np.integer)):
            if not 0 <= int(name_or_index) < len(self.cameras):
                raise ValueError(
                    f"expected a camera index 0..{len(self.cameras) - 1}, got {name_or_index}"
                )
            return int(name_or_index)
        names = self.names
        if name_or_index in names:
            return names.index(name_or_index)
        if str(name_or_index).isdigit() and int(name_or_index) < len(names):
            return int(name_or_index)
        raise ValueError(f"expected a camera among {names}, got {name_or_index!r}")

    def T_cam_cam(self, a: str | int, b: str | int) -> NDArray[np.float64]:
        """``T_b_a``: maps camera-a coordinates to camera b (OpenCV stereo's ``R, T`` for
        ``a`` = left, ``b`` = right)."""
        return relative_transform(self.camera(a).T_cam_ref, self.camera(b).T_cam_ref)

    def baseline(self, a: str | int, b: str | int) -> float:
        """Distance between the centres of cameras a and b, metres."""
        return float(np.linalg.norm(self.camera(a).centre_ref - self.camera(b).centre_ref))

    def baselines_m(self) -> dict[str, float]:
        """``"camA-camB"`` -> baseline in metres, for every pair ``A < B``."""
        out = {}
        for i in range(len(self.cameras)):
            for j in range(i + 1, len(self.cameras)):
                out[f"{self.cameras[i].name}-{self.cameras[j].name}"] = self.baseline(i, j)
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form; ``cameras`` in order, ``baselines_m`` per pair (SI units)."""
        return {
            "cameras": [c.to_dict() for c in self.cameras],
            "reference": self.cameras[self.reference].name,
            "baselines_m": self.baselines_m(),
            "baseline_std_m": dict(self.baseline_std_m),
            "baseline_std_iid_m": dict(self.baseline_std_iid_m),
            "baseline_std_robust_m": dict(self.baseline_std_robust_m),
            "uncertainty_method": self.uncertainty_method,
            "rms_px": self.rms_px,
            "rms_convention": "RMS per point (2-D norm)",
            "sigma_px": self.sigma_px,
            "pair_rms_px": dict(self.pair_rms_px),
            "board": self.board,
            "spanning_tree": [list(e) for e in self.spanning_tree],
            "n_iterations": self.n_iterations,
            "T_ref_board": {k: np.asarray(v).tolist() for k, v in self.T_ref_board.items()},
            "board_warp_m": None if self.board_warp_m is None else list(self.board_warp_m),
            "board_warp_std_m": None if self.board_warp_std_m is None else list(self.board_warp_std_m),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RigCalibration:
        """Inverse of :meth:`to_dict`."""
        cams = tuple(RigCamera.from_dict(c) for c in d["cameras"])
        names = [c.name for c in cams]
        ref = d.get("reference", 0)
        ref_i = names.index(ref) if isinstance(ref, str) and ref in names else int(ref or 0)
        return cls(
            cameras=cams,
            reference=ref_i,
            rms_px=float(d.get("rms_px", np.nan)),
            sigma_px=float(d.get("sigma_px", np.nan)),
            pair_rms_px={str(k): float(v) for k, v in d.get("pair_rms_px", {}).items()},
            baseline_std_m={str(k): float(v) for k, v in d.get("baseline_std_m", {}).items()},
            T_ref_board={
                str(k): np.asarray(v, dtype=np.float64) for k, v in d.get("T_ref_board", {}).items()
            },
            board=str(d.get("board", "")),
            spanning_tree=cast("tuple[tuple[int, int], ...]",
                               tuple(tuple(int(x) for x in e) for e in d.get("spanning_tree", []))),
            n_iterations=int(d.get("n_iterations", 1)),
            uncertainty_method=str(d.get("uncertainty_method", "")),
            baseline_std_iid_m={str(k): float(v) for k, v in d.get("baseline_std_iid_m", {}).items()},
            baseline_std_robust_m={str(k): float(v) for k, v in d.get("baseline_std_robust_m", {}).items()},
            board_warp_m=_pair(d.get("board_warp_m")),
            board_warp_std_m=_pair(d.get("board_warp_std_m")),
        )

    def summary(self) -> str:
        """A few lines for people: RMS per camera, baselines with 1-sigma."""
        lines = [f"rig of {len(self.cameras)} cameras, RMS {self.rms_px:.3f} px per point"]
        for c in self.cameras:
            t = c.T_cam_ref[:3, 3]
            lines.append(
                f"  {c.name}: {c.model.lens_model}, fx {c.model.fx:.2f} px, RMS {c.rms_px:.3f} px, "
                f"t_cam_ref ({', '.join(f'{1e3 * v:.2f}' for v in t)}) mm "
                f"+/- ({', '.join(f'{1e3 * v:.3f}' for v in c.translation_std_m)}) mm, "
                f"{c.n_outliers} outliers"
            )
        for k, v in self.baselines_m().items():
            sd = self.baseline_std_m.get(k, math.nan)
            lines.append(f"  baseline {k}: {1e3 * v:.3f} +/- {1e3 * sd:.3f} mm")
        if self.board_warp_m is not None:
            wsd = self.board_warp_std_m or (math.nan, math.nan)
            lines.append(f"  board warp (centre): x {1e3 * self.board_warp_m[0]:.3f} +/- {1e3 * wsd[0]:.3f} mm, "
                         f"y {1e3 * self.board_warp_m[1]:.3f} +/- {1e3 * wsd[1]:.3f} mm")
        return "\n".join(lines)


def _pair(v: Any) -> tuple[float, float] | None:
    return None if v is None else (float(v[0]), float(v[1]))
