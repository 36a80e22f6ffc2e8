"""Errors of a shape-from-shading result against ground truth, as Zhang et al. 1999 report them.

Zhang, Tsai, Cryer and Shah [1]_ compare SfS algorithms by the **mean and standard deviation of the
depth error** and the **mean error of the surface gradient (p, q)**. Here:

- depth: the recovered normals are integrated (the masked least-squares solver of
  :mod:`camoptics.radiometry.photometric.integrate`, free boundary) unless the method produced heights
  itself; the unknown constant is removed by aligning the means; errors are in pixels (the
  scenes of :mod:`camoptics.radiometry.photometric.render` are in pixel units). The same integration of the
  *true* normals is reported as ``depth_floor_px``: the part of the error due to discretisation;
- gradient: ``sqrt(dp^2 + dq^2)`` averaged over pixels whose true emittance angle is below
  ``max_emittance`` (the gradient is unbounded at the occluding contour);
- the mean and median angle between recovered and true normals, for comparison with
  photometric stereo.

The one-pixel ring of the silhouette is left out of every measure (its true normals are nearly
tangent to the view and the integration is ill-conditioned there).

References
----------
.. [1] R. Zhang, P.-S. Tsai, J. E. Cryer and M. Shah, "Shape from shading: a survey", *IEEE
   TPAMI* 21(8), 690-706, 1999, section 5 (error measures).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from camoptics.radiometry.photometric.gradient import normals_to_gradients
from camoptics.radiometry.photometric.shading._common import SFSResult

__all__ = ["SFSErrors", "evaluate_sfs"]


@dataclass(frozen=True)
class SFSErrors:
    """Zhang et al. 1999 error measures (see the module docstring); lengths in pixels."""

    mean_depth_error_px: float
    std_depth_error_px: float
    depth_floor_px: float
    mean_gradient_error: float
    mean_angular_error_deg: float
    median_angular_error_deg: float
    pixels: int
    coverage: float

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-able dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SFSErrors:
        """Inverse of :meth:`to_dict`."""
        return cls(**d)


def evaluate_sfs(
    result: SFSResult,
    true_normals: ArrayLike,
    true_height: ArrayLike,
    *,
    max_emittance: float = np.deg2rad(75.0),
) -> SFSErrors:
    """Compare an ``SFSResult`` with a scene's true normals and height (pixels).

    Parameters
    ----------
    result : SFSResult
    true_normals : array_like, shape (H, W, 3)
    true_height : array_like, shape (H, W)
        In pixels, like the scenes of :mod:`camoptics.radiometry.photometric.render`.
    max_emittance : float
        Radians; the gradient error is averaged where the true normal is within this of the view.

    Returns
    -------
    SFSErrors
    """
    from camoptics.radiometry.photometric.integrate import integrate_normals
    from camoptics.radiometry.photometric.shading.ikeuchi_horn1981 import boundary_pixels

    nt = np.asarray(true_normals, np.float64)
    zt = np.asarray(true_height, np.float64)
    if nt.shape != (*result.mask.shape, 3) or zt.shape != result.mask.shape:
        raise ValueError(
            f"expected truth of shape {result.mask.shape} (+3), got {nt.shape} and {zt.shape}"
        )
    m = result.mask & ~boundary_pixels(result.mask) & result.valid
    if m.sum() < 9:
        raise ValueError(f"expected at least 9 evaluated pixels, got {int(m.sum())}")
    n = result.normals.astype(np.float64)
    if result.height is not None and np.all(np.isfinite(result.height[m])):
        z = result.height
    else:
        z = integrate_normals(n, m, method="lsq")
    dz = (z - zt)[m]
    dz = dz - dz.mean()
    z0 = integrate_normals(nt, m, method="lsq")
    d0 = (z0 - zt)[m]
    d0 = d0 - d0.mean()
    p, q = normals_to_gradients(np.where(m[..., None], n, [0, 0, 1]))
    pt, qt = normals_to_gradients(np.where(m[..., None], nt, [0, 0, 1]))
    gm = m & (nt[..., 2] >= np.cos(max_emittance)) & (n[..., 2] > 1e-3)
    grad = np.hypot(p - pt, q - qt)[gm]
    ang = np.degrees(np.arccos(np.clip(np.sum(n * nt, axis=-1), -1.0, 1.0)))[m]
    return SFSErrors(
        float(np.mean(np.abs(dz))),
        float(np.std(dz)),
        float(np.mean(np.abs(d0))),
        float(np.mean(grad)) if grad.size else float("nan"),
        float(np.mean(ang)),
        float(np.median(ang)),
        int(m.sum()),
        float(result.valid[result.mask].mean()),
    )
