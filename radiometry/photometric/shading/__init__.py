"""Shape from shading: surface orientation from one image, a known light and reflectance.

:func:`shape_from_shading` dispatches by ``method=`` to one module per paper:

``"ikeuchi-horn"``
    :mod:`.ikeuchi_horn1981`, the iterative minimisation of brightness error plus smoothness in
    stereographic coordinates with occluding-contour boundary conditions (Woodham eqs. 17-22).
``"strips"``
    :mod:`.horn_strips`, Horn's characteristic-strip expansion (Woodham eqs. 15-16) from a small
    curve around a singular point.

:func:`evaluate_sfs` reports the errors of Zhang et al. 1999 (mean and standard deviation of the
depth error after integration, mean gradient error) against a ground-truth scene.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from camoptics.radiometry.photometric.shading._common import (
    SFSResult,
    Shading,
    check_image_mask,
    make_shading,
)
from camoptics.radiometry.photometric.shading.evaluate import SFSErrors, evaluate_sfs

# imported under other names: the package's attributes horn_strips and ikeuchi_horn1981 stay the
# modules (with their notes and references), not the functions of the same names
from camoptics.radiometry.photometric.shading.horn_strips import horn_strips as _strips
from camoptics.radiometry.photometric.shading.ikeuchi_horn1981 import ikeuchi_horn1981 as _ikeuchi_horn

__all__ = [
    "METHODS",
    "SFSErrors",
    "SFSResult",
    "Shading",
    "evaluate_sfs",
    "shape_from_shading",
]

#: Shape-from-shading methods by name.
METHODS: dict[str, Callable[..., SFSResult]] = {
    "ikeuchi-horn": _ikeuchi_horn,
    "strips": _strips,
}


def shape_from_shading(
    image: ArrayLike,
    light: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    method: str = "ikeuchi-horn",
    reflectance: str | Callable[..., Any] = "lambertian",
    albedo: float | None = None,
    reflectance_params: dict[str, Any] | None = None,
    **kwargs: Any,
) -> SFSResult:
    """Recover surface normals from one shaded image.

    Parameters
    ----------
    image : array_like, shape (H, W) or (H, W, 3)
        Linear brightness (colour is converted with the Rec. 601 weights 0.2989, 0.5870, 0.1140).
    light : array_like, shape (3,)
        Direction towards the distant source, viewer frame (x right, y up, z towards the viewer).
    mask : array_like of bool, optional
        The object (default: pixels brighter than 0). Its edge is the occluding contour.
    method : {"ikeuchi-horn", "strips"}
    reflectance : str or callable
        Reflectance function of the material (default Lambertian).
    albedo : float, optional
        Albedo x source intensity: the brightness of a surface facing the light. Default: the
        99th percentile of the brightness in the mask (a Lambertian object shows points facing
        the light; the percentile ignores small highlights: on DiLiGenT's ball image 52 it gives
        0.146 where the maximum is 0.92 and the true value 0.133). Give it when known.
    reflectance_params : dict, optional
        Parameters of the reflectance function.
    **kwargs
        Method parameters (``lam=``, ``iterations=`` for Ikeuchi-Horn; ``step=`` for strips).

    Returns
    -------
    SFSResult
    """
    if method not in METHODS:
        raise ValueError(f'"{method}" method is invalid, it must be one of {sorted(METHODS)}')
    img, m = check_image_mask(image, mask)
    if albedo is None:
        albedo = float(np.percentile(img[m], 99.0))
        if not albedo > 0:
            raise ValueError("image: expected some brightness inside the mask, got all zero")
    shading = make_shading(light, reflectance, albedo, **(reflectance_params or {}))
    # Work on the object's bounding box (plus a margin): the methods' cost scales with the
    # array size, and a small object in a large frame (DiLiGenT: 16k of 313k pixels) is common.
    rows, cols = np.nonzero(m)
    pad = 4
    r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, m.shape[0])
    c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, m.shape[1])
    res = METHODS[method](img[r0:r1, c0:c1], m[r0:r1, c0:c1], shading, **kwargs)
    if (r0, r1, c0, c1) == (0, m.shape[0], 0, m.shape[1]):
        return res
    normals = np.zeros((*m.shape, 3), np.float32)
    normals[r0:r1, c0:c1] = res.normals
    valid = np.zeros(m.shape, bool)
    valid[r0:r1, c0:c1] = res.valid
    height = None
    if res.height is not None:
        height = np.full(m.shape, np.nan)
        height[r0:r1, c0:c1] = res.height
    info = {**res.info, "crop_rows_cols": (int(r0), int(r1), int(c0), int(c1))}
    return replace(res, normals=normals, mask=m.copy(), valid=valid, height=height, info=info)
