"""The camera model: image size, camera matrix and lens distortion, with exact projection both ways.

:class:`CameraModel` is the one object the rest of camoptics passes around for a calibrated
camera. It projects camera-frame points to pixels exactly as ``cv2.projectPoints`` /
``cv2.fisheye.projectPoints`` [2]_ do, unprojects pixels to unit rays by Newton's method (an exact
inverse within the valid region), and knows where its distortion map is monotone and invertible
(:meth:`CameraModel.valid_mask`, :func:`check_valid_region`).

Conventions (``docs/conventions.md``): pixel ``(x, y) = (column, row)`` with the centre of the
top-left pixel at (0, 0); camera matrix ``K`` as Hartley and Zisserman's [3]_; camera frame x right,
y down, z forward; image size ``(width, height)``; distortion coefficients in OpenCV [1]_ order.

References
----------
.. [1] OpenCV, "Camera Calibration and 3D Reconstruction" (calib3d), ``cv::projectPoints``.
.. [2] OpenCV, "Fisheye camera model" (``cv::fisheye``), after Kannala and Brandt, TPAMI 2006.
.. [3] R. Hartley and A. Zisserman, *Multiple View Geometry*, 2nd ed., 2004, sec. 6.1 (K).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration import distortion as _dist

__all__ = [
    "LARGE_COEFFICIENT",
    "CameraModel",
    "InvalidDistortionError",
    "ValidRegionReport",
    "check_valid_region",
    "require_valid_region",
]

_CHUNK = 1 << 20  # points per block in masks and ray angles (bounds memory on 24-Mpx images)


class InvalidDistortionError(ValueError):
    """The distortion map folds over (is not monotone/invertible) inside the image."""


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A calibrated camera: image size, camera matrix and lens distortion.

    Parameters
    ----------
    image_size : tuple of int
        ``(width, height)`` in pixels.
    K : array_like, shape (3, 3)
        Camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels. The skew ``s`` must
        be 0 for the pinhole models (OpenCV ignores it there); the fisheye model's ``alpha`` is
        ``s / fx``.
    dist : array_like
        Distortion coefficients in OpenCV order, as many as ``lens_model`` takes
        (:data:`camoptics.calibration.distortion.LENS_MODELS`).
    lens_model : str, optional
        ``"opencv4" | "opencv5" | "opencv8" | "opencv12" | "opencv14" | "fisheye"``, or a splined
        stereographic model ``"splined_order=3_Nx=NX_Ny=NY_fov_x_deg=DEG"``
        (:mod:`camoptics.calibration.splined`, ``dist`` then holds the ``2 NX NY`` control values); when
        omitted, the pinhole model with ``len(dist)`` coefficients.

    Examples
    --------
    >>> cam = CameraModel((640, 480), [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]], [0, 0, 0, 0])
    >>> cam.project([0.0, 0.0, 1.0])
    array([319.5, 239.5])
    >>> bool(np.allclose(cam.unproject([319.5, 239.5]), [0, 0, 1]))
    True
    """

    image_size: tuple[int, int]
    K: NDArray[np.float64]
    dist: NDArray[np.float64] = field(default_factory=lambda: np.zeros(5))
    lens_model: str = None  # type: ignore[assignment]  # None: inferred from len(dist), pinhole

    if TYPE_CHECKING:  # what the generated __init__ takes: __post_init__ converts and checks it

        def __init__(
            self, image_size: Sequence[int], K: ArrayLike, dist: ArrayLike = ..., lens_model: str | None = None
        ) -> None: ...

    def __post_init__(self) -> None:
        size = tuple(int(v) for v in np.asarray(self.image_size).ravel())
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(
                f"image_size must be (width, height) > 0 pixels, got {self.image_size}"
            )
        K = np.array(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be a 3x3 camera matrix, got shape {K.shape}")
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"K must be finite with fx, fy > 0 pixels, got {K.tolist()}")
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
            raise ValueError(
                f"K must be upper triangular with last row (0, 0, 1), got {K.tolist()}"
            )
        lens = self.lens_model
        if lens is None:
            lens = _dist.lens_model_for_count(np.asarray(self.dist).size)
        if K[0, 1] != 0.0 and str(lens) != "fisheye":
            raise ValueError(
                f"pinhole lens models take no skew (cv2.projectPoints ignores K[0, 1]), got "
                f"K[0, 1] = {K[0, 1]}; only the fisheye model has one (alpha = K[0, 1] / fx)"
            )
        d = _dist.check_distortion(self.dist, lens)
        object.__setattr__(self, "lens_model", str(lens))
        K.setflags(write=False)
        d = d.copy()
        d.setflags(write=False)
        object.__setattr__(self, "image_size", size)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", d)

    # ----------------------------------------------------------------------------------------
    # Construction

    @classmethod
    def from_opencv(
        cls,
        image_size: tuple[int, int],
        K: ArrayLike,
        dist: ArrayLike,
        *,
        fisheye: bool = False,
    ) -> CameraModel:
        """Build from OpenCV's outputs, inferring the lens model from the coefficient count.

        ``dist`` may be any shape OpenCV returns (``(1, N)``, ``(N, 1)``, ``(N,)``); an empty
        vector means no distortion (``opencv5`` with zeros).
        """
        d = np.asarray(dist, dtype=np.float64).ravel()
        if d.size == 0:
            d = np.zeros(4 if fisheye else 5)
        return cls(
            tuple(image_size), np.asarray(K), d, _dist.lens_model_for_count(d.size, fisheye=fisheye)
        )

    @classmethod
    def pinhole(
        cls,
        image_size: tuple[int, int],
        fx: float,
        fy: float | None = None,
        cx: float | None = None,
        cy: float | None = None,
        *,
        lens_model: str = "opencv5",
    ) -> CameraModel:
        """A distortion-free camera; the principal point defaults to the image centre
        ``((W - 1) / 2, (H - 1) / 2)``. Focal lengths in pixels."""
        w, h = image_size
        fy = fx if fy is None else fy
        cx = (w - 1) / 2.0 if cx is None else cx
        cy = (h - 1) / 2.0 if cy is None else cy
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls((w, h), K, np.zeros(_dist.LENS_MODELS[lens_model]), lens_model)

    # ----------------------------------------------------------------------------------------
    # Accessors

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return self.image_size[0]

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return self.image_size[1]

    @property
    def fx(self) -> float:
        """Focal length along x, pixels."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along y, pixels."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point x, pixels (top-left pixel centre at 0)."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y, pixels (top-left pixel centre at 0)."""
        return float(self.K[1, 2])

    @property
    def skew(self) -> float:
        """``K[0, 1]`` in pixels (0 for OpenCV's pinhole calibration)."""
        return float(self.K[0, 1])

    @property
    def is_fisheye(self) -> bool:
        """True for the Kannala-Brandt fisheye model."""
        return self.lens_model == "fisheye"

    @property
    def is_splined(self) -> bool:
        """True for the splined stereographic model (:mod:`camoptics.calibration.splined`)."""
        return self.lens_model.startswith("splined")

    @property
    def coefficient_names(self) -> tuple[str, ...]:
        """Names of ``dist`` entries (``k1``, ``k2``, ``p1``, ...)."""
        return _dist.coefficient_names(self.lens_model)

    @property
    def param_names(self) -> tuple[str, ...]:
        """``("fx", "fy", "cx", "cy", *coefficient_names)``, the usual calibration parameters."""
        return ("fx", "fy", "cx", "cy", *self.coefficient_names)

    @property
    def params(self) -> NDArray[np.float64]:
        """Values in the order of :attr:`param_names`."""
        return np.concatenate([[self.fx, self.fy, self.cx, self.cy], self.dist])

    # ----------------------------------------------------------------------------------------
    # Variations (the model is immutable)

    def with_K(self, K: ArrayLike) -> CameraModel:
        """Same model with another camera matrix."""
        return CameraModel(self.image_size, np.asarray(K), self.dist, self.lens_model)

    def with_dist(self, dist: ArrayLike, lens_model: str | None = None) -> CameraModel:
        """Same camera matrix with other coefficients (and lens model, inferred when omitted)."""
        d = np.asarray(dist, dtype=np.float64).ravel()
        if lens_model is None:
            lens_model = (
                self.lens_model
                if d.size == self.dist.size
                else _dist.lens_model_for_count(d.size, fisheye=self.is_fisheye)
            )
        return CameraModel(self.image_size, self.K, d, lens_model)

    def with_params(self, params: ArrayLike) -> CameraModel:
        """Model from a vector ordered as :attr:`param_names` (keeps the skew)."""
        p = np.asarray(params, dtype=np.float64).ravel()
        if p.size != len(self.param_names):
            raise ValueError(
                f"expected {len(self.param_names)} parameters {self.param_names}, got {p.size}"
            )
        K = self.K.copy()
        K[0, 0], K[1, 1], K[0, 2], K[1, 2] = p[:4]
        return CameraModel(self.image_size, K, p[4:], self.lens_model)

    def with_image_size(self, image_size: tuple[int, int]) -> CameraModel:
        """Same intrinsics for another image size (a crop keeping the origin)."""
        return CameraModel(tuple(image_size), self.K, self.dist, self.lens_model)

    def without_distortion(self) -> CameraModel:
        """The ideal pinhole camera with the same K and zero distortion.

        For a fisheye this is the rectilinear camera (``cv2.fisheye.undistortPoints(..., P=K)``),
        not the equidistant one that zero Kannala-Brandt coefficients would give: undistorting
        means mapping to the pinhole projection. Rays at or beyond 90 degrees have no pinhole
        pixel.
        """
        if self.is_fisheye or self.is_splined:
            return CameraModel(self.image_size, self.K, np.zeros(5), "opencv5")
        return CameraModel(self.image_size, self.K, np.zeros_like(self.dist), self.lens_model)

    def scaled(self, factor: float) -> CameraModel:
        """The model of the image resized by ``factor`` (``cv2.resize`` geometry).

        With the top-left pixel centre at 0, a resize maps ``x -> factor * (x + 0.5) - 0.5``, so
        ``fx, fy, skew`` scale by ``factor`` and ``cx' = factor * (cx + 0.5) - 0.5``. The image
        size is rounded to whole pixels.
        """
        if not factor > 0:
            raise ValueError(f"scale factor must be > 0, got {factor}")
        K = self.K.copy()
        K[:2, :2] *= factor
        K[0, 2] = factor * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = factor * (K[1, 2] + 0.5) - 0.5
        size = (round(self.width * factor), round(self.height * factor))
        return CameraModel(size, K, self.dist, self.lens_model)

    # ----------------------------------------------------------------------------------------
    # Projection

    def project(self, points_cam: ArrayLike) -> NDArray[np.float64]:
        """Project camera-frame points to pixels.

        Parameters
        ----------
        points_cam : array_like, shape (..., 3)
            Points in the camera frame (x right, y down, z forward), any length unit.

        Returns
        -------
        ndarray, shape (..., 2)
            Pixel coordinates ``(x, y)``, top-left pixel centre at (0, 0). Pinhole models give NaN
            for ``z <= 0``. Agrees with ``cv2.projectPoints`` (``cv2.fisheye.projectPoints`` for
            the fisheye, with ``alpha = skew / fx``) for points in front of the camera.
        """
        q = _dist.rays_to_distorted(points_cam, self.dist, self.lens_model)
        return self._normalised_to_pixels(q)

    def unproject(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Unit rays in the camera frame for pixels; the exact inverse of :meth:`project`.

        Parameters
        ----------
        pixels : array_like, shape (..., 2)
            Pixel coordinates ``(x, y)``.

        Returns
        -------
        ndarray, shape (..., 3)
            Unit direction vectors (z > 0 for the pinhole models; the fisheye may exceed 90
            degrees). NaN for pixels outside the valid region (beyond a fold of the distortion
            map) or where the Newton iteration does not converge.

        Notes
        -----
        Newton's method on the analytic Jacobian, iterated to convergence (see
        :func:`camoptics.calibration.distortion.distorted_to_rays`); ``project(unproject(p))`` reproduces
        ``p`` to ~1e-9 px inside the valid region, where ``cv2.undistortPoints``' fixed
        iteration count leaves errors of 1e-3 px or more near the image corners.
        """
        if not self.is_fisheye and not self.is_splined and not np.any(self.dist):
            # distortion-free pinhole: the ray is (x, y, 1) normalised, no iteration needed
            q = self.pixels_to_distorted_normalised(pixels)
            ray = np.concatenate([q, np.ones((*q.shape[:-1], 1))], axis=-1)
            return ray / np.linalg.norm(ray, axis=-1, keepdims=True)
        rays, _ok = _dist.pixels_to_rays(
            pixels,
            self.K,
            self.dist,
            self.lens_model,
            max_angle=float(np.max(self.valid_field_angles.theta_max)),
            valid=self.valid_field_angles,
        )
        return rays

    def pixels_to_normalised(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Undistorted normalised coordinates ``(x/z, y/z)`` of pixels (``cv2.undistortPoints``
        without ``P``, but exact). NaN outside the valid region or beyond 90 degrees."""
        rays = self.unproject(pixels)
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.where(rays[..., 2] > 0.0, rays[..., 2], np.nan)
            return rays[..., :2] / z[..., None]

    def _normalised_to_pixels(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        K = self.K
        u = K[0, 0] * q[..., 0] + K[0, 1] * q[..., 1] + K[0, 2]
        v = K[1, 1] * q[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def pixels_to_distorted_normalised(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """``K^-1`` applied to pixels: the distorted normalised coordinates, shape (..., 2), that
        the distortion model maps to rays (no distortion removed)."""
        p = np.asarray(pixels, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 2:
            raise ValueError(f"pixels must have shape (..., 2), got {p.shape}")
        K = self.K
        y = (p[..., 1] - K[1, 2]) / K[1, 1]
        x = (p[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=-1)

    # ----------------------------------------------------------------------------------------
    # Valid region

    @functools.cached_property
    def valid_field_angles(self) -> _dist.ValidAngles:
        """The fold analysis of this model's distortion
        (:func:`camoptics.calibration.distortion.valid_field_angles`), computed once."""
        return _dist.valid_field_angles(self.dist, self.lens_model)

    @property
    def valid_angle(self) -> float:
        """Largest field angle (radians) inside which the distortion map is monotone in every
        direction (the search limit, ~89.4 deg pinhole / 180 deg fisheye, when it never folds)."""
        return float(np.min(self.valid_field_angles.theta_max))

    def valid_radius(self) -> float:
        """Radius in pixels, around the principal point, of the largest circle inside the valid
        region (``inf`` if the map never folds within the search limit)."""
        va = self.valid_field_angles
        if not np.any(va.folded):
            return math.inf
        b = self._normalised_to_pixels(va.boundary[va.folded])
        return float(np.min(np.hypot(b[:, 0] - self.cx, b[:, 1] - self.cy)))

    def valid_mask(self, pixels: ArrayLike | None = None) -> NDArray[np.bool_]:
        """True for pixels inside the valid region (where :meth:`unproject` is exact).

        Parameters
        ----------
        pixels : array_like, shape (..., 2), optional
            Pixel coordinates; default the centres of every image pixel, giving ``(H, W)``.
        """
        if pixels is None:
            return self._grid_map(lambda q: self.valid_field_angles.contains(q))
        return self.valid_field_angles.contains(self.pixels_to_distorted_normalised(pixels))

    def covers_image(self) -> bool:
        """True when the whole image (its outer pixel edges) lies inside the valid region."""
        return check_valid_region(self).covers_image

    def ray_angles(self, *, exact: bool = False) -> NDArray[np.float64]:
        """(H, W) angle (radians) between each pixel's ray and the optical axis (for cos^4).

        Parameters
        ----------
        exact : bool
            Unproject every pixel. By default images above 1 Mpx whose whole area is valid are
            unprojected exactly on every 8th pixel (and the last row and column) and the ray
            components filled in by bicubic splines: several times faster, and within 1e-7 rad
            of the exact angles (measured 3e-11 rad on OpenCV's left camera scaled to 27 Mpx).

        Returns
        -------
        ndarray, shape (H, W)
            Radians; NaN outside the valid region.
        """
        w, h = self.image_size
        if exact or w * h <= _CHUNK or not self.covers_image():
            return self._grid_map(lambda q: self._ray_angle_block(q))
        from scipy.interpolate import RectBivariateSpline

        step = 8
        xc = np.unique(np.r_[np.arange(0, w, step), w - 1]).astype(np.float64)
        yc = np.unique(np.r_[np.arange(0, h, step), h - 1]).astype(np.float64)
        gx, gy = np.meshgrid(xc, yc)
        # Interpolate smooth quantities, not the angle (a cone at the principal point): the
        # undistorted normalised coordinates for the pinhole models, the ray for the fisheye.
        rays = self.unproject(np.stack([gx, gy], axis=-1))
        ys, xs = np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64)

        def fill(v: NDArray[np.float64]) -> NDArray[np.float64]:
            return RectBivariateSpline(yc, xc, v, kx=3, ky=3)(ys, xs)

        if self.is_fisheye or self.is_splined:
            x, y, z = (fill(rays[..., i]) for i in range(3))
            return np.arctan2(np.hypot(x, y), z)
        return np.arctan(
            np.hypot(fill(rays[..., 0] / rays[..., 2]), fill(rays[..., 1] / rays[..., 2]))
        )

    def _ray_angle_block(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        rays, _ = _dist.distorted_to_rays(
            q, self.dist, self.lens_model, max_angle=float(np.max(self.valid_field_angles.theta_max))
        )
        ang = np.arccos(np.clip(rays[..., 2], -1.0, 1.0))
        ang[~self.valid_field_angles.contains(q)] = np.nan
        return ang

    def _grid_map(self, fn: Any) -> NDArray[Any]:
        """Evaluate ``fn(normalised (n, 2)) -> (n,)`` over every pixel centre, in row blocks."""
        w, h = self.image_size
        xs = np.arange(w, dtype=np.float64)
        rows = max(1, _CHUNK // w)
        parts = []
        for r0 in range(0, h, rows):
            ys = np.arange(r0, min(h, r0 + rows), dtype=np.float64)
            gx, gy = np.meshgrid(xs, ys)
            q = self.pixels_to_distorted_normalised(np.stack([gx, gy], axis=-1).reshape(-1, 2))
            parts.append(np.asarray(fn(q)).reshape(ys.size, w))
        return np.concatenate(parts, axis=0)

    def image_border(self, n_per_side: int = 64) -> NDArray[np.float64]:
        """Points along the outer edge of the image (pixel edges at -0.5 and W - 0.5), (4n, 2)."""
        w, h = self.image_size
        t = np.linspace(0.0, 1.0, n_per_side, endpoint=False)
        x0, x1, y0, y1 = -0.5, w - 0.5, -0.5, h - 0.5
        top = np.stack([x0 + t * (x1 - x0), np.full_like(t, y0)], -1)
        right = np.stack([np.full_like(t, x1), y0 + t * (y1 - y0)], -1)
        bottom = np.stack([x1 - t * (x1 - x0), np.full_like(t, y1)], -1)
        left = np.stack([np.full_like(t, x0), y1 - t * (y1 - y0)], -1)
        return np.concatenate([top, right, bottom, left], axis=0)

    # ----------------------------------------------------------------------------------------
    # Serialisation and comparison

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form: ``{"image_size": [w, h], "K": 3x3, "dist": [...], "lens_model": s}``."""
        return {
            "image_size": [int(self.width), int(self.height)],
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "lens_model": self.lens_model,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraModel:
        """Inverse of :meth:`to_dict` (``lens_model`` inferred from the count when absent)."""
        try:
            size = tuple(d["image_size"])
            K = np.asarray(d["K"], dtype=np.float64)
            dist = np.asarray(d.get("dist", []), dtype=np.float64).ravel()
        except KeyError as exc:
            raise ValueError(
                f"camera model dict is missing the key {exc}; got keys {sorted(d)}"
            ) from None
        lens = d.get("lens_model")
        if lens is None:
            return cls.from_opencv(size, K, dist)
        return cls(size, K, dist, str(lens))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraModel):
            return NotImplemented
        return (
            self.image_size == other.image_size
            and self.lens_model == other.lens_model
            and np.array_equal(self.K, other.K)
            and np.array_equal(self.dist, other.dist)
        )

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuild through the constructor (checks, read-only arrays) and keep the cached fold
        # analysis, so models sent to worker processes need not redo it.
        cache = {k: v for k, v in self.__dict__.items() if k == "valid_field_angles"}
        return (CameraModel, (self.image_size, self.K, self.dist, self.lens_model), cache)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def __hash__(self) -> int:
        return hash((self.image_size, self.lens_model, self.K.tobytes(), self.dist.tobytes()))

    def isclose(self, other: CameraModel, *, atol_px: float = 1e-9, rtol: float = 1e-12) -> bool:
        """Same size and lens model, and K and dist equal within tolerances."""
        return (
            self.image_size == other.image_size
            and self.lens_model == other.lens_model
            and np.allclose(self.K, other.K, atol=atol_px, rtol=rtol)
            and np.allclose(self.dist, other.dist, atol=1e-15, rtol=rtol)
        )

    def __repr__(self) -> str:
        d = ", ".join(
            f"{n}={v:.6g}" for n, v in zip(self.coefficient_names, self.dist, strict=True)
        )
        return (
            f"CameraModel({self.width}x{self.height}, {self.lens_model}, fx={self.fx:.6g}, "
            f"fy={self.fy:.6g}, cx={self.cx:.6g}, cy={self.cy:.6g}, {d})"
        )


# --------------------------------------------------------------------------------------------
# Valid-region checks for the solver and the CLI


@dataclass(frozen=True)
class ValidRegionReport:
    """Does the distortion map stay monotone and invertible where it has to?

    Attributes
    ----------
    covers_image : bool
        True when every point of the image border lies inside the valid region.
    covers_points : bool
        True when every point passed as ``points_px`` (e.g. the observed corners) is inside; equal
        to ``covers_image`` when none were passed.
    valid_fraction : float
        Fraction of the image border points inside the valid region (0..1).
    points_valid_fraction : float
        Fraction of ``points_px`` inside (1.0 when none were passed and the image is covered).
    valid_angle_rad : float
        Smallest fold angle over all directions (radians), or the search limit.
    valid_radius_px : float
        Radius of the largest valid circle around the principal point, pixels (``inf`` if none).
    image_max_angle_rad : float
        Largest field angle the image border reaches where it can be unprojected (NaN if none).
    first_invalid_px : tuple of float or None
        A point (of ``points_px``, else of the border) outside the valid region, for messages.
    message : str
        One line for users.
    large_coefficients : tuple of str
        Radial coefficients (k1..k6) larger than :data:`LARGE_COEFFICIENT` in magnitude: the
        rational numerator and denominator nearly cancel (OpenCV's RATIONAL fit of the SB
        corners of left*.jpg, k1 = -20, k2 = 110, is monotone over the image but ill-conditioned).
    """

    covers_image: bool
    covers_points: bool
    valid_fraction: float
    points_valid_fraction: float
    valid_angle_rad: float
    valid_radius_px: float
    image_max_angle_rad: float
    first_invalid_px: tuple[float, float] | None
    message: str
    large_coefficients: tuple[str, ...] = ()

    @property
    def ill_conditioned(self) -> bool:
        """True when some radial coefficient is implausibly large (see ``large_coefficients``)."""
        return bool(self.large_coefficients)

    @property
    def ok(self) -> bool:
        """``covers_points``: the model is invertible wherever it was required to be."""
        return self.covers_points

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (``inf`` becomes ``None`` through :func:`camoptics.core.io.to_jsonable`)."""
        return {
            "covers_image": self.covers_image,
            "covers_points": self.covers_points,
            "valid_fraction": self.valid_fraction,
            "points_valid_fraction": self.points_valid_fraction,
            "valid_angle_deg": math.degrees(self.valid_angle_rad),
            "valid_radius_px": self.valid_radius_px,
            "image_max_angle_deg": math.degrees(self.image_max_angle_rad),
            "first_invalid_px": None
            if self.first_invalid_px is None
            else list(self.first_invalid_px),
            "large_coefficients": list(self.large_coefficients),
            "message": self.message,
        }


#: Magnitude above which a radial coefficient (k1..k6) is reported as ill-conditioned; ordinary
#: lenses stay well below 1 (measured: OpenCV's RATIONAL fits of its own left*.jpg / right*.jpg
#: samples reach ``|k|`` = 9-147, the 5-coefficient fits of the same corners at most 0.3).
LARGE_COEFFICIENT = 5.0


def check_valid_region(
    model: CameraModel, points_px: ArrayLike | None = None, *, n_per_side: int = 64
) -> ValidRegionReport:
    """Report whether the distortion of ``model`` is monotone and invertible over its image.

    The image border (pixel edges, ``n_per_side`` points per side) is tested against the valid
    region of :func:`camoptics.calibration.distortion.valid_field_angles`; the region is star-shaped around
    the optical axis, so a border inside it means the whole image is inside.

    Parameters
    ----------
    model : CameraModel
    points_px : array_like, shape (..., 2), optional
        Pixels that must be invertible: pass every observed corner when calibrating. A circular
        fisheye's image circle need not fill the sensor, and its Kannala-Brandt polynomial may
        fold beyond the lens's field of view (in the black corners) harmlessly; a fold *among
        the observations* (``covers_points`` False) means the fit is degenerate.

    Returns
    -------
    ValidRegionReport

    Examples
    --------
    OpenCV's ``CALIB_RATIONAL_MODEL`` on its own ``left*.jpg`` samples (``calibrateCamera`` on
    the classic detector's corners, RMS 0.399 px; opencv/opencv#15577) folds 138 px from the
    principal point, inside the 640x480 image:

    >>> K = [[535.81, 0, 342.86], [0, 535.64, 235.73], [0, 0, 1]]
    >>> d = [-24.20, 147.14, 0.0018, -0.0004, -9.136, -23.92, 140.52, 30.82]
    >>> rep = check_valid_region(CameraModel((640, 480), K, d, "opencv8"))
    >>> rep.covers_image, round(rep.valid_radius_px)
    (False, 138)
    """
    border = model.image_border(n_per_side)
    inside = model.valid_mask(border)
    frac = float(np.mean(inside))
    va = model.valid_field_angles
    rays = model.unproject(border[inside]) if np.any(inside) else np.empty((0, 3))
    max_angle = float(np.nanmax(np.arccos(np.clip(rays[:, 2], -1, 1)))) if rays.size else math.nan
    covers = bool(np.all(inside))
    fold_deg = math.degrees(float(np.min(va.theta_max)))
    radius = model.valid_radius()
    if points_px is None:
        covers_pts, pfrac = covers, frac
        bad_pts = border[~inside]
        where = "image border"
    else:
        pts = np.asarray(points_px, dtype=np.float64)
        if pts.ndim == 0 or pts.shape[-1] != 2:
            raise ValueError(f"points_px must have shape (..., 2), got {pts.shape}")
        pts = pts.reshape(-1, 2)
        pin = model.valid_mask(pts) if pts.size else np.ones(0, bool)
        covers_pts = bool(np.all(pin))
        pfrac = float(np.mean(pin)) if pin.size else 1.0
        bad_pts = pts[~pin] if not covers_pts else border[~inside]
        where = "given points"
    first = (float(bad_pts[0, 0]), float(bad_pts[0, 1])) if bad_pts.size else None
    if not covers_pts and not np.any(va.folded):
        fr = 100 * (pfrac if points_px is not None else frac)
        msg = (
            f"{model.lens_model} distortion never folds but its rays up to {fold_deg:.1f} deg "
            f"reach only {fr:.0f}% of the {where} (pixel ({first[0]:.1f}, {first[1]:.1f}) has no "  # type: ignore[index]
            "ray): the coefficients compress the field too strongly for this image size"
        )
    elif not covers_pts:
        fr = 100 * (pfrac if points_px is not None else frac)
        msg = (
            f"{model.lens_model} distortion folds inside the image: only {fr:.0f}% of the {where} "
            f"is invertible (monotone up to {radius:.0f} px from the principal point, field angle "
            f"{fold_deg:.1f} deg; pixel ({first[0]:.1f}, {first[1]:.1f}) is beyond the fold); "  # type: ignore[index]
            f"the coefficients [{', '.join(f'{v:.4g}' for v in model.dist)}] "
            f"are degenerate: use fewer terms or regularise"
        )
    elif not covers:
        msg = (
            f"distortion is monotone over the given points but folds at {fold_deg:.1f} deg field "
            f"angle ({radius:.0f} px from the principal point); {100 * (1 - frac):.0f}% of the "
            f"image border lies beyond it (normal for a circular fisheye's black corners)"
        )
    else:
        msg = (
            "distortion is monotone over the whole image "
            f"(field angle up to {math.degrees(max_angle):.1f} deg)"
        )
    large = tuple(
        n for n, v in zip(model.coefficient_names, model.dist, strict=True)
        if n[0] == "k" and not model.is_fisheye and abs(v) > LARGE_COEFFICIENT
    )  # fmt: skip
    if large and covers_pts:
        msg += (
            f"; but {', '.join(large)} exceed {LARGE_COEFFICIENT:g} in magnitude: the rational "
            "terms nearly cancel and the fit is ill-conditioned"
        )
    return ValidRegionReport(
        large_coefficients=large,
        covers_image=covers,
        covers_points=covers_pts,
        valid_fraction=frac,
        points_valid_fraction=pfrac,
        valid_angle_rad=float(np.min(va.theta_max)),
        valid_radius_px=radius,
        image_max_angle_rad=max_angle,
        first_invalid_px=first,
        message=msg,
    )


def require_valid_region(model: CameraModel, points_px: ArrayLike | None = None) -> CameraModel:
    """Return ``model`` unchanged, or raise :class:`InvalidDistortionError` if its distortion
    folds among ``points_px`` (default: anywhere in the image); see :func:`check_valid_region`."""
    rep = check_valid_region(model, points_px)
    if not rep.covers_points:
        raise InvalidDistortionError(rep.message)
    return model
