"""From image stacks to reading matrices: the input checks and pixel gathering every photometric
stereo method shares.

A *reading matrix* ``M`` is ``(K, P)``: the grey value of each of ``P`` pixels under each of ``K``
lights, already divided by the light's intensity, so that a Lambertian pixel with ``b = rho n``
reads ``M[:, p] = max(0, S b)`` for unit light directions ``S`` (K, 3). The solvers
(:mod:`.solvers`, :mod:`.robust`) work on such matrices only; :func:`gather_readings` makes them
from an image stack without a loop over pixels.

Integer images are scaled to [0, 1] (``uint8`` by 1/255, ``uint16`` by 1/65535); a reading at the
largest code of its type is *saturated* (the sensor clipped it) and is reported as such, so robust
methods can drop it. A NaN reading counts as no reading (0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "GRAY_WEIGHTS",
    "Readings",
    "as_image_stack",
    "channel_gains",
    "check_lights",
    "dtype_scale",
    "gather_readings",
]

#: Colour-to-grey weights (Matlab ``rgb2gray``, ITU-R BT.601) used for the normals. With them the
#: least-squares result on DiLiGenT ball matches the official baseline to 0.08 deg mean (the
#: choice moves the result by 0.1-0.4 deg; Shi et al. 2019 do not state theirs).
GRAY_WEIGHTS = (0.2989, 0.5870, 0.1140)


def as_image_stack(images: ArrayLike | Sequence[ArrayLike]) -> NDArray[Any]:
    """The images as one ``(K, H, W)`` or ``(K, H, W, C)`` array (no copy of an array input).

    Raises
    ------
    ValueError
        No images, images of different sizes (naming the first offender), or a wrong rank.
    """
    if isinstance(images, np.ndarray):
        stack = images
    else:
        seq = [np.asarray(im) for im in images]  # type: ignore[union-attr]
        if not seq:
            raise ValueError("expected at least 3 images, got 0")
        for i, im in enumerate(seq):
            if im.shape != seq[0].shape:
                raise ValueError(
                    f"images of different sizes: image {i} has shape {im.shape}, expected "
                    f"{seq[0].shape} like image 0"
                )
        stack = np.stack(seq)
    if stack.ndim not in (3, 4):
        raise ValueError(f"expected images of shape (K, H, W) or (K, H, W, C), got {stack.shape}")
    return stack


def check_lights(lights: ArrayLike, k: int, *, minimum: int = 3) -> NDArray[np.float64]:
    """Unit light directions ``(K, 3)`` after checking count, finiteness and (for three or more)
    that they are not coplanar (condition number of ``S^T S`` below 1e10)."""
    s = np.asarray(lights, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 3:
        raise ValueError(f"expected light directions of shape (K, 3), got {s.shape}")
    if s.shape[0] != k:
        raise ValueError(f"expected {k} light directions (one per image), got {s.shape[0]}")
    if k < minimum:
        raise ValueError(f"photometric stereo needs at least {minimum} lights, got {k}")
    norms = np.linalg.norm(s, axis=1)
    if np.any(norms <= 0) or not np.all(np.isfinite(norms)):
        raise ValueError("expected non-zero finite light directions, got a zero or non-finite row")
    s = s / norms[:, None]
    if k >= 3:
        sv = np.linalg.svd(s, compute_uv=False)
        cond = float(sv[0] ** 2 / sv[-1] ** 2) if sv[-1] > 0 else float("inf")
        if cond > 1e10:
            raise ValueError(
                f"light directions are coplanar: S^T S is singular (condition number {cond:.3g}); "
                "photometric stereo needs 3 non-coplanar lights"
            )
    return s


def dtype_scale(dtype: np.dtype[Any]) -> float:
    """Factor taking integer codes to [0, 1] (1 for floats)."""
    if dtype == np.uint8:
        return 1.0 / 255.0
    if dtype == np.uint16:
        return 1.0 / 65535.0
    return 1.0


def channel_gains(
    intensities: ArrayLike | None, k: int, c: int, scale: float
) -> NDArray[np.float32]:
    """(K, C) factors turning raw readings into readings under unit-intensity lights.

    Parameters
    ----------
    intensities : (K,) or (K, C), optional
        Relative light intensities (DiLiGenT ``light_intensities.txt``); None = all equal.
    k, c : int
        Number of lights and of colour channels.
    scale : float
        The dtype scale (:func:`dtype_scale`).
    """
    if intensities is None:
        e = np.ones((k, c))
    else:
        e = np.asarray(intensities, dtype=np.float64)
        if e.ndim == 1:
            e = e[:, None]
        if e.shape[0] != k or e.shape[1] not in (1, c):
            raise ValueError(
                f"expected light intensities of shape ({k},) or ({k}, {c}), got {e.shape}"
            )
        if np.any(e <= 0) or not np.all(np.isfinite(e)):
            raise ValueError("expected positive finite light intensities, got a value <= 0")
        e = np.broadcast_to(e, (k, c))
    return (scale / e).astype(np.float32)


@dataclass(frozen=True)
class Readings:
    """The readings of the chosen pixels (see the module docstring).

    Attributes
    ----------
    gray : ndarray, shape (K, P), float32
        Grey readings under unit lights (C-contiguous).
    colour : ndarray, shape (K, P, C), float32
        The same per channel.
    saturated : ndarray of bool, shape (K, P), or None
        Readings with a channel at the largest code of an integer input (None for floats).
    """

    gray: NDArray[np.float32]
    colour: NDArray[np.float32]
    saturated: NDArray[np.bool_] | None


def gather_readings(
    stack: NDArray[Any], idx: NDArray[np.intp] | slice, gains: NDArray[np.float32],
    gray_weights: NDArray[np.float32],
) -> Readings:
    """Readings of the pixels ``idx`` (flat indices into H x W, or a slice) of a stack.

    ``gains`` come from :func:`channel_gains`; ``gray_weights`` (C,) sum to 1.
    """
    k = stack.shape[0]
    flat = stack.reshape(k, -1, *stack.shape[3:]) if stack.ndim == 4 else stack.reshape(k, -1)
    sub = flat[:, idx]
    if sub.ndim == 2:
        sub = sub[..., None]
    saturated = None
    if np.issubdtype(sub.dtype, np.integer):
        saturated = (sub == np.iinfo(sub.dtype).max).any(axis=2)
    col = sub.astype(np.float32) * gains[:, None, :]
    col = np.nan_to_num(col, nan=0.0, posinf=0.0, neginf=0.0)  # a NaN reading = no reading
    if col.shape[2] == 1:
        gray = col[..., 0]
    else:
        gray = np.tensordot(col, gray_weights, axes=([2], [0]))
    return Readings(np.ascontiguousarray(gray, dtype=np.float32), col, saturated)
