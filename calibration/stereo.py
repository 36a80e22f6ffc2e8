"""Stereo rectification of any camera pair of a rig: pinhole, fisheye, or one of each.

:class:`StereoRectifier` computes the rectifying rotations and projections once [1]_
(``cv2.stereoRectify`` [2]_ for two pinhole cameras, ``cv2.fisheye.stereoRectify`` for two fisheyes;
for a mixed pair the rotations depend on the extrinsics only, so ``cv2.stereoRectify`` is run on
the distortion-free cameras and each camera's own lens model builds its remap table), builds
both remap tables once and applies them to any number of image pairs. Corresponding points then
lie on the same image row: :meth:`StereoRectifier.row_errors` measures how well.

Conventions: ``T_right_left`` maps left-camera coordinates to the right camera (OpenCV's
``stereoCalibrate`` ``R, T``); metres; pixels with the top-left pixel centre at (0, 0).

References
----------
.. [1] A. Fusiello, E. Trucco, A. Verri, "A compact algorithm for rectification of stereo
   pairs", Machine Vision and Applications 12(1), 2000.
.. [2] OpenCV ``cv::stereoRectify`` (Bouguet's algorithm) and ``cv::fisheye::stereoRectify``.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.calibration.models import CameraModel

__all__ = ["StereoRectifier"]

_INTERP = {"nearest": 0, "linear": 1, "cubic": 2, "lanczos": 4}
_Maps = tuple[NDArray[np.float32], NDArray[np.float32]]  # cast target of OpenCV's map tables


class StereoRectifier:
    """Rectify a stereo pair; the remap tables are computed once.

    Parameters
    ----------
    left, right : CameraModel
        The two cameras (any lens models, same image size not required).
    T_right_left : array_like, shape (4, 4)
        Maps left-camera coordinates to the right camera, metres.
    alpha : float
        0 keeps only valid pixels (crop), 1 keeps every source pixel (black borders); passed as
        ``alpha`` to ``cv2.stereoRectify`` and as ``balance`` to the fisheye variant.
    new_size : tuple of int, optional
        ``(width, height)`` of the rectified images; default the left image size.
    interpolation : str
        ``"nearest" | "linear" | "cubic" | "lanczos"``.

    Attributes
    ----------
    R1, R2 : ndarray, shape (3, 3)
        Rotations from each camera's frame to its rectified frame.
    P1, P2 : ndarray, shape (3, 4)
        Rectified projections; ``P2[0, 3] = -fx * B`` (``Tx`` of ROS's camera_info) for a
        horizontal pair.
    Q : ndarray, shape (4, 4)
        Disparity-to-depth matrix (``cv2.reprojectImageTo3D``).
    method : str
        Which OpenCV function computed the rectification.
    maps : tuple of (map_x, map_y) for left and right, float32 (H', W')

    Examples
    --------
    >>> cam = CameraModel.pinhole((64, 48), 60.0)
    >>> T = np.eye(4); T[0, 3] = -0.1
    >>> st = StereoRectifier(cam, cam, T)
    >>> round(st.baseline, 6), round(float(st.P2[0, 3] / st.P2[0, 0]), 6)
    (0.1, -0.1)
    """

    def __init__(
        self,
        left: CameraModel,
        right: CameraModel,
        T_right_left: ArrayLike,
        *,
        alpha: float = 0.0,
        new_size: tuple[int, int] | None = None,
        interpolation: str = "linear",
    ) -> None:
        import cv2

        T = np.asarray(T_right_left, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_right_left must be a 4x4 transform, got shape {T.shape}")
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {alpha}")
        if interpolation not in _INTERP:
            raise ValueError(
                f'interpolation "{interpolation}" is invalid, it must be one of {sorted(_INTERP)}'
            )
        self.left, self.right = left, right
        self.T_right_left = T
        self.interpolation = interpolation
        size = tuple(new_size) if new_size is not None else left.image_size
        R, t = T[:3, :3].copy(), T[:3, 3].reshape(3, 1).copy()
        if left.is_fisheye and right.is_fisheye:
            R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(
                left.K, left.dist, right.K, right.dist, left.image_size, R, t,
                cv2.CALIB_ZERO_DISPARITY, newImageSize=size, balance=alpha,
            )  # fmt: skip
            self.method = "cv2.fisheye.stereoRectify"
        else:
            mixed = left.is_fisheye != right.is_fisheye
            d1 = np.zeros(5) if mixed else left.dist
            d2 = np.zeros(5) if mixed else right.dist
            R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
                left.K, d1, right.K, d2, left.image_size, R, t,
                flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha, newImageSize=size,
            )  # fmt: skip
            self.method = "cv2.stereoRectify" + (" (mixed pair: rotations only)" if mixed else "")
        self.R1, self.R2 = np.asarray(R1, np.float64), np.asarray(R2, np.float64)  # float64 already
        self.P1, self.P2, self.Q = np.asarray(P1, np.float64), np.asarray(P2, np.float64), np.asarray(Q, np.float64)
        self.size = (int(size[0]), int(size[1]))
        self.maps = (
            self._map(left, self.R1, self.P1),
            self._map(right, self.R2, self.P2),
        )

    @classmethod
    def from_rig(cls, rig: Any, left: str | int, right: str | int, **kwargs: Any) -> StereoRectifier:
        """For cameras ``left`` and ``right`` (names or indices) of a
        :class:`~camoptics.calibration.rig.model.RigCalibration`."""
        return cls(
            rig.camera(left).model, rig.camera(right).model, rig.T_cam_cam(left, right), **kwargs
        )

    def _map(
        self, cam: CameraModel, R: NDArray[np.float64], P: NDArray[np.float64]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        import cv2

        # cast: OpenCV's stubs type arrays as MatLike, without the dtype
        if cam.is_fisheye:
            return cast(_Maps, cv2.fisheye.initUndistortRectifyMap(cam.K, cam.dist, R, P, self.size, cv2.CV_32FC1))
        return cast(_Maps, cv2.initUndistortRectifyMap(cam.K, cam.dist, R, P, self.size, cv2.CV_32FC1))

    @property
    def baseline(self) -> float:
        """Distance between the two camera centres, metres."""
        T = self.T_right_left
        return float(np.linalg.norm(T[:3, :3].T @ T[:3, 3]))

    def rectify(
        self, left_image: NDArray[Any], right_image: NDArray[Any], *, border_value: float = 0.0
    ) -> tuple[NDArray[Any], NDArray[Any]]:
        """Rectified images ``(H', W'[, C])`` of a pair (any dtype and channel count)."""
        import cv2

        out = []
        for img, (mx, my), cam in zip((left_image, right_image), self.maps,
                                      (self.left, self.right), strict=True):  # fmt: skip
            a = np.asarray(img)
            if a.shape[:2] != (cam.height, cam.width):
                raise ValueError(
                    f"expected an image of {cam.width}x{cam.height} pixels, got "
                    f"{a.shape[1]}x{a.shape[0]}"
                )
            out.append(
                cv2.remap(a, mx, my, _INTERP[self.interpolation],
                          borderMode=cv2.BORDER_CONSTANT, borderValue=border_value)
            )
        return out[0], out[1]

    def rectify_points(self, pixels: ArrayLike, which: str = "left") -> NDArray[np.float64]:
        """Rectified pixel positions of original pixels, exactly (the camera model's Newton
        unprojection, the rectifying rotation, the rectified projection).

        Parameters
        ----------
        pixels : array_like, shape (..., 2)
        which : str
            ``"left"`` or ``"right"``.
        """
        if which not in ("left", "right"):
            raise ValueError(f'which must be "left" or "right", got {which!r}')
        cam, R, P = (self.left, self.R1, self.P1) if which == "left" else (
            self.right, self.R2, self.P2)  # fmt: skip
        rays = cam.unproject(pixels) @ R.T
        with np.errstate(invalid="ignore", divide="ignore"):
            x = rays[..., 0] / rays[..., 2]
            y = rays[..., 1] / rays[..., 2]
        return np.stack([P[0, 0] * x + P[0, 2], P[1, 1] * y + P[1, 2]], axis=-1)

    def row_errors(self, left_pixels: ArrayLike, right_pixels: ArrayLike) -> NDArray[np.float64]:
        """Row differences ``y_left - y_right`` after rectification of corresponding points,
        pixels (0 for a perfect calibration and noise-free points)."""
        yl = self.rectify_points(left_pixels, "left")[..., 1]
        yr = self.rectify_points(right_pixels, "right")[..., 1]
        return yl - yr

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form of the rectification (no maps)."""
        return {
            "method": self.method,
            "size": list(self.size),
            "R1": self.R1.tolist(),
            "R2": self.R2.tolist(),
            "P1": self.P1.tolist(),
            "P2": self.P2.tolist(),
            "Q": self.Q.tolist(),
            "baseline_m": self.baseline,
        }
