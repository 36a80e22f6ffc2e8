"""One-shot photometric stereo: three lights of three colours in one RGB image.

Woodham [1]_ notes that "an equivalent to photometric stereo can also be achieved in a single view
by using multiple sources that can be separated by color". With three distant lamps of different
spectra switched on together, camera channel ``c`` of a Lambertian surface of uniform
chromaticity (grey, or any colour folded into the mixing) reads

    I_c = rho * sum_k M_ck max(0, s_k . n),   i.e.  I = rho M S n = A b   where lit by all three,

with ``M_ck`` the response of channel ``c`` to lamp ``k`` (the crosstalk matrix: identity for
pure red, green and blue lamps seen through non-overlapping filters) and ``S`` the 3 x 3 light
directions. The normal is ``b / |b|`` with ``b = A^-1 I``, one 3 x 3 inverse for the whole
image. ``A`` is known from ``M`` and ``S``, or calibrated in one shot from an object of known
shape and the same material under the same lamps (a sphere: :func:`calibrate_colour_mixing`, as
Brostow et al. do [2]_),
which needs neither the lamps' directions nor their spectra. Pixels where a lamp is predicted
in attached shadow (``s_k . n <= 0`` for the recovered normal, when ``S`` is known) or with a
non-positive predicted reading are flagged.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining shape from shading", in *Image
   Understanding 1984*, section 4 (photometric stereo in a single view, lights separated by
   colour).
.. [2] G. J. Brostow, C. Hernández, G. Vogiatzis, B. Stenger, R. Cipolla, "Video normals from
   colored lights", IEEE TPAMI 33(10), 2011 (the 3 x 3 mixing calibrated on an object of known
   shape).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from camoptics.radiometry.photometric.readings import check_lights, dtype_scale

__all__ = ["ColourStereoResult", "calibrate_colour_mixing", "colour_photometric_stereo"]


@dataclass(frozen=True)
class ColourStereoResult:
    """Normals from one RGB image under three coloured lamps.

    Attributes
    ----------
    normals : (H, W, 3) float32 unit normals, viewer frame; 0 outside the mask.
    albedo : (H, W) float32 ``|b|`` (relative to the calibration object, or to ``rho`` = 1).
    shadowed : (H, W) bool
        Pixels where a lamp is predicted in attached shadow (the linear model fails there).
    A : (3, 3) the channel-from-``b`` matrix used.
    """

    normals: NDArray[np.float32]
    albedo: NDArray[np.float32]
    shadowed: NDArray[np.bool_]
    A: NDArray[np.float64]


def _rgb(image: ArrayLike) -> NDArray[np.float64]:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"expected one RGB image (H, W, 3), got shape {img.shape}")
    return img[..., :3].astype(np.float64) * dtype_scale(img.dtype)


def calibrate_colour_mixing(
    image: ArrayLike, normals: ArrayLike, mask: ArrayLike, *, min_shade: float = 0.05,
    lights: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """``A`` (3 x 3) with ``I = A n`` from one image of a calibration object of unit albedo.

    Parameters
    ----------
    image : (H, W, 3)
        The calibration object (a sphere) under the three lamps.
    normals : (H, W, 3)
        Its known normals.
    mask : (H, W) bool
        Pixels to use. With ``lights`` given only pixels lit by all three (``s_k . n >
        min_shade``) are used; without, the pixels whose three readings all exceed ``min_shade``
        of their channel's maximum, which is right only without crosstalk (a lamp leaking into
        another channel keeps it lit where that channel's own lamp is in shadow): give the
        directions, or a mask of pixels lit by all three.

    Returns
    -------
    (3, 3) ndarray, least squares over the pixels.
    """
    img = _rgb(image)
    n = np.asarray(normals, np.float64)
    m = np.asarray(mask, bool)
    if n.shape != img.shape or m.shape != img.shape[:2]:
        raise ValueError(
            f"expected normals {img.shape} and mask {img.shape[:2]}, got {n.shape} and {m.shape}"
        )
    if lights is not None:
        S = check_lights(lights, 3)
        m = m & ((n @ S.T) > min_shade).all(axis=-1)
    else:
        peak = img[m].max(axis=0)
        m = m & (img > min_shade * peak).all(axis=-1)
    if m.sum() < 10:
        raise ValueError(f"expected at least 10 calibration pixels lit by all lamps, got {m.sum()}")
    X, Y = n[m], img[m]
    At, *_ = np.linalg.lstsq(X, Y, rcond=None)  # Y = X A^T
    return At.T


def colour_photometric_stereo(
    image: ArrayLike, mask: ArrayLike | None = None, *, lights: ArrayLike | None = None,
    mixing: ArrayLike | None = None, A: ArrayLike | None = None,
) -> ColourStereoResult:
    """Normals from one RGB image under three lamps of different colours (module docstring).

    Parameters
    ----------
    image : (H, W, 3) array
        Linear RGB (uint8 / uint16 scaled to [0, 1]).
    mask : (H, W) bool, optional
    lights : (3, 3), optional
        The lamps' directions (rows), viewer frame; with ``mixing`` they give ``A = M S``.
    mixing : (3, 3), optional
        ``M[c, k]``: response of channel ``c`` to lamp ``k`` (default identity: lamp k is seen
        by channel k only).
    A : (3, 3), optional
        Instead of ``lights`` and ``mixing``: the calibrated matrix
        (:func:`calibrate_colour_mixing`).

    Returns
    -------
    ColourStereoResult
    """
    img = _rgb(image)
    h, w = img.shape[:2]
    m = np.ones((h, w), bool) if mask is None else np.asarray(mask, bool)
    if m.shape != (h, w):
        raise ValueError(f"expected a mask of shape {(h, w)}, got {m.shape}")
    S = None
    if A is None:
        if lights is None:
            raise ValueError("expected the lamps' directions (lights=) or a calibrated A, got neither")
        S = check_lights(lights, 3)
        Mx = np.eye(3) if mixing is None else np.asarray(mixing, np.float64)
        if Mx.shape != (3, 3):
            raise ValueError(f"mixing: expected a 3 x 3 matrix, got {Mx.shape}")
        Am = Mx @ S
    else:
        Am = np.asarray(A, np.float64)
        if Am.shape != (3, 3):
            raise ValueError(f"A: expected a 3 x 3 matrix, got {Am.shape}")
        if lights is not None:
            S = check_lights(lights, 3)
    cond = np.linalg.cond(Am)
    if not cond < 1e8:
        raise ValueError(f"expected an invertible mixing of the three lamps, got condition {cond:.3g}")
    b = img[m] @ np.linalg.inv(Am).T  # (P, 3): b = A^-1 I, one inverse for all pixels
    rho = np.linalg.norm(b, axis=1)
    n = b / np.maximum(rho, 1e-12)[:, None]
    shadow = np.any(img[m] <= 0, axis=1) | (rho <= 0)
    if S is not None:
        shadow |= ((n @ S.T) <= 0).any(axis=1)
    normals = np.zeros((h, w, 3), np.float32)
    albedo = np.zeros((h, w), np.float32)
    shadowed = np.zeros((h, w), bool)
    normals[m], albedo[m], shadowed[m] = n, rho, shadow
    return ColourStereoResult(normals, albedo, shadowed, Am)
