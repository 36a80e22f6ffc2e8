"""Woodham's table lookup: photometric stereo for any reflectance calibrated on a sphere.

After an initial calibration step (Woodham 1994 [2]_) with an object of known shape and the same
material under the same lights (a sphere shows every visible orientation), the normal of a pixel is
found by looking up its vector of readings, scaled to unit length to remove the albedo, in the table
of the sphere's reading vectors (Woodham 1984 [1]_, section 4: "purely local and may be implemented
by table lookup"). Inverted here by nearest-neighbour search (a k-d tree).

References
----------
.. [1] R. J. Woodham, "Photometric methods for determining shape from shading", in *Image
   Understanding 1984*, section 4.
.. [2] R. J. Woodham, "Gradient and curvature from the photometric-stereo method, including
   local confidence estimation", JOSA A 11(11), 3050-3068, 1994 (calibration from a sphere).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.photometric.readings import (
    GRAY_WEIGHTS,
    as_image_stack,
    channel_gains,
    dtype_scale,
    gather_readings,
)

__all__ = ["LookupTable", "calibrate_lookup_table", "lookup_normals", "sphere_normals"]


@dataclass(frozen=True)
class LookupTable:
    """Woodham's calibration table: normalised reading vectors of a sphere and their normals.

    Attributes
    ----------
    keys : ndarray, shape (N, K), float32
        Reading vectors of the calibration sphere's pixels, each scaled to unit length (removes
        the albedo; Woodham's intensity ratios).
    normals : ndarray, shape (N, 3), float32
        Sphere normals of those pixels (viewer frame).
    gray_weights : tuple of float
        Colour-to-grey weights used when the keys were made.
    """

    keys: NDArray[np.float32]
    normals: NDArray[np.float32]
    gray_weights: tuple[float, ...] = GRAY_WEIGHTS

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the table."""
        return {"keys": self.keys, "normals": self.normals, "gray_weights": list(self.gray_weights)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LookupTable:
        """Inverse of :meth:`to_dict`."""
        return cls(
            np.asarray(d["keys"], np.float32), np.asarray(d["normals"], np.float32),
            tuple(d.get("gray_weights", GRAY_WEIGHTS)),
        )


def sphere_normals(
    shape: tuple[int, int], center_xy: tuple[float, float], radius_px: float
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Normals of a sphere seen orthographically, and its disc mask.

    Parameters
    ----------
    shape : (H, W)
        Image size in pixels.
    center_xy : (x, y)
        Centre of the sphere's image in pixels (column, row; top-left pixel centre (0, 0)).
    radius_px : float
        Radius of the sphere's image in pixels.

    Returns
    -------
    normals : (H, W, 3) float32, viewer frame, 0 outside the disc
    mask : (H, W) bool, the pixels strictly inside the disc
    """
    h, w = shape
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    nx = (cols - center_xy[0]) / radius_px
    ny = -(rows - center_xy[1]) / radius_px  # viewer y is up, rows go down
    r2 = nx * nx + ny * ny
    mask = r2 < 1.0
    nz = np.sqrt(np.clip(1 - r2, 0, None))
    n = np.stack([nx, ny, nz], axis=-1) * mask[..., None]
    return n.astype(np.float32), mask


def calibrate_lookup_table(
    images: ArrayLike | Sequence[ArrayLike],
    normals: ArrayLike,
    mask: ArrayLike,
    *,
    intensities: ArrayLike | None = None,
    gray_weights: Sequence[float] = GRAY_WEIGHTS,
    min_reading: float = 1e-6,
) -> LookupTable:
    """Calibrate Woodham's lookup table from images of a sphere of the object's material.

    Parameters
    ----------
    images : (K, H, W[, C]) array or sequence of images
        The calibration object (a sphere) under the same K lights as the object.
    normals : (H, W, 3) array
        Its known normals (e.g. from :func:`sphere_normals` with the fitted circle).
    mask : (H, W) bool array
        Pixels to use.
    intensities : (K,) or (K, C), optional
        Light intensities (as in :func:`~camoptics.radiometry.photometric.stereo.photometric_stereo`).

    Returns
    -------
    LookupTable

    References
    ----------
    .. [1] R. J. Woodham, "Photometric methods for determining shape from shading", 1984,
       section 4 ("after an initial calibration step, ... implemented by table lookup").
    .. [2] R. J. Woodham, "Gradient and curvature from the photometric-stereo method, including
       local confidence estimation", JOSA A 11(11), 1994 (calibration from a sphere).
    """
    stack = as_image_stack(images)
    k, h, w = stack.shape[:3]
    m = np.asarray(mask, bool)
    nrm = np.asarray(normals, np.float32)
    if m.shape != (h, w) or nrm.shape != (h, w, 3):
        raise ValueError(
            f"expected mask ({h}, {w}) and normals ({h}, {w}, 3), got {m.shape} and {nrm.shape}"
        )
    c = 1 if stack.ndim == 3 else stack.shape[3]
    gains = channel_gains(intensities, k, c, dtype_scale(stack.dtype))
    idx = np.flatnonzero(m)
    gw = np.asarray(gray_weights, np.float32)[:c]
    gray = gather_readings(stack, idx, gains, gw / gw.sum()).gray
    length = np.linalg.norm(gray, axis=0)
    ok = length > min_reading
    keys = (gray[:, ok] / length[ok]).T
    return LookupTable(
        np.ascontiguousarray(keys, np.float32),
        nrm.reshape(-1, 3)[idx[ok]].astype(np.float32),
        tuple(float(x) for x in gray_weights),
    )


def lookup_normals(
    table: LookupTable, gray: NDArray[np.float32], S: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``b = rho n`` per pixel: the normal of the nearest table key to each unit reading vector
    (Woodham's lookup), the albedo by least squares given that normal.

    Parameters
    ----------
    table : LookupTable
    gray : (K, P) readings under unit lights (:mod:`.readings`).
    S : (K, 3) unit light directions (for the albedo).
    """
    from scipy.spatial import cKDTree

    length = np.linalg.norm(gray, axis=0)
    keys = (gray / np.maximum(length, 1e-30)).T
    _, nearest = cKDTree(table.keys).query(keys, k=1)
    n = table.normals[nearest].astype(np.float64)
    shade = np.clip(S @ n.T, 0, None)  # (K, P)
    rho = (shade * gray).sum(axis=0) / np.maximum((shade * shade).sum(axis=0), 1e-30)
    return n * rho[:, None]
