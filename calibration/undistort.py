"""Undistortion: the new camera of the undistorted image, remap tables computed once, points.

An :class:`Undistorter` computes the remap tables once (``cv2.initUndistortRectifyMap`` or its
fisheye variant) and applies them to any number of images of any dtype and channel count. Output
pixels whose ray lies beyond a fold of the distortion map (see
:func:`camoptics.calibration.models.check_valid_region`) are masked out, so a degenerate model never paints
a ghost copy of the image into the corners.

:func:`new_camera_matrix` chooses the pinhole camera of the undistorted image with OpenCV's [1]_
``alpha`` convention (``cv::getOptimalNewCameraMatrix``): ``alpha = 0`` crops to valid pixels only,
``alpha = 1`` keeps every source pixel. It computes the image border's rays with the exact
Newton inverse of :meth:`~camoptics.calibration.models.CameraModel.unproject` (``getOptimalNewCameraMatrix`` uses
``cv::undistortPoints``' fixed iteration count), handles the fisheye in the same way, and stays
inside the valid region.

References
----------
.. [1] OpenCV, ``cv::getOptimalNewCameraMatrix``, ``cv::initUndistortRectifyMap``,
   ``cv::fisheye::initUndistortRectifyMap`` (calib3d documentation).
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration import distortion as _dist
from camoptics.calibration.models import CameraModel

__all__ = [
    "FISHEYE_MAX_ANGLE",
    "Undistorter",
    "distort_points",
    "new_camera_matrix",
    "undistort_image",
    "undistort_points",
]

_INTERP = {"nearest": 0, "linear": 1, "cubic": 2, "lanczos": 4}  # cv2.INTER_* values
#: Largest field angle an undistorted (pinhole) image keeps by default for a fisheye: 70 degrees
#: (tan 70 = 2.7; nearer 90 degrees the periphery is stretched without bound).
FISHEYE_MAX_ANGLE = math.radians(70.0)
# cast target of OpenCV's map tables: its stubs type arrays as MatLike, without the dtype
_Maps = tuple[NDArray[np.float32], NDArray[np.float32]]


def _border_rays(model: CameraModel, n: int, max_angle: float | None) -> dict[str, NDArray[np.float64]]:
    """Undistorted normalised coordinates of a (n x n) grid's outer ring, kept in the valid region.

    Border points outside the valid region are pulled back, along their direction in the
    distorted plane, to just inside the fold; field angles are capped at ``max_angle``.
    """
    w, h = model.image_size
    # OpenCV's icvGetRectangles samples pixel centres 0..W-1 (not the pixel edges).
    t = np.linspace(0.0, 1.0, n)
    xs, ys = t * (w - 1), t * (h - 1)
    rings = {
        "top": np.stack([xs, np.zeros(n)], -1),
        "bottom": np.stack([xs, np.full(n, h - 1.0)], -1),
        "left": np.stack([np.zeros(n), ys], -1),
        "right": np.stack([np.full(n, w - 1.0), ys], -1),
    }
    va = model.valid_field_angles
    out: dict[str, NDArray[np.float64]] = {}
    for side, px in rings.items():
        q = model.pixels_to_distorted_normalised(px)
        inside = va.contains(q)
        if not np.all(inside):
            # bisect the scale s in (0, 1] so that s * q is inside the valid region
            lo, hi = np.zeros(n), np.ones(n)
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                ok = va.contains(q * mid[:, None])
                lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
            q = np.where(inside[:, None], q, q * (0.999 * lo)[:, None])
        rays, _ = _dist.distorted_to_rays(q, model.dist, model.lens_model)
        theta = np.arccos(np.clip(rays[:, 2], -1.0, 1.0))
        cap = min(max_angle if max_angle is not None else math.pi / 2, math.pi / 2 - 1e-6)
        with np.errstate(invalid="ignore", divide="ignore"):
            rxy = np.hypot(rays[:, 0], rays[:, 1])
            r = np.tan(np.minimum(theta, cap))
            scale = np.where(rxy > 0, r / np.where(rxy > 0, rxy, 1.0), 0.0)
        out[side] = rays[:, :2] * scale[:, None]
    return out


def new_camera_matrix(
    model: CameraModel,
    alpha: float = 0.0,
    *,
    new_size: tuple[int, int] | None = None,
    max_angle: float | None = None,
    n_samples: int = 64,
    keep_aspect: bool = True,
) -> CameraModel:
    """The distortion-free camera of the undistorted image (OpenCV's ``alpha`` convention).

    Parameters
    ----------
    model : CameraModel
        The distorted camera.
    alpha : float
        0 keeps only valid pixels (crops the black border away), 1 keeps every source pixel
        (black corners appear); values in between interpolate the camera matrix linearly, as in
        ``cv::getOptimalNewCameraMatrix``.
    new_size : tuple of int, optional
        ``(width, height)`` of the undistorted image, pixels; default the input size.
    max_angle : float, optional
        Largest field angle (radians) kept; default 70 degrees for the fisheye, none otherwise
        (a pinhole image cannot hold 90 degrees).
    n_samples : int
        Points per image side where the border is undistorted (OpenCV uses 9).
    keep_aspect : bool
        Keep the input's ``fy / fx`` (square pixels stay square) and centre the rectangle in the
        output. ``False`` reproduces ``cv::getOptimalNewCameraMatrix``, which stretches x and y
        independently to fill the output (and what the ROS calibrator writes).

    Returns
    -------
    CameraModel
        Same size (or ``new_size``), lens model ``opencv5`` with zero coefficients.

    References
    ----------
    .. [1] OpenCV ``cv::getOptimalNewCameraMatrix`` (``icvGetRectangles``: the inner rectangle
       of the undistorted border and its bounding box, then a linear blend).
    """
    if not (0.0 <= float(alpha) <= 1.0):
        raise ValueError(
            f"alpha must be in [0, 1] (0 crop to valid pixels, 1 keep all), got {alpha}"
        )
    w, h = model.image_size if new_size is None else tuple(int(v) for v in new_size)
    if max_angle is None and model.is_fisheye:
        max_angle = FISHEYE_MAX_ANGLE
    b = _border_rays(model, n_samples, max_angle)
    every = np.concatenate(list(b.values()))
    ox0, oy0 = np.nanmin(every, axis=0)
    ox1, oy1 = np.nanmax(every, axis=0)
    ix0, ix1 = np.nanmax(b["left"][:, 0]), np.nanmin(b["right"][:, 0])
    iy0, iy1 = np.nanmax(b["top"][:, 1]), np.nanmin(b["bottom"][:, 1])
    if not (ix1 > ix0 and iy1 > iy0):
        raise ValueError(
            f"the undistorted image border of this {model.lens_model} model has no valid inner "
            f"rectangle (x {ix0:.3g}..{ix1:.3g}, y {iy0:.3g}..{iy1:.3g}); the model is degenerate"
        )
    # Map each rectangle onto the output viewport [0, w-1] x [0, h-1] (pixel centres).
    fx0, fy0 = (w - 1) / (ix1 - ix0), (h - 1) / (iy1 - iy0)
    fx1, fy1 = (w - 1) / (ox1 - ox0), (h - 1) / (oy1 - oy0)
    if keep_aspect:
        # one scale: the inner rectangle must cover the viewport (alpha 0), the viewport must
        # cover the outer rectangle (alpha 1); both centred
        a = model.fy / model.fx
        fx0 = max(fx0, fy0 / a)
        fx1 = min(fx1, fy1 / a)
        fy0, fy1 = a * fx0, a * fx1
        cx0, cy0 = (w - 1) / 2 - fx0 * (ix0 + ix1) / 2, (h - 1) / 2 - fy0 * (iy0 + iy1) / 2
        cx1, cy1 = (w - 1) / 2 - fx1 * (ox0 + ox1) / 2, (h - 1) / 2 - fy1 * (oy0 + oy1) / 2
    else:
        cx0, cy0 = -fx0 * ix0, -fy0 * iy0
        cx1, cy1 = -fx1 * ox0, -fy1 * oy0
    a = float(alpha)
    K = np.array(
        [
            [fx0 * (1 - a) + fx1 * a, 0.0, cx0 * (1 - a) + cx1 * a],
            [0.0, fy0 * (1 - a) + fy1 * a, cy0 * (1 - a) + cy1 * a],
            [0.0, 0.0, 1.0],
        ]
    )
    return CameraModel((w, h), K, np.zeros(5), "opencv5")


def undistort_points(
    pixels: ArrayLike, model: CameraModel, new_model: CameraModel | None = None
) -> NDArray[np.float64]:
    """Pixels of the distorted image to pixels of the undistorted one (exact, vectorised).

    Parameters
    ----------
    pixels : array_like, shape (..., 2)
        Pixel coordinates in the image of ``model``.
    model : CameraModel
    new_model : CameraModel, optional
        The undistorted camera (e.g. ``Undistorter.new_model``); default ``model`` without
        distortion (``cv2.undistortPoints(..., P=K)``).

    Returns
    -------
    ndarray, shape (..., 2)
        NaN where the pixel is outside the valid region or beyond 90 degrees.
    """
    target = model.without_distortion() if new_model is None else new_model
    if target.is_fisheye and np.any(target.dist):
        raise ValueError("new_model must be distortion-free, got a fisheye with coefficients")
    rays = model.unproject(pixels)
    return target.project(rays)


def distort_points(
    pixels_new: ArrayLike, model: CameraModel, new_model: CameraModel
) -> NDArray[np.float64]:
    """Inverse of :func:`undistort_points`: undistorted-image pixels to distorted-image pixels."""
    return model.project(new_model.unproject(pixels_new))


class Undistorter:
    """Remap tables from one camera to its undistorted version, computed once and reused.

    Parameters
    ----------
    model : CameraModel
        The distorted camera (its image size is the input size).
    alpha : float
        Crop (0) to keep-all (1) trade-off, see :func:`new_camera_matrix`.
    new_model : CameraModel, optional
        The output camera; overrides ``alpha`` and ``new_size``. Must be distortion-free.
    new_size : tuple of int, optional
        ``(width, height)`` of the output, pixels.
    interpolation : str
        ``"nearest" | "linear" | "cubic" | "lanczos"`` (``cv2.INTER_*``).

    Attributes
    ----------
    model, new_model : CameraModel
    map_x, map_y : ndarray of float32, shape (H', W')
        Source pixel coordinates of each output pixel (``-1`` where masked).
    valid : ndarray of bool, shape (H', W')
        Output pixels that come from inside the source image and the valid region.

    Examples
    --------
    >>> K = [[60, 0, 31.5], [0, 60, 23.5], [0, 0, 1]]
    >>> cam = CameraModel((64, 48), K, [-0.2, 0.05, 0, 0, 0])
    >>> und = Undistorter(cam, alpha=0.0)
    >>> und.apply(np.ones((48, 64, 3), np.uint8)).shape
    (48, 64, 3)
    """

    def __init__(
        self,
        model: CameraModel,
        alpha: float = 0.0,
        *,
        new_model: CameraModel | None = None,
        new_size: tuple[int, int] | None = None,
        interpolation: str = "linear",
    ) -> None:
        import cv2

        if interpolation not in _INTERP:
            raise ValueError(
                f'interpolation "{interpolation}" is invalid, it must be one of {sorted(_INTERP)}'
            )
        if new_model is None:
            new_model = new_camera_matrix(model, alpha, new_size=new_size)
        elif np.any(new_model.dist):
            raise ValueError(
                f"new_model must be distortion-free, got coefficients {new_model.dist.tolist()}"
            )
        self.model = model
        self.new_model = new_model
        self.alpha = float(alpha)
        self.interpolation = interpolation
        size = new_model.image_size
        if model.skew != 0.0:
            # cv2.fisheye.initUndistortRectifyMap ignores K[0, 1] (measured: 3 px off for a
            # skew of 3 px); build the tables from the exact model instead.
            src = model.project(new_model.unproject(_grid(size))).astype(np.float32)
            map_x, map_y = np.ascontiguousarray(src[..., 0]), np.ascontiguousarray(src[..., 1])
            np.nan_to_num(map_x, copy=False, nan=-1.0)
            np.nan_to_num(map_y, copy=False, nan=-1.0)
        elif model.is_fisheye:
            map_x, map_y = cast(_Maps, cv2.fisheye.initUndistortRectifyMap(
                model.K, model.dist, np.eye(3), new_model.K, size, cv2.CV_32FC1
            ))
        else:
            map_x, map_y = cast(_Maps, cv2.initUndistortRectifyMap(
                model.K, model.dist, None, new_model.K, size, cv2.CV_32FC1
            ))
        # Mask output pixels whose rays lie beyond the fold: there the forward map lands back
        # inside the image and would paint a second, wrong copy of it.
        if np.any(model.valid_field_angles.folded):
            inside_fold = _rays_inside_valid(model, new_model.unproject(_grid(size)))
        else:
            inside_fold = np.ones(map_x.shape, dtype=bool)
        w, h = model.image_size
        inside_img = (map_x >= -0.5) & (map_x <= w - 0.5) & (map_y >= -0.5) & (map_y <= h - 0.5)
        self.valid = inside_fold & inside_img
        map_x[~inside_fold] = -1.0
        map_y[~inside_fold] = -1.0
        self.map_x, self.map_y = map_x, map_y
        # Fixed-point tables (1/32 px, what cv::remap uses internally for float tables too, and
        # what cv2.undistort builds): the same result, faster to apply.
        self._fixed: tuple[Any, Any] | None = None  # built on the first integer image
        self._invalid = None if self.valid.all() else ~self.valid

    def apply(self, image: NDArray[Any], *, border_value: float = 0.0) -> NDArray[Any]:
        """Undistort one image of shape ``(H, W)`` or ``(H, W, C)`` (any C), keeping its dtype.

        uint8, uint16, int16, float32 and float64 are remapped natively; other dtypes raise.
        Pixels with no source are ``border_value``.
        """
        import cv2

        img = np.asarray(image)
        w, h = self.model.image_size
        if img.shape[:2] != (h, w):
            raise ValueError(
                f"image must be {h}x{w} (H x W) for this camera, got shape {img.shape}"
            )
        if img.dtype not in (np.uint8, np.uint16, np.int16, np.float32, np.float64):
            raise ValueError(
                f"expected a uint8, uint16, int16, float32 or float64 image, got {img.dtype}"
            )
        flag = _INTERP[self.interpolation]

        def remap(a: NDArray[Any]) -> NDArray[Any]:
            # Replicate the edge so that samples within half a pixel of it are not darkened;
            # everything without a true source is set to border_value afterwards.
            # float images keep the float tables (sub-1/32-px positions matter for linear data)
            exact = a.dtype.kind == "f" or flag == _INTERP["lanczos"]
            m1: NDArray[Any]
            m2: NDArray[Any]
            if exact:
                m1, m2 = self.map_x, self.map_y
            else:
                if self._fixed is None:
                    self._fixed = cv2.convertMaps(self.map_x, self.map_y, cv2.CV_16SC2)
                m1, m2 = self._fixed
            out = cv2.remap(np.ascontiguousarray(a), m1, m2, flag, borderMode=cv2.BORDER_REPLICATE)
            if self._invalid is not None:
                out[self._invalid] = border_value
            return out

        if img.ndim == 2 or (img.ndim == 3 and img.shape[2] <= 4):
            out = remap(img)
            return out.reshape(out.shape[:2] + img.shape[2:])
        if img.ndim != 3:
            raise ValueError(f"image must be (H, W) or (H, W, C), got shape {img.shape}")
        # cv2.remap takes at most 4 channels: do them in groups of 4.
        parts = [remap(img[..., c : c + 4]) for c in range(0, img.shape[2], 4)]
        parts = [p if p.ndim == 3 else p[..., None] for p in parts]
        return np.concatenate(parts, axis=2)

    __call__ = apply

    def undistort_points(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Source-image pixels to output-image pixels (see :func:`undistort_points`)."""
        return undistort_points(pixels, self.model, self.new_model)

    def distort_points(self, pixels_new: ArrayLike) -> NDArray[np.float64]:
        """Output-image pixels to source-image pixels."""
        return distort_points(pixels_new, self.model, self.new_model)

    def to_dict(self) -> dict[str, Any]:
        """What was applied (for the JSON sidecar of a corrected image)."""
        return {
            "camera": self.model.to_dict(),
            "new_camera": self.new_model.to_dict(),
            "alpha": self.alpha,
            "interpolation": self.interpolation,
            "valid_fraction": float(self.valid.mean()),
        }


def undistort_image(image: NDArray[Any], model: CameraModel, alpha: float = 0.0) -> NDArray[Any]:
    """One-off convenience: ``Undistorter(model, alpha).apply(image)`` (reuse an
    :class:`Undistorter` for many images)."""
    return Undistorter(model, alpha).apply(image)


def _grid(size: tuple[int, int]) -> NDArray[np.float64]:
    w, h = size
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    return np.stack([xs, ys], axis=-1)


def _rays_inside_valid(model: CameraModel, rays: NDArray[np.float64]) -> NDArray[np.bool_]:
    """True where a ray's field angle is below the fold angle of its azimuth."""
    va = model.valid_field_angles
    theta = np.arccos(np.clip(rays[..., 2], -1.0, 1.0))
    phi = np.arctan2(rays[..., 1], rays[..., 0])
    # va.phi is sorted on [-pi, pi); wrap for periodic interpolation.
    p = np.concatenate([va.phi, va.phi[:1] + 2 * np.pi])
    t = np.concatenate([va.theta_max, va.theta_max[:1]])
    limit = np.interp(np.where(phi < va.phi[0], phi + 2 * np.pi, phi), p, t)
    with np.errstate(invalid="ignore"):
        return theta < limit
